"""Temporal background propagation: fill the actor's pixels from other frames of the clip.

The actor moves, so a pixel it hides in one frame is often seen in another. For each frame,
the other frames are tried, near ones first, then farther at growing steps: each is aligned to it by a homography (ORB features
on the unmasked pixels of both frames, matched and fitted with RANSAC; a homography is exact
for a rotating camera and for a planar scene, and close for small camera motion), warped, and
its unmasked pixels vote for the missing ones: the median where enough frames see a pixel,
the nearest frame's value where few do. (An exposure gain per source, and a diffused
correction of the shade difference at the hole's edge, were tried and measured: both lowered
the PSNR on the drawn test scene, by 1.6 and 10 dB, and changed the synthetic clips by under
0.5 dB.) What no frame shows is filled by OpenCV
inpainting. Frames with an empty mask are returned unchanged.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import cv2
import numpy as np

from embodiswap.models.inpainting.opencv import OpenCVInpaint
from embodiswap.models.protocols import ClipFrames
from embodiswap.models.threads import resolve_workers, thread_map


@dataclass
class _Features:
    keypoints: np.ndarray  # (N, 2) pixels
    descriptors: np.ndarray | None  # (N, 32) uint8


class TemporalInpaint:
    """Fill masked pixels from homography-aligned frames of the clip, OpenCV where none shows them.

    Args:
        dilate_px: grow the mask by this many pixels (the actor's soft edge and shadow go too;
            the inpaint step sets it from the frame width for an estimated mask).
        max_sources: at most this many other frames fill pixels of one frame.
        max_tries: at most this many other frames are aligned per frame.
        votes: a pixel seen by at least this many frames takes their median (a prop that moved
            through it in a minority of them is rejected), else the nearest frame's value.
        max_offset_frames: only frames at most this far in time are tried (the scene changes).
        features: ORB features per frame.
        min_inliers: a homography with fewer RANSAC inliers is not trusted.
        ransac_px: RANSAC reprojection threshold.
        match_ratio: Lowe's ratio test for descriptor matches.
        fallback_radius_px: OpenCV inpainting radius for what no frame shows.
        workers: threads the frames are filled on (default `models.threads.default_workers()`:
            EMBODISWAP_CPU_WORKERS, else 2; 1: the calling thread). The result does not depend
            on it: frame s is aligned to frame t by matching s to t, whichever frame asks first
            (not by inverting t to s, which made the result depend on the order).
    """

    CHEAP_TO_BUILD = True
    """Its constructor loads nothing: `check_backend_options` builds it to check given options early."""

    def __init__(
        self,
        dilate_px: int = 3,
        max_sources: int = 8,
        max_tries: int = 16,
        votes: int = 3,
        max_edge_error: float | None = 12.0,
        edge_px: int = 6,
        edge_sigma_px: float = 12.0,
        max_offset_frames: int = 60,
        features: int = 1000,
        min_inliers: int = 25,
        ransac_px: float = 2.0,
        match_ratio: float = 0.75,
        fallback_radius_px: int = 5,
        workers: int | None = None,
    ) -> None:
        self.workers = resolve_workers(workers)
        self.dilate_px = dilate_px
        self.max_sources = max_sources
        self.max_tries = max_tries
        self.votes = votes
        self.max_edge_error = max_edge_error
        self.edge_px = edge_px
        self.edge_sigma_px = edge_sigma_px
        self.max_offset_frames = max_offset_frames
        self.features = features
        self.min_inliers = min_inliers
        self.ransac_px = ransac_px
        self.match_ratio = match_ratio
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

    def _agrees(self, src: np.ndarray, frame: np.ndarray, ring: np.ndarray) -> np.ndarray:
        """(h, w) bool: where the aligned source is expected to match the frame.

        The source and the frame are compared on the ring around the hole, where both are
        seen; the error is spread inside by normalised Gaussian averaging of the nearby ring
        pixels. Where it is large the source shows something else there: a prop the actor moved
        (a drawer front, a lid), or scene parallax the homography does not model.
        """
        if ring.sum() < 8:
            return np.zeros(ring.shape, bool)
        err = np.zeros(ring.shape, np.float32)
        err[ring] = np.abs(src[ring] - frame[ring].astype(np.float32)).mean(axis=1)
        weight = cv2.GaussianBlur(ring.astype(np.float32), (0, 0), self.edge_sigma_px)
        # far inside a large hole no ring pixel is near: there the whole ring's error decides
        prior = 0.02
        local = (cv2.GaussianBlur(err, (0, 0), self.edge_sigma_px) + prior * err[ring].mean()) / (weight + prior)
        return local <= self.max_edge_error

    def source_order(self, t: int, T: int) -> list[int]:
        """Frames to try for frame t: a few neighbours, then farther at growing steps, then the rest.

        The nearest frames look most alike but a slow actor hides the same pixels there too;
        frames farther away are likelier to show them.
        """
        near = [o for o in (1, 2, 3, 5, 8, 12, 17, 24, 34, 48, 68, 96) if o <= self.max_offset_frames]
        first = [s for o in near for s in (t - o, t + o) if 0 <= s < T]
        rest = sorted((s for s in range(T) if s != t and abs(s - t) <= self.max_offset_frames), key=lambda s: (abs(s - t), s))
        return first + [s for s in rest if s not in set(first)]

    def __call__(self, clip: ClipFrames, mask: np.ndarray) -> np.ndarray:
        out, missing = self.propagate(clip, mask)

        def fallback(t: int) -> None:
            ys, xs = np.nonzero(missing[t])
            r = self.fallback.radius_px + 2
            y0, y1 = max(0, ys.min() - r), min(out.shape[1], ys.max() + 1 + r)
            x0, x1 = max(0, xs.min() - r), min(out.shape[2], xs.max() + 1 + r)
            crop = np.ascontiguousarray(out[t, y0:y1, x0:x1])
            hole = missing[t, y0:y1, x0:x1].astype(np.uint8) * 255
            out[t, y0:y1, x0:x1] = cv2.inpaint(crop, hole, self.fallback.radius_px, self.fallback.flag)

        thread_map(fallback, np.flatnonzero(missing.any(axis=(1, 2))).tolist(), self.workers)
        return out

    def propagate(self, clip: ClipFrames, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fill what other frames show.

        Returns:
            rgb: (T, H, W, 3) uint8, the masked pixels that no frame showed left as they were.
            missing: (T, H, W) bool, those pixels (the dilated mask less what was filled).
        """
        rgb = clip.rgb
        T, H, W = rgb.shape[:3]
        holes = self._holes(mask)
        out = rgb.copy()
        still = np.zeros((T, H, W), bool)
        todo = [t for t in range(T) if holes[t].any()]
        if not todo:
            return out, still
        local = threading.local()  # each thread's ORB and matcher (OpenCV's objects are not shared)
        feats: dict[int, _Features] = {}
        pair_H: dict[tuple[int, int], np.ndarray | None] = {}

        def tools() -> tuple[cv2.ORB, cv2.BFMatcher]:
            if getattr(local, "orb", None) is None:
                local.orb = cv2.ORB_create(nfeatures=self.features, fastThreshold=10)
                local.matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
            return local.orb, local.matcher

        def features(t: int) -> _Features:
            if t not in feats:  # two threads may both compute it: the same features
                feats[t] = self._features(rgb[t], holes[t], tools()[0])
            return feats[t]

        def homography(s: int, t: int) -> np.ndarray | None:
            """H mapping frame s to frame t, matched s to t (once; two threads may both compute it)."""
            if (s, t) not in pair_H:
                pair_H[(s, t)] = self.homography(features(s), features(t), tools()[1])
            return pair_H[(s, t)]

        pad = self.edge_px + 2  # the agreement ring and the erosion fit inside

        def fill(t: int) -> None:  # frame t's rows of out and still only: the frames run on threads
            ys, xs = np.nonzero(holes[t])
            x0, y0 = max(0, xs.min() - pad), max(0, ys.min() - pad)
            x1, y1 = min(W, xs.max() + 1 + pad), min(H, ys.max() + 1 + pad)
            bw, bh = x1 - x0, y1 - y0
            shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
            hole = holes[t, y0:y1, x0:x1]
            frame = out[t, y0:y1, x0:x1]
            ring = (cv2.dilate(hole.astype(np.uint8), np.ones((2 * self.edge_px + 1,) * 2, np.uint8)) > 0) & ~hole
            votes: list[np.ndarray] = []  # (bh, bw, 3) float32, NaN where the source does not see
            count = np.zeros((bh, bw), np.int32)
            tried = 0
            for s in self.source_order(t, T):
                if len(votes) >= self.max_sources or tried >= self.max_tries:
                    break
                if not (hole & (count < self.votes)).any():
                    break
                tried += 1
                Hm = homography(s, t)
                if Hm is None:
                    continue
                Hb = shift @ Hm
                seen = cv2.warpPerspective((~holes[s]).astype(np.uint8), Hb, (bw, bh), flags=cv2.INTER_NEAREST, borderValue=0)
                # stay a pixel away from the source's own hole edge and the image border
                visible = cv2.erode(seen, np.ones((3, 3), np.uint8)) > 0
                seen = visible & hole
                if not seen.any():
                    continue
                src = cv2.warpPerspective(rgb[s], Hb, (bw, bh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float32)
                if self.max_edge_error is not None:
                    seen &= self._agrees(src, frame, ring & visible)
                src[~seen] = np.nan
                votes.append(src)
                count += seen
            missing = hole & (count == 0)
            if votes:
                filled = hole & (count > 0)
                stack = np.stack([v[filled] for v in votes])  # (k, n, 3), nearest first
                seen_k = ~np.isnan(stack[..., 0])
                value = stack[np.argmax(seen_k, axis=0), np.arange(stack.shape[1])]  # the nearest seeing source
                # where enough frames see a pixel, their median rejects a prop that moved through
                # it in a minority of them; elsewhere the nearest frame is the best guess
                many = seen_k.sum(axis=0) >= self.votes
                if many.any():
                    value[many] = np.nanmedian(stack[:, many], axis=0)
                frame[filled] = np.clip(value, 0, 255).astype(np.uint8)
            still[t, y0:y1, x0:x1] = missing

        thread_map(fill, todo, self.workers)
        return out, still
