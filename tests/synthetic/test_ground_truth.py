"""The synthetic ground truth is right, not just present: it agrees with what was rendered."""

import cv2
import numpy as np
import pytest

from embodiswap.robots.camera import lens_blur
from embodiswap.storage.sources.synthetic import (
    EPIC_K,
    VISIBLE_DEPTH_M,
    egocentric_camera,
    generate_clip,
)

ACTIONS = ("open", "close", "pour", "cut", "place")


def _pixels(clip):
    uv = np.rint(clip.keypoints_2d).astype(int)
    t = np.arange(clip.num_frames)[:, None]
    return t, uv[..., 1].clip(0, clip.size[1] - 1), uv[..., 0].clip(0, clip.size[0] - 1)


def test_camera_is_epic_like_with_square_pixels():
    full = egocentric_camera(1920, 1080)
    np.testing.assert_allclose(full.K, EPIC_K)
    small = egocentric_camera(320, 240)  # 4:3: centre crop of 1440x1080, then scaled
    fx, fy, cx, cy = small.K[0, 0], small.K[1, 1], small.K[0, 2], small.K[1, 2]
    assert fx == pytest.approx(1050 * 320 / 1440) and fy == pytest.approx(fx)
    assert (cx, cy) == pytest.approx((160.0, 120.0))


@pytest.mark.parametrize("action", ACTIONS)
def test_3d_keypoints_project_onto_2d_keypoints(clips, action):
    clip = clips[action]
    K = clip.K
    p = clip.keypoints_3d.astype(np.float64)
    wrist_m = np.linalg.norm(p[:, 0], axis=-1)
    assert (wrist_m > 0.3).all() and (wrist_m < 0.7).all(), f"wrist {wrist_m.min():.2f}-{wrist_m.max():.2f} m from the camera"
    assert (p[..., 2] > 0.15).all()
    uv = np.stack([K[0, 0] * p[..., 0] / p[..., 2] + K[0, 2], K[1, 1] * p[..., 1] / p[..., 2] + K[1, 2]], -1)
    assert np.abs(uv - clip.keypoints_2d).max() < 0.5


@pytest.mark.parametrize("action", ACTIONS)
def test_camera_poses_map_3d_keypoints_consistently(clips, action):
    """World keypoints (through the stored camera poses) move rigidly with the hand: the
    bone lengths measured from the camera-frame keypoints stay constant over the clip."""
    clip = clips[action]
    p = clip.keypoints_3d.astype(np.float64)
    bones = np.linalg.norm(p[:, 6] - p[:, 5], axis=-1)  # index proximal phalanx
    assert bones.std() < 1e-5 and 0.03 < bones.mean() < 0.05
    R = clip.T_world_camera[:, :3, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)


@pytest.mark.parametrize("action", ACTIONS)
def test_depth_at_visible_keypoints_matches_their_z(clips, action):
    """Within 1 cm; the wrist, the thumb CMC and (in large hands) the thumb MCP lie deeper
    inside the hand than 1 cm (the clip's keypoint_surface_offset_m) and get that bound."""
    clip = clips[action]
    t, v, u = _pixels(clip)
    d = clip.depth_m[t, v, u]
    z = clip.keypoints_3d[..., 2]
    vis = clip.keypoint_visible
    assert VISIBLE_DEPTH_M == 0.01
    bound = np.maximum(0.01, clip.keypoint_surface_offset_m)
    assert (bound == 0.01).sum() >= 18
    err = np.abs(d - z)
    assert (err[vis] <= np.broadcast_to(bound, err.shape)[vis] + 1e-6).all()


def test_enough_keypoints_are_visible_to_test(clips):
    visible = sum(int(c.keypoint_visible.sum()) for c in clips.values())
    in_view = sum(c.keypoint_visible.size for c in clips.values())
    assert visible >= 40, f"only {visible} of {in_view} keypoints visible"


