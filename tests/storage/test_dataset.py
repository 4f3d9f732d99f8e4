"""The Zarr dataset: constructors, clips, arrays, step markers, idempotence, concurrency."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import zarr

from embodiswap.storage import schema
from embodiswap.storage.dataset import (
    DEFAULT_IMAGE_CODEC,
    SCHEMA_VERSION,
    ClipAttrs,
    Dataset,
    DatasetError,
    StepMarker,
    content_hash,
    describe_error,
)

W, H, T = 64, 48, 6


def tree_bytes(root: Path) -> dict[str, bytes]:
    """Every file under root, by relative path."""
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def write_clip(ds: Dataset, clip_id: str, attrs: ClipAttrs, arrays: dict[str, np.ndarray]) -> list[dict]:
    clip = ds.create_clip(clip_id, attrs)
    return [clip.write_array(name, data) for name, data in arrays.items()]


# -- constructors ---------------------------------------------------------------------------


def test_create_writes_root_attrs_and_open_reads_them(tmp_path):
    ds = Dataset.create(tmp_path / "d.zarr", attrs={"robot": "panda", "settings": {"fps": 30}})
    again = Dataset.open(tmp_path / "d.zarr", mode="r")
    assert again.attrs["schema_version"] == SCHEMA_VERSION
    assert again.attrs["created_by"].startswith("embodiswap")
    assert again.attrs["robot"] == "panda" and again.attrs["settings"] == {"fps": 30}
    assert again.image_codec == DEFAULT_IMAGE_CODEC == ds.image_codec
    assert again.clip_ids() == []
    node = json.loads((tmp_path / "d.zarr" / "zarr.json").read_text())
    assert node["zarr_format"] == 3 and node["node_type"] == "group"


def test_create_on_existing_dataset_is_idempotent_and_merges_attrs(tmp_path, make_attrs):
    path = tmp_path / "d.zarr"
    ds = Dataset.create(path, attrs={"robot": "panda"}, image_codec="zstd")
    ds.create_clip("c0", make_attrs())
    before = tree_bytes(path)
    ds2 = Dataset.create(path, attrs={"robot": "panda"})
    assert tree_bytes(path) == before, "re-creating with the same attrs must not rewrite anything"
    assert ds2.image_codec == "zstd:3" and ds2.clip_ids() == ["c0"]
    Dataset.create(path, attrs={"pipeline": {"k": 1}})
    assert Dataset.open(path).attrs["robot"] == "panda"
    assert Dataset.open(path).attrs["pipeline"] == {"k": 1}


def test_create_refuses_other_image_codec_reserved_attrs_and_foreign_folders(tmp_path):
    path = tmp_path / "d.zarr"
    Dataset.create(path, image_codec="jpeg:90")
    with pytest.raises(DatasetError, match="stores images as 'jpeg:90'"):
        Dataset.create(path, image_codec="avif:80")
    Dataset.create(path, image_codec="jpeg")  # same codec spelled short
    with pytest.raises(DatasetError, match="schema_version"):
        Dataset.create(tmp_path / "e.zarr", attrs={"schema_version": 9})
    with pytest.raises(DatasetError, match="unknown codec"):
        Dataset.create(tmp_path / "f.zarr", image_codec="gif")
    foreign = tmp_path / "notes"
    foreign.mkdir()
    (foreign / "a.txt").write_text("x")
    with pytest.raises(DatasetError, match="is not a dataset"):
        Dataset.create(foreign)
    with pytest.raises(DatasetError, match="is a file"):
        Dataset.create(foreign / "a.txt")
    assert (foreign / "a.txt").read_text() == "x"


def test_open_refuses_what_is_not_a_dataset(tmp_path):
    with pytest.raises(DatasetError, match="no dataset at .*missing.zarr"):
        Dataset.open(tmp_path / "missing.zarr")
    (tmp_path / "plain").mkdir()
    with pytest.raises(DatasetError, match="plain is not a dataset: no zarr.json"):
        Dataset.open(tmp_path / "plain")
    zarr.open_group(tmp_path / "group.zarr", mode="w", attributes={"x": 1})
    with pytest.raises(DatasetError, match="not an embodiswap dataset"):
        Dataset.open(tmp_path / "group.zarr")
    zarr.create_array(tmp_path / "array.zarr", shape=(2,), dtype="f4")
    with pytest.raises(DatasetError, match="is a Zarr array"):
        Dataset.open(tmp_path / "array.zarr")
    zarr.open_group(tmp_path / "v2.zarr", mode="w", zarr_format=2)
    with pytest.raises(DatasetError, match="Zarr v2"):
        Dataset.open(tmp_path / "v2.zarr")
    with pytest.raises(DatasetError, match="mode"):
        Dataset.open(tmp_path / "group.zarr", mode="w")


def test_open_refuses_another_schema_version(tmp_path):
    path = tmp_path / "d.zarr"
    Dataset.create(path)
    meta = json.loads((path / "zarr.json").read_text())
    meta["attributes"]["schema_version"] = SCHEMA_VERSION + 1
    (path / "zarr.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match=f"schema_version {SCHEMA_VERSION + 1}; this embodiswap reads schema_version {SCHEMA_VERSION}"):
        Dataset.open(path)
    with pytest.raises(DatasetError, match="schema_version"):
        Dataset.create(path)


def test_read_only_dataset_refuses_writes(tmp_path, make_attrs):
    Dataset.create(tmp_path / "d.zarr").create_clip("c0", make_attrs())
    ds = Dataset.open(tmp_path / "d.zarr", mode="r")
    clip = ds.clip("c0")
    for write in (
        lambda: ds.create_clip("c1", make_attrs()),
        lambda: ds.update_attrs(robot="x"),
        lambda: clip.write_array("ik/valid", np.ones(T, bool)),
        lambda: clip.mark_step("ik", key="k"),
        lambda: clip.delete("ik"),
    ):
        with pytest.raises(DatasetError, match="read-only"):
            write()
    assert ds.clip_ids() == ["c0"] and clip.array_names() == [] and clip.steps() == {}


# -- clips -------------------------------------------------------------------------------------


def test_clips_are_listed_sorted_and_a_missing_one_names_the_known(tmp_path, make_attrs):
    ds = Dataset.create(tmp_path / "d.zarr")
    for cid in ("b-2", "a_1", "c.3"):
        ds.create_clip(cid, make_attrs())
    assert ds.clip_ids() == ["a_1", "b-2", "c.3"]
    assert ds.has_clip("a_1") and not ds.has_clip("zz") and not ds.has_clip("../x")
    with pytest.raises(DatasetError, match="no clip 'zz' .* known clips: a_1, b-2, c.3"):
        ds.clip("zz")
    for bad in ("", "../up", "a/b", ".hidden", "sp ace"):
        with pytest.raises(DatasetError, match="invalid clip id"):
            ds.create_clip(bad, make_attrs())


def test_clip_attrs_round_trip_and_validation(tmp_path, make_attrs):
    ds = Dataset.create(tmp_path / "d.zarr")
    attrs = make_attrs(seed=3)
    clip = ds.create_clip("c0", attrs)
    assert clip.info == attrs
    stored = clip.attrs
    assert stored["K"] == attrs.K and stored["size"] == [W, H] and stored["steps"] == {}
    assert stored["extra"] == {"seed": 3}
    clip.update_attrs(content_hash="abc", note="hello")
    assert clip.info.content_hash == "abc" and clip.attrs["note"] == "hello"
    with pytest.raises(DatasetError, match="hand"):
        clip.update_attrs(hand="middle")
    assert clip.info.hand == "right"
    with pytest.raises(DatasetError, match="mark_step"):
        clip.update_attrs(steps={})
    with pytest.raises(ValueError, match="3x3"):
        ClipAttrs(source="s", action="a", hand="left", fps=30, K=[[1, 0], [0, 1]], size=(4, 4), num_frames=1)
    with pytest.raises(ValueError, match="fps"):
        ClipAttrs(source="s", action="a", hand="left", fps=0, K=np.eye(3).tolist(), size=(4, 4), num_frames=1)
    with pytest.raises(DatasetError, match="bad attributes"):
        ds.create_clip("c1", {"source": "s"})


def test_create_clip_is_idempotent_and_new_attrs_reset_the_steps(tmp_path, make_attrs):
    ds = Dataset.create(tmp_path / "d.zarr")
    clip = ds.create_clip("c0", make_attrs())
    clip.write_array("ik/valid", np.ones(T, bool))
    clip.mark_step("ik", key="k1")
    again = ds.create_clip("c0", make_attrs())
    assert again.steps()["ik"].key == "k1" and again.array_names() == ["ik/valid"]
    clip.update_attrs(content_hash="h1")
    assert ds.create_clip("c0", make_attrs()).steps()["ik"].key == "k1", "no content hash given: keep it"
    assert clip.info.content_hash == "h1"
    assert ds.create_clip("c0", make_attrs().model_copy(update={"content_hash": "h2"})).steps() == {}
    clip.mark_step("ik", key="k1")
    changed = ds.create_clip("c0", make_attrs(num_frames=T + 1))
    assert changed.info.num_frames == T + 1
    assert changed.steps() == {}, "a clip whose source changed must redo every step"


def test_delete_clip(tmp_path, make_attrs):
    ds = Dataset.create(tmp_path / "d.zarr")
    ds.create_clip("c0", make_attrs()).write_array("ik/valid", np.ones(T, bool))
    ds.create_clip("c1", make_attrs())
    ds.delete_clip("c0")
    ds.delete_clip("c0")
    assert ds.clip_ids() == ["c1"]
    assert sorted(p.name for p in (tmp_path / "d.zarr" / "clips").iterdir()) == ["c1", "zarr.json"]


# -- arrays ------------------------------------------------------------------------------------


def test_arrays_round_trip_lossless_with_refs(tmp_path, make_attrs, make_arrays):
    ds = Dataset.create(tmp_path / "d.zarr", image_codec="zstd")
    arrays = make_arrays()
    clip = ds.create_clip("c0", make_attrs())
    refs = {ref["name"]: ref for ref in write_clip(ds, "c0", make_attrs(), arrays)}
    assert clip.array_names() == sorted(arrays)
    for name, data in arrays.items():
        back = clip.read_array(name)
        assert back.dtype == data.dtype and back.shape == data.shape
        np.testing.assert_array_equal(back, data)
        ref = refs[name]
        assert ref["shape"] == list(data.shape) and ref["dtype"] == data.dtype.name
        assert ref["sha256"] == content_hash([data]) and ref["clip"] == "c0"
        assert ref["path"] == str(ds.path)
        assert clip.has_array(name)
    json.dumps(list(refs.values()))  # references are JSON
    np.testing.assert_array_equal(clip.read_array("source/rgb", slice(2, 5)), arrays["source/rgb"][2:5])
    np.testing.assert_array_equal(clip.read_array("annotations/depth", 4), arrays["annotations/depth"][4])
    assert not clip.has_array("source") and not clip.has_array("nope/x")


def test_arrays_are_chunked_along_time_only(tmp_path, make_attrs, make_arrays):
    ds = Dataset.create(tmp_path / "d.zarr")
    clip = ds.create_clip("c0", make_attrs(num_frames=40))
    arrays = make_arrays(num_frames=40)
    for name, data in arrays.items():
        clip.write_array(name, data)
        info = clip.array_info(name)
        assert info["chunks"][1:] == list(data.shape[1:]), name
    rgb = clip.write_array("source/rgb", arrays["source/rgb"], chunk_frames=3)
    assert rgb["codec"] == DEFAULT_IMAGE_CODEC and clip.array_info("source/rgb")["chunks"] == [3, H, W, 3]
    assert clip.array_info("annotations/depth")["codecs"][-2]["name"] == "blosc"  # zstd, byte-shuffled
    # 40 frames in chunks of 3: the last chunk is partial and must read back right
    assert clip.read_array("source/rgb", slice(38, 40)).shape == (2, H, W, 3)
    with pytest.raises(DatasetError, match="chunk_frames"):
        clip.write_array("ik/valid", np.ones(40, bool), chunk_frames=0)


def test_write_array_checks_known_families_and_keeps_the_old_array(tmp_path, make_attrs, make_arrays):
    ds = Dataset.create(tmp_path / "d.zarr")
    clip = ds.create_clip("c0", make_attrs())
    arrays = make_arrays()
    for name, data in arrays.items():
        clip.write_array(name, data)
    before = tree_bytes(tmp_path / "d.zarr")
    depth = arrays["annotations/depth"]
    bad = {
        "annotations/keypoints_2d": (np.zeros((T, 21, 2)), "float32"),  # float64
        "annotations/depth": (depth[:, :-1], "shape"),
        "source/rgb": (np.zeros((T + 1, H, W, 3), np.uint8), "T=6"),
        "annotations/camera_pose": (np.full((T, 4, 4), np.nan), "finite"),
        "annotations/mask": (np.zeros((T, H, W), np.uint8), "bool"),
        "ik/joints": (np.zeros((T, 7, 1)), "shape"),
    }
    bad_depth = depth.copy()
    bad_depth[0, 0, 0] = -1
    bad["annotations/background_depth"] = (bad_depth, ">= 0")
    for name, (data, message) in bad.items():
        with pytest.raises(DatasetError, match=message) as info:
            clip.write_array(name, data)
        assert "clip 'c0'" in str(info.value) and name in str(info.value)
    for data in (np.array(3.0), np.array(["a", "b"])):
        with pytest.raises(DatasetError, match="time-first numeric"):
            clip.write_array("custom/x", data)
    with pytest.raises(DatasetError, match="invalid array name"):
        clip.write_array("../escape", np.zeros(T))
    with pytest.raises(DatasetError, match="uint8 frames"):
        clip.write_array("annotations/depth", depth, codec="jpeg:90")
    assert tree_bytes(tmp_path / "d.zarr") == before, "rejected writes must leave the store untouched"
    # NaN is allowed where a family permits it (unknown depth), and unknown names are free
    nan_depth = depth.copy()
    nan_depth[0, :2] = np.nan
    clip.write_array("annotations/depth", nan_depth)
    assert np.isnan(clip.read_array("annotations/depth")[0, :2]).all()
    clip.write_array("custom/anything", np.arange(5, dtype=np.int16))
    assert clip.read_array("custom/anything").tolist() == [0, 1, 2, 3, 4]


def test_write_array_replaces_whole_arrays_and_leaves_no_temporaries(tmp_path, make_attrs, make_rgb):
    ds = Dataset.create(tmp_path / "d.zarr", image_codec="png")
    clip = ds.create_clip("c0", make_attrs(num_frames=T))
    clip.write_array("source/rgb", make_rgb(T, seed=1), chunk_frames=1)
    second = make_rgb(T, seed=2)
    second[3] = 0  # an all-zero frame must not show the old frame through
    clip.write_array("source/rgb", second, chunk_frames=2)
    np.testing.assert_array_equal(clip.read_array("source/rgb"), second)
    clip.write_array("custom/x", np.arange(10.0))
    reader = ds.clip("c0")
    assert reader.read_array("custom/x").shape == (10,)  # opened and kept by this reader
    clip.write_array("custom/x", np.arange(3.0))
    assert reader.read_array("custom/x").tolist() == [0.0, 1.0, 2.0], "a reader must see the rewritten array"
    hidden = [p for p in (tmp_path / "d.zarr").rglob(".*")]
    assert hidden == []
    stale = tmp_path / "d.zarr/clips/c0/source/.rgb.tmp-0123"  # what a killed writer leaves
    (stale / "c.0.0.0.0").parent.mkdir(parents=True)
    (stale / "c.0.0.0.0").write_bytes(b"half")
    assert clip.array_names() == ["custom/x", "source/rgb"]
    clip.write_array("source/rgb", second)
    assert not stale.exists()
    with pytest.raises(DatasetError, match="is a group"):
        clip.write_array("source", np.zeros(T))
    with pytest.raises(DatasetError, match="is an array"):
        clip.write_array("custom/x/y", np.zeros(T))


def test_missing_array_error_lists_the_clip_arrays(tmp_path, make_attrs):
    ds = Dataset.create(tmp_path / "d.zarr")
    clip = ds.create_clip("c0", make_attrs())
    clip.write_array("ik/valid", np.ones(T, bool))
    with pytest.raises(DatasetError, match="no array 'render/rgb'; it has: ik/valid"):
        clip.read_array("render/rgb")


def test_delete_removes_a_step_group(tmp_path, make_attrs, make_arrays):
    ds = Dataset.create(tmp_path / "d.zarr")
    clip = ds.create_clip("c0", make_attrs())
    write_clip(ds, "c0", make_attrs(), make_arrays())
    clip.mark_step("annotations", key="k")
    clip.delete("annotations")
    assert clip.array_names() == ["ik/joints", "source/rgb"]
    assert "annotations" in clip.steps(), "delete leaves markers to clear_step"
    clip.clear_step("annotations")
    clip.clear_step("never-marked")
    assert clip.steps() == {}
    clip.delete("annotations")
    clip.delete("ik/joints")
    assert clip.array_names() == ["source/rgb"]


# -- steps -------------------------------------------------------------------------------------


def test_step_markers(tmp_path, make_attrs):
    ds = Dataset.create(tmp_path / "d.zarr")
    clip = ds.create_clip("c0", make_attrs())
    assert clip.step("render") is None and clip.steps() == {}
    clip.mark_step("render", key="k1", status="running")
    assert clip.step("render").status == "running"
    clip.mark_step("render", key="k1", seconds=1.25)
    try:
        raise ValueError("IK diverged at frame 3")
    except ValueError as exc:
        error = describe_error(exc)
    clip.mark_step("ik", key="k2", status="failed", reason="IK diverged", seconds=0.5, error=error)
    steps = Dataset.open(tmp_path / "d.zarr", mode="r").clip("c0").steps()
    assert set(steps) == {"render", "ik"}
    render, ik = steps["render"], steps["ik"]
    assert isinstance(render, StepMarker)
    assert (render.key, render.status, render.seconds) == ("k1", "done", 1.25)
    assert render.finished_at.endswith("+00:00")
    assert ik.status == "failed" and ik.reason == "IK diverged"
    assert ik.error["type"] == "ValueError" and ik.error["message"] == "IK diverged at frame 3"
    assert "test_dataset.py" in ik.error["where"] and len(ik.error["traceback_digest"]) == 12
    with pytest.raises(DatasetError, match="status"):
        clip.mark_step("ik", key="k", status="finished")
    clip.clear_step("render")
    assert set(clip.steps()) == {"ik"}


# -- hashing, idempotence ----------------------------------------------------------------------


def test_content_hash_is_stable_and_sensitive():
    a = np.arange(12, dtype=np.uint8).reshape(3, 4)
    expected = hashlib.sha256(b"|u1(3, 4);" + bytes(range(12))).hexdigest()
    assert content_hash([a]) == expected
    assert content_hash([a]) == content_hash([a.copy(order="F")])
    assert content_hash([a]) != content_hash([a.reshape(4, 3)])
    assert content_hash([a]) != content_hash([a.astype(np.int8)])
    assert content_hash([a, a]) != content_hash([a])
    assert content_hash([a[:, :2], a[:, 2:]]) != content_hash([a[:, 2:], a[:, :2]])


@pytest.mark.parametrize("codec", ["jpeg:90", "zstd"])
def test_writing_the_same_clip_twice_gives_the_same_bytes(tmp_path, make_attrs, make_arrays, codec):
    arrays = make_arrays()
    first, second = tmp_path / "a.zarr", tmp_path / "b.zarr"
    for path in (first, second):
        ds = Dataset.create(path, attrs={"robot": "panda"}, image_codec=codec)
        write_clip(ds, "c0", make_attrs(), arrays)
    once = tree_bytes(first)
    assert once == tree_bytes(second), "two datasets written alike must be byte-identical"
    refs_again = write_clip(Dataset.create(first, attrs={"robot": "panda"}, image_codec=codec), "c0", make_attrs(), arrays)
    assert tree_bytes(first) == once, "rewriting a clip must give the same bytes"
    assert [r["sha256"] for r in refs_again] == [content_hash([a]) for a in arrays.values()]


# -- concurrency -------------------------------------------------------------------------------

WORKER = textwrap.dedent(
    """
    import sys, numpy as np
    from embodiswap.storage.dataset import ClipAttrs, Dataset
    path, worker, n_clips, barrier = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
    import os, time
    open(f"{barrier}.{worker}", "w").close()
    while not all(os.path.exists(f"{barrier}.{w}") for w in (0, 1)):
        time.sleep(0.01)
    ds = Dataset.create(path, attrs={"robot": "panda"})
    K = [[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]]
    # both processes create these at the same moment, and a clip in each
    for k in range(20):
        Dataset.create(f"{path}-new{k}", attrs={"robot": "panda"}).create_clip(
            f"w{worker}", ClipAttrs(source="test", action="open", hand="left", fps=30, K=K, size=(64, 48), num_frames=8))
    for i in range(n_clips):
        seed = worker * 100 + i
        rng = np.random.default_rng(seed)
        clip = ds.create_clip(f"w{worker}-{i}", ClipAttrs(source="test", action="open", hand="left", fps=30,
                                                           K=K, size=(64, 48), num_frames=8, extra={"seed": seed}))
        clip.write_array("source/rgb", rng.integers(0, 255, (8, 48, 64, 3), dtype=np.uint8), codec="zstd", chunk_frames=2)
        clip.write_array("annotations/depth", rng.uniform(0.5, 2, (8, 48, 64)).astype(np.float32))
        clip.mark_step("ingest", key=f"k{seed}")
        # markers of the shared clip come from both processes at once: none may be lost
        for j in range(30):
            ds.clip("shared").mark_step(f"w{worker}-step{j}", key=str(j))
    """
)


def test_two_processes_writing_different_clips_lose_nothing(tmp_path, make_attrs):
    path = tmp_path / "d.zarr"
    ds = Dataset.create(path, attrs={"robot": "panda"})
    ds.create_clip("shared", make_attrs())
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    n_clips = 4
    procs = [
        subprocess.Popen([sys.executable, str(script), str(path), str(w), str(n_clips), str(tmp_path / "ready")])
        for w in (0, 1)
    ]
    assert [p.wait(timeout=300) for p in procs] == [0, 0], "a writer process failed (its traceback is above)"
    ds = Dataset.open(path, mode="r")
    expected_ids = sorted(["shared"] + [f"w{w}-{i}" for w in (0, 1) for i in range(n_clips)])
    assert ds.clip_ids() == expected_ids
    for w in (0, 1):
        for i in range(n_clips):
            seed = w * 100 + i
            rng = np.random.default_rng(seed)
            clip = ds.clip(f"w{w}-{i}")
            np.testing.assert_array_equal(clip.read_array("source/rgb"), rng.integers(0, 255, (8, 48, 64, 3), dtype=np.uint8))
            np.testing.assert_array_equal(clip.read_array("annotations/depth"), rng.uniform(0.5, 2, (8, 48, 64)).astype(np.float32))
            assert clip.step("ingest").key == f"k{seed}" and clip.info.extra == {"seed": seed}
    for k in range(20):
        assert Dataset.open(f"{path}-new{k}").clip_ids() == ["w0", "w1"]
        assert Dataset.open(f"{path}-new{k}").attrs["robot"] == "panda"
    assert sorted(ds.clip("shared").steps()) == sorted(f"w{w}-step{j}" for w in (0, 1) for j in range(30))


# -- schema table ------------------------------------------------------------------------------


def test_schema_table_covers_the_design_layout():
    names = set(schema.FAMILIES)
    for name in (
        "source/rgb", "segment/mask", "hands/keypoints_2d", "hands/keypoints_3d", "hands/valid", "hands/camera_pose",
        "depth/metric", "inpaint/rgb", "retarget/gripper_pose", "retarget/aperture", "ik/joints", "ik/error",
        "ik/valid", "render/rgb", "render/depth", "render/mask", "composite/rgb", "labels/relative_pose",
        "labels/proprio", "labels/location", "labels/valid", "annotations/mask", "annotations/keypoints_2d",
        "annotations/keypoints_3d", "annotations/keypoint_visible", "annotations/hand_valid",
        "annotations/camera_pose", "annotations/depth", "annotations/background_rgb",
        "annotations/background_depth", "annotations/target_point",
    ):
        assert name in names, name
    for fam in schema.FAMILIES.values():
        assert all(isinstance(d, int) or d in schema.SYMBOLS for d in fam.shape), fam.name
        # each accepted dtype is a numpy dtype spelled by its canonical name (the check compares names)
        assert fam.dtypes and all(np.dtype(d).name == d for d in fam.dtypes), fam.name
    # the layout's dtypes: images uint8, masks and valid flags bool, depth, keypoints and labels float32
    for dtype, names in {
        "uint8": ("source/rgb", "inpaint/rgb", "render/rgb", "composite/rgb"),
        "bool": ("segment/mask", "render/mask", "hands/valid", "ik/valid", "labels/valid"),
        "float32": ("depth/metric", "render/depth", "hands/keypoints_2d", "hands/keypoints_3d", "labels/relative_pose"),
    }.items():
        for name in names:
            assert schema.FAMILIES[name].dtypes[0] == dtype, (name, schema.FAMILIES[name].dtypes)
    assert schema.FAMILIES["hands/keypoints_2d"].shape_text == "(T,21,2)"
    assert schema.FAMILIES["annotations/target_point"].shape_text == "(3,)"


def test_default_chunks_keep_one_640x480_frame_per_image_chunk(tmp_path):
    ds = Dataset.create(tmp_path / "d.zarr")
    K = [[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]]
    clip = ds.create_clip("c0", ClipAttrs(source="t", action="open", hand="left", fps=30, K=K, size=(640, 480), num_frames=3))
    rgb = np.zeros((3, 480, 640, 3), np.uint8)
    for codec in ("jpeg:90", "zstd"):
        assert clip.write_array("source/rgb", rgb, codec=codec)["chunk_frames"] == 1
    assert clip.write_array("annotations/depth", np.ones((3, 480, 640), np.float32))["chunk_frames"] == 3
    assert clip.write_array("annotations/hand_valid", np.ones(3, bool))["chunk_frames"] == 3


def test_write_arrays_checks_all_before_writing_any(tmp_path, make_attrs, make_arrays):
    ds = Dataset.create(tmp_path / "d.zarr", image_codec="zstd")
    clip = ds.create_clip("c0", make_attrs())
    arrays = {k: v for k, v in make_arrays().items() if k.startswith("annotations/")}
    refs = clip.write_arrays(arrays)
    assert [r["name"] for r in refs] == list(arrays)
    back = clip.read_arrays("annotations")
    assert sorted(back) == sorted(arrays)
    for name, data in arrays.items():
        np.testing.assert_array_equal(back[name], data)
    before = tree_bytes(tmp_path / "d.zarr")
    changed = {name: data.copy() for name, data in arrays.items()}
    changed["annotations/depth"] += 1.0
    changed["annotations/keypoints_2d"] = changed["annotations/keypoints_2d"].astype(np.float64)  # wrong dtype
    with pytest.raises(DatasetError, match="keypoints_2d"):
        clip.write_arrays(changed)
    assert tree_bytes(tmp_path / "d.zarr") == before, "no array of a rejected group may be written"
    assert clip.read_arrays("ik") == {}


def test_create_while_another_process_creates_the_same_dataset(tmp_path, monkeypatch):
    """The other creator writes zarr.json, then `clips/`, between our look for zarr.json and
    our look at the folder: that is its dataset being made, not a foreign folder."""
    from embodiswap.storage import dataset as dataset_module

    path = tmp_path / "d.zarr"
    path.mkdir()
    real_read_node = dataset_module._read_node
    raced = []

    def read_node_while_another_creates(folder):
        node = real_read_node(folder)
        if folder == path and not raced:
            raced.append(True)
            Dataset.create(path, attrs={"robot": "panda"})  # the other process, all at once
        return node

    monkeypatch.setattr(dataset_module, "_read_node", read_node_while_another_creates)
    ds = Dataset.create(path, attrs={"robot": "panda"})
    assert raced and ds.attrs["robot"] == "panda" and ds.clip_ids() == []


def test_acting_hand_is_the_hands_steps_choice_once_it_ran(tmp_path):
    # a video asked for `--hand auto` stores "right" as its source hand until the hands step chose
    ds = Dataset.create(tmp_path / "d.zarr")
    attrs = ClipAttrs(source="video:x.mp4", action="place", hand="right", fps=30.0, K=np.eye(3).tolist(),
                      size=(W, H), num_frames=T, extra={"hand_requested": "auto"})
    clip = ds.create_clip("c", attrs)
    assert clip.acting_hand == "right"
    clip.update_attrs(hands_dominant="left")
    assert clip.acting_hand == "left" and clip.info.hand == "right"
