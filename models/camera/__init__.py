"""Camera motion backends: `T_world_camera` per frame (the `camera` step)."""
