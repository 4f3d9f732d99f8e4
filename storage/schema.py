"""The known arrays of a clip: name, dtype, shape, units, and the rule that checks them.

Shapes are written with symbols: ``T`` is the clip's frame count (``ClipAttrs.num_frames``),
``H`` and ``W`` its image size (``ClipAttrs.size`` is ``(W, H)``), ``J`` any joint count that
stays the same over the clip. `Clip.write_array` checks every known name against this table
before it touches the store; a name not listed here is stored without checks.

The table is the layout of DESIGN.md ("The Zarr dataset") plus the ground truth the synthetic
source writes under ``annotations/``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SYMBOLS = ("T", "H", "W", "J")


@dataclass(frozen=True)
class ArrayFamily:
    """The rule for one known array name.

    Attributes:
        name: array path inside the clip group, ``"group/array"``.
        dtypes: accepted dtypes; the first is the one to write when in doubt.
        shape: dimensions, ints or symbols from `SYMBOLS`.
        description: what it holds, with units and frame.
        finite: every value must be finite (no NaN or inf).
        non_negative: every finite value must be >= 0 (NaN is allowed where ``finite`` is False).
    """

    name: str
    dtypes: tuple[str, ...]
    shape: tuple[int | str, ...]
    description: str
    finite: bool = False
    non_negative: bool = False

    @property
    def shape_text(self) -> str:
        """The shape as written in DESIGN.md, e.g. ``(T,21,2)``."""
        return "(" + ",".join(str(d) for d in self.shape) + ("," if len(self.shape) == 1 else "") + ")"


def _f(name, dtypes, shape, description, **rules) -> ArrayFamily:
    return ArrayFamily(name, tuple(dtypes.split("|")), tuple(shape), description, **rules)


_RGB, _MASK, _DEPTH = ("T", "H", "W", 3), ("T", "H", "W"), ("T", "H", "W")
_POSE = ("T", 4, 4)

FAMILIES: dict[str, ArrayFamily] = {
    f.name: f
    for f in [
        _f("source/rgb", "uint8", _RGB, "input video frames, RGB"),
        # ground truth written by clip sources that have it (the synthetic source has all of it)
        _f("annotations/mask", "bool", _MASK, "body (hand and arm) mask"),
        _f("annotations/keypoints_2d", "float32", ("T", 21, 2), "21 hand keypoints, pixels (x, y), MANO/OpenPose order"),
        _f("annotations/keypoints_3d", "float32", ("T", 21, 3), "21 hand keypoints, metres, camera frame"),
        _f("annotations/keypoint_visible", "bool", ("T", 21), "keypoint in view and not occluded"),
        _f("annotations/hand_valid", "bool", ("T",), "the hand is present in the frame"),
        _f("annotations/camera_pose", "float64", _POSE, "T_world_camera: camera pose in world", finite=True),
        _f("annotations/depth", "float32", _DEPTH, "metric depth, metres (z along the optical axis)", non_negative=True),
        _f("annotations/background_rgb", "uint8", _RGB, "the same frames without the hand and arm, RGB"),
        _f("annotations/background_depth", "float32", _DEPTH, "depth of the hand-free scene, metres", non_negative=True),
        _f("annotations/target_point", "float64", (3,), "the action's target point, metres, world frame", finite=True),
        # pipeline steps
        _f("segment/mask", "bool", _MASK, "estimated body mask: the whole actor (both hands and forearms)"),
        _f("segment/dominant_mask", "bool", _MASK, "the part of the body mask the robot replaces (the dominant hand and forearm)"),
        _f("hands/keypoints_2d", "float32", ("T", 21, 2), "estimated 21 keypoints, pixels (x, y)"),
        _f("hands/keypoints_3d", "float32", ("T", 21, 3), "estimated 21 keypoints, metres, camera frame"),
        _f("hands/valid", "bool", ("T",), "a hand was found in the frame"),
        _f("hands/other_keypoints_2d", "float32", ("T", 21, 2), "the non-dominant hand's 21 keypoints, pixels (x, y)"),
        _f("hands/other_valid", "bool", ("T",), "the non-dominant hand was found in the frame"),
        _f("hands/camera_pose", "float64", _POSE, "T_world_camera from the hands backend (identity when it has none)"),
        _f("camera/pose", "float64", _POSE, "estimated T_world_camera: camera pose in world (the camera step)", finite=True),
        _f("camera/tracked", "bool", ("T",), "the camera's motion into this frame was measured (else held)"),
        _f("depth/metric", "float32", _DEPTH, "estimated metric depth, metres", non_negative=True),
        _f("depth/hand", "float32", ("T", 21), "the depth backend's depth of the frame as seen at the dominant hand's keypoints, metres (NaN: not measured)"),
        _f("inpaint/rgb", "uint8", _RGB, "frames with the body removed, RGB"),
        _f("retarget/gripper_pose", "float64", _POSE, "T_camera_gripper: gripper pose in the camera frame"),
        _f("retarget/aperture", "float32", ("T",), "gripper opening, metres"),
        _f("retarget/hand_scale", "float32", ("T",), "the factor the hand's 3D keypoints were moved by along their rays to the measured depth (1: not moved)"),
        _f("retarget/keypoints_3d", "float32", ("T", 21, 3), "the hand's 3D keypoints the gripper pose was made from, metres, camera frame (at the measured depth and tilt; NaN: no pose)"),
        _f("ik/joints", "float64", ("T", "J"), "robot joint positions, radians or metres per joint type"),
        _f("ik/error", "float64|float32", ("T", 2), "IK residual: position (metres), rotation (radians)"),
        _f("ik/valid", "bool", ("T",), "IK reached the gripper pose within bounds"),
        _f("render/rgb", "uint8", _RGB, "the robot rendered from the clip's camera, RGB"),
        _f("render/depth", "float32", _DEPTH, "depth of the rendered robot, metres (inf or 0 off the robot)"),
        _f("render/mask", "bool", _MASK, "pixels covered by the rendered robot"),
        _f("composite/rgb", "uint8", _RGB, "the robot composited over the inpainted frame, RGB"),
        _f("labels/relative_pose", "float32", ("T", 9), "future-relative gripper pose: translation (3) + 6D rotation (6)"),
        _f("labels/proprio", "float32|float64", _POSE, "current gripper pose (proprioception), camera frame"),
        _f("labels/location", "float32|float64", ("T", 3), "action location input, metres"),
        _f("labels/start", "float32", ("T", 3), "where the action began (the gripper at the first labelled frame), camera frame, metres"),
        _f("labels/valid", "bool", ("T",), "the frame has a valid label"),
    ]
}


def family(name: str) -> ArrayFamily | None:
    """The rule for a known array name, or None for a name the table does not know."""
    return FAMILIES.get(name)


def check_array(name: str, data: np.ndarray, *, num_frames: int, size_wh: tuple[int, int]) -> str | None:
    """Why ``data`` cannot be stored under ``name`` in a clip, or None when it can.

    Args:
        name: array path inside the clip, e.g. ``"hands/keypoints_2d"``.
        data: the whole array, time first.
        num_frames: the clip's frame count T.
        size_wh: the clip's image size (W, H) in pixels.

    Returns:
        None, or one sentence naming the array, what is wrong and what was expected.
    """
    fam = FAMILIES.get(name)
    if fam is None:
        return None
    want = f"{fam.shape_text} {'|'.join(fam.dtypes)} ({fam.description})"
    if data.dtype.name not in fam.dtypes:
        return f"{name} must be {want}; got dtype {data.dtype}: convert it with .astype(np.{fam.dtypes[0]})"
    dims = {"T": num_frames, "W": size_wh[0], "H": size_wh[1]}
    expected = tuple(dims.get(d, d) if isinstance(d, str) else d for d in fam.shape)
    ok = len(data.shape) == len(expected) and all(
        e == "J" or e == got for e, got in zip(expected, data.shape)
    )
    if not ok:
        concrete = "(" + ",".join(str(e) for e in expected) + ")"
        return f"{name} must be {want} = {concrete} for this clip (T={num_frames}, W={size_wh[0]}, H={size_wh[1]}); got shape {data.shape}"
    if data.dtype.kind == "f" and data.size:
        if fam.finite and not np.isfinite(data).all():
            return f"{name} must be finite ({fam.description}); it holds {int((~np.isfinite(data)).sum())} NaN or inf values"
        if fam.non_negative and bool(np.any(data < 0)):  # NaN compares False: allowed
            return f"{name} must be >= 0 ({fam.description}); it holds {int((data < 0).sum())} negative values"
    return None
