"""Evaluation reproduces numbers worked out by hand on hand-made predictors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from embodiswap.robots.geometry import matrix_to_6d, rot_axis
from embodiswap.models.policy.metrics import (
    errors_with_baselines,
    no_motion_prediction,
    pose_errors,
    table_markdown,
    train_mean_prediction,
)

ID6 = [1.0, 0, 0, 0, 1.0, 0]
RZ90 = list(matrix_to_6d(rot_axis([0, 0, 1], math.pi / 2)))  # columns (0,1,0), (-1,0,0)


@pytest.fixture
def targets() -> np.ndarray:
    return np.array([[0.1, 0.0, 0.0] + ID6, [0.0, 0.2, 0.0] + RZ90])


def test_constant_no_motion_predictor(targets):
    e = pose_errors(no_motion_prediction(2), targets)
    assert e.n == 2
    assert e.translation_m == pytest.approx(0.15)  # (0.1 + 0.2) / 2
    # frame 1: 0; frame 2: |0-1| + |1-0| + 0 + |-1-0| + |0-1| + 0 = 4 over 6 numbers
    assert e.rotation_6d_l1 == pytest.approx((0 + 4 / 6) / 2)
    assert e.rotation_deg == pytest.approx(45.0)  # (0 + 90) / 2


def test_train_mean_baseline_and_a_perfect_predictor(targets):
    train = np.array([[0.0, 0.0, 0.3] + ID6, [0.0, 0.0, 0.1] + ID6])
    mean = train_mean_prediction(train, 2)
    np.testing.assert_allclose(mean, [[0, 0, 0.2] + ID6] * 2)
    res = errors_with_baselines(targets.copy(), targets, train)
    assert res["model"].translation_m == 0 and res["model"].rotation_6d_l1 == 0
    assert res["model"].rotation_deg == pytest.approx(0.0, abs=1e-6)
    expected_t = (math.hypot(0.1, 0.2) + math.hypot(0.2, 0.2)) / 2
    assert res["train_mean"].translation_m == pytest.approx(expected_t)
    assert res["no_motion"].rotation_deg == pytest.approx(45.0)


def test_shape_errors_and_markdown(targets):
    with pytest.raises(ValueError, match=r"\(N, 9\)"):
        pose_errors(np.zeros((2, 7)), targets)
    res = {"open": errors_with_baselines(no_motion_prediction(2), targets, targets)}
    md = table_markdown(res, "vjepa-tiny", pretrained=False, synthetic=True)
    assert "RANDOM" in md and "synthetic" in md
    assert "| vjepa-tiny (ours) | 0.150 / 0.333 / 45.0 |" in md


def test_comparison_table_composites_baselines_and_reasons(targets):
    from embodiswap.models.policy.metrics import comparison_markdown

    e1 = pose_errors(no_motion_prediction(2), targets).as_dict()  # 0.150 / 0.333 / 45.0
    e2 = pose_errors(targets.copy(), targets).as_dict()  # 0 / 0 / 0
    per = {"open": {"model": e1, "no_motion": e1, "train_mean": e2}, "pour": {"model": e2, "no_motion": e1, "train_mean": e2}}
    rows = [
        {"backbone": "vjepa-l", "pretrained": True, "reason": None, "actions": per},
        {"backbone": "r3m", "pretrained": False, "reason": None, "actions": {"open": per["open"]}},
        {"backbone": "octo", "pretrained": None, "reason": "no features | here", "actions": {}},
    ]
    md = comparison_markdown(rows, ["open", "pour"], synthetic=False, epochs=3)
    assert "| vjepa-l | pretrained | 0.150 / 0.333 / 45.0 | 0.000 / 0.000 / 0.0 | 0.075 | 0.167 |  |" in md
    assert "| r3m | random weights | 0.150 / 0.333 / 45.0 | - | 0.150 | 0.333 |  |" in md
    assert "| octo | - | - | - | - | - | not run: no features / here |" in md  # a | in a reason would split the cell
    assert "| no motion (baseline) | - | 0.150 / 0.333 / 45.0 | 0.150 / 0.333 / 45.0 | 0.150 | 0.333 | same held-out frames |" in md
    assert "| train mean (baseline) | - | 0.000 / 0.000 / 0.0 | 0.000 / 0.000 / 0.0 | 0.000 | 0.000 | same held-out frames |" in md
    assert "3 epochs" in md and "data: real" in md
