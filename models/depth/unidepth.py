"""UniDepthV2 metric depth, the paper's depth model (an adapter; user-installed package).

UniDepth is not on PyPI: the user installs it from its repository and downloads a V2
checkpoint folder. The network takes the intrinsics, so the video's K goes in and no focal
correction is needed; the running-median flicker correction of
`embodiswap.models.depth.consistency` still applies across the clip.
"""

from __future__ import annotations

import numpy as np

from embodiswap.models.depth.consistency import stabilise_scale
from embodiswap.models.optional import present, require
from embodiswap.models.protocols import ClipFrames, DepthEstimate, HandTrack
from embodiswap.models.weights import offline_hub, require_weights

WHAT = "the UniDepthV2 metric depth backend"
SOURCE = (
    "the official UniDepthV2 release (github.com/lpiccinelli-eth/UniDepth; weights at "
    "huggingface.co/lpiccinelli/unidepth-v2-vitl14, or -vits14 / -vitb14: the folder with config.json and "
    "model.safetensors or pytorch_model.bin)"
)


class UniDepthV2Depth:
    """Metric depth per frame with UniDepthV2, given the clip's intrinsics.

    Args:
        model_dir: the local UniDepthV2 checkpoint folder; nothing downloads.
        device: torch device, e.g. "cuda".
        resolution_level: UniDepthV2's input resolution level 0-10 (higher is sharper and
            slower); None keeps the checkpoint's.
        pass_intrinsics: give the network the clip's K (the paper's use); False lets it
            estimate the camera itself.
        scale_window_frames: running-median window over per-frame median depths; 1 turns
            the flicker correction off.
    """

    def __init__(
        self,
        model_dir: str | None = None,
        device: str = "cpu",
        resolution_level: int | None = None,
        pass_intrinsics: bool = True,
        scale_window_frames: int = 9,
    ) -> None:
        folder = self.check_ready(model_dir=model_dir)
        self.torch = require("torch", what=WHAT)
        require("unidepth", what=WHAT)
        offline_hub()
        from unidepth.models import UniDepthV2

        model = UniDepthV2.from_pretrained(str(folder))
        if resolution_level is not None:
            model.resolution_level = int(resolution_level)
        self.device = self.torch.device(device)
        self.model = model.to(self.device).eval()
        self.pass_intrinsics, self.scale_window_frames = pass_intrinsics, int(scale_window_frames)

    @classmethod
    def check_ready(cls, *, model_dir: str | None):
        """What the constructor checks before it loads anything, without loading: the torch and
        unidepth packages (found, not imported), then the model folder. Returns the folder.
        `embodiswap run` calls it before anything is written (`models.registry.backend_problem`)."""
        present("torch", what=WHAT)
        present("unidepth", what=WHAT)
        return require_weights(model_dir, what=WHAT, setting="model_dir", source=SOURCE, folder=True)

    def camera(self, K: np.ndarray):
        """The intrinsics in the form UniDepthV2.infer takes (a Pinhole camera where the package has it)."""
        k = self.torch.from_numpy(np.asarray(K, np.float32))[None].to(self.device)  # (1, 3, 3)
        try:
            from unidepth.utils.camera import Pinhole
        except ImportError:  # older V2 releases take the K tensor itself
            return k
        return Pinhole(K=k)

    def __call__(self, clip: ClipFrames, hands: HandTrack) -> DepthEstimate:
        torch = self.torch
        T, H, W = clip.num_frames, clip.rgb.shape[1], clip.rgb.shape[2]
        camera = self.camera(clip.K) if self.pass_intrinsics else None
        depth = np.empty((T, H, W), np.float32)
        for t in range(T):
            rgb = torch.from_numpy(np.ascontiguousarray(clip.rgb[t])).permute(2, 0, 1).to(self.device)  # (3, H, W) uint8
            with torch.inference_mode():
                pred = self.model.infer(rgb, camera)["depth"]  # (1, 1, H, W) metres
            depth[t] = pred.reshape(pred.shape[-2:]).float().cpu().numpy()
        depth = np.maximum(stabilise_scale(depth, self.scale_window_frames), 1e-3).astype(np.float32)
        return DepthEstimate(depth_m=depth, scene_occlusion=True, actor_depth_m=depth)  # run on the frames as seen
