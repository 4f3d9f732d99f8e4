"""compare-backbones: one row per backbone; backbones that cannot run here are rows with the reason."""

from __future__ import annotations

import json

from embodiswap.flows.cli import main


def test_compare_backbones_rows_and_reasons(policy_dataset, tmp_path, capsys):
    out = tmp_path / "cmp"
    args = ["compare-backbones", "--data", str(policy_dataset), "--out", str(out), "--epochs", "1", "--batch-size", "8",
            "--probe-dim", "32", "--backbones", "vjepa-tiny,vjepa-tiny+T,vjepa-l,octo,no-such-net"]
    assert main(args) == 0
    text = capsys.readouterr().out
    rows = {r["backbone"]: r for r in json.loads((out / "comparison.json").read_text())["rows"]}
    for name in ("vjepa-tiny", "vjepa-tiny+T"):
        assert rows[name]["reason"] is None and rows[name]["pretrained"] is False
        e = rows[name]["actions"]["open"]
        assert set(e) == {"model", "no_motion", "train_mean"} and e["model"]["n"] > 0
        # the comparison trains the probe alone with neither proprioception nor location
        cfg = json.loads((out / name / "open" / "config.json").read_text())
        assert cfg["settings"]["train"] == "probe"
        assert cfg["policy"]["proprio"] == "placeholder" and cfg["policy"]["location"] == "placeholder"
    # both backbones are measured on the same held-out frames
    assert rows["vjepa-tiny"]["actions"]["open"]["no_motion"] == rows["vjepa-tiny+T"]["actions"]["open"]["no_motion"]
    assert "--checkpoint" in rows["vjepa-l"]["reason"] or "weights" in rows["vjepa-l"]["reason"]
    assert "features" in rows["octo"]["reason"]
    assert "unknown backbone" in rows["no-such-net"]["reason"]
    md = (out / "comparison.md").read_text()
    assert md.strip() in text
    assert "| vjepa-tiny | random weights |" in md and "data: synthetic" in md
    assert md.count("not run:") == 3 and "no motion (baseline)" in md and "train mean (baseline)" in md
    assert (out / "comparison.png").read_bytes()[:4] == b"\x89PNG"


def test_timm_backbone_without_timm_is_a_row(policy_dataset, tmp_path, capsys):
    out = tmp_path / "timm"
    assert main(["compare-backbones", "--data", str(policy_dataset), "--out", str(out), "--epochs", "1",
                 "--backbones", "resnet50", "--random-weights"]) == 0
    row = json.loads((out / "comparison.json").read_text())["rows"][0]
    assert "timm" in row["reason"] and "pip install" in row["reason"]
    assert "not run:" in capsys.readouterr().out
