"""SAM2 body masks prompted from the hand keypoints (the paper's segmenter; an adapter).

Prompts, per prompted frame:
- positive points: the hand's keypoints that fall inside the image;
- negative points: grid points far from the hand (more than `negative_margin` hand sizes from
  every keypoint) and off the forearm's side of the wrist, the farthest first;
- optionally the box of the embedded GrabCut mask (`prompt="points+box"`), which covers the
  forearm that keypoints alone do not reach.

Two modes. "image": every frame with a hand is segmented on its own (no memory, frames
without a hand get an empty mask). "video": SAM2's video predictor tracks the mask over the
clip. Memory is bounded on long clips by processing `chunk_frames` frames at a time: each
chunk is prompted again from its own first frame with a hand, and the previous chunk's last
mask is given to the chunk's first frame so the object carries over; the state can be kept
on the CPU as well (`offload_state`).

The PyPI `sam2` package is installed without its dependencies (it requires torchvision, which
would replace the project's torch); this adapter needs neither torchvision nor the image
predictor: it normalises frames itself and calls the model's own prompt/mask heads.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import numpy as np

from embodiswap.models.optional import present, require
from embodiswap.models.protocols import ClipFrames, HandTrack
from embodiswap.models.weights import require_weights
from embodiswap.robots.geometry import MIDDLE_MCP, WRIST

WHAT = "the SAM2 segmentation backend"
SOURCE = (
    "the official SAM 2.1 release (github.com/facebookresearch/sam2, checkpoints/download_ckpts.sh: "
    "sam2.1_hiera_large.pt, or sam2.1_hiera_base_plus.pt / _small.pt / _tiny.pt with the matching config)"
)
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)
PROMPTS = ("points", "points+box", "box")
MODES = ("video", "image")


def hand_points(uv: np.ndarray, width: int, height: int, negatives: int, margin: float, grid: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """SAM point prompts for one frame.

    Args:
        uv: (21, 2) keypoints, pixels.
        width, height: the image size.
        negatives: at most this many negative points.
        margin: negatives lie farther than this many hand sizes (wrist to middle knuckle)
            from every keypoint.
        grid: candidates for negatives on a grid x grid lattice.

    Returns:
        points (N, 2) float32 pixels, labels (N,) int32 (1 positive, 0 negative).
    """
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height) & np.isfinite(uv).all(1)
    pos = uv[inside]
    hand_px = max(float(np.linalg.norm(uv[MIDDLE_MCP] - uv[WRIST])), 4.0)
    gx, gy = np.meshgrid((np.arange(grid) + 0.5) * width / grid, (np.arange(grid) + 0.5) * height / grid)
    cand = np.stack([gx.ravel(), gy.ravel()], 1)
    dist = np.linalg.norm(cand[:, None] - uv[None], axis=2).min(1)
    # the forearm continues the hand beyond the wrist: no negatives in that half-plane's cone
    axis = uv[WRIST] - uv[MIDDLE_MCP]
    axis = axis / (np.linalg.norm(axis) + 1e-9)
    rel = cand - uv[WRIST]
    cos = rel @ axis / (np.linalg.norm(rel, axis=1) + 1e-9)
    ok = (dist > margin * hand_px) & (cos < 0.5)
    neg = cand[ok][np.argsort(-dist[ok])][: max(0, negatives)]
    points = np.concatenate([pos, neg]).astype(np.float32)
    labels = np.concatenate([np.ones(len(pos)), np.zeros(len(neg))]).astype(np.int32)
    return points, labels


def mask_box(mask: np.ndarray) -> np.ndarray | None:
    """(4,) x0, y0, x1, y1 pixels of a mask's bounding box, None when empty."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return None
    return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], np.float32)


