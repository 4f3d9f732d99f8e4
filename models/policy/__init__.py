"""The policy (PAPER.md section 7): V-JEPA encoder + predictor, attention probe, 9-number relative pose.

Modules, all pure torch / numpy (no Prefect, no paths but those passed in):

- `vjepa`: the encoder and predictor at any size (`vjepa-tiny`, `vjepa-l`, `vjepa-h`), official names.
- `checkpoint`: loads the official `.pth.tar` files, every name and shape checked.
- `backbones`: every Table I backbone by name behind one interface, tokens (B, N, D) out.
- `features`: the file format of precomputed features (Octo, pi0, RoboFlamingo).
- `convnets`: plain-torch ResNet-50, R3D-18 and ViT for the adapter backbones.
- `probe`: the attention probe and the per-action input modes (proprio, location).
- `policy`: `Policy`, `PolicySpec`, `TrainSettings` (the paper's recipe) and the training step.
- `mirror`: horizontal-flip mirroring of labels, poses, points and intrinsics (the pose maths
  itself is `embodiswap.robots.geometry`).
- `augment`: random resized crop + flip with the intrinsics they imply.
- `data`: the torch Dataset over labelled clips and the split by clip.
- `metrics`: translation / rotation errors, the no-motion and train-mean baselines, the tables.
- `trainer`: `Trainer`, the training loop, its checkpoint format and resume (files through a
  `RunFiles` the caller gives: `storage.policy_data.PolicyRunDir` in the flows).
- `report`: the honesty words, the loss curve (PNG and Rerun) and the comparison chart.
"""
