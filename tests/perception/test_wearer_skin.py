"""Arms no hand detector found are masked by the clip's own skin colour (`segmentation.skin`):
on the Ego4D GIF clip MediaPipe never found the sponge hand in most frames, which stayed in the
composites. The regions taken must be shaped like an arm entering the image; skin-coloured
things that are not (a plate's rim, a blob in the middle of the table) and colours common in
the clip's background stay."""

from __future__ import annotations

import cv2
import numpy as np

from embodiswap.models.segmentation.skin import SKIN_MIN_PIXELS, bone_mask, hull_area, learn_skin, wearer_arms

H, W, T = 360, 480, 6
SKIN = (205, 150, 120)
TABLE = (90, 120, 160)
WOOD = (190, 150, 90)  # near the skin's colour, but half of the background


def _hand(cx: float, cy: float, s: float = 18.0) -> np.ndarray:
    """21 keypoints of an upright hand of size s (wrist to middle knuckle) with its wrist at (cx, cy)."""
    uv = np.zeros((21, 2))
    uv[0] = (cx, cy)
    for f, dx in enumerate((-0.9, -0.45, 0.0, 0.4, 0.8)):
        for j in range(4):
            uv[1 + 4 * f + j] = (cx + dx * s * (1 + 0.1 * j), cy - s * (0.6 + 0.35 * j) + (0.4 * s if f == 0 else 0))
    return uv


