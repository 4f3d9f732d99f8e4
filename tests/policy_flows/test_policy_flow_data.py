"""storage.policy_data: which clips the policy may use, and what it reads of them."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from embodiswap.storage.dataset import Dataset, DatasetError
from embodiswap.storage.policy_data import open_dataset, read_labelled_clip, usable_clips


def test_usable_clips_and_reasons(policy_dataset, tmp_path):
    path = tmp_path / "d.zarr"
    shutil.copytree(policy_dataset, path)
    ds = Dataset.open(path)
    a, b, c = ds.clip_ids()
    ds.clip(a).mark_step("labels", key="k", status="failed", reason="IK exploded")
    ds.clip(b).clear_step("labels")
    listing = usable_clips(open_dataset(path))
    assert listing.by_action == {"open": [c]}
    assert listing.skipped[a] == "labels step failed: IK exploded"
    assert listing.skipped[b] == "labels step not run"
    assert usable_clips(open_dataset(path), ["pour"]).by_action == {}


def test_read_labelled_clip_keeps_valid_frames_only(policy_dataset):
    ds = open_dataset(policy_dataset)
    cid = ds.clip_ids()[0]
    clip = ds.clip(cid)
    got = read_labelled_clip(ds, cid)
    valid = clip.read_array("labels/valid")
    assert got.index.tolist() == np.flatnonzero(valid).tolist() and len(got.index) > 0
    np.testing.assert_array_equal(got.label, clip.read_array("labels/relative_pose")[valid])
    np.testing.assert_allclose(got.proprio, clip.read_array("labels/proprio")[valid], rtol=1e-6)
    assert got.frames.shape == clip.read_array("composite/rgb").shape and got.synthetic and got.action == "open"
    assert got.lookahead_frames == clip.attrs["labels_lookahead_frames"] and got.location_kind == "placeholder"
    no_frames = read_labelled_clip(ds, cid, frames=False)
    assert no_frames.frames.shape[0] == 0 and np.array_equal(no_frames.label, got.label)


def test_read_labelled_clip_can_read_where_the_action_began(policy_dataset, tmp_path):
    ds = open_dataset(policy_dataset)
    cid = ds.clip_ids()[0]
    clip = ds.clip(cid)
    got = read_labelled_clip(ds, cid, frames=False, location="start")
    valid = clip.read_array("labels/valid")
    assert got.location_kind == "start"
    np.testing.assert_array_equal(got.location, clip.read_array("labels/start")[valid])
    # the point is fixed in the world: seen from each frame's camera it is the first labelled gripper position
    first = clip.attrs["labels_start_frame"]
    assert first == int(np.flatnonzero(valid)[0])
    T_wc, T_cg = clip.read_array("camera/pose"), clip.read_array("retarget/gripper_pose")
    p_world = (T_wc[first] @ T_cg[first])[:, 3]
    for t in np.flatnonzero(valid):
        np.testing.assert_allclose(clip.read_array("labels/start")[t], (np.linalg.inv(T_wc[t]) @ p_world)[:3], atol=1e-5)
    # a dataset labelled before labels/start existed is refused with the fix
    old = tmp_path / "old.zarr"
    shutil.copytree(policy_dataset, old)
    shutil.rmtree(old / "clips" / cid / "labels" / "start")
    with pytest.raises(DatasetError, match="no labels/start.*rerun `embodiswap run`"):
        read_labelled_clip(open_dataset(old), cid, location="start")