class SAM2Mask:
    """Hand and forearm mask by SAM2, prompted from the hand keypoints.

    Args:
        checkpoint: the local SAM 2 / 2.1 checkpoint (.pt with a "model" state dict).
        config: the model config inside the `sam2` package matching the checkpoint, e.g.
            "configs/sam2.1/sam2.1_hiera_l.yaml" (l, b+, s, t).
        device: torch device, e.g. "cuda".
        mode: "video" (track with memory) or "image" (each frame alone).
        chunk_frames: video mode: frames per chunk; memory grows with it, not with the clip.
        prompt: "points" (keypoints and negatives), "points+box" (and the GrabCut mask's
            box) or "box" (the box and the keypoints, no negatives).
        negative_points: at most this many negative points per prompted frame.
        negative_margin: negatives lie farther than this many hand sizes from the hand.
        offload_state: video mode: keep frames and memory on the CPU (slower, less GPU memory).
        bfloat16: run under bfloat16 autocast on CUDA (as SAM2's own examples do).
        hydra_overrides: extra Hydra overrides for the model config (e.g.
            "++model.image_size=512" for a smaller input, with a checkpoint trained for it).
    """

    def __init__(
        self,
        checkpoint: str | None = None,
        config: str = "configs/sam2.1/sam2.1_hiera_l.yaml",
        device: str = "cpu",
        mode: str = "video",
        chunk_frames: int = 64,
        prompt: str = "points",
        negative_points: int = 4,
        negative_margin: float = 2.5,
        offload_state: bool = False,
        bfloat16: bool = True,
        hydra_overrides: tuple[str, ...] | list[str] = (),
    ) -> None:
        ckpt = self.check_ready(checkpoint=checkpoint, mode=mode, prompt=prompt, chunk_frames=chunk_frames)
        self.torch = require("torch", what=WHAT)
        require("sam2", what=WHAT)
        from sam2.build_sam import build_sam2_video_predictor

        self.device = self.torch.device(device)
        # one model serves both modes: the video predictor is SAM2Base with tracking added
        self.model = build_sam2_video_predictor(config, str(ckpt), device=str(self.device), hydra_overrides_extra=list(hydra_overrides))
        self.image_size = int(self.model.image_size)
        self.mode, self.chunk_frames, self.prompt = mode, int(chunk_frames), prompt
        self.negative_points, self.negative_margin = int(negative_points), float(negative_margin)
        self.offload_state, self.bfloat16 = bool(offload_state), bool(bfloat16)

    @classmethod
    def check_ready(cls, *, checkpoint: str | None, mode: str, prompt: str, chunk_frames: int):
        """What the constructor checks before it loads anything, without loading: the option values,
        the torch and sam2 packages (found, not imported), the checkpoint file. Returns its path.
        `embodiswap run` calls it before anything is written (`models.registry.backend_problem`)."""
        if mode not in MODES:
            raise ValueError(f"{WHAT}: mode must be one of {MODES}, not {mode!r}")
        if prompt not in PROMPTS:
            raise ValueError(f"{WHAT}: prompt must be one of {PROMPTS}, not {prompt!r}")
        if chunk_frames < 1:
            raise ValueError(f"{WHAT}: chunk_frames must be >= 1")
        present("torch", what=WHAT)
        present("sam2", what=WHAT)
        return require_weights(checkpoint, what=WHAT, setting="checkpoint", source=SOURCE)

    # -- inputs -------------------------------------------------------------------------
    def normalised(self, rgb: np.ndarray):
        """(T, 3, S, S) float32 tensor: frames resized to the model's square input, ImageNet-normalised."""
        import cv2

        S = self.image_size
        x = np.stack([cv2.resize(f, (S, S), interpolation=cv2.INTER_LINEAR) for f in rgb]).astype(np.float32) / 255.0
        x = (x - IMAGENET_MEAN) / IMAGENET_STD
        return self.torch.from_numpy(x).permute(0, 3, 1, 2).contiguous()

    def prompts(self, clip: ClipFrames, hands: HandTrack) -> list[tuple[np.ndarray, np.ndarray, np.ndarray | None] | None]:
        """Per frame: (points (N, 2) px, labels (N,), box (4,) px or None), None without a hand."""
        W, H = clip.size
        boxes: np.ndarray | list = [None] * clip.num_frames
        if "box" in self.prompt:
            from embodiswap.models.registry import load_backend

            prior = np.asarray(load_backend("segment", "grabcut")(clip, hands), bool)
            boxes = [mask_box(m) for m in prior]
        out = []
        for t in range(clip.num_frames):
            if not bool(hands.valid[t]):
                out.append(None)
                continue
            negatives = 0 if self.prompt == "box" else self.negative_points
            pts, lab = hand_points(np.asarray(hands.keypoints_2d[t], np.float64), W, H, negatives, self.negative_margin)
            if len(pts) == 0 and boxes[t] is None:
                out.append(None)
                continue
            out.append((pts, lab, boxes[t]))
        return out

    @contextlib.contextmanager
    def autocast(self) -> Iterator[None]:
        torch = self.torch
        with torch.inference_mode():
            if self.bfloat16 and self.device.type == "cuda":
                with torch.autocast("cuda", dtype=torch.bfloat16):
                    yield
            else:
                yield

    # -- image mode ---------------------------------------------------------------------
    def segment_frame(self, image, size_hw: tuple[int, int], prompt: tuple[np.ndarray, np.ndarray, np.ndarray | None]) -> np.ndarray:
        """(H, W) bool mask of one frame from its (1, 3, S, S) normalised image and prompt."""
        torch, m = self.torch, self.model
        H, W = size_hw
        pts, lab, box = prompt
        scale = np.array([self.image_size / W, self.image_size / H], np.float32)
        coords, labels = pts * scale, lab
        if box is not None:  # SAM encodes a box as two points labelled 2 and 3, first
            coords = np.concatenate([box.reshape(2, 2) * scale, coords])
            labels = np.concatenate([np.array([2, 3], np.int32), labels])
        point_inputs = {
            "point_coords": torch.from_numpy(coords[None]).to(self.device),  # (1, N, 2) model pixels
            "point_labels": torch.from_numpy(labels[None]).to(self.device),  # (1, N)
        }
        backbone_out = m.forward_image(image.to(self.device))
        _, feats, pos, sizes = m._prepare_backbone_features(backbone_out)
        out = m.track_step(
            frame_idx=0, is_init_cond_frame=True, current_vision_feats=feats, current_vision_pos_embeds=pos,
            feat_sizes=sizes, point_inputs=point_inputs, mask_inputs=None,
            output_dict={"cond_frame_outputs": {}, "non_cond_frame_outputs": {}}, num_frames=1, run_mem_encoder=False,
        )  # fmt: skip
        logits = torch.nn.functional.interpolate(out["pred_masks"].float(), size=(H, W), mode="bilinear", align_corners=False)
        return (logits[0, 0] > 0).cpu().numpy()

    def segment_images(self, clip: ClipFrames, prompts: list) -> np.ndarray:
        T, H, W = clip.num_frames, clip.rgb.shape[1], clip.rgb.shape[2]
        mask = np.zeros((T, H, W), bool)
        with self.autocast():
            for t, p in enumerate(prompts):
                if p is not None:
                    mask[t] = self.segment_frame(self.normalised(clip.rgb[t : t + 1]), (H, W), p)
        return mask

    # -- video mode ---------------------------------------------------------------------
    @contextlib.contextmanager
    def frames_in_memory(self, images, height: int, width: int) -> Iterator[None]:
        """Let the video predictor's init_state take frames already in memory.

        The package reads a video only from a JPEG folder or an mp4 path; the frames here
        are arrays (models/ opens no paths), so its loader is swapped for one call.
        """
        import sam2.sam2_video_predictor as vp

        original = vp.load_video_frames
        vp.load_video_frames = lambda **_: (images, height, width)
        try:
            yield
        finally:
            vp.load_video_frames = original

    def segment_chunk(self, images, size_hw: tuple[int, int], prompts: list, carry: np.ndarray | None) -> np.ndarray:
        """(n, H, W) bool masks of one chunk tracked by the video predictor."""
        torch, m = self.torch, self.model
        H, W = size_hw
        n = len(prompts)
        with self.frames_in_memory(images if self.offload_state else images.to(self.device), H, W):
            state = m.init_state(video_path="<frames in memory>", offload_video_to_cpu=self.offload_state, offload_state_to_cpu=self.offload_state)
        first = next((i for i, p in enumerate(prompts) if p is not None), None)
        if carry is not None and carry.any():
            m.add_new_mask(state, frame_idx=0, obj_id=1, mask=torch.from_numpy(carry))
        if first is not None:
            pts, lab, box = prompts[first]
            m.add_new_points_or_box(state, frame_idx=first, obj_id=1, points=pts, labels=lab, box=box)
        if first is None and (carry is None or not carry.any()):
            return np.zeros((n, H, W), bool)
        start = 0 if carry is not None and carry.any() else first
        masks = np.zeros((n, H, W), bool)
        for reverse in (False, True):
            if reverse and start == 0:
                break
            for t, _, logits in m.propagate_in_video(state, start_frame_idx=start, reverse=reverse):
                masks[t] = (logits[0, 0] > 0).cpu().numpy()
        m.reset_state(state)
        del state
        return masks

    def segment_video(self, clip: ClipFrames, prompts: list) -> np.ndarray:
        T, H, W = clip.num_frames, clip.rgb.shape[1], clip.rgb.shape[2]
        mask = np.zeros((T, H, W), bool)
        carry = None
        with self.autocast():
            for s in range(0, T, self.chunk_frames):
                e = min(T, s + self.chunk_frames)
                mask[s:e] = self.segment_chunk(self.normalised(clip.rgb[s:e]), (H, W), prompts[s:e], carry)
                carry = mask[e - 1]
        return mask

    def __call__(self, clip: ClipFrames, hands: HandTrack) -> np.ndarray:
        prompts = self.prompts(clip, hands)
        if self.mode == "image":
            return self.segment_images(clip, prompts)
        return self.segment_video(clip, prompts)