def _frames(background=TABLE, wood_floor: bool = False):
    rng = np.random.default_rng(0)
    frames = np.empty((T, H, W, 3), np.uint8)
    uv = np.stack([_hand(90.0, 170.0)] * T)
    for t in range(T):
        f = np.empty((H, W, 3), np.uint8)
        f[:] = background
        if wood_floor:
            f[: H // 2] = WOOD
        # the tracked hand: a palm and fingers of skin at the left, its arm to the bottom border
        cv2.circle(f, (90, 150), 22, SKIN, -1)
        cv2.line(f, (90, 170), (70, H), SKIN, 22)
        # an arm nobody tracked, entering from the right border
        cv2.line(f, (W, 200 - 4 * t), (230, 120), SKIN, 20)
        # a skin-coloured blob on the table, touching no border, and a thin rim at the bottom
        cv2.circle(f, (170, 60), 12, SKIN, -1)
        cv2.ellipse(f, (250, H), (40, 25), 0, 180, 360, SKIN, 3)
        frames[t] = np.clip(f.astype(np.int16) + rng.integers(-6, 7, f.shape), 0, 255).astype(np.uint8)
    return frames, uv


def _tracked_mask(uv: np.ndarray) -> np.ndarray:
    m = np.zeros((T, H, W), bool)
    for t in range(T):
        mm = np.zeros((H, W), np.uint8)
        cv2.circle(mm, (90, 150), 26, 1, -1)
        cv2.line(mm, (90, 170), (70, H), 1, 28)
        m[t] = mm > 0
    return m


def _model(frames, uv, valid=None):
    """As `GrabCutMask.learn_skin` does: skin on the tracked hand's bones, background outside its arm."""
    valid = np.ones(T, bool) if valid is None else valid
    near = cv2.dilate(_tracked_mask(uv)[0].astype(np.uint8), np.ones((31, 31), np.uint8)) > 0
    samples = [(frames[t], bone_mask(uv[t], H, W, 3), ~near) for t in np.flatnonzero(valid)]
    return learn_skin(samples, hull_area(uv[0]))


def test_an_untracked_arm_entering_at_the_border_is_masked_and_nothing_else():
    frames, uv = _frames()
    model = _model(frames, uv)
    assert model is not None and model.pixels >= SKIN_MIN_PIXELS
    mask = _tracked_mask(uv)
    for t in range(T):
        got = wearer_arms(model, frames[t], mask[t])
        arm = np.zeros((H, W), np.uint8)
        cv2.line(arm, (W, 200 - 4 * t), (230, 120), 1, 20)
        arm = arm > 0
        assert (got & arm).sum() > 0.8 * arm.sum(), t
        assert (got & ~cv2.dilate(arm.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)).sum() == 0, t
        assert not got[40:80, 150:190].any() and not got[H - 30:, 205:295].any()  # the blob and the rim stay


def test_a_region_excluded_or_already_masked_is_not_added():
    frames, uv = _frames()
    model = _model(frames, uv)
    arm = np.zeros((H, W), np.uint8)
    cv2.line(arm, (W, 200), (230, 120), 1, 20)
    assert not wearer_arms(model, frames[0], _tracked_mask(uv)[0], exclude=arm > 0).any()
    assert not wearer_arms(model, frames[0], _tracked_mask(uv)[0] | (arm > 0)).any()


def test_a_colour_the_background_is_full_of_is_not_skin():
    """The wood floor (half of every frame) is near the skin's colour: its probability stays low
    (under the hysteresis' lower threshold: nothing of it joins a region), the skin's above it."""
    frames, uv = _frames(wood_floor=True)
    model = _model(frames, uv)
    wood = np.full((8, 8, 3), WOOD, np.uint8)
    skin = np.full((8, 8, 3), SKIN, np.uint8)
    assert model.probability(wood).max() < 0.1 and model.probability(skin).min() > 0.3


def test_no_tracked_hand_no_model():
    frames, uv = _frames()
    assert _model(frames, uv, np.zeros(T, bool)) is None
    assert learn_skin([], 100.0) is None


def test_grabcut_masks_an_arm_no_track_found_by_the_skin_of_the_tracked_hand():
    """The segment backend end to end (no detector pass): the tracked hand and its arm are masked
    by GrabCut; the arm entering from the right border, which no track has, by its skin."""
    from embodiswap.models.protocols import ClipFrames, HandTrack
    from embodiswap.models.segmentation.grabcut import GrabCutMask

    frames, uv = _frames()
    K = np.array([[400.0, 0, W / 2], [0, 400.0, H / 2], [0, 0, 1]])
    track = HandTrack(uv.astype(np.float32), np.zeros((T, 21, 3), np.float32), np.ones(T, bool),
                      np.tile(np.eye(4), (T, 1, 1)), "left", np.ones(T, np.float32))
    clip = ClipFrames("skin", frames, K, 30.0)
    arm = np.zeros((T, H, W), bool)
    for t in range(T):
        a = np.zeros((H, W), np.uint8)
        cv2.line(a, (W, 200 - 4 * t), (230, 120), 1, 20)
        arm[t] = a > 0
    with_skin = GrabCutMask(detector=None, workers=1)
    whole, dominant = with_skin.split_masks(clip, track)
    without, _ = GrabCutMask(detector=None, workers=1, skin_arms=False).split_masks(clip, track)
    assert (without & arm).sum() < 0.05 * arm.sum()
    assert (whole & arm).sum() > 0.8 * arm.sum()
    assert not (dominant & arm).any()  # the robot replaces the tracked hand, not this arm
    assert with_skin.skin_grown.all()


def _right_side_cleared(frames: np.ndarray) -> np.ndarray:
    """The frames with `_frames`' untracked arm taken out (the rim kept)."""
    for f in frames:
        f[:, 200:] = TABLE
        cv2.ellipse(f, (250, H), (40, 25), 0, 180, 360, SKIN, 3)
    return frames


def _arm_off_border(frames: np.ndarray, t: int, shift: int = 0) -> np.ndarray:
    """Draw an untracked arm that stops 30 px short of the right border (its end in shadow) into
    frame t; its mask."""
    a = np.zeros((H, W), np.uint8)
    cv2.line(a, (W - 30, 230 + shift), (300, 160 + shift), 1, 18)
    frames[t][a > 0] = SKIN
    return a > 0


def test_an_arm_short_of_the_border_continues_the_arm_of_the_frame_before():
    """A skin region shaped like an arm that does not reach the border is taken where it lies on
    the neighbouring frame's arm (grown: the arm moved 12 px), not elsewhere, and not beside the
    mask already made (what a masked hand holds)."""
    from embodiswap.models.segmentation.skin import grown_arms

    frames, uv = _frames()
    model = _model(frames, uv)
    frames = _right_side_cleared(frames)
    mask = _tracked_mask(uv)[0]
    before = np.zeros((H, W), np.uint8)
    cv2.line(before, (W, 218), (300, 148), 1, 18)  # the arm a frame before, whole to the border
    arm = _arm_off_border(frames, 0)
    alone = wearer_arms(model, frames[0], mask)
    assert not (alone & arm).any()  # not at the border: not an arm on its own
    got = wearer_arms(model, frames[0], mask, near=grown_arms(before > 0))
    assert (got & arm).sum() > 0.8 * arm.sum()
    assert not got[40:80, 150:190].any() and not got[H - 30:, 205:295].any()  # the blob and the rim stay
    elsewhere = np.zeros((H, W), np.uint8)
    cv2.circle(elsewhere, (120, 40), 15, 1, -1)
    assert not (wearer_arms(model, frames[0], mask, near=grown_arms(elsewhere > 0)) & arm).any()
    beside = mask | cv2.dilate(arm.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~arm
    assert not (wearer_arms(model, frames[0], beside, near=grown_arms(before > 0)) & arm).any()


def test_grabcut_carries_an_untracked_arm_through_frames_where_it_leaves_the_border():
    """End to end: the untracked arm touches the right border in frame 0 only; in frames 1-5 it
    stops short of it (moving 6 px a frame). The skin pass finds it in frame 0 and carries it on."""
    from embodiswap.models.protocols import ClipFrames, HandTrack
    from embodiswap.models.segmentation.grabcut import GrabCutMask

    frames, uv = _frames()
    frames = _right_side_cleared(frames)
    arm = np.zeros((T, H, W), bool)
    for t in range(T):
        if t == 0:
            a = np.zeros((H, W), np.uint8)
            cv2.line(a, (W, 248), (300, 160), 1, 18)
            frames[t][a > 0] = SKIN
            arm[t] = a > 0
        else:
            arm[t] = _arm_off_border(frames, t, shift=6 * t)
    K = np.array([[400.0, 0, W / 2], [0, 400.0, H / 2], [0, 0, 1]])
    track = HandTrack(uv.astype(np.float32), np.zeros((T, 21, 3), np.float32), np.ones(T, bool),
                      np.tile(np.eye(4), (T, 1, 1)), "left", np.ones(T, np.float32))
    whole, dominant = GrabCutMask(detector=None, workers=1).split_masks(ClipFrames("skin", frames, K, 30.0), track)
    for t in range(T):
        assert (whole[t] & arm[t]).sum() > 0.8 * arm[t].sum(), t
    assert not (dominant & arm).any()
