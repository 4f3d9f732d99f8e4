"""Depth Anything V2 metric adapter: the real transformers model at a tiny random size."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from embodiswap.models.depth.consistency import focal_scale, stabilise_scale
from embodiswap.models.depth.depth_anything import DepthAnythingMetric, network_size
from embodiswap.models.weights import MissingWeightsError

torch.set_num_threads(1)
transformers = pytest.importorskip("transformers", reason="the depth extra is installed by `make test`")


def save_tiny(path, kind: str = "metric") -> str:
    """A random Depth Anything with a 2-layer, 32-wide DINOv2 backbone, saved as a local model folder."""
    backbone = transformers.Dinov2Config(
        hidden_size=32, num_hidden_layers=2, num_attention_heads=2, intermediate_size=64, patch_size=14,
        image_size=56, out_features=["stage1", "stage2"], reshape_hidden_states=False,
    )  # fmt: skip
    config = transformers.DepthAnythingConfig(
        backbone_config=backbone, reassemble_hidden_size=32, reassemble_factors=[2, 1], neck_hidden_sizes=[16, 32],
        fusion_hidden_size=16, head_hidden_size=8, depth_estimation_type=kind, max_depth=20,
    )  # fmt: skip
    torch.manual_seed(0)
    transformers.DepthAnythingForDepthEstimation(config).save_pretrained(path)
    return str(path)


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    return save_tiny(tmp_path_factory.mktemp("da") / "tiny-metric")


def test_depth_is_positive_metres_at_the_frame_size(tiny_model, tiny_clip):
    clip, hands = tiny_clip
    est = DepthAnythingMetric(model_dir=tiny_model, input_size=56, batch_size=1)(clip, hands)
    assert est.depth_m.shape == (2, 48, 64) and est.depth_m.dtype == np.float32
    assert np.isfinite(est.depth_m).all() and (est.depth_m > 0).all()
    # the metric head is a sigmoid times max_depth, then the focal correction
    k = focal_scale(clip.K, 64, 886.81 / 1024)
    assert est.depth_m.max() <= 20 * k * 1.5 and est.scene_occlusion


def test_focal_correction_scales_depth_by_the_focal_ratio(tiny_model, tiny_clip):
    clip, hands = tiny_clip
    a = DepthAnythingMetric(model_dir=tiny_model, input_size=56, train_focal_ratio=None, scale_window_frames=1)(clip, hands).depth_m
    b = DepthAnythingMetric(model_dir=tiny_model, input_size=56, train_focal_ratio=0.45, scale_window_frames=1)(clip, hands).depth_m
    np.testing.assert_allclose(b, np.maximum(a * (clip.K[0, 0] / 64 / 0.45), 1e-3), rtol=1e-4)


def test_relative_checkpoint_is_refused(tmp_path):
    with pytest.raises(ValueError, match="relative-depth"):
        DepthAnythingMetric(model_dir=save_tiny(tmp_path / "rel", kind="relative"))


def test_missing_model_folder_names_the_release(tmp_path):
    with pytest.raises(MissingWeightsError) as e:
        DepthAnythingMetric(model_dir=str(tmp_path / "none"))
    assert "Depth-Anything-V2-Metric-Indoor" in str(e.value) and "'model_dir'" in str(e.value)


def test_network_size_keeps_the_aspect_in_patch_multiples():
    assert network_size(1080, 1920, 518) == (518, 924)
    h, w = network_size(48, 64, 56)
    assert h % 14 == 0 and w % 14 == 0 and h >= 56


def test_scale_flicker_is_removed_but_slow_changes_kept():
    base = np.linspace(1.0, 2.0, 9, dtype=np.float32)  # the camera slowly backs away
    jump = base.copy()
    jump[4] *= 1.6  # one frame's scale jumps
    d = np.broadcast_to(jump[:, None, None], (9, 3, 3)).copy()
    out = stabilise_scale(d, 5)[:, 0, 0]
    assert abs(out[4] - base[4]) < 0.15 * base[4]
    assert out[-1] > 1.5 * out[0]
    assert stabilise_scale(d, 1) is d
