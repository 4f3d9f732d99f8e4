"""Forecasting errors of the 9-number relative pose, and the two baselines they are read against.

- translation error: mean Euclidean distance of the translation parts, metres.
- rotation error, "6D L1": mean absolute difference over the 6 rotation numbers (the predicted 6D as
  the network outputs it, the quantity the L1 loss sees). PAPER.md section 9 calls its rotation
  error "unitless" without defining it; this is the likeliest reading.
- rotation error, degrees: mean geodesic angle between the re-orthonormalised prediction and the target.

Baselines on the same frames: "no motion" predicts the identity (translation 0, 6D of I);
"train mean" predicts the mean label of the training frames.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from embodiswap.robots.geometry import IDENTITY_6D, geodesic_deg, sixd_to_matrix


@dataclass(frozen=True)
class PoseErrors:
    """Mean errors over N frames.

    Attributes:
        n: frames.
        translation_m: mean L2 translation error, metres.
        rotation_6d_l1: mean absolute error over the 6D numbers (unitless).
        rotation_deg: mean geodesic angle, degrees.
    """

    n: int
    translation_m: float
    rotation_6d_l1: float
    rotation_deg: float

    def as_dict(self) -> dict:
        """Plain dict for JSON."""
        return asdict(self)


def pose_errors(pred: np.ndarray, target: np.ndarray) -> PoseErrors:
    """Errors of predictions (N, 9) against labels (N, 9)."""
    pred = np.asarray(pred, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if pred.shape != target.shape or pred.ndim != 2 or pred.shape[1] != 9:
        raise ValueError(f"predictions and labels must both be (N, 9); got {pred.shape} and {target.shape}")
    if len(pred) == 0:
        raise ValueError("no frames to evaluate")
    trans = np.linalg.norm(pred[:, :3] - target[:, :3], axis=1).mean()
    rot_l1 = np.abs(pred[:, 3:] - target[:, 3:]).mean()
    deg = geodesic_deg(sixd_to_matrix(pred[:, 3:]), sixd_to_matrix(target[:, 3:])).mean()
    return PoseErrors(len(pred), float(trans), float(rot_l1), float(deg))


def no_motion_prediction(n: int) -> np.ndarray:
    """The "no motion" baseline: (n, 9) of translation 0 and the identity's 6D."""
    return np.tile(np.array((0.0, 0.0, 0.0) + IDENTITY_6D), (n, 1))


def train_mean_prediction(train_labels: np.ndarray, n: int) -> np.ndarray:
    """The "train mean" baseline: the mean training label, repeated (n, 9)."""
    train_labels = np.asarray(train_labels, dtype=np.float64)
    if train_labels.ndim != 2 or train_labels.shape[1] != 9 or len(train_labels) == 0:
        raise ValueError(f"training labels must be a non-empty (N, 9) array; got {train_labels.shape}")
    return np.tile(train_labels.mean(axis=0), (n, 1))


def errors_with_baselines(pred: np.ndarray, target: np.ndarray, train_labels: np.ndarray) -> dict[str, PoseErrors]:
    """The model's errors beside both baselines on the same frames: keys "model", "no_motion", "train_mean"."""
    n = len(target)
    return {
        "model": pose_errors(pred, target),
        "no_motion": pose_errors(no_motion_prediction(n), target),
        "train_mean": pose_errors(train_mean_prediction(train_labels, n), target),
    }


def table_markdown(results: dict[str, dict[str, PoseErrors]], backbone: str, pretrained: bool, synthetic: bool) -> str:
    """A Table I style markdown table: one row per predictor, one column per action.

    Args:
        results: action -> {"model" | "no_motion" | "train_mean" -> errors}.
        backbone: the policy's backbone name, for the row label.
        pretrained: whether the backbone had trained weights (said in the caption).
        synthetic: whether the data is synthetic (said in the caption).

    Cells read "translation m / 6D L1 / degrees".
    """
    actions = list(results)
    rows = {"model": f"{backbone} (ours)", "no_motion": "no motion", "train_mean": "train mean"}
    lines = [
        f"Forecasting error (translation m / rotation 6D L1 / rotation deg); backbone weights: "
        f"{'pretrained' if pretrained else 'RANDOM'}; data: {'synthetic' if synthetic else 'real'}",
        "",
        "| predictor | " + " | ".join(actions) + " |",
        "|---|" + "---|" * len(actions),
    ]
    for key, label in rows.items():
        cells = []
        for a in actions:
            e = results[a].get(key)
            cells.append("-" if e is None else f"{e.translation_m:.3f} / {e.rotation_6d_l1:.3f} / {e.rotation_deg:.1f}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def comparison_markdown(rows: list[dict], actions: list[str], synthetic: bool, epochs: int) -> str:
    """The backbone comparison in the paper's Table I form, with both baselines.

    Args:
        rows: one per backbone: {"backbone", "pretrained" (bool or None), "reason" (why it did not
            run, or None), "actions": {action: {"model", "no_motion", "train_mean"}: each a
            `PoseErrors.as_dict()`}}.
        actions: the table's columns.
        synthetic: whether the data is synthetic (said in the caption).
        epochs: training epochs of every probe (said in the caption).

    Cells read "translation m / rotation 6D L1 / rotation deg"; the composite columns are the
    means over actions. The baseline rows come from the first backbone that ran (the same
    held-out frames for every backbone).
    """
    lines = [
        f"Frozen-backbone comparison (probe only, no proprioception or location), {epochs} epochs; cells: translation m / "
        f"rotation 6D L1 (unitless) / rotation deg; data: {'synthetic' if synthetic else 'real'}",
        "",
        "| backbone | weights | " + " | ".join(actions) + " | composite trans | composite rot | note |",
        "|---|---|" + "---|" * len(actions) + "---|---|---|",
    ]

    def cells(per_action: dict[str, dict]) -> list[str]:
        out = []
        for a in actions:
            e = per_action.get(a)
            out.append("-" if e is None else f"{e['translation_m']:.3f} / {e['rotation_6d_l1']:.3f} / {e['rotation_deg']:.1f}")
        got = [per_action[a] for a in actions if a in per_action]
        comp_t = f"{np.mean([e['translation_m'] for e in got]):.3f}" if got else "-"
        comp_r = f"{np.mean([e['rotation_6d_l1'] for e in got]):.3f}" if got else "-"
        return out + [comp_t, comp_r]

    for r in rows:
        if r["reason"]:
            lines.append(f"| {r['backbone']} | {'-' if r['pretrained'] is None else ('pretrained' if r['pretrained'] else 'random weights')} | "
                         + " | ".join("-" for _ in actions) + f" | - | - | not run: {r['reason'].replace('|', '/')} |")
        else:
            model = {a: v["model"] for a, v in r["actions"].items()}
            lines.append(f"| {r['backbone']} | {'pretrained' if r['pretrained'] else 'random weights'} | " + " | ".join(cells(model)) + " |  |")
    done = [r for r in rows if not r["reason"]]
    if done:
        for key, name in (("no_motion", "no motion (baseline)"), ("train_mean", "train mean (baseline)")):
            base = {a: v[key] for a, v in done[0]["actions"].items()}
            lines.append(f"| {name} | - | " + " | ".join(cells(base)) + " | same held-out frames |")
    return "\n".join(lines)