def test_rendered_hand_surface_sits_on_the_keypoints():
    """An open hand seen straight from the back, nothing in front: each finger joint's
    pixel shows the skin exactly one capsule radius in front of the joint, so FK, the drawn
    body, the camera and the projection agree (to tessellation, a few tenths of a mm)."""
    from embodiswap.robots._pybullet import pybullet
    from embodiswap.robots.camera import look_at, render
    from embodiswap.robots.hand import POSES, HandShape
    from embodiswap.robots.hand_body import HandBody
    from embodiswap.storage.sources.synthetic import keypoint_visibility

    pb = pybullet()
    client = pb.connect(pb.DIRECT)
    try:
        shape = HandShape(scale=1.0)
        hand = HandBody(client, shape)
        T = np.eye(4)
        T[:3, :3] = np.stack([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], axis=1)
        T[:3, 3] = [0.0, -0.09, 0.0]
        kp_world = hand.set_pose(POSES["open"], T, np.array([0.0, -0.35, 0.0]))
        camera = egocentric_camera(320, 240)
        T_wc = look_at(np.array([0.0, 0.0, 0.4]), np.zeros(3), up=(0.0, 1.0, 0.0))
        rgb, depth, seg = render(client, camera, T_wc)
        mask = np.isin(seg, hand.body_ids)
    finally:
        pb.disconnect(client)
    kp_cam = (np.linalg.inv(T_wc) @ np.c_[kp_world, np.ones(21)].T).T[:, :3]
    kp_2d = camera.project(kp_cam)
    uv = np.rint(kp_2d).astype(int)
    d = depth[uv[:, 1], uv[:, 0]]
    fingers = [i for i in range(21) if i not in (0, 1, 2)]  # joints in capsules, not the palm's edge
    assert mask[uv[:, 1], uv[:, 0]].all()
    offset = shape.surface_offset_m
    # knuckles (MCPs) sit under the palm's edge, which may bulge a little above their sphere;
    # fingertips carry a nail on their back
    atol = np.where(np.isin(fingers, (5, 9, 13, 17)), 0.003, np.where(np.isin(fingers, (4, 8, 12, 16, 20)), 0.003, 0.0012))
    err = np.abs(d[fingers] - (kp_cam[fingers, 2] - offset[fingers]))
    assert (err <= atol).all(), err.round(4)
    visible, _ = keypoint_visibility(kp_2d[None], kp_cam[None], depth[None], mask[None], offset, camera.near_m)
    assert visible.sum() >= 19


@pytest.mark.parametrize("action", ACTIONS)
def test_visible_keypoints_lie_inside_the_body_mask(clips, action):
    clip = clips[action]
    t, v, u = _pixels(clip)
    assert clip.mask[t, v, u][clip.keypoint_visible].all()
    assert clip.hand_valid.all(), "the scripted hand stays in view"
    assert clip.mask.any(axis=(1, 2)).all()


@pytest.mark.parametrize("action", ACTIONS)
def test_background_differs_from_the_frame_only_inside_the_mask(clips, settings, action):
    clip = clips[action]
    # depth exactly under the hand; colour within the lens blur's reach of it (3 sigma)
    assert not ((clip.background_depth_m != clip.depth_m) & ~clip.mask).any()
    r = int(np.ceil(3 * settings.lens_blur_px)) + 1
    near = np.stack([cv2.dilate(m.astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)) > 0 for m in clip.mask])
    changed = np.any(clip.background_rgb != clip.rgb, axis=-1) | (clip.background_depth_m != clip.depth_m)
    assert not (changed & ~near).any()
    # under the hand the background is what the hand was hiding: farther away
    m = clip.mask
    assert (clip.background_depth_m[m] >= clip.depth_m[m] - 1e-5).all()
    assert (clip.background_depth_m[m] > clip.depth_m[m] + 0.005).mean() > 0.9
    assert changed[m].mean() > 0.5


