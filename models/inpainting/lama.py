"""LaMa inpainting from a local TorchScript checkpoint (an adapter; no package needed).

The usual LaMa TorchScript export (big-lama.pt) is called as `model(image, mask)` with
image (1, 3, H, W) float in [0, 1], mask (1, 1, H, W) float {0, 1}, H and W multiples of 8,
and returns (1, 3, H, W) in [0, 1]. Frames are padded symmetrically to a multiple of 8,
optionally shrunk so the longer side is at most `max_side_px`, and only the masked pixels are
replaced: outside the mask the output is the input, bit for bit.
"""

from __future__ import annotations

import cv2
import numpy as np

from embodiswap.models.masks import grow_mask
from embodiswap.models.optional import present, require
from embodiswap.models.protocols import ClipFrames
from embodiswap.models.weights import require_weights

WHAT = "the LaMa inpainting backend"
SOURCE = (
    "the TorchScript export of the official Big-LaMa model (github.com/advimman/lama): big-lama.pt from the "
    "release v0.1.0 of github.com/enesmsahin/simple-lama-inpainting"
)


def paste_inside(frame: np.ndarray, filled: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8: `filled` where mask, `frame` elsewhere."""
    out = frame.copy()
    out[mask] = filled[mask]
    return out


class LamaInpaint:
    """Inpaint the masked actor with LaMa, frame by frame.

    Args:
        checkpoint: the local TorchScript file (big-lama.pt).
        device: torch device, e.g. "cuda".
        dilate_px: grow the mask by this many pixels first (covers the mask's soft edge).
        max_side_px: shrink frames whose longer side exceeds this before the network (LaMa
            was trained at 256-512 px; it generalises up to about 2k); None keeps full size.
    """

    def __init__(self, checkpoint: str | None = None, device: str = "cpu", dilate_px: int = 0, max_side_px: int | None = 1024) -> None:
        path = self.check_ready(checkpoint=checkpoint)
        self.torch = require("torch", what=WHAT)
        self.device = self.torch.device(device)
        try:
            self.model = self.torch.jit.load(str(path), map_location=self.device).eval()
        except RuntimeError as exc:
            raise ValueError(f"{WHAT}: {str(path)!r} is not a TorchScript LaMa export ({exc}); use {SOURCE}") from exc
        self.dilate_px, self.max_side_px = int(dilate_px), max_side_px

    @classmethod
    def check_ready(cls, *, checkpoint: str | None):
        """What the constructor checks before it loads anything, without loading: the torch package
        (found, not imported), then the checkpoint file. Returns its path.
        `embodiswap run` calls it before anything is written (`models.registry.backend_problem`)."""
        present("torch", what=WHAT)
        return require_weights(checkpoint, what=WHAT, setting="checkpoint", source=SOURCE)

    def inpaint_frame(self, frame: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 with the masked pixels filled by LaMa."""
        torch = self.torch
        H, W = mask.shape
        s = 1.0 if not self.max_side_px or max(H, W) <= self.max_side_px else self.max_side_px / max(H, W)
        img, m = frame, mask.astype(np.uint8)
        if s < 1.0:
            size = (max(8, round(W * s)), max(8, round(H * s)))
            img, m = cv2.resize(frame, size, interpolation=cv2.INTER_AREA), cv2.resize(m, size, interpolation=cv2.INTER_NEAREST)
        h, w = m.shape
        ph, pw = (-h) % 8, (-w) % 8
        img = np.pad(img, ((0, ph), (0, pw), (0, 0)), mode="symmetric")
        m = np.pad(m, ((0, ph), (0, pw)), mode="symmetric")
        x = torch.from_numpy(img).permute(2, 0, 1)[None].float().div(255).to(self.device)  # (1, 3, h', w')
        mk = torch.from_numpy(m)[None, None].float().to(self.device)  # (1, 1, h', w')
        with torch.inference_mode():
            y = self.model(x, mk)
        out = (y[0].permute(1, 2, 0).float().clamp(0, 1) * 255).round().byte().cpu().numpy()[:h, :w]
        if s < 1.0:
            out = cv2.resize(out, (W, H), interpolation=cv2.INTER_CUBIC)
        return out

    def __call__(self, clip: ClipFrames, mask: np.ndarray) -> np.ndarray:
        rgb = np.asarray(clip.rgb, np.uint8)
        out = rgb.copy()
        for t in range(clip.num_frames):
            m = grow_mask(np.asarray(mask[t], bool), self.dilate_px)
            if m.any():
                out[t] = paste_inside(rgb[t], self.inpaint_frame(rgb[t], m), m)
        return out
