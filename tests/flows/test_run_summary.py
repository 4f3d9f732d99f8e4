"""The run's clip table: how much of each clip has a hand, a robot drawn and a label."""

from embodiswap.flows.commands.run import print_summary, yield_note


def _summary(**clip):
    base = {"state": "done", "action": "place", "failed_step": None, "reason": "", "quality": None,
            "steps": {"ik": {"status": "done", "seconds": 1.0, "reason": ""}}}
    return {"dataset": "d.zarr", "clips": {"c": {**base, **clip}}, "clip_states": {"done": 1, "failed": 0, "partial": 0},
            "per_step": {"ik": {"done": 1, "failed": 0, "pending": 0}}, "steps_ran": 1, "steps_cached": 0}


def test_a_clip_whose_robot_reaches_few_hand_frames_says_so(capsys):
    s = _summary(hand_detection_rate=0.48, ik_valid_fraction=0.02, labels_valid_fraction=0.0)
    assert "reaches 4% of the frames with a hand" in yield_note(s["clips"]["c"])
    print_summary(s)
    out = capsys.readouterr().out
    assert "robot drawn" in out and "labelled" in out and "48%" in out and "reaches" in out


def test_a_clip_the_robot_follows_has_no_note():
    assert yield_note(_summary(hand_detection_rate=0.8, ik_valid_fraction=0.79)["clips"]["c"]) == ""
    assert yield_note(_summary(state="failed", hand_detection_rate=0.5, ik_valid_fraction=0.0)["clips"]["c"]) == ""


def test_a_done_clip_with_no_hand_says_so():
    # e.g. ../shared/data/images/epic_P28_101: fingertips at the bottom of two of its 8 frames, all steps done
    note = yield_note(_summary(hand_detection_rate=0.0, ik_valid_fraction=0.0, labels_valid_fraction=0.0)["clips"]["c"])
    assert note.startswith("no hand found in any frame") and "--size" in note
    assert yield_note(_summary(state="failed", hand_detection_rate=0.0, ik_valid_fraction=0.0)["clips"]["c"]) == ""


def test_a_clip_shorter_than_its_look_ahead_says_why_it_has_no_label():
    c = _summary(hand_detection_rate=1.0, ik_valid_fraction=1.0, labels_valid_fraction=0.0, labels_lookahead_frames=15,
                 num_frames=12)["clips"]["c"]
    assert "12 frames are not more than its look-ahead (15 frames); a longer clip, or --set labels.lookahead_s.place=" in yield_note(c)
    c["num_frames"] = 1  # a one-frame clip (--frame-range 5:6)
    assert "the clip's 1 frame is not more than its look-ahead (15 frames)" in yield_note(c)
    c["num_frames"] = 40
    assert yield_note(c) == ""  # long enough: the labels are missing for another reason (frame by frame in labels/reason)


def test_a_clip_whose_hands_were_misfits_says_so_not_that_the_robot_cannot_reach():
    c = _summary(hand_detection_rate=1.0, ik_valid_fraction=0.0, labels_valid_fraction=0.0, num_frames=36,
                 misfit_frames=36)["clips"]["c"]
    note = yield_note(c)
    assert note.startswith("36 of the 36 frames with a hand got no pose") and "retarget.max_depth_ratio=1" in note
    assert "reach" not in note
    c["misfit_frames"] = 2  # a few misfits: the reach is what is missing
    assert "reaches 0% of the frames with a hand" in yield_note(c)


def test_a_clip_whose_palms_the_depth_map_contradicts_says_so():
    # e.g. the seed-5 synthetic cut clip with the true depth: MediaPipe's fist flipped palm for back in 20 of 28 frames
    c = _summary(hand_detection_rate=0.78, ik_valid_fraction=0.22, labels_valid_fraction=0.0, num_frames=36,
                 misfit_frames=0, palm_contradicted_frames=20)["clips"]["c"]
    note = yield_note(c)
    assert note.startswith("20 of the 28 frames with a hand got no pose") and "retarget.max_palm_turn_deg=180" in note
    c["palm_contradicted_frames"] = 2
    assert "reaches 28% of the frames with a hand" in yield_note(c)


def test_an_other_hand_track_taken_for_an_object_is_said_after_the_table(capsys):
    # e.g. the Ego4D spray clip: a red cloth tracked as the left hand over 14 frames
    print_summary(_summary(hand_detection_rate=1.0, ik_valid_fraction=1.0, labels_valid_fraction=0.52, not_wearer_frames=14))
    out = " ".join(capsys.readouterr().out.split())
    assert "c: the other hand's track in 14 frames is not joined to the image border" in out
    assert "segment.options.wearer_at_border=false" in out
    print_summary(_summary(hand_detection_rate=1.0, ik_valid_fraction=1.0, not_wearer_frames=0))
    assert "image border" not in capsys.readouterr().out


def test_frames_with_the_robot_at_the_camera_are_said_after_the_table(capsys):
    # e.g. the shared kitchen clip at its fixed base: the head turns to the sink and a link fills the view
    print_summary(_summary(hand_detection_rate=1.0, ik_valid_fraction=1.0, robot_at_camera_frames=[56, 57, 58, 65, 70, 71, 72]))
    out = " ".join(capsys.readouterr().out.split())
    assert "c: the robot comes nearer the camera than render.min_camera_distance_m in 7 posed frames" in out
    assert "(56, 57, 58, 65, 70, 71 and 1 more)" in out and "no valid composite and no label" in out
    print_summary(_summary(hand_detection_rate=1.0, ik_valid_fraction=1.0, robot_at_camera_frames=[]))
    assert "nearer the camera" not in capsys.readouterr().out


def test_a_clip_whose_targets_are_all_within_reach_says_the_orientation_is_what_is_missed():
    # e.g. pybullet_data's r2d2.urdf on the spray clip: the placement's margin is positive, IK fails every frame
    c = _summary(hand_detection_rate=1.0, ik_valid_fraction=0.0, labels_valid_fraction=0.0, reach_margin_m=0.07)["clips"]["c"]
    note = yield_note(c)
    assert "lie within its reach" in note and "IK does not reach their poses" in note and "fewer than 6 joints" in note
    assert "out of its reach" not in note
    c["reach_margin_m"] = -0.04  # some target outside the reach shell
    assert "out of its reach" in yield_note(c)
