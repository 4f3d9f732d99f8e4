"""What a URDF cannot say: typed settings for one robot (tool, hand-to-tool calibration, gripper, IK).

A built-in robot keeps its spec in `robots/assets/<name>/robot.json`; any other URDF gets the
defaults below (tool link auto-detected, gripper auto-calibrated from the URDF) and the user
may override each field.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator


def _check_T(v) -> list[list[float]]:
    T = np.asarray(v, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"a transform must be 4x4, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError("the rotation part of the transform is not a proper rotation (orthonormal, det +1)")
    if not np.allclose(T[3], [0, 0, 0, 1]):
        raise ValueError("the last row of a transform must be [0, 0, 0, 1]")
    return T.tolist()


IDENTITY = np.eye(4).tolist()


class GripperSpec(BaseModel):
    """How an aperture in metres maps onto gripper joints.

    The curve is piecewise linear: `curve[i] = (aperture_m, [value of joints[0], joints[1], ...])`.
    Mimic joints of the URDF follow their leader and need not be listed. A three-finger gripper
    lists one joint (or several) per finger; all follow the one aperture.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    kind: Literal["two-finger", "three-finger"] = "two-finger"
    """Gripper type; the aperture is the thumb-index distance for both (three-finger: all fingers follow it)."""
    joints: list[str] = Field(default_factory=list)
    """Driven gripper joints (not mimic joints); empty = every movable non-mimic joint off the arm chain."""
    curve: list[tuple[float, list[float]]] = Field(default_factory=list)
    """(aperture_m, joint values) points, any order; empty = calibrated from the URDF by forward kinematics."""

    @field_validator("curve")
    @classmethod
    def _sorted(cls, v):
        return sorted(((float(a), [float(x) for x in q]) for a, q in v), key=lambda p: p[0])

    @property
    def aperture_range_m(self) -> tuple[float, float]:
        """(smallest, largest) aperture of the curve, metres."""
        if not self.curve:
            raise ValueError("gripper curve is empty (not calibrated yet)")
        return self.curve[0][0], self.curve[-1][0]

    def joint_values(self, aperture_m: np.ndarray | float) -> np.ndarray:
        """Joint values (..., len(joints)) for apertures (...), metres, clamped to the curve's range."""
        a = np.asarray(aperture_m, dtype=np.float64)
        xs = np.array([p[0] for p in self.curve])
        ys = np.array([p[1] for p in self.curve], dtype=np.float64).reshape(len(self.curve), -1)  # (P, G)
        a = np.clip(a, xs[0], xs[-1])
        if ys.shape[1] == 0:
            return np.zeros(a.shape + (0,))
        return np.stack([np.interp(a, xs, ys[:, g]) for g in range(ys.shape[1])], axis=-1)


class IKSettings(BaseModel):
    """Inverse kinematics bounds and effort."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    max_position_error_m: float = 1e-3
    """A frame whose tool position misses its target by more than this is invalid."""
    max_orientation_error_deg: float = 0.6
    """A frame whose tool orientation misses its target by more than this (geodesic angle) is invalid."""
    orientation_weight: float = Field(1.0, gt=0.0, le=1.0)
    """Weight of the orientation error (per rad) against the position error (per m) in the damped
    least-squares polish. 1 for an arm of 6 or more joints, which meets both; an arm of fewer
    joints cannot take every orientation at a position, and a small weight (`UNDERACTUATED_IK`)
    makes it reach the position and turn as near the hand's orientation as it can."""
    max_joint_step_rad: float = 0.35
    """Largest joint change between consecutive valid frames (rad, or m for prismatic joints); a larger jump is a flip: invalid."""
    restarts: int = 32
    """Random initial configurations per pose in the batched (pytorch-kinematics) solve."""
    batch_iterations: int = 80
    """Iterations of the batched solve."""
    tracking_iterations: int = 30
    """PyBullet IK iterations per tracked frame (seeded from the previous frame). Measured on a
    UR10: 20 iterations 0.6 ms, 50 1.4 ms, 200 4.4 ms a frame, all with a 0.01 mm median error;
    the rare frame still over the bound is polished by `refine_iterations`."""
    refine_iterations: int = 30
    """Damped least-squares steps that polish a tracked frame to the error bounds."""
    seed: int = 0
    """Seed of the random restarts (results are deterministic)."""

    @property
    def max_orientation_error_rad(self) -> float:
        """`max_orientation_error_deg` in radians."""
        return float(np.deg2rad(self.max_orientation_error_deg))


UNDERACTUATED_IK = {"orientation_weight": 0.02, "max_orientation_error_deg": 25.0}
"""IK settings `load_robot` gives an arm of fewer than 6 joints whose spec sets none: it reaches
the hand's position (the same 1 mm bound) and is valid within 25 degrees of its orientation (a
5-joint arm such as the SO-100/SO-101 cannot turn its approach out of the plane of its base's pan;
placed at the shoulder, like a human arm, the hand mostly points along that plane)."""


class PlacementSettings(BaseModel):
    """Where to put the robot base for a clip (see `embodiswap.robots.placement`)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    T_world_base: list[list[float]] | None = None
    """A fixed base pose (4x4, world frame) chosen by the user; skips the search."""
    behind_m: float = 0.25
    """How far behind the camera (against its forward direction) the base is first put."""
    below_m: float = 0.55
    """How far below the camera (world down) the base is first put."""
    side_m: float = 0.25
    """How far towards the acting hand's side (camera right for a right hand) the base is first put."""
    camera_clearance_m: float = 0.3
    """The arm's joints should stay at least this far from the camera (start configuration choice)."""
    margin_m: float = 0.05
    """Wanted reachability margin: every target this far inside the workspace boundary."""
    search_radius_m: float = 0.5
    """Largest distance the search moves the base from the human-like start position."""
    world_up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """World up direction (the base's z axis is set along it)."""

    @field_validator("T_world_base")
    @classmethod
    def _T(cls, v):
        return None if v is None else _check_T(v)


class RobotSpec(BaseModel):
    """Everything about a robot that its URDF does not say."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str | None = None
    """Display name (default: the URDF's robot name)."""
    urdf: str | None = None
    """URDF path, relative to the spec file, or `pybullet_data:REL/PATH` (built-in robots only)."""
    package_paths: list[str] = Field(default_factory=list)
    """Folders searched for `package://NAME/` meshes, besides the folders above the URDF (in a spec
    file, relative to the file)."""
    base_link: str | None = None
    """Root of the arm chain (default: the URDF's root link)."""
    tool_link: str | None = None
    """The link the hand pose drives (default: auto-detected, the end of the longest movable chain)."""
    T_tool_hand: list[list[float]] = Field(default_factory=lambda: [r[:] for r in IDENTITY])
    """Pose of the paper's hand frame (x thumb base to finger bases, z palm normal, origin palm
    centre) in the tool frame, 4x4. Not given: `load_robot` reads one off the gripper's meshes
    (`robots.robot.auto_T_tool_hand`), or keeps identity (the tool frame is the hand frame) for an
    arm without gripper joints."""
    gripper: GripperSpec = Field(default_factory=GripperSpec)
    """Aperture-to-joints map."""
    ik: IKSettings = Field(default_factory=IKSettings)
    """IK bounds and effort."""
    placement: PlacementSettings = Field(default_factory=PlacementSettings)
    """Base placement."""

    @field_validator("T_tool_hand")
    @classmethod
    def _T(cls, v):
        return _check_T(v)
