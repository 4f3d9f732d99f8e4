"""LaMa adapter: a tiny random network exported as TorchScript in LaMa's calling convention."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from embodiswap.models.inpainting.lama import LamaInpaint, grow_mask
from embodiswap.models.weights import MissingWeightsError

torch.set_num_threads(1)


class TinyLama(torch.nn.Module):
    """LaMa's interface, random weights: (image (1,3,H,W) in [0,1], mask (1,1,H,W)) -> (1,3,H,W) in [0,1]."""

    def __init__(self) -> None:
        super().__init__()
        self.net = torch.nn.Sequential(torch.nn.Conv2d(4, 8, 3, padding=1), torch.nn.ReLU(), torch.nn.Conv2d(8, 3, 3, stride=2, padding=1))

    def forward(self, image: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        if image.shape[-1] % 8 != 0 or image.shape[-2] % 8 != 0:
            raise RuntimeError("LaMa needs sides that are multiples of 8")
        y = self.net(torch.cat([image * (1 - mask), mask], 1))
        return torch.sigmoid(torch.nn.functional.interpolate(y, size=image.shape[-2:], mode="nearest"))


@pytest.fixture(scope="module")
def tiny_lama(tmp_path_factory):
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("lama") / "big-lama.pt"
    torch.jit.script(TinyLama().eval()).save(str(path))
    return str(path)


@pytest.mark.parametrize("size,max_side", [((62, 45), None), ((64, 48), 32)])
def test_only_masked_pixels_change(tiny_lama, clip_factory, size, max_side):
    W, H = size
    clip, _ = clip_factory(T=2, W=W, H=H)
    mask = np.zeros((2, H, W), bool)
    mask[0, 10:30, 20:40] = True  # frame 1 has no mask
    out = LamaInpaint(checkpoint=tiny_lama, max_side_px=max_side)(clip, mask)
    assert out.shape == clip.rgb.shape and out.dtype == np.uint8
    np.testing.assert_array_equal(out[~mask], clip.rgb[~mask])
    assert (out[mask] != clip.rgb[mask]).any()


def test_dilation_grows_the_filled_region(tiny_lama, tiny_clip):
    clip, _ = tiny_clip
    mask = np.zeros((2, 48, 64), bool)
    mask[:, 20:24, 30:34] = True
    out = LamaInpaint(checkpoint=tiny_lama, dilate_px=3)(clip, mask)
    grown = grow_mask(mask[0], 3)
    np.testing.assert_array_equal(out[0][~grown], clip.rgb[0][~grown])
    assert grown.sum() > mask[0].sum()


def test_missing_or_wrong_checkpoint_is_explained(tmp_path):
    with pytest.raises(MissingWeightsError) as e:
        LamaInpaint(checkpoint=str(tmp_path / "big-lama.pt"))
    assert "big-lama.pt" in str(e.value) and "simple-lama-inpainting" in str(e.value)
    bad = tmp_path / "state_dict.pt"
    torch.save({"w": torch.zeros(1)}, bad)
    with pytest.raises(ValueError, match="TorchScript"):
        LamaInpaint(checkpoint=str(bad))
