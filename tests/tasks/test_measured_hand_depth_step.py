"""The depth step reads the depth of the frames as seen at the hand's keypoints (`depth/hand`) and
retarget puts a monocular hand at that distance (`retarget.hand_depth`); a hands backend that
knows the distance (the source's truth) is kept as it is by default.

The DAG runs through `run_step` on a 12-frame 160x120 synthetic clip with the annotation
backends; the hands' distance is then spoiled on a copy, as a detector's misfit would, and
retarget run again.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from embodiswap.flows.pipeline import prepare_clip
from embodiswap.flows.requests import RunRequest, synthetic_clips
from embodiswap.models.hands.lifting import HAND_DEPTH_POINTS
from embodiswap.robots.geometry import geodesic_deg
from embodiswap.storage.dataset import ClipAttrs, Dataset
from embodiswap.tasks.base import StepJob, run_step
from embodiswap.tasks.dag import STEP_NAMES, clip_keys, step_module
from embodiswap.tasks.settings import PipelineSettings


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("hand-depth") / "d.zarr"
    req = RunRequest(out=str(out), source="synthetic", actions=["place"], clips=1, frames=12, size="160x120", seed=2)
    entry = synthetic_clips(req)[0]
    settings = req.pipeline_settings()
    ds = Dataset.create(out)
    h = prepare_clip(ds, entry["clip_id"], entry["source"], ClipAttrs.model_validate(entry["attrs"]))
    keys = clip_keys(h, settings)
    for step in STEP_NAMES[:STEP_NAMES.index("retarget") + 1]:
        mod = step_module(step)
        job = StepJob(dataset=str(ds.path), clip_id=entry["clip_id"], step=step, key=keys[step],
                      settings=settings.model_dump(mode="json"), source=entry["source"] if step == "ingest" else {})
        run_step(job, mod.compute, mod.OUTPUTS)
    return out, entry["clip_id"]


def retarget_again(src: Path, cid: str, tmp: Path, name: str, hand_scale, **retarget) -> Dataset:
    copy = tmp / f"{name}.zarr"
    shutil.copytree(src, copy)
    clip = Dataset.open(copy).clip(cid)
    if hand_scale is not None:  # the hand at the wrong distance, along its rays (the 2D keypoints stay)
        scale = np.broadcast_to(np.asarray(hand_scale, np.float64), (clip.info.num_frames,))[:, None, None]
        clip.write_array("hands/keypoints_3d", (clip.read_array("hands/keypoints_3d") * scale).astype(np.float32))
    base = PipelineSettings()
    settings = PipelineSettings.model_validate({**base.model_dump(), "retarget": {**base.retarget.model_dump(), **retarget}})
    mod = step_module("retarget")
    run_step(StepJob(dataset=str(copy), clip_id=cid, step="retarget", key=f"retarget-{name}",
                     settings=settings.model_dump(mode="json")), mod.compute, mod.OUTPUTS)
    return Dataset.open(copy)


def test_depth_step_reads_the_seen_depth_at_the_hands_keypoints(finished):
    out, cid = finished
    clip = Dataset.open(out).clip(cid)
    at_hand = clip.read_array("depth/hand")
    valid = clip.read_array("hands/valid")
    assert at_hand.shape == (12, 21) and valid.any()
    assert np.isnan(at_hand[~valid]).all()
    # what the source's depth with the actor says there: the skin a few millimetres in front of the joints
    palm = list(HAND_DEPTH_POINTS)
    gap = clip.read_array("hands/keypoints_3d")[valid][:, palm, 2] - at_hand[valid][:, palm]
    assert np.isfinite(gap).mean() > 0.8
    assert 0.0 < np.nanmedian(gap) < 0.02, np.nanmedian(gap)
    assert clip.attrs["steps"]["depth"]["seconds"] >= 0 and clip.attrs["depth_hand_measured"] == int(valid.sum())


def test_retarget_puts_a_misplaced_hand_at_the_measured_distance(finished, tmp_path):
    out, cid = finished
    exact = Dataset.open(out).clip(cid)
    assert exact.attrs["retarget_hand_depth"] == "fitted"  # auto: the truth's distance is kept
    T_true = exact.read_array("retarget/gripper_pose")
    valid = exact.read_array("retarget/valid")

    def position_error_mm(ds: Dataset) -> float:
        T = ds.clip(cid).read_array("retarget/gripper_pose")
        return float(np.median(np.linalg.norm(T[valid, :3, 3] - T_true[valid, :3, 3], axis=1)) * 1000)

    fitted = retarget_again(out, cid, tmp_path, "fitted", 1.4, hand_depth="fitted")
    measured = retarget_again(out, cid, tmp_path, "measured", 1.4, hand_depth="measured")
    assert position_error_mm(fitted) > 150
    # 12 mm here: at 160x120 a palm point's pixel can fall on the background beside the hand
    assert position_error_mm(measured) < 20, position_error_mm(measured)
    attrs = measured.clip(cid).attrs
    assert attrs["retarget_hand_depth"] == "measured"
    assert 0.66 < attrs["retarget_depth_scale_median"] < 0.76  # 1 / 1.4, up to the skin offset
    assert attrs["retarget_depth_misfit_frames"] == 0  # 1.4x off is a size error, not a misfit
    # the factor is kept, so the recording draws the keypoints where the gripper is
    hand_scale = measured.clip(cid).read_array("retarget/hand_scale")
    assert np.all(np.abs(hand_scale[valid] * 1.4 - 1) < 0.1) and (fitted.clip(cid).read_array("retarget/hand_scale") == 1).all()
    # without the palm's tilt the orientation does not change: the hand only moves along its rays
    untilted = retarget_again(out, cid, tmp_path, "untilted", 1.4, hand_depth="measured", palm_tilt=False)
    R_u = untilted.clip(cid).read_array("retarget/gripper_pose")[valid, :3, :3]
    np.testing.assert_allclose(R_u, T_true[valid, :3, :3], atol=1e-5)
    assert untilted.clip(cid).attrs["retarget_palm_tilted_frames"] == 0
    # the keypoints the pose was made from are kept, for the recording
    kp = measured.clip(cid).read_array("retarget/keypoints_3d")
    assert kp.shape == (12, 21, 3) and np.isfinite(kp[valid]).all() and np.isnan(kp[~valid]).all()


def test_retarget_turns_a_wrongly_tilted_palm_to_the_depths_measured_on_it(finished, tmp_path):
    """The detector's usual error: the 2D keypoints right, the depths within the hand wrong (a plane
    of slope 0.7 over the image's x here: the gripper 23 degrees off). retarget tilts the palm back (median error of the
    gripper's orientation under 10 degrees at 160x120, where a pixel is 4 mm on the palm)."""
    out, cid = finished
    exact = Dataset.open(out).clip(cid)
    T_true, valid = exact.read_array("retarget/gripper_pose"), exact.read_array("retarget/valid")
    copy = tmp_path / "spoiled.zarr"
    shutil.copytree(out, copy)
    clip = Dataset.open(copy).clip(cid)
    kp = clip.read_array("hands/keypoints_3d").astype(np.float64)
    palm = kp[:, [0, 5, 9, 13, 17], 0].mean(axis=1, keepdims=True)
    z = kp[..., 2] + 0.7 * (kp[..., 0] - palm)
    clip.write_array("hands/keypoints_3d", (kp * (z / kp[..., 2])[..., None]).astype(np.float32))
    tilted = retarget_again(copy, cid, tmp_path, "tilted", None, hand_depth="measured")
    kept = retarget_again(copy, cid, tmp_path, "kept", None, hand_depth="measured", palm_tilt=False)
    def error(ds):
        return np.median(geodesic_deg(ds.clip(cid).read_array("retarget/gripper_pose")[valid, :3, :3], T_true[valid, :3, :3]))
    assert error(kept) > 20 and error(tilted) < 10, (error(kept), error(tilted))
    assert tilted.clip(cid).attrs["retarget_palm_tilted_frames"] == int(valid.sum())
    assert kept.clip(cid).attrs["retarget_palm_tilted_frames"] == 0


