"""The ik step passes the clip's K and actor mask to placement (`placement.cover_actor`, default on)."""

from __future__ import annotations

import numpy as np

from embodiswap.storage.dataset import ClipAttrs, Dataset
from embodiswap.tasks import ik as ik_step
from embodiswap.tasks.base import StepJob, run_step
from embodiswap.tasks.settings import PipelineSettings


def _clip(tmp_path):
    from embodiswap.models.camera.base import level_world_pose

    T, W, H = 4, 64, 48
    ds = Dataset.create(tmp_path / "d.zarr")
    K = [[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]]
    clip = ds.create_clip("c0", ClipAttrs(source="test", action="place", hand="right", fps=30.0, K=K, size=(W, H), num_frames=T))
    T_cg = np.tile(np.eye(4), (T, 1, 1))
    for t in range(T):  # a palm-down hand 45 cm ahead moving right
        T_cg[t, :3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]
        T_cg[t, :3, 3] = [0.02 * t, 0.1, 0.45]
    clip.write_array("retarget/gripper_pose", T_cg)
    clip.write_array("retarget/valid", np.ones(T, bool))
    clip.write_array("retarget/aperture", np.full(T, 0.04, np.float32))
    clip.write_array("camera/pose", np.tile(level_world_pose(45.0), (T, 1, 1)))
    mask = np.zeros((T, H, W), bool)
    mask[:, 28:, 34:52] = True  # the forearm from the hand to the bottom right
    clip.write_array("segment/dominant_mask", mask)
    clip.write_array("segment/mask", mask)
    return ds


def test_ik_step_scores_the_actor_mask_unless_switched_off(tmp_path):
    ds = _clip(tmp_path)
    on = PipelineSettings()
    off = PipelineSettings.model_validate({**on.model_dump(), "placement": {"cover_actor": False}})
    assert on.placement.cover_actor is True
    assert ik_step.settings_of(on) != ik_step.settings_of(off)  # part of the step's key
    assert "segment" in ik_step.UPSTREAM

    def run(settings, key):
        job = StepJob(dataset=str(ds.path), clip_id="c0", step="ik", key=key, settings=settings.model_dump(mode="json"))
        assert run_step(job, ik_step.compute, "ik").status == "done"
        return ds.clip("c0").attrs

    a = run(on, "k-on")
    image = a["ik_placement_image"]
    assert image is not None and 0.0 <= image["image_coverage"] <= 1.0 and image["image_area_ratio"] >= 0.0
    assert a["ik_valid_fraction"] == 1.0
    b = run(off, "k-off")
    assert b["ik_placement_image"] is None and b["ik_valid_fraction"] == 1.0


def test_image_inputs_read_the_mask_onto_the_grid(tmp_path):
    from embodiswap.robots.placement import grid_masks, grid_size
    from embodiswap.tasks.base import StepContext

    ds = _clip(tmp_path)
    clip = ds.clip("c0")
    settings = PipelineSettings.model_validate({**PipelineSettings().model_dump(), "pipeline": {"chunk_frames": 3}})
    ctx = StepContext(clip=clip, settings=settings, job=None)
    got = ik_step.image_inputs(ctx)
    assert got["image_size"] == (64, 48) and got["K"].shape == (3, 3) and len(got["aperture_m"]) == 4
    expect = grid_masks(clip.read_array("segment/dominant_mask"), grid_size((64, 48)))
    assert got["actor_mask"].shape == expect.shape and (got["actor_mask"] == expect).all()
    assert "frame_weight" not in got  # no hands/confidence in this clip
