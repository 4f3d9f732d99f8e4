"""The synthetic source: procedural human demonstrations with exact ground truth.

A procedural forearm and hand (`embodiswap.robots.hand`) performs one of five scripted
actions (`embodiswap.robots.sim.actions`) on a tabletop (`embodiswap.robots.sim.scene`), seen by an egocentric camera
with EPIC-KITCHENS-like intrinsics and a little head motion. PyBullet's TinyRenderer draws each
frame twice: with the hand (RGB, metric depth, segmentation) and without it (the hand-free
background). No shadows are cast, so the two renders differ only where the hand is (the colour
frames, blurred like a camera's by `lens_blur_px`, within a few pixels of it).

    settings = SynthSettings(actions=["open", "pour"], clips=1, frames=12, size="320x240")
    clip = generate_clip("open", 0, settings)          # arrays in memory
    ids = write_clips(Dataset.create("s.zarr"), settings)  # into a dataset

The same settings give byte-identical clips: every random choice comes from a generator
seeded by (seed, action, index), and each clip is rendered in its own fresh PyBullet client.
"""

from __future__ import annotations

import time
import zlib
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, field_validator

from embodiswap.robots._pybullet import pybullet, quiet_fds
from embodiswap.robots.camera import LENS_BLUR_PX, PinholeCamera, lens_blur, render
from embodiswap.robots.geometry import rot_axis
from embodiswap.robots.hand import NUM_KEYPOINTS, sample_hand_shape
from embodiswap.robots.hand_body import HandBody
from embodiswap.robots.sim.actions import ACTIONS, Action
from embodiswap.robots.sim.scene import (
    EPIC_K,  # noqa: F401  (re-exported: the synthetic camera's intrinsics)
    HeadMotion,
    M_HAND,
    M_WORLD,
    Builder,
    build_room,
    egocentric_camera,
    mirror_pose,
    sample_lighting,
)

GENERATOR_VERSION = "synthetic-2"
"""Changes whenever the generator would draw a different clip from the same settings (2: the lens blur)."""


# A keypoint is visible when the rendered surface at its pixel is the hand, at most
# VISIBLE_DEPTH_M in front of the keypoint (or its depth beneath the skin, for the joints
# that lie deeper: the wrist, the thumb's CMC and, in large hands, its MCP), and no farther
# than VISIBLE_FAR_MARGIN_M behind it. Another finger in front is at least a finger's
# thickness (about 1.5 cm) nearer, so it counts as an occluder.
VISIBLE_DEPTH_M = 0.01
VISIBLE_FAR_MARGIN_M = 0.003
# A frame has the hand in view when at least this many keypoints project inside the image.
MIN_KEYPOINTS_IN_VIEW = 5

ARRAY_NAMES = (
    "source/rgb",
    "annotations/mask",
    "annotations/depth",
    "annotations/background_rgb",
    "annotations/background_depth",
    "annotations/keypoints_2d",
    "annotations/keypoints_3d",
    "annotations/keypoint_visible",
    "annotations/hand_valid",
    "annotations/camera_pose",
    "annotations/target_point",
)


