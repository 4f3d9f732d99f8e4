"""Temporal background propagation: fill the actor's pixels from other frames of the clip.

The actor moves, so a pixel it hides in one frame is often seen in another. For each frame,
the other frames are tried nearest first: each is aligned to it by a homography (ORB features
on the unmasked pixels of both frames, matched and fitted with RANSAC; a homography is exact
for a rotating camera and for a planar scene, and close for small camera motion), warped, and
its unmasked pixels fill what is still missing, after a per-channel gain that matches its
exposure to the frame's own pixels around the hole. What no frame shows is filled by OpenCV
inpainting. Frames with an empty mask are returned unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from embodiswap.models.inpainting.opencv import OpenCVInpaint
from embodiswap.models.protocols import ClipFrames


@dataclass
class _Features:
    keypoints: np.ndarray  # (N, 2) pixels
    descriptors: np.ndarray | None  # (N, 32) uint8


class TemporalInpaint:
    """Fill masked pixels from homography-aligned frames of the clip, OpenCV where none shows them.

    Args:
        dilate_px: grow the mask by this many pixels (the actor's soft edge and shadow go too).
        max_sources: at most this many other frames are warped per frame.
        max_offset_frames: only frames at most this far in time are tried (the scene changes).
        features: ORB features per frame.
        min_inliers: a homography with fewer RANSAC inliers is not trusted.
        ransac_px: RANSAC reprojection threshold.
        match_ratio: Lowe's ratio test for descriptor matches.
        gain: match each source's exposure to the target around the hole.
        fallback_radius_px: OpenCV inpainting radius for what no frame shows.
    """

    def __init__(
        self,
        dilate_px: int = 3,
        max_sources: int = 8,
        max_offset_frames: int = 60,
        features: int = 1500,
        min_inliers: int = 25,
        ransac_px: float = 2.0,
        match_ratio: float = 0.75,
        gain: bool = True,
        fallback_radius_px: int = 5,
    ) -> None:
        self.dilate_px = dilate_px
        self.max_sources = max_sources
        self.max_offset_frames = max_offset_frames
        self.features = features
        self.min_inliers = min_inliers
        self.ransac_px = ransac_px
        self.match_ratio = match_ratio
        self.gain = gain
        self.fallback = OpenCVInpaint(radius_px=fallback_radius_px, dilate_px=0)

    def _holes(self, mask: np.ndarray) -> np.ndarray:
        masks = np.asarray(mask, dtype=bool)
        if self.dilate_px <= 0:
            return masks
        kernel = np.ones((2 * self.dilate_px + 1,) * 2, np.uint8)
        return np.stack([cv2.dilate(m.astype(np.uint8), kernel) > 0 for m in masks])

    def _features(self, rgb: np.ndarray, hole: np.ndarray, orb: cv2.ORB) -> _Features:
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        # keep features off the actor and its edge: they move with it, not with the scene
        keep = cv2.erode((~hole).astype(np.uint8) * 255, np.ones((9, 9), np.uint8))
        kps, desc = orb.detectAndCompute(gray, keep)
        pts = np.array([k.pt for k in kps], dtype=np.float32).reshape(-1, 2)
        return _Features(pts, desc)

    def homography(self, src: _Features, dst: _Features, matcher: cv2.BFMatcher) -> np.ndarray | None:
        """H (3, 3) mapping pixels of the source frame to the target frame, or None."""
        if src.descriptors is None or dst.descriptors is None or len(src.keypoints) < 8 or len(dst.keypoints) < 8:
            return None
        pairs = matcher.knnMatch(src.descriptors, dst.descriptors, k=2)
        good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < self.match_ratio * p[1].distance]
        if len(good) < self.min_inliers:
            return None
        a = src.keypoints[[m.queryIdx for m in good]]
        b = dst.keypoints[[m.trainIdx for m in good]]
        H, inliers = cv2.findHomography(a, b, cv2.RANSAC, self.ransac_px)
        if H is None or int(inliers.sum()) < self.min_inliers:
            return None
        return H

    def __call__(self, clip: ClipFrames, mask: np.ndarray) -> np.ndarray:
        rgb = clip.rgb
        T, H, W = rgb.shape[:3]
        holes = self._holes(mask)
        out = rgb.copy()
        todo = [t for t in range(T) if holes[t].any()]
        if not todo:
            return out
        orb = cv2.ORB_create(nfeatures=self.features, fastThreshold=10)
        matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        feats: dict[int, _Features] = {}

        def features(t: int) -> _Features:
            if t not in feats:
                feats[t] = self._features(rgb[t], holes[t], orb)
            return feats[t]

        ring_kernel = np.ones((15, 15), np.uint8)
        for t in todo:
            missing = holes[t].copy()
            frame = out[t]
            ring = (cv2.dilate(holes[t].astype(np.uint8), ring_kernel) > 0) & ~holes[t]
            order = sorted((s for s in range(T) if s != t and abs(s - t) <= self.max_offset_frames), key=lambda s: (abs(s - t), s))
            used = 0
            for s in order:
                if used >= self.max_sources or not missing.any():
                    break
                Hm = self.homography(features(s), features(t), matcher)
                if Hm is None:
                    continue
                used += 1
                warped = cv2.warpPerspective(rgb[s], Hm, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
                seen = cv2.warpPerspective((~holes[s]).astype(np.uint8), Hm, (W, H), flags=cv2.INTER_NEAREST, borderValue=0) > 0
                # stay a pixel away from the source's own hole edge and the image border
                seen = cv2.erode(seen.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
                fill = missing & seen
                if not fill.any():
                    continue
                src = warped.astype(np.float32)
                if self.gain:
                    both = ring & seen
                    if both.sum() >= 50:
                        g = (frame[both].astype(np.float32).mean(0) + 1.0) / (src[both].mean(0) + 1.0)
                        src = src * np.clip(g, 0.67, 1.5)
                frame[fill] = np.clip(src[fill], 0, 255).astype(np.uint8)
                missing &= ~fill
            if missing.any():
                frame[:] = cv2.inpaint(frame, missing.astype(np.uint8) * 255, self.fallback.radius_px, self.fallback.flag)
        return out
