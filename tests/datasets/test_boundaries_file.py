"""boundaries.json: round trip, validation, partial updates, the labels span, and proposals."""

from __future__ import annotations

import json

import numpy as np
import pytest

from embodiswap.storage import boundaries as B
from embodiswap.tasks.labels import REASONS, compute_labels


def test_round_trip_and_update(tmp_path):
    ds = tmp_path / "d.zarr"
    ds.mkdir()
    assert B.load(ds).clips == {}
    b = B.ClipBoundary(start=3, end=20, hand="left", note="door open at 20",
                       sub_actions=[B.SubAction(name="grasp", start=3, end=5), B.SubAction(name="use", start=6, end=20)])
    B.save(ds, B.Boundaries(clips={"c1": b}))
    back = B.load(ds)
    assert back.clips["c1"] == b and json.loads(B.boundaries_path(ds).read_text())["version"] == 1
    B.update(ds, {"c2": B.ClipBoundary(start=0, end=4)}, num_frames={"c2": 5})
    assert set(B.load(ds).clips) == {"c1", "c2"} and B.load(ds).clips["c1"] == b
    B.update(ds, {"c1": None})
    assert set(B.load(ds).clips) == {"c2"}
    with pytest.raises(B.BoundaryError, match="clip c3: the action ends at frame 9 but the clip has frames 0..4"):
        B.update(ds, {"c3": B.ClipBoundary(start=0, end=9)}, num_frames={"c3": 5})


def test_bad_files_and_boundaries_are_refused(tmp_path):
    ds = tmp_path / "d.zarr"
    ds.mkdir()
    B.boundaries_path(ds).write_text("{not json")
    with pytest.raises(B.BoundaryError, match="not valid JSON"):
        B.load(ds)
    B.boundaries_path(ds).write_text(json.dumps({"version": 1, "clips": {"c": {"start": 5, "end": 2}}}))
    with pytest.raises(B.BoundaryError, match="clips.c: .*end"):
        B.load(ds)
    with pytest.raises(ValueError, match="not a Therblig"):
        B.SubAction(name="dance", start=0, end=1)


def test_labels_outside_the_span_are_invalid():
    T, k = 12, 2
    poses = np.tile(np.eye(4), (T, 1, 1))
    poses[:, 0, 3] = np.linspace(0, 0.11, T)
    ok = np.ones(T, bool)
    rel, valid, reason = compute_labels(poses, ok, ok, k, span=(3, 8))
    assert valid.tolist() == [t in range(3, 7) for t in range(T)]
    assert [REASONS[r] for r in reason[[0, 7, 9]]] == ["before the action starts", "future beyond the action's end",
                                                      "after the action ends"]
    full, valid_all, _ = compute_labels(poses, ok, ok, k)
    assert np.allclose(rel[valid], full[valid]) and valid_all.sum() == T - k


def test_propose_finds_the_grasp_and_the_release():
    fps, T = 30.0, 60
    t = np.arange(T)
    # the palm moves fast, stops at frame 20 (grasp, the hand closes), moves, stops at 45 and opens (release)
    speed = 0.02 + np.abs(t - 20) * (t < 33) * 0.01 + np.abs(t - 45) * (t >= 33) * 0.01
    x = np.cumsum(speed) / fps
    kp = np.zeros((T, 21, 3))
    kp[:, :, 2] = 0.5
    kp[:, :, 0] = x[:, None]
    aperture = np.where(t < 20, 0.08 - 0.003 * np.clip(t - 10, 0, None), 0.05)
    aperture = np.where(t > 46, 0.05 + 0.004 * (t - 46), aperture)
    kp[:, B.THUMB_TIP, 1] = aperture
    b, signals = B.propose(kp, np.ones(T, bool), fps)
    assert abs(b.start - 20) <= 3, b
    assert 44 <= b.end <= 50, b
    assert [s.name for s in b.sub_actions] == ["grasp", "use", "release"] and b.origin == "proposed"
    assert signals["speed_m_s"].shape == (T,)
    few, _ = B.propose(kp, np.arange(T) < 2, fps)
    assert (few.start, few.end) == (0, T - 1) and "only 2 frames" in few.note