def synthetic_size(v: str) -> str:
    """A synthetic frame size "WxH" checked (each side 16..4096 pixels) and normalised, or a ValueError."""
    try:
        w, h = (int(p) for p in v.lower().split("x"))
    except ValueError:
        raise ValueError(f"size must be WxH in pixels, like 320x240; got {v!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise ValueError(f"size {v!r} is out of range: each side must be 16..4096 pixels")
    return f"{w}x{h}"


class SynthSettings(BaseModel):
    """What `embodiswap synth` makes; the command's options are built from these fields."""

    model_config = ConfigDict(frozen=True, use_attribute_docstrings=True, extra="forbid")

    actions: list[str] = list(ACTIONS)
    """Actions to script, any of open, close, pour, cut, place."""
    clips: int = 1
    """Clips per action."""
    frames: int = 24
    """Frames per clip (the whole action, from grasp to post-condition)."""
    size: str = "320x240"
    """Image size WxH in pixels; the EPIC-like camera is centre-cropped to its aspect, then scaled."""
    hand: Literal["right", "left"] = "right"
    """The acting (dominant) hand; a left-handed clip is the mirror image of a right-handed one."""
    seed: int = 0
    """Seed of every random choice: the same seed gives byte-identical clips."""
    fps: float = 30.0
    """Frame rate written into the clip, frames per second."""

    lens_blur_px: float = LENS_BLUR_PX
    """Blur of the camera's optics on the colour frames (with and without the hand), a Gaussian
    of this standard deviation in pixels; 0 keeps the renderer's pixel-sharp, aliased edges."""

    exact_background: bool = False
    """Render the whole hand-free frame instead of only the bands the hand covers (slower;
    the same pixels, which the tests check)."""

    @field_validator("actions", mode="before")
    @classmethod
    def _split(cls, v: Any) -> Any:
        return [a.strip() for a in v.split(",") if a.strip()] if isinstance(v, str) else v

    @field_validator("actions")
    @classmethod
    def _known(cls, v: list[str]) -> list[str]:
        bad = [a for a in v if a not in ACTIONS]
        if bad or not v:
            raise ValueError(f"unknown action(s) {bad or v}; choose from {', '.join(ACTIONS)}")
        return v

    @field_validator("clips")
    @classmethod
    def _clips(cls, v: int) -> int:
        if v < 1:
            raise ValueError(f"clips must be >= 1, got {v}")
        return v

    @field_validator("frames")
    @classmethod
    def _frames(cls, v: int) -> int:
        if v < 2:
            raise ValueError(f"frames must be >= 2 (an action needs a start and an end), got {v}")
        return v

    @field_validator("size")
    @classmethod
    def _size(cls, v: str) -> str:
        return synthetic_size(v)

    @field_validator("lens_blur_px")
    @classmethod
    def _blur(cls, v: float) -> float:
        if not 0.0 <= v <= 5.0:
            raise ValueError(f"lens_blur_px must be between 0 and 5 pixels, got {v}")
        return v

    @field_validator("fps")
    @classmethod
    def _fps(cls, v: float) -> float:
        if not v > 0:
            raise ValueError(f"fps must be positive, got {v}")
        return v

    @property
    def width_height(self) -> tuple[int, int]:
        """(W, H) in pixels."""
        w, h = self.size.split("x")
        return int(w), int(h)


def clip_id(action: str, index: int, settings: SynthSettings) -> str:
    """Deterministic clip id, e.g. ``synth-open-s3-000`` (``-left`` for a left hand)."""
    hand = "" if settings.hand == "right" else "-left"
    return f"synth-{action}-s{settings.seed}-{index:03d}{hand}"


@dataclass(frozen=True)
class SyntheticClip:
    """One synthetic clip, all arrays in memory.

    Attributes:
        clip_id: deterministic id.
        action: open, close, pour, cut or place.
        hand: the acting hand, "right" or "left".
        fps: frames per second.
        K: (3, 3) intrinsics, pixels.
        size: (W, H) pixels.
        rgb: (T, H, W, 3) uint8 frames.
        mask: (T, H, W) bool hand and forearm (and sleeve) pixels.
        depth_m: (T, H, W) float32 metric depth along the optical axis, metres.
        background_rgb: (T, H, W, 3) uint8 the same frames without the hand and arm.
        background_depth_m: (T, H, W) float32 depth of the hand-free scene, metres.
        keypoints_2d: (T, 21, 2) float32 pixels (x, y), MANO/OpenPose order.
        keypoints_3d: (T, 21, 3) float32 metres, camera frame (OpenCV).
        keypoint_visible: (T, 21) bool in the image and not occluded.
        hand_valid: (T,) bool the hand is in view.
        T_world_camera: (T, 4, 4) float64 camera poses.
        target_point: (3,) float64 world frame: the vessel (pour), the target spot (place), the
            handle at the end (open, close) or the cut point on the board (cut).
        keypoint_surface_offset_m: (21,) how deep each keypoint lies beneath the skin.
        progress: per-frame (T,) scalars of the action's progress (drawer opening, tilt, ...).
        object_poses: per-frame (T, 4, 4) world poses of the props that move, by name
            (drawer or door; cup and piece<i>; knife and slice; object).
        extra: JSON description (generator settings, seed, hand, props, lighting).
    """

    clip_id: str
    action: str
    hand: str
    fps: float
    K: np.ndarray
    size: tuple[int, int]
    rgb: np.ndarray
    mask: np.ndarray
    depth_m: np.ndarray
    background_rgb: np.ndarray
    background_depth_m: np.ndarray
    keypoints_2d: np.ndarray
    keypoints_3d: np.ndarray
    keypoint_visible: np.ndarray
    hand_valid: np.ndarray
    T_world_camera: np.ndarray
    target_point: np.ndarray
    keypoint_surface_offset_m: np.ndarray
    progress: dict[str, np.ndarray] = field(default_factory=dict)
    object_poses: dict[str, np.ndarray] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        """T."""
        return int(self.rgb.shape[0])

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays to store, by their dataset names (storage/schema.py)."""
        return {
            "source/rgb": self.rgb,
            "annotations/mask": self.mask,
            "annotations/depth": self.depth_m,
            "annotations/background_rgb": self.background_rgb,
            "annotations/background_depth": self.background_depth_m,
            "annotations/keypoints_2d": self.keypoints_2d,
            "annotations/keypoints_3d": self.keypoints_3d,
            "annotations/keypoint_visible": self.keypoint_visible,
            "annotations/hand_valid": self.hand_valid,
            "annotations/camera_pose": self.T_world_camera,
            "annotations/target_point": self.target_point,
        }


def background_bands(height: int) -> int:
    """How many bands of rows the hand-free background is re-rendered in around the mask.

    Each band is one extra TinyRenderer call with a fixed cost, so small images take one band
    (the mask's bounding box) and larger ones more, which skip more pixels beside a diagonal arm.
    """
    return int(max(1, min(4, height // 200)))


def render_background(
    client: int,
    camera: PinholeCamera,
    T_world_camera: np.ndarray,
    rgb: np.ndarray,
    depth_m: np.ndarray,
    mask: np.ndarray,
    render_kw: dict,
    exact: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """The frame without the hand (which must be hidden already): RGB (H, W, 3), depth (H, W).

    Without shadows a pixel the hand does not cover shows the same surface with or without
    the hand, so only the pixels under the mask need rendering again: each of a few bands of
    rows is rendered as a crop (a camera with the principal point shifted) covering the mask's
    columns in that band. `exact` renders the whole frame instead.
    """
    if exact or not mask.any():
        bg, bd, _ = render(client, camera, T_world_camera, **render_kw)
        return bg, bd
    bg, bd = rgb.copy(), depth_m.copy()
    H, W = mask.shape
    rows = np.nonzero(mask.any(axis=1))[0]
    edges = np.linspace(rows[0], rows[-1] + 1, background_bands(H) + 1).round().astype(int)
    for y0, y1 in zip(edges[:-1], edges[1:]):
        band = mask[y0:y1]
        cols = np.nonzero(band.any(axis=0))[0]
        if y1 <= y0 or len(cols) == 0:
            continue
        x0, x1 = cols[0], cols[-1] + 1
        K = camera.K.copy()
        K[0, 2] -= x0
        K[1, 2] -= y0
        crop = PinholeCamera(K, int(x1 - x0), int(y1 - y0), camera.near_m, camera.far_m)
        c_rgb, c_depth, _ = render(client, crop, T_world_camera, **render_kw)
        m = band[:, x0:x1]
        bg[y0:y1, x0:x1][m] = c_rgb[m]
        bd[y0:y1, x0:x1][m] = c_depth[m]
    return bg, bd


def _rng(settings: SynthSettings, action: str, index: int) -> np.random.Generator:
    # crc32 is stable across runs and machines (Python's hash() of a str is not)
    return np.random.default_rng([settings.seed, zlib.crc32(action.encode()), index])


MAX_WRIST_BEND_RAD = np.deg2rad(55.0)
"""The forearm leaves the wrist within this angle of the hand's long axis."""


def _elbow(T_world_hand: np.ndarray, shoulder: np.ndarray, l_fore: float) -> np.ndarray:
    """Elbow position: the forearm points from the shoulder's side to the wrist, bent at
    most `MAX_WRIST_BEND_RAD` away from the hand's axis so the wrist looks natural."""
    wrist, x_hand = T_world_hand[:3, 3], T_world_hand[:3, 0]
    d = wrist - shoulder
    d /= np.linalg.norm(d)
    angle = float(np.arccos(np.clip(np.dot(d, x_hand), -1.0, 1.0)))
    if angle > MAX_WRIST_BEND_RAD:
        axis = np.cross(x_hand, d)
        if np.linalg.norm(axis) < 1e-9:
            axis = T_world_hand[:3, 1]
        d = rot_axis(axis, MAX_WRIST_BEND_RAD) @ x_hand
    return wrist - d * l_fore


FRAME_ARRAYS = ARRAY_NAMES[:-1]
"""The per-frame arrays of a clip (all but the target point), in the order chunks carry them."""


@dataclass(frozen=True)
class ClipChunk:
    """Frames ``start`` .. ``start + n - 1`` of a clip being rendered (`iter_clip`).

    Attributes:
        start: the first frame's index.
        arrays: the per-frame arrays of these frames by dataset name (`FRAME_ARRAYS`), each (n, ...).
    """

    start: int
    arrays: dict[str, np.ndarray]


@dataclass(frozen=True)
class ClipEnd:
    """What `iter_clip` knows once every frame is drawn: the clip's small, whole-clip parts."""

    clip_id: str
    action: str
    hand: str
    fps: float
    K: np.ndarray
    size: tuple[int, int]
    target_point: np.ndarray
    keypoint_surface_offset_m: np.ndarray
    progress: dict[str, np.ndarray]
    object_poses: dict[str, np.ndarray]
    extra: dict[str, Any]


def generate_clip(action: str, index: int, settings: SynthSettings) -> SyntheticClip:
    """Script, render and annotate one clip, all in memory (`iter_clip` streams it instead).

    Args:
        action: one of open, close, pour, cut, place.
        index: which clip of this action (0, 1, ...); part of the seed and the id.
        settings: size, frame count, hand, seed, fps.

    Returns:
        The clip with every array of `SyntheticClip`.

    Raises:
        KeyError: an unknown action (the message lists the known ones).
    """
    parts: dict[str, list[np.ndarray]] = {n: [] for n in FRAME_ARRAYS}
    end = None
    for item in iter_clip(action, index, settings, chunk_frames=max(1, settings.frames)):
        if isinstance(item, ClipChunk):
            for n, a in item.arrays.items():
                parts[n].append(a)
        else:
            end = item
    whole = {n: (v[0] if len(v) == 1 else np.concatenate(v)) for n, v in parts.items()}
    return SyntheticClip(
        clip_id=end.clip_id, action=end.action, hand=end.hand, fps=end.fps, K=end.K, size=end.size,
        rgb=whole["source/rgb"], mask=whole["annotations/mask"], depth_m=whole["annotations/depth"],
        background_rgb=whole["annotations/background_rgb"], background_depth_m=whole["annotations/background_depth"],
        keypoints_2d=whole["annotations/keypoints_2d"], keypoints_3d=whole["annotations/keypoints_3d"],
        keypoint_visible=whole["annotations/keypoint_visible"], hand_valid=whole["annotations/hand_valid"],
        T_world_camera=whole["annotations/camera_pose"], target_point=end.target_point,
        keypoint_surface_offset_m=end.keypoint_surface_offset_m, progress=end.progress,
        object_poses=end.object_poses, extra=end.extra,
    )


def iter_clip(action: str, index: int, settings: SynthSettings, chunk_frames: int = 8):
    """Script, render and annotate one clip chunk by chunk: the same clip as `generate_clip`,
    byte for byte, holding only ``chunk_frames`` frames of images at a time.

    Yields:
        A `ClipChunk` per ``chunk_frames`` frames, in order, then one `ClipEnd`.

    Raises:
        KeyError: an unknown action (the message lists the known ones).
    """
    if action not in ACTIONS:
        raise KeyError(f"unknown synthetic action {action!r}; known: {', '.join(ACTIONS)}")
    pb = pybullet()
    W, H = settings.width_height
    T_frames = settings.frames
    n_chunk = max(1, int(chunk_frames))
    camera = egocentric_camera(W, H)
    rng = _rng(settings, action, index)
    side = settings.hand
    sign = 1.0 if side == "right" else -1.0
    shape = sample_hand_shape(rng, side)
    lighting = sample_lighting(rng)
    offsets = shape.surface_offset_m
    with quiet_fds():
        client = pb.connect(pb.DIRECT)
    try:
        b = Builder(client, sign)
        # TinyRenderer draws bodies in creation order and skips fragments behind what it has
        # already drawn, so near things first: hand, props, then the room behind them.
        hand = HandBody(client, shape)
        act: Action = ACTIONS[action](rng, shape)
        act.build(b)
        room = build_room(b, rng)
        head = HeadMotion(rng, act.focus())
        # where the elbow hangs: beside and below the head, about hand height
        shoulder_offset = np.array([rng.uniform(0.12, 0.2), rng.uniform(-0.1, 0.0), -rng.uniform(0.40, 0.50)])
        l_fore = 0.26 * shape.scale
        light = lighting if sign > 0 else lighting.mirrored()
        render_kw = light.render_kwargs()

        progress: dict[str, list[float]] = {}
        poses: dict[str, list[np.ndarray]] = {}
        hand_ids = np.array(hand.body_ids)
        for a in range(0, T_frames, n_chunk):
            n = min(n_chunk, T_frames - a)
            rgb = np.zeros((n, H, W, 3), np.uint8)
            bg_rgb = np.zeros_like(rgb)
            depth = np.zeros((n, H, W), np.float32)
            bg_depth = np.zeros_like(depth)
            mask = np.zeros((n, H, W), bool)
            kp_world = np.zeros((n, NUM_KEYPOINTS, 3))
            T_wc = np.zeros((n, 4, 4))
            for i, t in enumerate(range(a, a + n)):
                u = t / (T_frames - 1)
                st = act.state(u)
                for body, T in st.poses:
                    b.place(body, T)
                    name = act.prop_names.get(body, f"body{body}")
                    poses.setdefault(name, []).append(T if sign > 0 else mirror_pose(T))
                for k, v in st.progress.items():
                    progress.setdefault(k, []).append(v)
                wrist = st.T_world_hand[:3, 3]
                elbow = _elbow(st.T_world_hand, head.eye0 + shoulder_offset, l_fore)
                T_cam = head.pose(t / settings.fps, wrist)
                T_hand = st.T_world_hand
                if sign < 0:
                    T_hand, elbow = mirror_pose(T_hand, M_HAND), M_WORLD @ elbow
                    T_cam = mirror_pose(T_cam, np.diag([-1.0, 1.0, 1.0]))
                kp_world[i] = hand.set_pose(st.angles, T_hand, elbow)
                T_wc[i] = T_cam
                rgb[i], depth[i], seg = render(client, camera, T_cam, **render_kw)
                mask[i] = np.isin(seg, hand_ids)
                hand.hide()
                bg_rgb[i], bg_depth[i] = render_background(
                    client, camera, T_cam, rgb[i], depth[i], mask[i], render_kw, exact=settings.exact_background
                )
                if settings.lens_blur_px > 0:  # after the background is put together from the frame
                    rgb[i], bg_rgb[i] = lens_blur(rgb[i], settings.lens_blur_px), lens_blur(bg_rgb[i], settings.lens_blur_px)
            # the annotations of each frame depend on that frame alone
            T_cw = np.linalg.inv(T_wc)
            kp_cam = np.einsum("tij,tkj->tki", T_cw[:, :3, :3], kp_world) + T_cw[:, None, :3, 3]
            kp_2d = camera.project(kp_cam)
            visible, in_view = keypoint_visibility(kp_2d, kp_cam, depth, mask, offsets, camera.near_m)
            hand_valid = (in_view.sum(axis=1) >= MIN_KEYPOINTS_IN_VIEW) & mask.any(axis=(1, 2))
            yield ClipChunk(a, {
                "source/rgb": rgb,
                "annotations/mask": mask,
                "annotations/depth": depth,
                "annotations/background_rgb": bg_rgb,
                "annotations/background_depth": bg_depth,
                "annotations/keypoints_2d": kp_2d.astype(np.float32),
                "annotations/keypoints_3d": kp_cam.astype(np.float32),
                "annotations/keypoint_visible": visible,
                "annotations/hand_valid": hand_valid,
                "annotations/camera_pose": T_wc,
            })
    finally:
        pb.disconnect(client)

    target = act.target_point if act.target_point is not None else _default_target(act)
    target = np.asarray(target, dtype=np.float64) * (np.diag(M_WORLD) if sign < 0 else 1.0)
    extra = {
        "generator": {
            "version": GENERATOR_VERSION,
            "settings": settings.model_dump(mode="json"),
            "action": action,
            "index": index,
        },
        "renderer": "TinyRenderer",
        "dominant_hand": side,
        "hand_shape": {
            "scale": shape.scale,
            "skin_rgb": list(shape.skin_rgb),
            "sleeve_rgb": list(shape.sleeve_rgb),
            "cuff_m": shape.cuff_m,
        },
        "keypoint_surface_offset_m": offsets.round(6).tolist(),
        "room": room,
        "props": _jsonable(act.props),
        "lighting": {k: (list(v) if isinstance(v, tuple) else v) for k, v in light.__dict__.items()},
        "target_point_kind": TARGET_KIND[action],
    }
    yield ClipEnd(
        clip_id=clip_id(action, index, settings),
        action=action,
        hand=side,
        fps=float(settings.fps),
        K=camera.K.copy(),
        size=(W, H),
        target_point=target,
        keypoint_surface_offset_m=offsets,
        progress={k: np.asarray(v, dtype=np.float64) for k, v in progress.items()},
        object_poses={k: np.stack(v) for k, v in poses.items()},
        extra=extra,
    )


TARGET_KIND = {
    "open": "handle at the end",
    "close": "handle at the end",
    "pour": "vessel centre",
    "cut": "cut point on the board",
    "place": "target spot",
}


def _default_target(act: Action) -> np.ndarray:
    """The handle's bar at the end of the motion (open, close), right-handed layout."""
    return act.handle(1.0)[1]


def _jsonable(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, (np.floating, float)):
            out[k] = round(float(v), 6)
        elif isinstance(v, (np.integer, int)):
            out[k] = int(v)
        else:
            out[k] = v
    return out


def keypoint_visibility(
    keypoints_2d: np.ndarray,
    keypoints_cam: np.ndarray,
    depth_m: np.ndarray,
    mask: np.ndarray,
    surface_offset_m: np.ndarray,
    near_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Which keypoints are in the image and which of those are seen.

    A keypoint is visible when its pixel (rounded) is inside the image, in front of the near
    plane, on the hand in the mask, and the rendered depth there is at most 1 cm nearer than
    the keypoint (its depth beneath the skin where that is more) and no farther than 3 mm
    behind it: nothing else (another finger, an object, the sleeve) is in front of it.

    Args:
        keypoints_2d: (T, 21, 2) pixels. keypoints_cam: (T, 21, 3) metres, camera frame.
        depth_m: (T, H, W) rendered depth. mask: (T, H, W) hand pixels.
        surface_offset_m: (21,) depth of each keypoint beneath the skin, metres.
        near_m: the camera's near plane.

    Returns:
        visible (T, 21) bool, in_view (T, 21) bool.
    """
    T, H, W = depth_m.shape
    uv = np.rint(keypoints_2d).astype(np.int64)
    z = keypoints_cam[..., 2]
    in_view = (uv[..., 0] >= 0) & (uv[..., 0] < W) & (uv[..., 1] >= 0) & (uv[..., 1] < H) & (z > near_m)
    u = np.clip(uv[..., 0], 0, W - 1)
    v = np.clip(uv[..., 1], 0, H - 1)
    t = np.arange(T)[:, None]
    d = depth_m[t, v, u]
    on_hand = mask[t, v, u]
    near_ok = d >= z - np.maximum(VISIBLE_DEPTH_M, surface_offset_m[None])
    far_ok = d <= z + VISIBLE_FAR_MARGIN_M
    return in_view & on_hand & near_ok & far_ok, in_view


def write_clip(dataset, clip: SyntheticClip):
    """Store one clip (attributes, then every array) in a `Dataset`; returns the Clip."""
    from embodiswap.storage.dataset import ClipAttrs, content_hash

    arrays = clip.arrays()
    attrs = ClipAttrs(
        source="synthetic",
        action=clip.action,
        hand=clip.hand,
        fps=clip.fps,
        K=clip.K.tolist(),
        size=clip.size,
        num_frames=clip.num_frames,
        content_hash=content_hash(arrays[n] for n in ARRAY_NAMES),
        extra=clip.extra,
    )
    out = dataset.create_clip(clip.clip_id, attrs)
    for name in ARRAY_NAMES:
        out.write_array(name, arrays[name])
    return out


def _already_written(dataset, cid: str, settings: SynthSettings, action: str, index: int) -> bool:
    if not dataset.has_clip(cid):
        return False
    clip = dataset.clip(cid)
    gen = clip.attrs.get("extra", {}).get("generator", {})
    want = {"version": GENERATOR_VERSION, "settings": settings.model_dump(mode="json"), "action": action, "index": index}
    return gen == want and all(clip.has_array(n) for n in ARRAY_NAMES)


@dataclass(frozen=True)
class WrittenClip:
    """One row of the `write_clips` summary."""

    clip_id: str
    action: str
    frames: int
    hand_valid_frames: int
    visible_keypoints: float
    seconds: float
    skipped: bool


def write_clips(dataset, settings: SynthSettings, progress: bool = True, force: bool = False) -> list[str]:
    """Generate every clip of `settings` into `dataset` (new or existing).

    A clip already written by the same generator with the same settings is kept as it is
    (so an interrupted run resumes) unless `force`.

    Args:
        dataset: an `embodiswap.storage.dataset.Dataset` opened for writing.
        settings: what to make.
        progress: show a rich progress bar.
        force: regenerate clips that are already there.

    Returns:
        The clip ids, in order (action by action).
    """
    return [row.clip_id for row in write_clips_report(dataset, settings, progress=progress, force=force)]


def write_clips_report(dataset, settings: SynthSettings, progress: bool = True, force: bool = False) -> list[WrittenClip]:
    """`write_clips`, returning a summary row per clip (for the command's table)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    jobs = [(a, i) for a in settings.actions for i in range(settings.clips)]
    rows: list[WrittenClip] = []
    bar = Progress(
        TextColumn("[bold]synth[/] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        disable=not progress,
    )
    with bar:
        task = bar.add_task("", total=len(jobs))
        for action, index in jobs:
            cid = clip_id(action, index, settings)
            bar.update(task, description=cid)
            t0 = time.perf_counter()
            if not force and _already_written(dataset, cid, settings, action, index):
                c = dataset.clip(cid)
                valid = c.read_array("annotations/hand_valid")
                vis = c.read_array("annotations/keypoint_visible")
                rows.append(WrittenClip(cid, action, len(valid), int(valid.sum()), float(vis.mean()), 0.0, True))
            else:
                clip = generate_clip(action, index, settings)
                write_clip(dataset, clip)
                rows.append(
                    WrittenClip(
                        cid,
                        action,
                        clip.num_frames,
                        int(clip.hand_valid.sum()),
                        float(clip.keypoint_visible.mean()),
                        time.perf_counter() - t0,
                        False,
                    )
                )
            bar.advance(task)
    return rows
