"""Clip sources: where human demonstration clips come from (synthetic, video, datasets)."""
