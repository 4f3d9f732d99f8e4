"""What a training or a comparison reports beside its numbers: the honesty words, loss curves, charts.

- `honesty`: the words every report carries, whether the backbone weights were pretrained and
  whether the data is synthetic.
- `plot_losses`: the loss curve of a training run as a PNG; `LossRecording`: the same losses in a
  Rerun recording, written live.
- `comparison_chart`: the backbone comparison as a bar chart (its table is
  `metrics.comparison_markdown`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def honesty(pretrained: bool, synthetic: bool, sources: dict[str, str] | None = None) -> str:
    """The words every report carries: weights and data."""
    data = "synthetic data" if synthetic else "real data"
    if sources:
        n_syn = sum(s == "synthetic" for s in sources.values())
        if 0 < n_syn < len(sources):
            data = f"mixed data ({n_syn} of {len(sources)} clips synthetic)"
    return f"{'pretrained' if pretrained else 'random weights'}, {data}"


def plot_losses(history: dict, path: Path, title: str) -> Path:
    """The loss curve as a PNG: per-step training L1, per-epoch training and held-out L1."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    steps = history["step_loss"]
    spe = max(1, history.get("steps_per_epoch", 1))
    if steps:
        ax.plot(np.arange(1, len(steps) + 1) / spe, steps, color="0.7", lw=0.8, label="train L1 (step)")
    ep = history["epochs"]
    if ep:
        x = [e["epoch"] for e in ep]
        ax.plot(x, [e["train_l1"] for e in ep], "o-", color="C0", label="train L1 (epoch mean)")
        held = [e.get("held_out_l1") for e in ep]
        if any(h is not None for h in held):
            ax.plot(x, held, "s-", color="C1", label="held-out L1 (no augmentation)")
    ax.set_xlabel("epoch")
    ax.set_ylabel("L1 loss over the 9 numbers")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


class LossRecording:
    """A Rerun recording of a training run's losses, rewritten whole: the history so far, then live.

    Timelines: "step" (loss/train_step) and "epoch" (loss/train_epoch, loss/held_out, lr).
    """

    def __init__(self, path: Path, recording_id: str, history: dict):
        """
        Args:
            path: the .rrd file to write.
            recording_id: Rerun's recording id (the model folder's name).
            history: a `trainer.Trainer.history` to log first (a resumed run's losses so far).
        """
        import rerun as rr

        self._rr = rr
        self.rec = rr.RecordingStream("embodiswap-train", recording_id=recording_id)
        self.rec.save(path)
        for step, loss in enumerate(history["step_loss"]):
            self.step(step, loss)
        for e in history["epochs"]:
            self.epoch(e)

    def step(self, step: int, loss: float) -> None:
        """Log one training step's L1 loss."""
        self.rec.set_time("step", sequence=step)
        self.rec.log("loss/train_step", self._rr.Scalars(loss))

    def epoch(self, e: dict) -> None:
        """Log one finished epoch (a history entry)."""
        rr = self._rr
        self.rec.set_time("epoch", sequence=e["epoch"])
        self.rec.log("loss/train_epoch", rr.Scalars(e["train_l1"]))
        if e.get("held_out_l1") is not None:
            self.rec.log("loss/held_out", rr.Scalars(e["held_out_l1"]))
        self.rec.log("lr", rr.Scalars(e["lr"]))

    def flush(self) -> None:
        """Write what is buffered."""
        self.rec.flush()


def comparison_chart(rows: list[dict], path: Path, synthetic: bool) -> Path:
    """Bar chart of the composite translation and rotation errors per backbone (baselines as lines)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(max(7, 0.6 * len(rows) + 3), 4), dpi=100)
    names = [r["backbone"] for r in rows]
    done = [r for r in rows if not r["reason"]]
    for ax, key, title in ((axes[0], "translation_m", "translation error (m)"), (axes[1], "rotation_6d_l1", "rotation error (6D L1)")):
        vals = [np.mean([v["model"][key] for v in r["actions"].values()]) if not r["reason"] else 0.0 for r in rows]
        colors = ["C0" if not r["reason"] and r["pretrained"] else ("C7" if not r["reason"] else "white") for r in rows]
        ax.bar(range(len(rows)), vals, color=colors, edgecolor="0.3")
        bases = {b: float(np.mean([v[b][key] for v in done[0]["actions"].values()])) for b in ("no_motion", "train_mean")} if done else {}
        top = max(vals + list(bases.values()) + [1e-6])
        for i, r in enumerate(rows):
            if r["reason"]:
                ax.text(i, 0.03 * top, "not run", ha="center", va="bottom", fontsize=7, rotation=90, color="0.4")
        for (base, value), style in zip(bases.items(), ("--", ":")):
            ax.axhline(value, ls=style, color="C3", label=base.replace("_", " ") + " (baseline)")
        if bases:
            ax.legend(fontsize=7)
        ax.set_xticks(range(len(rows)), names, rotation=60, ha="right", fontsize=7)
        ax.set_title(title, fontsize=9)
    fig.suptitle(f"frozen backbones, probe only; grey bars: random weights; data: {'synthetic' if synthetic else 'real'}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
