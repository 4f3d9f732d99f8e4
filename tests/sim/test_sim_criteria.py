"""Each task's success criterion on simulator states built to pass and to fail."""

import numpy as np
import pytest

from embodiswap.robots.geometry import invert_pose, make_T
from embodiswap.robots.sim.scene import TABLE_Z
from embodiswap.robots.sim.tasks import SIM_TASKS

from sim_helpers import build_task, close


def _set_q(task, q):
    task.pb.resetJointState(task.mech, 0, q, physicsClientId=task.client)


@pytest.mark.parametrize("kind", ["drawer", "door"])
def test_open_criterion(kind):
    task, c = build_task("open", kind=kind)
    try:
        assert not task.criterion().success  # starts shut
        _set_q(task, 0.9 * task.act.travel if kind == "drawer" else np.deg2rad(70))
        assert task.criterion().success, task.criterion().detail
        _set_q(task, 0.5 * task.act.travel if kind == "drawer" else np.deg2rad(40))
        assert not task.criterion().success
        assert task.criterion().value == pytest.approx(0.5 if kind == "drawer" else 40.0, rel=1e-3)
    finally:
        close(c)


@pytest.mark.parametrize("kind", ["drawer", "door"])
def test_close_criterion(kind):
    task, c = build_task("close", kind=kind)
    try:
        assert not task.criterion().success  # starts open
        _set_q(task, 0.002 if kind == "drawer" else np.deg2rad(1.0))
        assert task.criterion().success, task.criterion().detail
        _set_q(task, 0.05 if kind == "drawer" else np.deg2rad(10.0))
        assert not task.criterion().success
    finally:
        close(c)


def test_pour_criterion_counts_pieces_in_the_vessel():
    task, c = build_task("pour")
    try:
        act = task.act
        assert not task.criterion().success  # the pieces start in the cup
        for k, body in enumerate(task.pieces):  # a pile at the vessel's floor
            task._move(body, make_T(t=act.vessel_c + np.array([0.01 * (k % 3), 0.01 * (k // 3 % 3), 0.012 + 0.02 * (k // 9)])))
        assert task.criterion().success, task.criterion().detail
        for body in task.pieces[:2]:  # two on the table outside: 80% or less of 6-10 pieces
            task._move(body, make_T(t=act.vessel_c + np.array([act.vessel_r + 0.1, 0, 0.01])))
        inside, spilled = task.counts()
        assert (inside, spilled) == (len(task.pieces) - 2, 2)
        assert not task.criterion().success
    finally:
        close(c)


def test_pour_pieces_fall_in_physics():
    """The pieces are rigid bodies: let go above the vessel, they land in it."""
    task, c = build_task("pour")
    try:
        act = task.act
        task.pb.removeConstraint(task.constraint, physicsClientId=c)
        task._move(task.cup, make_T(t=[0, 0, -5.0]))
        for k, body in enumerate(task.pieces):
            task._move(body, make_T(t=act.vessel_c + np.array([0.012 * (k % 3) - 0.012, 0.012 * (k // 3 % 3) - 0.012, 0.1 + 0.02 * k])))
        for _ in range(480):
            task.pb.stepSimulation(physicsClientId=c)
        assert task.criterion().success, task.criterion().detail
    finally:
        close(c)


def test_cut_criterion_needs_the_edge_on_the_board_over_the_food():
    task, c = build_task("cut")
    try:
        act = task.act
        assert not task.criterion().success  # the knife starts above the food
        T_knife_end = dict(act.state(1.0).poses)[act.knife]  # edge 0.5 mm above the board at the cut
        task.hold(T_knife_end @ invert_pose(task.T_hand_knife))
        assert task.criterion().success, task.criterion().detail
        aside = T_knife_end.copy()
        aside[1, 3] += 0.4  # the same height, beside the food: nothing is cut
        task.hold(aside @ invert_pose(task.T_hand_knife))
        assert not task.criterion().success
        assert not np.isfinite(task.criterion().value)
    finally:
        close(c)


def test_place_criterion_needs_the_target_under_the_object():
    task, c = build_task("place")
    try:
        act = task.act
        assert not task.criterion().success  # held in the air
        T_obj = make_T(t=act.target_point)
        task.hold(T_obj @ invert_pose(task.T_hand_obj))
        assert task.criterion().success, task.criterion().detail
        assert task.in_contact()  # standing on the disc
        off = make_T(t=act.target_point + np.array([0.1, 0.0, 0.0]))
        task.hold(off @ invert_pose(task.T_hand_obj))
        assert not task.criterion().success
        high = make_T(t=act.target_point + np.array([0.0, 0.0, 0.05]))
        task.hold(high @ invert_pose(task.T_hand_obj))
        assert not task.criterion().success and not task.in_contact()
        assert TABLE_Z < act.target_point[2] < TABLE_Z + 0.01
    finally:
        close(c)


def test_task_names_match_the_synthetic_actions():
    from embodiswap.robots.sim.actions import ACTIONS

    assert list(SIM_TASKS) == ["open", "close", "pour", "cut", "place"]
    assert set(SIM_TASKS) == set(ACTIONS)
