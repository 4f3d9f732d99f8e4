"""Visual odometry on the CPU: the camera's motion from the background outside the actor mask.

Corners of the background (outside the dilated actor mask, where the scene does not move with
the hand) are found in a keyframe and tracked frame to frame by pyramidal Lucas-Kanade with a
forward-backward check; each frame's motion is solved against the keyframe, so errors do not
add up frame by frame. Their bearings K^-1 [u, v, 1] give the rotation (an egocentric camera mostly turns:
the head rotates about the neck, a few millimetres of translation per frame): a RANSAC over
two-point Kabsch fits, then Kabsch on the inliers. Where the rotation fitted to every tracked
corner (iteratively reweighted, `robust_rotation`) differs from that, the one whose homography
K R K^-1 maps the keyframe's image onto the frame better on the background's edges is taken
(`photometric_error`): in a scene with few corners, a cluster of them sliding along one edge
can outvote the rest (the seed-1 synthetic place clip: a plain table, a mat and two cubes; the
camera 14.9 degrees off after a fast turn). The translation is zero (rotation only,
recorded as `method`): on the seed-5 synthetic clips, whose heads turn about the neck, that left
a smaller translation error than measuring it, even from the true depth. With `use_depth` and a
depth backend's metric scene depth the translation is measured: PnP (RANSAC, seeded with that
rotation) on the keyframe's back-projected corners, kept only if its rotation agrees with the
bearing fit's, then the translation that fits the bearing fit's rotation on PnP's inliers
(`translation_given_rotation`).

Poses: T_world_camera[0] = `level_world_pose(pitch_deg)` (the world is the first camera's
frame turned so that its z axis is up, assuming the camera looks `pitch_deg` below the horizon),
T_world_camera[t] = T_world_camera[key] @ inv(T_camera[t]_camera[key]). A frame with too few
inliers against the keyframe is solved against the frame before, from fresh corners of that frame
(a fast turn loses the keyframe's corners; holding the pose dropped the turn for good); failing
that too, it holds the previous pose and is marked untracked. Either way it starts a new keyframe.
"""

from __future__ import annotations

import cv2
import numpy as np

from embodiswap.models.camera.base import CameraInputs, CameraTrack, level_world_pose
from embodiswap.models.protocols import ClipFrames
from embodiswap.robots.geometry import geodesic_deg


