"""Depth Anything V2 metric depth through `transformers` (an adapter for a paper-model stage).

The network predicts metric depth (metres) from the image alone, for the focal length of its
training cameras (Hypersim for the indoor checkpoints: fx / W = 886.81 / 1024 = 0.866). The
video's K enters as a fixed per-clip focal correction, and a running median of per-frame
medians removes scale flicker (see `embodiswap.models.depth.consistency`).

Weights: a local Hugging Face model folder (config.json + model.safetensors), for example
`depth-anything/Depth-Anything-V2-Metric-Indoor-Small-hf` (or -Base-hf, -Large-hf; Outdoor
for street scenes, with `train_focal_ratio=0.584` for Virtual KITTI's 725 px at 1242 px).
"""

from __future__ import annotations

import numpy as np

from embodiswap.models.depth.consistency import focal_scale, stabilise_scale
from embodiswap.models.optional import present, require
from embodiswap.models.protocols import ClipFrames, DepthEstimate, HandTrack
from embodiswap.models.weights import offline_hub, require_weights

WHAT = "the Depth Anything V2 metric depth backend"
SOURCE = (
    "the official Hugging Face release of Depth Anything V2 metric "
    "(huggingface.co/depth-anything/Depth-Anything-V2-Metric-Indoor-Large-hf, or the -Small-hf / -Base-hf "
    "variants: the whole folder with config.json and model.safetensors)"
)
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)


def network_size(height: int, width: int, short_side: int, multiple: int = 14) -> tuple[int, int]:
    """(h, w) the frame is resized to: the shorter side at least `short_side`, aspect kept,
    both a multiple of the ViT patch (Depth Anything's own 'lower_bound' resizing)."""
    s = short_side / min(height, width)
    h = max(multiple, int(np.ceil(height * s / multiple)) * multiple)
    w = max(multiple, int(np.ceil(width * s / multiple)) * multiple)
    return h, w


class DepthAnythingMetric:
    """Metric depth per frame with Depth Anything V2 (metric head), scale-consistent per clip.

    Args:
        model_dir: the local model folder (config.json, model.safetensors); nothing downloads.
        device: torch device, e.g. "cuda" or "cpu".
        input_size: the shorter side of the network input in pixels (518 as trained).
        max_depth_m: overrides the checkpoint's max_depth (20 indoor, 80 outdoor) if set.
        train_focal_ratio: fx / width of the training cameras, for the K-based focal
            correction; None turns it off.
        scale_window_frames: running-median window over per-frame median depths; 1 turns
            the flicker correction off.
        batch_size: frames per forward pass.
        half: run in float16 on CUDA.
    """

    def __init__(
        self,
        model_dir: str | None = None,
        device: str = "cpu",
        input_size: int = 518,
        max_depth_m: float | None = None,
        train_focal_ratio: float | None = 886.81 / 1024,
        scale_window_frames: int = 9,
        batch_size: int = 4,
        half: bool = False,
    ) -> None:
        folder = self.check_ready(model_dir=model_dir)
        torch = require("torch", what=WHAT)
        transformers = require("transformers", what=WHAT)
        offline_hub()
        kwargs = {}
        if max_depth_m is not None:
            kwargs["max_depth"] = int(round(max_depth_m))  # transformers 5 types it as int
        model = transformers.DepthAnythingForDepthEstimation.from_pretrained(str(folder), local_files_only=True, **kwargs)
        if getattr(model.config, "depth_estimation_type", "relative") != "metric":
            raise ValueError(
                f"{WHAT}: the model in {str(folder)!r} is a relative-depth checkpoint; use a Metric one ({SOURCE})"
            )
        self.torch = torch
        self.device = torch.device(device)
        self.dtype = torch.float16 if half and self.device.type == "cuda" else torch.float32
        self.model = model.to(self.device, self.dtype).eval()
        self.input_size, self.batch_size = int(input_size), max(1, int(batch_size))
        self.train_focal_ratio, self.scale_window_frames = train_focal_ratio, int(scale_window_frames)

    @classmethod
    def check_ready(cls, *, model_dir: str | None):
        """What the constructor checks before it loads anything, without loading: the model folder,
        then the torch and transformers packages (found, not imported). Returns the folder.
        `embodiswap run` calls it before anything is written (`models.registry.backend_problem`)."""
        folder = require_weights(model_dir, what=WHAT, setting="model_dir", source=SOURCE, folder=True)
        present("torch", what=WHAT)
        present("transformers", what=WHAT)
        return folder

    def predict_raw(self, rgb: np.ndarray) -> np.ndarray:
        """(T, H, W) float32 depth in metres as the network answers, at the frame size."""
        import cv2

        torch = self.torch
        T, H, W, _ = rgb.shape
        h, w = network_size(H, W, self.input_size)
        out = np.empty((T, H, W), np.float32)
        for s in range(0, T, self.batch_size):
            batch = np.stack([cv2.resize(f, (w, h), interpolation=cv2.INTER_CUBIC) for f in rgb[s : s + self.batch_size]])
            x = (batch.astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD  # (b, h, w, 3)
            x = torch.from_numpy(x).permute(0, 3, 1, 2).to(self.device, self.dtype)
            with torch.inference_mode():
                pred = self.model(pixel_values=x).predicted_depth  # (b, h', w') metres
                pred = torch.nn.functional.interpolate(pred[:, None].float(), size=(H, W), mode="bilinear", align_corners=False)
            out[s : s + len(batch)] = pred[:, 0].cpu().numpy()
        return out

    def __call__(self, clip: ClipFrames, hands: HandTrack) -> DepthEstimate:
        W = clip.size[0]
        depth = self.predict_raw(np.asarray(clip.rgb, np.uint8)) * focal_scale(np.asarray(clip.K), W, self.train_focal_ratio)
        depth = stabilise_scale(depth, self.scale_window_frames)
        # the metric head ends in a sigmoid times max_depth: zero means "nearer than anything"
        depth = np.maximum(depth, 1e-3).astype(np.float32)
        return DepthEstimate(depth_m=depth, scene_occlusion=True, actor_depth_m=depth)  # run on the frames as seen
