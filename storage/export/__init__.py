"""Exports of a dataset to the formats other tools train on: LeRobot (v3.0 and v2.1), MCAP with
Foxglove's protobuf schemas, and diffusion_policy's replay-buffer Zarr. `common` selects the
clips and reads them; one module per format writes them."""

FORMATS = ("lerobot-v3", "lerobot-v2.1", "mcap", "diffusion-policy")
