"""The ik step on a clip where no hand was found: marked, never failed by a NaN in its attributes;
and the placement hands its tracked trajectory on (IK is not solved twice)."""

from __future__ import annotations

import numpy as np

from embodiswap.storage.dataset import ClipAttrs, Dataset
from embodiswap.tasks import ik as ik_step
from embodiswap.tasks.base import StepJob, run_step
from embodiswap.tasks.settings import PipelineSettings


def test_ik_step_with_no_hand_is_done_and_json_clean(tmp_path):
    T = 4
    ds = Dataset.create(tmp_path / "d.zarr")
    K = [[100.0, 0, 16], [0, 100.0, 12], [0, 0, 1]]
    clip = ds.create_clip("c0", ClipAttrs(source="test", action="cut", hand="right", fps=30.0, K=K, size=(32, 24), num_frames=T))
    clip.write_array("retarget/gripper_pose", np.full((T, 4, 4), np.nan))
    clip.write_array("retarget/valid", np.zeros(T, bool))
    clip.write_array("camera/pose", np.tile(np.eye(4), (T, 1, 1)))
    settings = PipelineSettings().model_dump(mode="json")
    ref = run_step(StepJob(dataset=str(ds.path), clip_id="c0", step="ik", key="k1", settings=settings), ik_step.compute, "ik")
    assert ref.status == "done"
    attrs = ds.clip("c0").attrs
    assert attrs["ik_no_target"] is True and attrs["ik_reach_margin_m"] is None and attrs["ik_valid_fraction"] == 0.0
    assert not ds.clip("c0").read_array("ik/valid").any()


def test_placement_trajectory_is_the_one_solve_trajectory_gives(tmp_path):
    from embodiswap.robots.ik import solve_trajectory
    from embodiswap.robots.placement import place_base
    from embodiswap.tasks.robot_io import robot_for
    from embodiswap.models.camera.base import level_world_pose

    robot = robot_for("ur10_2f85")
    T = 5
    T_wc = np.tile(level_world_pose(45.0), (T, 1, 1))
    T_cg = np.tile(np.eye(4), (T, 1, 1))
    for t in range(T):  # a hand 40 cm ahead moving right, palm down
        T_cg[t, :3, 3] = [0.02 * t, 0.05, 0.4]
        T_cg[t, :3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]
    T_wt = robot.tool_from_hand(T_wc @ T_cg)
    valid = np.ones(T, bool)
    pl = place_base(robot, T_wt, valid, T_wc, hand="right")
    assert pl.trajectory is not None
    again = solve_trajectory(robot, np.linalg.inv(pl.T_world_base) @ T_wt, valid, q_init=pl.q_start)
    np.testing.assert_allclose(pl.trajectory.joints, again.joints, atol=1e-9)
    assert np.array_equal(pl.trajectory.valid, again.valid)


def test_forearm_term_prefers_the_robot_forearm_towards_the_acting_shoulder():
    from embodiswap.models.camera.base import level_world_pose
    from embodiswap.robots.ik import ik_solutions
    from embodiswap.robots.placement import FOREARM_WEIGHT, arm_look_cost
    from embodiswap.tasks.robot_io import robot_for

    robot = robot_for("ur10_2f85")
    T_wc = level_world_pose(45.0)
    T_wb = np.eye(4)
    T_wb[:3, 3] = T_wc[:3, 3] + [0.3, -0.3, -0.6]  # behind, right of and below the camera
    T_ct = np.eye(4)
    T_ct[:3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]
    T_ct[:3, 3] = [0.05, 0.1, 0.45]
    sols = ik_solutions(robot, np.linalg.inv(T_wb) @ T_wc @ T_ct)
    assert len(sols) >= 2
    plain, _ = arm_look_cost(robot, sols, T_wb, T_wc, 0.3)
    right, _ = arm_look_cost(robot, sols, T_wb, T_wc, 0.3, hand="right")
    left, _ = arm_look_cost(robot, sols, T_wb, T_wc, 0.3, hand="left")
    extra_r, extra_l = right - plain, left - plain
    assert np.all((extra_r >= 0) & (extra_r <= 2 * FOREARM_WEIGHT + 1e-9))
    assert not np.allclose(extra_r, extra_l)  # the side of the shoulder matters