def test_a_detection_far_off_its_measured_distance_is_a_misfit_and_gets_no_pose(finished, tmp_path):
    """A detector whose 2D keypoints span part of the hand fits it far away (twice the distance on
    frames 4-7 here); the rest of the clip is 20 % off, as a detector's size error is."""
    out, cid = finished
    valid = Dataset.open(out).clip(cid).read_array("retarget/valid")
    scale = np.full(12, 1.2)
    scale[4:8] = 2.0
    default = retarget_again(out, cid, tmp_path, "misfit", scale, hand_depth="measured")
    kept = retarget_again(out, cid, tmp_path, "kept", scale, hand_depth="measured", max_depth_ratio=1.0)
    got = default.clip(cid).read_array("retarget/valid")
    np.testing.assert_array_equal(got[4:8], False)
    np.testing.assert_array_equal(np.delete(got, range(4, 8)), np.delete(valid, range(4, 8)))
    assert default.clip(cid).attrs["retarget_depth_misfit_frames"] == int(valid[4:8].sum()) > 0
    np.testing.assert_array_equal(kept.clip(cid).read_array("retarget/valid"), valid)
    assert kept.clip(cid).attrs["retarget_depth_misfit_frames"] == 0


def test_a_palm_the_measured_depths_contradict_gets_no_pose(finished, tmp_path):
    """The detector's palm/back flip: the hand's depths mirrored about its palm on frames 4-7 (the
    2D keypoints stay), so the depth map would turn the palm by 90 degrees and more. Those frames
    get no pose (`retarget.max_palm_turn_deg`); 180 keeps them, as before."""
    out, cid = finished
    valid = Dataset.open(out).clip(cid).read_array("retarget/valid")
    copy = tmp_path / "flipped.zarr"
    shutil.copytree(out, copy)
    clip = Dataset.open(copy).clip(cid)
    kp = clip.read_array("hands/keypoints_3d").astype(np.float64)
    z = kp[..., 2].copy()
    z[4:8] = 2 * kp[4:8][:, [0, 5, 9, 13, 17], 2].mean(axis=1, keepdims=True) - z[4:8]
    clip.write_array("hands/keypoints_3d", (kp * (z / kp[..., 2])[..., None]).astype(np.float32))
    default = retarget_again(copy, cid, tmp_path, "contradicted", None, hand_depth="measured")
    kept = retarget_again(copy, cid, tmp_path, "kept", None, hand_depth="measured", max_palm_turn_deg=180.0)
    got = default.clip(cid).read_array("retarget/valid")
    assert valid[4:8].all()
    np.testing.assert_array_equal(got[4:8], False)
    np.testing.assert_array_equal(np.delete(got, range(4, 8)), np.delete(valid, range(4, 8)))
    assert default.clip(cid).attrs["retarget_palm_contradicted_frames"] == 4
    np.testing.assert_array_equal(kept.clip(cid).read_array("retarget/valid"), valid)
    assert kept.clip(cid).attrs["retarget_palm_contradicted_frames"] == 0