def translation_given_rotation(X: np.ndarray, uv: np.ndarray, Kinv: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The translation t (3,) that best maps points X (N, 3) by R X + t onto the rays of their
    pixels uv (N, 2): least squares of the rays' cross products, b x (R X + t) = 0, b the unit
    bearing K^-1 [u, v, 1]."""
    b = np.c_[uv, np.ones(len(uv))] @ Kinv.T
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    Bx = np.zeros((len(b), 3, 3))  # [b]_x
    Bx[:, 0, 1], Bx[:, 0, 2], Bx[:, 1, 2] = -b[:, 2], b[:, 1], -b[:, 0]
    Bx -= np.swapaxes(Bx, 1, 2)
    A = Bx.reshape(-1, 3)
    y = -(Bx @ (X @ R.T)[..., None]).reshape(-1)
    return np.linalg.lstsq(A, y, rcond=None)[0]


def kabsch(a: np.ndarray, b: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """The rotation R (3, 3) minimising sum w_i |R a_i - b_i|^2 for vectors a, b (N, 3)."""
    w = np.ones(len(a)) if w is None else w
    H = (a * w[:, None]).T @ b
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    return Vt.T @ np.diag([1.0, 1.0, d]) @ U.T


def _kabsch_batch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Kabsch for batches: a, b (M, n, 3) -> R (M, 3, 3)."""
    H = np.einsum("mni,mnj->mij", a, b)
    U, _, Vt = np.linalg.svd(H)
    V, Ut = np.swapaxes(Vt, 1, 2), np.swapaxes(U, 1, 2)
    d = np.sign(np.linalg.det(V @ Ut))
    D = np.tile(np.eye(3), (len(a), 1, 1))
    D[:, 2, 2] = d
    return V @ D @ Ut


def rotation_ransac(b0: np.ndarray, b1: np.ndarray, threshold_rad: float, hypotheses: int = 256,
                    rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The rotation taking unit bearings b0 (N, 3) to b1 (N, 3), robust to outliers.

    Returns:
        R (3, 3) with b1 ~ R b0, and the inlier mask (N,).
    """
    rng = rng or np.random.default_rng(0)
    n = len(b0)
    if n < 3:
        return np.eye(3), np.zeros(n, bool)
    idx = np.stack([rng.choice(n, 2, replace=False) for _ in range(hypotheses)])
    a, b = b0[idx], b1[idx]  # (M, 2, 3)
    a = np.concatenate([a, np.cross(a[:, 0], a[:, 1])[:, None]], axis=1)
    b = np.concatenate([b, np.cross(b[:, 0], b[:, 1])[:, None]], axis=1)
    Rs = _kabsch_batch(a, b)
    res = np.linalg.norm(np.einsum("mij,nj->mni", Rs, b0) - b1[None], axis=-1)  # chord ~ angle
    counts = (res < threshold_rad).sum(axis=1)
    inl = res[int(np.argmax(counts))] < threshold_rad
    R = np.eye(3)
    for _ in range(3):
        if inl.sum() < 3:
            break
        R = kabsch(b0[inl], b1[inl])
        inl = np.linalg.norm(b0 @ R.T - b1, axis=1) < threshold_rad
    return R, inl


def robust_rotation(b0: np.ndarray, b1: np.ndarray, R: np.ndarray, scale_rad: float, iterations: int = 10) -> np.ndarray:
    """The rotation fitted to every bearing pair b0 -> b1 (N, 3) by iteratively reweighted Kabsch
    from R, Cauchy weights 1 / (1 + (r / c)^2) with c the larger of `scale_rad` and the residuals'
    robust spread (1.4826 x their median): unlike RANSAC's consensus it cannot be taken by a
    cluster of corners sliding along one edge (the aperture problem of a scene with few corners),
    though a large moving structure pulls it more."""
    for _ in range(iterations):
        r = np.linalg.norm(b0 @ R.T - b1, axis=1)
        c = max(scale_rad, 1.4826 * float(np.median(r)))
        R = kabsch(b0, b1, 1.0 / (1.0 + (r / c) ** 2))
    return R


def photometric_error(g_key: np.ndarray, bg_key: np.ndarray, g: np.ndarray, bg: np.ndarray, edges: np.ndarray,
                      K: np.ndarray, R: np.ndarray, keep: float = 0.8) -> float:
    """How badly rotation R (camera t <- keyframe) maps the keyframe's image onto frame t: the mean
    absolute grey-level difference, over the lower `keep` share of the background pixels on image
    structure (`edges`, (h, w) bool) that both frames see, after warping the keyframe by the
    rotation's homography K R K^-1 (inf where fewer than 100 such pixels)."""
    h, w = g.shape
    H = K @ R @ np.linalg.inv(K)
    warped = cv2.warpPerspective(g_key, H, (w, h), flags=cv2.INTER_LINEAR, borderValue=0)
    seen = cv2.warpPerspective(bg_key, H, (w, h), flags=cv2.INTER_NEAREST, borderValue=0) > 0
    sel = seen & (bg > 0) & edges
    if sel.sum() < 100:
        return float("inf")
    d = np.sort(np.abs(g[sel].astype(np.float32) - warped[sel].astype(np.float32)))
    return float(d[: max(1, int(keep * len(d)))].mean())


class VisualOdometry:
    """Frame-to-frame visual odometry of the background (see the module docstring).

    Args:
        max_side_px: frames are shrunk so their longer side is at most this (K follows).
        corners: most corners tracked per frame.
        min_distance_px: least distance between corners (working resolution).
        mask_dilate_frac: the actor mask grows by this fraction of the image diagonal before
            its complement is taken as background (the mask's edge is uncertain).
        ransac_px: inlier threshold, pixels at the working resolution.
        min_inliers: fewer inliers than this: the frame is not tracked (its pose is held).
        use_depth: take metric translation from the depth backend's depth where it is finite. Off
            by default: on the five seed-5 synthetic clips (real-video backends, the source's
            true depth) the camera's median translation error was 12-20 mm without it, 12-42 mm
            with it (open 20 -> 42), and the labels' 6-42 mm without, 12-44 mm with.
        max_depth_m: depths beyond this are not used for PnP.
        max_rotation_disagreement_deg: a PnP solution whose rotation differs this much from the
            rotation-only fit is rejected (translation 0 for that frame).
        pitch_deg: the first camera's assumed look below the horizon (sets the world's up).
        keyframe_every: a new keyframe at least this often (frames): parallax grows with time.
        keyframe_keep: a new keyframe when fewer than this share of its corners are still tracked.
        photometric_check: where the rotation fitted to every tracked corner (`robust_rotation`)
            differs from RANSAC's by more than 0.2 degrees, the one that maps the keyframe's image
            onto the frame better (`photometric_error` on the background's edges) is taken.
    """

    CHEAP_TO_BUILD = True
    """Its constructor loads nothing: `check_backend_options` builds it to check given options early."""

    def __init__(self, max_side_px: int = 640, corners: int = 600, min_distance_px: int = 7,
                 mask_dilate_frac: float = 0.02, ransac_px: float = 2.0, min_inliers: int = 15,
                 use_depth: bool = False, max_depth_m: float = 20.0, max_rotation_disagreement_deg: float = 1.0,
                 pitch_deg: float = 45.0, keyframe_every: int = 15, keyframe_keep: float = 0.5,
                 photometric_check: bool = True) -> None:
        self.photometric_check = photometric_check
        self.pitch_deg = pitch_deg
        self.keyframe_every = keyframe_every
        self.keyframe_keep = keyframe_keep
        self.max_side_px = max_side_px
        self.corners = corners
        self.min_distance_px = min_distance_px
        self.mask_dilate_frac = mask_dilate_frac
        self.ransac_px = ransac_px
        self.min_inliers = min_inliers
        self.use_depth = use_depth
        self.max_depth_m = max_depth_m
        self.max_rotation_disagreement_deg = max_rotation_disagreement_deg

    def __call__(self, clip: ClipFrames, inputs: CameraInputs) -> CameraTrack:
        T = clip.num_frames
        W, H = clip.size
        s = min(1.0, self.max_side_px / max(W, H))
        w, h = max(1, round(W * s)), max(1, round(H * s))
        K = np.asarray(clip.K, dtype=np.float64).copy()
        if s < 1.0:  # pixel centres at integers: x' = (x + 0.5) s - 0.5
            K[0, 0], K[1, 1] = K[0, 0] * s, K[1, 1] * s
            K[0, 2], K[1, 2] = (K[0, 2] + 0.5) * s - 0.5, (K[1, 2] + 0.5) * s - 0.5
        Kinv = np.linalg.inv(K)
        f = 0.5 * (K[0, 0] + K[1, 1])
        grow = max(1, int(round(self.mask_dilate_frac * np.hypot(w, h))))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow + 1,) * 2)

        def gray(t: int) -> np.ndarray:
            g = cv2.cvtColor(np.ascontiguousarray(clip.rgb[t]), cv2.COLOR_RGB2GRAY)
            return cv2.resize(g, (w, h), interpolation=cv2.INTER_AREA) if s < 1.0 else g

        def background(t: int) -> np.ndarray:
            bg = np.full((h, w), 255, np.uint8)
            if inputs.actor_mask is not None:
                m = inputs.actor_mask[t].astype(np.uint8)
                if s < 1.0:
                    m = cv2.resize(m, (w, h), interpolation=cv2.INTER_NEAREST)
                bg[cv2.dilate(m, kernel) > 0] = 0
            return bg

        def depth_at(t: int, uv: np.ndarray) -> np.ndarray:
            if inputs.depth_m is None or not self.use_depth:
                return np.full(len(uv), np.nan)
            d = inputs.depth_m[t]
            x = np.clip(np.round((uv[:, 0] + 0.5) / s - 0.5).astype(int), 0, W - 1)
            y = np.clip(np.round((uv[:, 1] + 0.5) / s - 0.5).astype(int), 0, H - 1)
            z = np.asarray(d[y, x], dtype=np.float64)
            return np.where(np.isfinite(z) & (z > 0.05) & (z < self.max_depth_m), z, np.nan)

        poses = np.tile(level_world_pose(self.pitch_deg), (T, 1, 1))
        tracked = np.zeros(T, bool)
        tracked[:1] = T > 0
        inliers = np.zeros(T, np.int32)
        with_depth = keyframes = 0
        rng = np.random.default_rng(0)

        def corners(g: np.ndarray, bg: np.ndarray) -> np.ndarray:
            p = cv2.goodFeaturesToTrack(g, self.corners, 0.01, self.min_distance_px, mask=bg, blockSize=5)
            return np.zeros((0, 2), np.float32) if p is None else p.reshape(-1, 2).astype(np.float32)

        # Corners are tracked frame to frame from a keyframe, and each frame's pose is solved
        # against the keyframe (not chained frame to frame), so small per-frame errors do not
        # add up; a new keyframe starts when too few corners survive or it is too old.
        key = 0
        g_prev = gray(0) if T else None
        bg_prev = background(0) if T else None
        g_key, bg_key = g_prev, bg_prev
        counts = {"checked": 0, "switched": 0, "retried": 0}
        key_pts = cur = corners(g_prev, bg_prev) if T else np.zeros((0, 2), np.float32)
        key_z = depth_at(0, key_pts) if T else np.zeros(0)
        n_key = len(key_pts)

        def track(g0: np.ndarray, g1: np.ndarray, pts: np.ndarray, bg1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            """pts (N, 2) of g0 tracked into g1: their positions there and which were kept."""
            if not len(pts):
                return pts, np.zeros(0, bool)
            p1, st, _ = cv2.calcOpticalFlowPyrLK(g0, g1, pts.reshape(-1, 1, 2), None, winSize=(21, 21), maxLevel=3)
            pb, stb, _ = cv2.calcOpticalFlowPyrLK(g1, g0, p1, None, winSize=(21, 21), maxLevel=3)
            p1, pb = p1.reshape(-1, 2), pb.reshape(-1, 2)
            ok = (st.ravel() == 1) & (stb.ravel() == 1) & (np.linalg.norm(pb - pts, axis=1) < 1.0)
            ok &= (p1[:, 0] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= h - 1)
            xi = np.clip(np.round(p1[:, 0]).astype(int), 0, w - 1)
            yi = np.clip(np.round(p1[:, 1]).astype(int), 0, h - 1)
            return p1, ok & (bg1[yi, xi] > 0)

        def solve(p0: np.ndarray, p1: np.ndarray, z0: np.ndarray, g0: np.ndarray, bg0: np.ndarray,
                  g1: np.ndarray, bg1: np.ndarray) -> tuple[np.ndarray, int, bool] | None:
            """T_camera[1]_camera[0] (4, 4) from corners p0 of frame 0 at p1 in frame 1, with its
            inlier count and whether PnP on the depth gave its translation, or None where too few
            corners agree."""
            if len(p0) < self.min_inliers:
                return None
            p0, p1 = p0.astype(np.float64), p1.astype(np.float64)
            b0 = np.c_[p0, np.ones(len(p0))] @ Kinv.T
            b1 = np.c_[p1, np.ones(len(p1))] @ Kinv.T
            b0 /= np.linalg.norm(b0, axis=1, keepdims=True)
            b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
            R, inl = rotation_ransac(b0, b1, self.ransac_px / f, rng=rng)
            if inl.sum() < self.min_inliers:
                return None
            if self.photometric_check:
                R_all = robust_rotation(b0, b1, R, self.ransac_px / f)
                if geodesic_deg(R, R_all) > 0.2:
                    gx, gy = cv2.Sobel(g1, cv2.CV_32F, 1, 0), cv2.Sobel(g1, cv2.CV_32F, 0, 1)
                    edges = np.hypot(gx, gy) > 40.0
                    e_r, e_all = (photometric_error(g0, bg0, g1, bg1, edges, K, Rc) for Rc in (R, R_all))
                    counts["checked"] += 1
                    if e_all < e_r:
                        R = R_all
                        counts["switched"] += 1
            T_rel = np.eye(4)
            T_rel[:3, :3] = R
            pnp = self._pnp(p0, p1, z0, Kinv, K, R)
            return (T_rel if pnp is None else pnp), int(inl.sum()), pnp is not None

        for t in range(1, T):
            g, bg = gray(t), background(t)
            p1, ok = track(g_prev, g, cur, bg)
            key_pts, cur, key_z = key_pts[ok], p1[ok], key_z[ok]
            found = solve(key_pts, cur, key_z, g_key, bg_key, g, bg)
            if found is not None:
                poses[t] = poses[key] @ np.linalg.inv(found[0])
            elif key != t - 1:
                # the keyframe's corners are lost (a fast turn): fresh corners of the frame before,
                # so that this frame's motion is measured, not dropped
                p_prev = corners(g_prev, bg_prev)
                p1, ok = track(g_prev, g, p_prev, bg)
                found = solve(p_prev[ok], p1[ok], depth_at(t - 1, p_prev[ok]), g_prev, bg_prev, g, bg)
                if found is not None:
                    poses[t] = poses[t - 1] @ np.linalg.inv(found[0])
                    counts["retried"] += 1
            solved = found is not None
            if solved:
                tracked[t], inliers[t] = True, found[1]
                with_depth += int(found[2])
            else:
                poses[t] = poses[t - 1]
            if not solved or len(cur) < max(2 * self.min_inliers, self.keyframe_keep * n_key) or t - key >= self.keyframe_every:
                key, keyframes = t, keyframes + 1
                g_key, bg_key = g, bg
                key_pts = cur = corners(g, bg)
                key_z, n_key = depth_at(t, key_pts), len(key_pts)
            g_prev, bg_prev = g, bg
        info = {"method": "rotation + depth translation" if with_depth else "rotation only",
                "tracked_fraction": round(float(tracked.mean()), 4) if T else 0.0,
                "median_inliers": int(np.median(inliers[1:])) if T > 1 else 0,
                "frames_with_depth_translation": int(with_depth), "keyframes": int(keyframes) + 1,
                "photometric_checks": counts["checked"], "photometric_switches": counts["switched"],
                "frames_solved_from_the_frame_before": counts["retried"]}
        return CameraTrack(poses, tracked, info)

    def _pnp(self, p0: np.ndarray, p1: np.ndarray, z0: np.ndarray, Kinv: np.ndarray, K: np.ndarray,
             R: np.ndarray) -> np.ndarray | None:
        """T_camera[t]_camera[key] from PnP on the keyframe's depth (its inliers), or None."""
        good = np.isfinite(z0)
        if good.sum() < max(self.min_inliers, 6):
            return None
        X = (np.c_[p0[good], np.ones(good.sum())] @ Kinv.T) * z0[good, None]
        rvec0 = cv2.Rodrigues(R)[0]
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            X, p1[good], K, None, rvec=rvec0.copy(), tvec=np.zeros((3, 1)), useExtrinsicGuess=True,
            iterationsCount=100, reprojectionError=self.ransac_px, confidence=0.99, flags=cv2.SOLVEPNP_ITERATIVE,
        )
        if not ok or inl is None or len(inl) < self.min_inliers:
            return None
        R2 = cv2.Rodrigues(rvec)[0]
        if geodesic_deg(R2, R) > self.max_rotation_disagreement_deg:
            return None
        # the rotation of the bearing fit (measured more accurately than PnP's) and the translation
        # that fits it: PnP's own goes with PnP's rotation, and a rotation off by d moves the best
        # translation by about d x the scene's depth (0.5 degree at 1.5 m: 13 mm)
        T_rel = np.eye(4)
        T_rel[:3, :3], T_rel[:3, 3] = R, translation_given_rotation(X[inl.ravel()], p1[good][inl.ravel()], Kinv, R)
        return T_rel
