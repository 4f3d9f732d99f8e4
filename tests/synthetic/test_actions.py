"""Each scripted action moves its object as the paper's boundaries say (no rendering needed)."""

import numpy as np
import pytest

from embodiswap.robots._pybullet import pybullet
from embodiswap.robots.hand import sample_hand_shape
from embodiswap.robots.sim.actions import ACTIONS
from embodiswap.robots.sim.scene import Builder

U = np.linspace(0.0, 1.0, 21)


def scripted(action: str, seed: int):
    """Build the action's props in a scratch client and sample its states over the clip."""
    pb = pybullet()
    client = pb.connect(pb.DIRECT)
    try:
        rng = np.random.default_rng(seed)
        act = ACTIONS[action](rng, sample_hand_shape(rng))
        act.build(Builder(client))
        states = [act.state(u) for u in U]
    finally:
        pb.disconnect(client)
    return act, states


def _series(states, key):
    return np.array([s.progress[key] for s in states])


@pytest.mark.parametrize("action", ["open", "close"])
def test_drawer_and_door_reach_the_post_condition(action):
    kinds = set()
    for seed in range(12):
        act, states = scripted(action, seed)
        kinds.add(act.kind)
        if act.kind == "drawer":
            q, travel = _series(states, "drawer_opening_m"), states[0].progress["drawer_travel_m"]
            ends = (q[0], q[-1]) if action == "open" else (q[-1], q[0])
            assert ends[0] == pytest.approx(0.0) and ends[1] > 0.8 * travel  # paper: past 80% of range
            # the drawer body slides by exactly the opening, straight towards the actor
            T0, T1 = states[0].poses[0][1], states[-1].poses[0][1]
            assert (T0[:3, 3] - T1[:3, 3])[1] == pytest.approx(q[-1] - q[0] if action == "open" else q[-1] - q[0])
        else:
            ang = _series(states, "door_angle_deg")
            ends = (ang[0], ang[-1]) if action == "open" else (ang[-1], ang[0])
            assert ends[0] == pytest.approx(0.0) and ends[1] > 65.0  # paper: past 65 degrees
        assert np.all(np.diff(q if act.kind == "drawer" else ang) * (1 if action == "open" else -1) >= -1e-9)
        # the hand stays on the handle: the wrist follows the moving part
        wrist = np.array([s.T_world_hand[:3, 3] for s in states])
        body = np.array([s.poses[0][1][:3, 3] for s in states])
        if act.kind == "drawer":
            np.testing.assert_allclose(wrist - wrist[0], body - body[0], atol=1e-9)
    assert kinds == {"drawer", "door"}


def test_pour_tilts_the_cup_and_the_pieces_land_in_the_vessel():
    act, states = scripted("pour", 3)
    tilt = _series(states, "cup_tilt_deg")
    assert tilt[0] == 0.0 and tilt[-1] > 100.0
    landed, n = _series(states, "pieces_in_vessel"), states[0].progress["pieces"]
    assert landed[0] == 0 and landed[-1] == n  # paper: over 80% of the pieces in the vessel
    pieces = np.array([T[:3, 3] for _, T in states[-1].poses[1:]])
    radial = np.linalg.norm(pieces[:, :2] - act.vessel_c[:2], axis=1)
    assert (radial < act.vessel_r * 0.6).all() and (pieces[:, 2] < act.target_point[2]).all()
    # the cup's axis turns from up towards the vessel side
    cup0, cup1 = states[0].poses[0][1], states[-1].poses[0][1]
    assert cup0[2, 2] > 0.99 and cup1[2, 2] < 0.0 and cup1[0, 2] < -0.8


def test_cut_brings_the_knife_edge_down_through_the_food():
    act, states = scripted("cut", 4)
    edge = _series(states, "knife_edge_above_board_m")
    assert edge[0] >= states[0].progress["food_height_m"]
    assert edge[-1] == pytest.approx(0.0005, abs=1e-6)
    assert np.all(np.diff(edge) <= 1e-9)
    # the knife blade stays in the cut plane, and the cut-off slice falls away at the end
    knife_x = np.array([s.poses[0][1][0, 3] for s in states])
    np.testing.assert_allclose(knife_x, act.x_cut, atol=1e-9)
    slice0, slice1 = states[0].poses[1][1], states[-1].poses[1][1]
    assert slice1[0, 3] > slice0[0, 3] and slice1[2, 2] < 0.99


def test_place_carries_the_object_onto_the_target():
    act, states = scripted("place", 5)
    dist = _series(states, "object_to_target_m")
    assert dist[0] > 0.1 and dist[-1] < 1e-6
    obj = np.array([s.poses[0][1][:3, 3] for s in states])
    assert obj[:, 2].max() > obj[0, 2] + 0.03, "lifted on the way"
    # the object moves rigidly with the hand
    rel = [np.linalg.inv(s.T_world_hand) @ s.poses[0][1] for s in states]
    np.testing.assert_allclose(rel[-1][:3, 3], rel[0][:3, 3], atol=1e-9)
