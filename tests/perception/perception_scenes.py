"""Small drawn test scenes for the perception backends (made in memory, seeded)."""

from __future__ import annotations

import cv2
import numpy as np


def textured_background(height: int, width: int, seed: int = 0) -> np.ndarray:
    """(H, W, 3) uint8 static texture with structure at several scales (ORB finds corners)."""
    rng = np.random.default_rng(seed)
    img = np.zeros((height, width, 3), np.float32)
    for cell in (64, 16, 4):
        small = rng.uniform(0, 255, (height // cell + 2, width // cell + 2, 3)).astype(np.float32)
        img += cv2.resize(small, (width + 2 * cell, height + 2 * cell), interpolation=cv2.INTER_CUBIC)[cell:cell + height, cell:cell + width] / 3
    for _ in range(60):
        x, y = rng.integers(0, width), rng.integers(0, height)
        color = tuple(float(c) for c in rng.uniform(0, 255, 3))
        cv2.rectangle(img, (int(x), int(y)), (int(x + rng.integers(5, 40)), int(y + rng.integers(5, 40))), color, -1)
    return np.clip(img, 0, 255).astype(np.uint8)


def moving_blob_clip(
    frames: int = 12, height: int = 120, width: int = 160, pan_px: float = 1.5, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A skin-coloured disc crossing a static texture while the camera pans.

    Returns:
        rgb: (T, H, W, 3) uint8 frames with the disc.
        mask: (T, H, W) bool, the disc.
        background: (T, H, W, 3) uint8 the same frames without the disc (ground truth).
    """
    margin = int(np.ceil(pan_px * frames)) + 2
    world = textured_background(height + 2 * margin, width + 2 * margin, seed)
    rgb, mask, bg = [], [], []
    radius = height // 5
    for t in range(frames):
        ox = margin + int(round(pan_px * (t - frames / 2)))
        oy = margin + int(round(0.5 * pan_px * (t - frames / 2)))
        frame_bg = world[oy:oy + height, ox:ox + width].copy()
        centre = (int(radius + (width - 2 * radius) * t / max(frames - 1, 1)), height // 2)
        m = np.zeros((height, width), np.uint8)
        cv2.circle(m, centre, radius, 1, -1)
        frame = frame_bg.copy()
        frame[m > 0] = (224, 172, 140)
        rgb.append(frame)
        mask.append(m > 0)
        bg.append(frame_bg)
    return np.stack(rgb), np.stack(mask), np.stack(bg)


def psnr(a: np.ndarray, b: np.ndarray, where: np.ndarray) -> float:
    """PSNR in dB between uint8 images over the pixels `where`."""
    d = a[where].astype(np.float64) - b[where].astype(np.float64)
    mse = max(float((d**2).mean()), 1e-10)
    return 10.0 * np.log10(255.0**2 / mse)


# A right hand, palm away from the camera, fingers up and curled towards the palm (+z),
# hand-centred, metres (the shape MediaPipe's world landmarks have).
_FINGER_X = (-0.03, -0.01, 0.01, 0.03)  # index, middle, ring, pinky at the knuckles


def right_hand_shape() -> np.ndarray:
    """(21, 3) metres, KEYPOINT_NAMES order."""
    p = np.zeros((21, 3))
    p[0] = (0.0, 0.05, 0.0)
    p[1:5] = [(-0.025, 0.035, 0.005), (-0.045, 0.015, 0.01), (-0.055, -0.005, 0.02), (-0.06, -0.02, 0.03)]
    for f, x in enumerate(_FINGER_X):
        base = 5 + 4 * f
        p[base] = (x, -0.03, 0.0)
        p[base + 1 : base + 4] = [(x, -0.06, 0.01), (x, -0.08, 0.025), (x, -0.09, 0.04)]
    return p


def drawn_hand(
    uv: np.ndarray, background: np.ndarray, forearm_to=None, skin=(205, 150, 120), sleeve=(40, 60, 150), forearm: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Draw a flat hand (thick bones, filled palm) and a sleeved forearm to the border.

    Args:
        uv: (21, 2) keypoints, pixels.
        background: (H, W, 3) uint8.
        forearm_to: (x, y) pixel the forearm runs towards (a shoulder); None continues the
            hand's axis (a straight wrist).
        forearm: False draws the hand alone (nothing joins it to the border: an object shaped
            like a hand).

    Returns:
        rgb (H, W, 3) uint8 and the true mask (H, W) bool.
    """
    from embodiswap.robots.geometry import HAND_BONES

    H, W = background.shape[:2]
    img = background.copy()
    mask = np.zeros((H, W), np.uint8)
    hand_px = float(np.linalg.norm(uv[9] - uv[0]))
    d = uv[0] - uv[9] if forearm_to is None else np.asarray(forearm_to, dtype=np.float64) - uv[0]
    d = d / (np.linalg.norm(d) + 1e-9)
    end = uv[0] + d * 3 * (W + H)
    width = int(0.9 * np.linalg.norm(uv[5] - uv[17]))
    pts = np.round(uv).astype(np.int32)
    for layer, colour in ((img, sleeve), (mask, 1)) if forearm else ():
        cv2.line(layer, tuple(map(int, uv[0] + 0.2 * hand_px * d)), tuple(map(int, end)), colour, width)
    for layer, colour in ((img, skin), (mask, 1)):
        cv2.fillConvexPoly(layer, cv2.convexHull(pts[[0, 1, 5, 9, 13, 17]]), colour)
        for a, b in HAND_BONES:
            cv2.line(layer, tuple(map(int, pts[a])), tuple(map(int, pts[b])), colour, max(2, int(0.2 * hand_px)))
    return img, mask > 0


def two_hands_scene(W: int = 320, H: int = 240, T: int = 3, other_tracked: bool = True):
    """Both hands drawn with their forearms (right arm to the bottom right, left to the bottom
    left) in a still clip, and the hand track a tracker would give: the right hand dominant, the
    left one as the other hand when `other_tracked` (else the tracker missed it).

    Returns:
        clip (ClipFrames), track (ActorHandTrack), right_uv, left_uv (21, 2), right_mask,
        left_mask (H, W) bool (the left one without the pixels the right arm covers).
    """
    from embodiswap.models.hands.lifting import ActorHandTrack, project
    from embodiswap.models.protocols import ClipFrames
    from embodiswap.storage.video import pinhole_from_fov

    K = pinhole_from_fov(W, H, 70.0)
    bg = textured_background(H, W, seed=4)
    right_uv = project(right_hand_shape() + np.array([0.06, 0.0, 0.35]), K)
    left_uv = project(right_hand_shape() * [-1.0, 1.0, 1.0] + np.array([-0.07, 0.0, 0.35]), K)
    rgb, right_mask = drawn_hand(right_uv, bg, forearm_to=(W * 1.05, H * 1.15))
    rgb, left_mask = drawn_hand(left_uv, rgb, forearm_to=(-W * 0.05, H * 1.15))
    left_mask &= ~right_mask
    clip = ClipFrames("two-hands", np.repeat(rgb[None], T, 0), K, 30.0)
    valid = np.ones(T, bool)
    track = ActorHandTrack(
        keypoints_2d=np.repeat(right_uv[None], T, 0).astype(np.float32), keypoints_3d=np.zeros((T, 21, 3), np.float32),
        valid=valid, camera_pose=np.tile(np.eye(4), (T, 1, 1)), hand="right", confidence=valid.astype(np.float32),
        other_keypoints_2d=(np.repeat(left_uv[None], T, 0) if other_tracked else np.zeros((T, 21, 2))).astype(np.float32),
        other_valid=valid.copy() if other_tracked else np.zeros(T, bool),
    )
    return clip, track, right_uv, left_uv, right_mask, left_mask


def object_hand_scene(W: int = 320, H: int = 240, T: int = 3):
    """The right arm of `two_hands_scene` (dominant, tracked) and, up on the left, an object
    shaped and coloured like a hand with nothing joining it to the image border (a glove on the
    table): the track's other hand is that object, as a detector on real video sometimes has it.

    Returns:
        clip (ClipFrames), track (ActorHandTrack), object_uv (21, 2), object_mask (H, W) bool.
    """
    from embodiswap.models.hands.lifting import ActorHandTrack, project
    from embodiswap.models.protocols import ClipFrames
    from embodiswap.storage.video import pinhole_from_fov

    K = pinhole_from_fov(W, H, 70.0)
    # a grey-green table top, lightly textured (the real clips' tables are plainer than the
    # many-coloured texture of the other scenes, where GrabCut's probable forearm band grows
    # over whatever colour lies in it)
    rng = np.random.default_rng(5)
    bg = np.clip(np.array([110.0, 125.0, 105.0]) + rng.normal(0, 8, (H, W, 3)), 0, 255).astype(np.uint8)
    right_uv = project(right_hand_shape() + np.array([0.06, 0.0, 0.35]), K)
    rgb, _ = drawn_hand(right_uv, bg, forearm_to=(W * 1.05, H * 1.15))
    object_uv = project(right_hand_shape() * [-1.0, 1.0, 1.0] + np.array([-0.12, -0.02, 0.6]), K)
    rgb, mask = drawn_hand(object_uv, rgb, forearm=False)
    clip = ClipFrames("object-hand", np.repeat(rgb[None], T, 0), K, 30.0)
    valid = np.ones(T, bool)
    track = ActorHandTrack(
        keypoints_2d=np.repeat(right_uv[None], T, 0).astype(np.float32), keypoints_3d=np.zeros((T, 21, 3), np.float32),
        valid=valid, camera_pose=np.tile(np.eye(4), (T, 1, 1)), hand="right", confidence=valid.astype(np.float32),
        other_keypoints_2d=np.repeat(object_uv[None], T, 0).astype(np.float32), other_valid=valid.copy(),
    )
    return clip, track, object_uv, mask
