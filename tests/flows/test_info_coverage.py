"""`embodiswap info` shows how well the robot covers the human arm (the quality step's numbers)."""

from embodiswap.flows.commands.info import describe
from embodiswap.storage.dataset import ClipAttrs, Dataset


def test_info_reports_robot_over_actor(tmp_path):
    ds = Dataset.create(tmp_path / "d.zarr")
    K = [[100.0, 0, 16], [0, 100.0, 12], [0, 0, 1]]
    for cid in ("a", "b"):
        ds.create_clip(cid, ClipAttrs(source="test", action="place", hand="right", fps=30.0, K=K, size=(32, 24), num_frames=2))
    ds.clip("a").update_attrs(quality={"robot_actor_coverage": 0.71, "robot_actor_area_ratio": 1.3, "coverage_frames": 2,
                                       "hands_left_share": 0.5, "hands_left_frames": [1]})
    clips = {c["id"]: c for c in describe(Dataset.open(ds.path, mode="r"))["clips"]}
    assert clips["a"]["robot_over_actor"] == {"coverage": 0.71, "area_ratio": 1.3, "frames": 2, "hands_left": 0.5,
                                              "hands_left_frames": [1], "oversize_frames": None}
    assert clips["b"]["robot_over_actor"] is None


def test_info_lists_the_frames_where_the_robot_is_much_larger_than_the_arm(tmp_path, capsys):
    from embodiswap.flows.commands.info import _print_tables

    ds = Dataset.create(tmp_path / "d.zarr")
    ds.create_clip("a", ClipAttrs(source="test", action="place", hand="right", fps=30.0, K=[[100.0, 0, 16], [0, 100.0, 12], [0, 0, 1]],
                                  size=(32, 24), num_frames=40))
    ds.clip("a").update_attrs(quality={"robot_actor_coverage": 0.68, "robot_actor_area_ratio": 1.33, "coverage_frames": 21,
                                       "robot_actor_oversize_frames": [33, 34, 35, 36]})
    report = describe(Dataset.open(ds.path, mode="r"))
    assert report["clips"][0]["robot_over_actor"]["oversize_frames"] == [33, 34, 35, 36]
    _print_tables(report)
    out = capsys.readouterr().out
    assert "robot over 3x the arm" in out and "4 (frames 33, 34, 35, 36)" in out


def test_info_lists_the_hands_left_frames():
    from embodiswap.flows.commands.info import _frames_list

    assert _frames_list([]) == "" and _frames_list(None) == ""
    assert _frames_list([40]) == " (frame 40)"
    assert _frames_list([1, 40, 84, 108]) == " (frames 1, 40, 84, 108)"
    assert _frames_list(list(range(10))) == " (frames 0, 1, 2, 3, 4, 5 and 4 more)"


def test_info_counts_the_frames_where_the_other_hand_was_an_object(tmp_path, capsys):
    from embodiswap.flows.commands.info import _print_tables

    ds = Dataset.create(tmp_path / "d.zarr")
    ds.create_clip("a", ClipAttrs(source="test", action="place", hand="right", fps=30.0, K=[[100.0, 0, 16], [0, 100.0, 12], [0, 0, 1]],
                                  size=(32, 24), num_frames=2))
    ds.clip("a").update_attrs(hands_detection_rate=1.0, ik_valid_fraction=1.0, segment_not_wearer_frames=14,
                              segment_skin_arm_frames=9)
    report = describe(Dataset.open(ds.path, mode="r"))
    assert report["clips"][0]["yield"]["not_wearer"] == 14
    assert report["clips"][0]["yield"]["skin_arms"] == 9
    _print_tables(report)
    out = capsys.readouterr().out
    table = out[out.index("frames with a hand found"):]
    assert "other hand" in table and "an object" in table
    row = next(line for line in table.splitlines() if line.startswith("│ a "))
    assert row.rstrip(" │").endswith("14")  # the last column
    assert [c.strip() for c in row.strip("│ ").split("│")][-2] == "9"  # arms by skin, before it
    assert "arms by skin" in table
