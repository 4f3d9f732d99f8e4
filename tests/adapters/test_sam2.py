"""SAM2 adapter: the real model (Hiera-T config, random weights, small input) on a tiny clip."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from embodiswap.models.segmentation.sam2 import SAM2Mask, hand_points, mask_box
from embodiswap.models.weights import MissingWeightsError

torch.set_num_threads(1)
sam2 = pytest.importorskip("sam2", reason="the sam2 package is installed by `make test` (see Makefile)")
CONFIG = "configs/sam2.1/sam2.1_hiera_t.yaml"
SMALL = ["++model.image_size=128"]  # 8x8 memory tokens instead of 64x64: seconds on a CPU


@pytest.fixture(scope="module")
def random_checkpoint(tmp_path_factory):
    """A checkpoint in the official format ({"model": state_dict}) holding random weights."""
    from sam2.build_sam import build_sam2_video_predictor

    torch.manual_seed(0)
    model = build_sam2_video_predictor(CONFIG, None, device="cpu", hydra_overrides_extra=SMALL)
    path = tmp_path_factory.mktemp("sam2") / "sam2.1_hiera_tiny_random.pt"
    torch.save({"model": model.state_dict()}, path)
    return str(path)


def test_points_are_on_the_hand_and_negatives_far_from_it(tiny_clip):
    clip, hands = tiny_clip
    uv = hands.keypoints_2d[0]
    pts, lab = hand_points(uv, 64, 48, negatives=4, margin=1.5)
    assert (lab == 1).sum() == 21 and 0 < (lab == 0).sum() <= 4
    hand_px = np.linalg.norm(uv[9] - uv[0])
    neg = pts[lab == 0]
    assert (np.linalg.norm(neg[:, None] - uv[None], axis=2).min(1) > 1.5 * hand_px).all()
    # none of them on the forearm, which continues below the wrist in this clip
    assert not ((neg[:, 1] > uv[0, 1]) & (np.abs(neg[:, 0] - uv[0, 0]) < hand_px)).any()
    assert mask_box(np.zeros((4, 4), bool)) is None
    m = np.zeros((10, 10), bool)
    m[2:5, 3:9] = True
    assert mask_box(m).tolist() == [3, 2, 9, 5]


@pytest.mark.parametrize("mode,prompt", [("image", "points"), ("video", "points"), ("image", "points+box")])
def test_masks_have_the_clip_shape(random_checkpoint, tiny_clip, mode, prompt):
    clip, hands = tiny_clip
    hands_one = type(hands)(**{**hands.__dict__, "valid": np.array([True, False])})
    seg = SAM2Mask(checkpoint=random_checkpoint, config=CONFIG, mode=mode, prompt=prompt, chunk_frames=1, hydra_overrides=SMALL)
    mask = seg(clip, hands_one)
    assert mask.shape == (2, 48, 64) and mask.dtype == bool
    if mode == "image":  # no memory: a frame without a hand has nothing to segment
        assert not mask[1].any()


def test_video_chunks_start_where_the_hand_is_first_seen(random_checkpoint, clip_factory):
    clip, hands = clip_factory(T=4)
    late = type(hands)(**{**hands.__dict__, "valid": np.array([False, False, True, True])})
    seg = SAM2Mask(checkpoint=random_checkpoint, config=CONFIG, mode="video", chunk_frames=2, offload_state=True, hydra_overrides=SMALL)
    mask = seg(clip, late)
    assert mask.shape == (4, 48, 64) and mask.dtype == bool
    # the first chunk has no hand and nothing carried into it: nothing to track
    assert not mask[:2].any()


def test_missing_checkpoint_names_the_file_and_the_setting(tmp_path):
    with pytest.raises(MissingWeightsError) as e:
        SAM2Mask(checkpoint=str(tmp_path / "nope.pt"), config=CONFIG)
    msg = str(e.value)
    assert "sam2.1_hiera_large.pt" in msg and "facebookresearch/sam2" in msg and "'checkpoint'" in msg
    with pytest.raises(MissingWeightsError, match="none given"):
        SAM2Mask(config=CONFIG)


def test_bad_settings_fail_before_loading():
    with pytest.raises(ValueError, match="mode"):
        SAM2Mask(checkpoint="x.pt", mode="webcam")
    with pytest.raises(ValueError, match="prompt"):
        SAM2Mask(checkpoint="x.pt", prompt="text")


def test_run_settings_reach_the_adapter(random_checkpoint, tiny_clip):
    """`--set segment.options.X=...` (values as JSON) builds the adapter the segment step calls."""
    from embodiswap.flows.commands.run import parse_overrides
    from embodiswap.models.registry import load_backend
    from embodiswap.tasks.settings import PipelineSettings

    sets = ["segment.name=sam2", f"segment.options.checkpoint={random_checkpoint}", f"segment.options.config={CONFIG}",
            'segment.options.hydra_overrides=["++model.image_size=128"]', "segment.options.mode=image"]  # fmt: skip
    choice = PipelineSettings.model_validate(parse_overrides(sets)).segment
    clip, hands = tiny_clip
    mask = load_backend("segment", choice.name, **choice.options)(clip, hands)
    assert mask.shape == (2, 48, 64) and mask.dtype == bool
