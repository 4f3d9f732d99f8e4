"""The camera step's backends: visual odometry of a textured scene against its true rotation."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from embodiswap.models.camera.base import CameraInputs, level_world_pose
from embodiswap.models.camera.simple import StaticCamera
from embodiswap.models.camera.vo import VisualOdometry, kabsch, rotation_ransac
from embodiswap.models.protocols import ClipFrames
from embodiswap.robots.geometry import geodesic_deg


def _rot(axis, deg):
    return cv2.Rodrigues(np.asarray(axis, float) * np.deg2rad(deg) / np.linalg.norm(axis))[0]


def _panorama_clip(T=10, W=240, H=180, seed=0):
    """A camera turning inside a textured sphere (pure rotation: depth does not matter)."""
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur(rng.integers(0, 255, (512, 1024, 3), dtype=np.uint8), (0, 0), 2.0)
    K = np.array([[200.0, 0, (W - 1) / 2], [0, 200.0, (H - 1) / 2], [0, 0, 1]])
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    rays = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3) @ np.linalg.inv(K).T
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    Rs = [_rot([0.2, 1.0, 0.1], 1.5 * t) for t in range(T)]  # R_world_camera
    frames = []
    for R in Rs:
        d = rays @ R.T
        lon = (np.arctan2(d[:, 0], d[:, 2]) / (2 * np.pi) + 0.5) * 1023
        lat = (np.arcsin(np.clip(d[:, 1], -1, 1)) / np.pi + 0.5) * 511
        img = cv2.remap(tex, lon.reshape(H, W).astype(np.float32), lat.reshape(H, W).astype(np.float32), cv2.INTER_LINEAR)
        frames.append(img)
    return ClipFrames("vo-test", np.stack(frames), K, 30.0), np.stack(Rs)


def test_kabsch_and_ransac_recover_a_rotation_with_outliers():
    rng = np.random.default_rng(1)
    R = _rot([1, 2, 3], 10)
    b0 = rng.normal(size=(200, 3))
    b0 /= np.linalg.norm(b0, axis=1, keepdims=True)
    b1 = b0 @ R.T
    assert geodesic_deg(kabsch(b0, b1)[None], R[None])[0] < 1e-6
    b1[:60] = rng.normal(size=(60, 3))  # 30% outliers
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    R_est, inl = rotation_ransac(b0, b1, 1e-3)
    assert geodesic_deg(R_est[None], R[None])[0] < 0.01
    assert inl[60:].all() and inl[:60].mean() < 0.1


def test_vo_follows_a_turning_camera_and_ignores_the_actor():
    clip, R_true = _panorama_clip()
    mask = np.zeros(clip.rgb.shape[:3], bool)
    rgb = clip.rgb.copy()
    for t in range(len(rgb)):  # an "actor" moving against the scene, masked out
        x = 20 + 12 * t
        rgb[t, 100:180, x:x + 50] = (200, 150, 120) + np.random.default_rng(t).integers(0, 40, (80, 50, 3))
        mask[t, 95:180, x - 5:x + 55] = True
    clip = ClipFrames(clip.clip_id, rgb, clip.K, clip.fps)
    track = VisualOdometry(use_depth=False)(clip, CameraInputs(actor_mask=mask))
    assert track.tracked.all()
    T0 = level_world_pose(45.0)
    assert np.allclose(track.T_world_camera[0], T0)
    rel_est = np.linalg.inv(track.T_world_camera[0]) @ track.T_world_camera
    rel_true = np.swapaxes(R_true[0], -1, -2)[None] @ R_true
    err = geodesic_deg(rel_est[:, :3, :3], rel_true)
    assert err.max() < 0.5, err  # the true turn reaches 13.5 degrees
    assert np.allclose(track.T_world_camera[:, :3, 3], 0.0)  # no depth: rotation only


def test_static_camera_is_one_level_pose_or_identity():
    clip = ClipFrames("s", np.zeros((3, 8, 8, 3), np.uint8), np.eye(3), 30.0)
    T = StaticCamera()(clip, CameraInputs()).T_world_camera
    assert np.allclose(T, level_world_pose(45.0)) and np.allclose(T[0, :3, 2], [0, np.cos(np.pi / 4), -np.sin(np.pi / 4)])
    assert np.allclose(StaticCamera(level=False)(clip, CameraInputs()).T_world_camera, np.eye(4))


@pytest.mark.parametrize("pitch", [0.0, 45.0, 80.0])
def test_level_world_pose_is_a_rotation_with_z_up(pitch):
    T = level_world_pose(pitch)
    R = T[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    # the camera's image "up" (-y) has a positive world z component below 90 degrees of pitch
    assert (-R[:, 1])[2] > 0


def test_translation_given_rotation_is_the_one_that_fits_the_rays():
    from embodiswap.models.camera.vo import translation_given_rotation

    rng = np.random.default_rng(3)
    K = np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]])
    X = rng.uniform([-1, -1, 1], [1, 1, 3], (80, 3))
    R, t = _rot([0.3, 1, 0.2], 4), np.array([0.02, -0.01, 0.03])
    Y = X @ R.T + t
    uv = (Y @ K.T)[:, :2] / Y[:, 2:]
    np.testing.assert_allclose(translation_given_rotation(X, uv, np.linalg.inv(K), R), t, atol=1e-9)
    noisy = uv + rng.normal(0, 0.3, uv.shape)  # a third of a pixel
    assert np.linalg.norm(translation_given_rotation(X, noisy, np.linalg.inv(K), R) - t) < 3e-3


def test_vo_measures_translation_only_when_asked():
    """With the scene's depth given (the sphere's, seen from its centre: the camera only turns),
    the default stays rotation only; `use_depth` measures the translation, here about none."""
    clip, _ = _panorama_clip()
    T, H, W = clip.rgb.shape[:3]
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(clip.K).T
    depth = np.broadcast_to((2.0 / np.linalg.norm(rays, axis=-1)).astype(np.float32), (T, H, W))
    plain = VisualOdometry()(clip, CameraInputs(depth_m=depth))
    assert plain.info["method"] == "rotation only" and np.allclose(plain.T_world_camera[:, :3, 3], 0.0)
    measured = VisualOdometry(use_depth=True)(clip, CameraInputs(depth_m=depth))
    assert measured.info["method"] == "rotation + depth translation" and measured.info["frames_with_depth_translation"] > 0
    moved = np.linalg.norm(measured.T_world_camera[:, :3, 3] - measured.T_world_camera[:1, :3, 3], axis=1)
    assert moved.max() < 0.01, moved
    np.testing.assert_allclose(measured.T_world_camera[:, :3, :3], plain.T_world_camera[:, :3, :3], atol=1e-9)


def test_a_cluster_sliding_along_an_edge_does_not_take_the_rotation():
    """Corners on a long edge slide along it together (the aperture problem, a scene with few
    corners): a tight cluster of them fits a wrong rotation better than the rest, which are right
    but noisy, fit any. RANSAC's consensus takes the cluster; the rotation fitted to every pair
    (`robust_rotation`) stays near the truth, and the image says which maps the frames better."""
    from embodiswap.models.camera.vo import photometric_error, robust_rotation

    rng = np.random.default_rng(4)
    R = _rot([0.1, 1.0, 0.2], 6.0)
    b0 = rng.normal(size=(60, 3)) * [0.3, 0.3, 1.0] + [0, 0, 3]
    b0 /= np.linalg.norm(b0, axis=1, keepdims=True)
    b1 = b0 @ R.T + rng.normal(0, 0.006, (60, 3))  # right, 0.3 degrees of noise
    b1[:22] = b0[:22] @ (R @ _rot([1.0, 0.0, 0.0], 3.0)).T  # the sliding cluster: exact, 3 degrees off
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    R_ransac, _ = rotation_ransac(b0, b1, 2e-3)
    R_all = robust_rotation(b0, b1, R_ransac, 2e-3)
    assert geodesic_deg(R_ransac[None], R[None])[0] > 2.0
    assert geodesic_deg(R_all[None], R[None])[0] < 1.0
    clip, R_true = _panorama_clip()
    g = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in clip.rgb]
    bg = np.full(g[0].shape, 255, np.uint8)
    edges = np.hypot(cv2.Sobel(g[4], cv2.CV_32F, 1, 0), cv2.Sobel(g[4], cv2.CV_32F, 0, 1)) > 40.0
    R_40 = R_true[4].T @ R_true[0]  # camera 4 <- camera 0
    right = photometric_error(g[0], bg, g[4], bg, edges, clip.K, R_40)
    wrong = photometric_error(g[0], bg, g[4], bg, edges, clip.K, R_40 @ _rot([1.0, 0.0, 0.0], 1.0))
    assert right < 0.5 * wrong, (right, wrong)


def test_a_frame_whose_keyframe_corners_are_all_lost_is_solved_from_the_frame_before():
    """The keyframe's corners left in the left third are masked in frames 1-3 (dropped), the rest
    in frame 5: none is left there. Its motion is measured from fresh corners of frame 4 (the left
    third is seen again in 4 and 5), not dropped by holding frame 4's pose."""
    clip, R_true = _panorama_clip()
    T, H, W = clip.rgb.shape[:3]
    mask = np.zeros((T, H, W), bool)
    mask[1:4, :, : W // 3] = True
    mask[5, :, W // 3:] = True
    track = VisualOdometry()(clip, CameraInputs(actor_mask=mask))
    assert track.tracked.all() and track.info["frames_solved_from_the_frame_before"] >= 1
    rel_est = np.linalg.inv(track.T_world_camera[0]) @ track.T_world_camera
    err = geodesic_deg(rel_est[:, :3, :3], np.swapaxes(R_true[0], -1, -2)[None] @ R_true)
    assert err.max() < 0.5, err
