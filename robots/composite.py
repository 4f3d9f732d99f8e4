"""Composite a rendered robot over a scene by per-pixel nearer depth (pure numpy).

The robot wins a pixel where it was drawn and is nearer than the scene (or the scene has no
valid depth there); scene objects in front of the robot therefore still hide it. Compositing
a robot rendered alone equals rendering robot and scene together, pixel for pixel.
"""

from __future__ import annotations

import numpy as np


def robot_visible(scene_depth_m: np.ndarray, robot_depth_m: np.ndarray, robot_mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels where the robot is drawn and nearer than the scene.

    Scene depth that is not finite or not positive counts as infinitely far.
    """
    scene = np.asarray(scene_depth_m, dtype=np.float32)
    scene = np.where(np.isfinite(scene) & (scene > 0), scene, np.inf)
    return np.asarray(robot_mask, dtype=bool) & (np.asarray(robot_depth_m, dtype=np.float32) < scene)


def feather_alpha(visible: np.ndarray, feather_px: float) -> np.ndarray:
    """(H, W) float32 alpha in [0, 1]: 1 inside `visible`, ramping to 0 over `feather_px` at its edges.

    The ramp lies inside the visible region (no robot colour is painted outside it, so no halo).
    """
    vis = np.asarray(visible, dtype=bool)
    if feather_px <= 0:
        return vis.astype(np.float32)
    import cv2

    dist = cv2.distanceTransform(vis.astype(np.uint8), cv2.DIST_L2, 5)  # px to the nearest hidden pixel
    return np.clip(dist / float(feather_px), 0.0, 1.0).astype(np.float32)


def composite(
    scene_rgb: np.ndarray,
    scene_depth_m: np.ndarray,
    robot_rgb: np.ndarray,
    robot_depth_m: np.ndarray,
    robot_mask: np.ndarray,
    feather_px: float = 0.0,
) -> np.ndarray:
    """Put the robot over the scene where it is nearer.

    Args:
        scene_rgb: (H, W, 3) uint8 background (e.g. the inpainted frame).
        scene_depth_m: (H, W) metric depth of the scene along the optical axis.
        robot_rgb: (H, W, 3) uint8 robot render.
        robot_depth_m: (H, W) robot depth (+inf or anything off the mask).
        robot_mask: (H, W) bool, pixels the robot covers.
        feather_px: width of the soft edge in pixels (0 = hard edges, exact).

    Returns:
        (H, W, 3) uint8 composite.
    """
    scene_rgb = np.asarray(scene_rgb)
    robot_rgb = np.asarray(robot_rgb)
    if scene_rgb.shape != robot_rgb.shape or scene_rgb.shape[:2] != np.shape(robot_mask):
        raise ValueError(f"shapes differ: scene {scene_rgb.shape}, robot {robot_rgb.shape}, mask {np.shape(robot_mask)}")
    vis = robot_visible(scene_depth_m, robot_depth_m, robot_mask)
    if feather_px <= 0:
        return np.where(vis[..., None], robot_rgb, scene_rgb).astype(np.uint8)
    a = feather_alpha(vis, feather_px)[..., None]
    out = a * robot_rgb.astype(np.float32) + (1.0 - a) * scene_rgb.astype(np.float32)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)