def test_banded_background_equals_the_full_hand_free_render(settings):
    """The fast path (re-render only bands under the mask) gives the full render's pixels
    (compared as rendered, before the lens blur)."""
    sharp = settings.model_copy(update={"lens_blur_px": 0.0})
    fast = generate_clip("place", 0, sharp.model_copy(update={"exact_background": False}))
    exact = generate_clip("place", 0, sharp)
    np.testing.assert_array_equal(fast.rgb, exact.rgb)
    m = exact.mask
    same = np.all(fast.background_rgb == exact.background_rgb, axis=-1)
    assert same[m].mean() > 0.999
    assert same[~m].all()
    assert np.abs(fast.background_depth_m - exact.background_depth_m).max() < 1e-4


def test_lens_blur_is_a_gaussian_of_the_rendered_frames(clips, settings):
    """The colour frames are the renders blurred by `lens_blur_px` (a camera's point spread);
    depth, masks and keypoints are the sharp render's."""
    blurred = clips["place"]
    sharp = generate_clip("place", 0, settings.model_copy(update={"lens_blur_px": 0.0}))
    assert settings.lens_blur_px > 0
    np.testing.assert_array_equal(blurred.rgb, np.stack([lens_blur(f, settings.lens_blur_px) for f in sharp.rgb]))
    np.testing.assert_array_equal(blurred.background_rgb, np.stack([lens_blur(f, settings.lens_blur_px) for f in sharp.background_rgb]))
    np.testing.assert_array_equal(blurred.depth_m, sharp.depth_m)
    np.testing.assert_array_equal(blurred.mask, sharp.mask)
    np.testing.assert_array_equal(blurred.keypoints_2d, sharp.keypoints_2d)
    # the blur softens edges: far fewer steps of over 40 levels between neighbouring pixels
    steps = lambda f: (np.abs(np.diff(f.astype(np.int16), axis=2)) > 40).sum()
    assert steps(blurred.rgb) < 0.5 * steps(sharp.rgb)


def test_left_hand_is_the_mirror_of_the_right(clips, left_pour):
    right = clips["pour"]
    W = right.size[0]
    np.testing.assert_allclose(left_pour.keypoints_3d[..., 0], -right.keypoints_3d[..., 0], atol=1e-6)
    np.testing.assert_allclose(left_pour.keypoints_3d[..., 1:], right.keypoints_3d[..., 1:], atol=1e-6)
    np.testing.assert_allclose(left_pour.keypoints_2d[..., 0], W - right.keypoints_2d[..., 0], atol=1e-3)
    flipped = right.mask[:, :, ::-1]
    iou = (flipped & left_pour.mask).sum() / (flipped | left_pour.mask).sum()
    assert iou > 0.9
    assert left_pour.hand == "left" and left_pour.extra["dominant_hand"] == "left"
    assert left_pour.clip_id.endswith("-left")


def _world(clip, t: int) -> np.ndarray:
    T = clip.T_world_camera[t]
    return clip.keypoints_3d[t].astype(np.float64) @ T[:3, :3].T + T[:3, 3]


def test_target_points_are_where_the_actions_end(clips):
    place = clips["place"]
    np.testing.assert_allclose(place.object_poses["object"][-1][:3, 3], place.target_point, atol=1e-6)
    pour = clips["pour"]
    pieces = np.array([p[-1][:3, 3] for name, p in pour.object_poses.items() if name.startswith("piece")])
    assert len(pieces) >= 6
    assert (np.linalg.norm(pieces[:, :2] - pour.target_point[:2], axis=1) < 0.1).all()
    for action in ("open", "close"):
        clip = clips[action]
        palm = _world(clip, -1)[[0, 5, 9, 13, 17]].mean(axis=0)
        assert np.linalg.norm(palm - clip.target_point) < 0.1, action
    cut = clips["cut"]
    knife_end = cut.object_poses["knife"][-1][:3, 3]
    assert abs(knife_end[0] - cut.target_point[0]) < 1e-9  # the blade ends in the cut plane
