"""A procedural human hand: shape, finger poses and forward kinematics (pure numpy).

The hand has 21 keypoints in the MANO/OpenPose order of PAPER.md section 2 (0 wrist; 1-4 thumb
CMC, MCP, IP, tip; 5-8 index; 9-12 middle; 13-16 ring; 17-20 pinky), defined once with their
names and bones in `embodiswap.robots.geometry`.

Hand frame (`T_world_hand` is its pose; origin at the wrist keypoint):
x points from the wrist to the middle knuckle (distal), z out of the back of the hand
(dorsal), y = z cross x. For a right hand y points to the thumb side; a left hand is the
mirror image (the template's y is negated), so the same `T_world_hand` puts a left hand's
thumb on the other side, exactly as a mirror would.

Finger angles are a (5, 4) array, rows thumb, index, middle, ring, pinky:
- thumb: [opposition in 0..1, CMC flexion, MCP flexion, IP flexion] (radians after the first)
- fingers: [abduction, MCP flexion, PIP flexion, DIP flexion] (radians)
Positive flexion curls a finger towards the palm (-z). The PyBullet body that draws this
hand lives in `embodiswap.robots.hand_body`; this module never imports PyBullet.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from embodiswap.robots.geometry import (
    FINGER_BASE,
    FINGER_BONES,
    NUM_KEYPOINTS,
    frame_from_xz,
    rot_y,
    rot_z,
    slerp_rotation,
)

# --- template of an adult right hand, scale 1 (metres), hand length about 0.185 m ---------
# Knuckle (MCP, or thumb CMC) positions in the hand frame.
_BASE_POS = np.array(
    [
        [0.026, 0.021, -0.004],  # thumb CMC, inside the thenar eminence
        [0.092, 0.024, 0.000],  # index MCP
        [0.096, 0.004, 0.000],  # middle MCP
        [0.090, -0.015, -0.001],  # ring MCP
        [0.080, -0.032, -0.004],  # pinky MCP
    ]
)
# Bone lengths: thumb metacarpal/proximal/distal; fingers proximal/middle/distal (to the tip).
_BONE_LEN = np.array(
    [
        [0.042, 0.032, 0.027],
        [0.040, 0.024, 0.020],
        [0.045, 0.028, 0.021],
        [0.042, 0.027, 0.020],
        [0.033, 0.019, 0.018],
    ]
)
# Capsule radii of the three bones of each finger (taper towards the tip), metres.
_BONE_RADIUS = np.array(
    [
        [0.0100, 0.0086, 0.0079],
        [0.0080, 0.0072, 0.0064],
        [0.0082, 0.0074, 0.0066],
        [0.0078, 0.0070, 0.0062],
        [0.0068, 0.0061, 0.0055],
    ]
)
# Resting splay of the fingers about the palm normal (radians, + towards the thumb).
_SPLAY = np.array([0.0, 0.13, 0.0, -0.12, -0.26])
# The fingertip's end sphere is this fraction of the distal bone's radius.
TIP_TAPER = 0.85
# Half-thickness of palm and wrist at the wrist keypoint, and of the palm over the thumb's
# CMC joint (metres, scale 1); robots/hand_body.py lofts the palm with these.
WRIST_HALF_THICKNESS = 0.0115
THENAR_HALF_THICKNESS = 0.0125


# Thumb base frames: at rest the thumb points distal-radial; opposed it swings across the
# palm (towards the middle finger) with its pad facing the finger pads.
_THUMB_REST = frame_from_xz(np.array([0.68, 0.68, -0.28]), np.array([-0.10, 0.45, 0.89]))
_THUMB_OPPOSED = frame_from_xz(np.array([0.70, 0.05, -0.72]), np.array([0.10, 0.95, 0.10]))


@dataclass(frozen=True)
class HandShape:
    """The fixed anatomy and colours of one synthetic hand.

    Attributes:
        side: "right" or "left".
        scale: overall size relative to the adult template (about 0.85 small to 1.08 large).
        length_jitter: (5, 3) per-bone length factors (near 1).
        skin_rgb: skin colour, linear RGB in 0..1.
        sleeve_rgb: sleeve colour, RGB in 0..1.
        cuff_m: distance from the wrist to the sleeve's cuff along the forearm, metres.
    """

    side: str = "right"
    scale: float = 1.0
    length_jitter: np.ndarray = field(default_factory=lambda: np.ones((5, 3)))
    skin_rgb: tuple[float, float, float] = (0.85, 0.64, 0.52)
    sleeve_rgb: tuple[float, float, float] = (0.2, 0.3, 0.6)
    cuff_m: float = 0.09

    def __post_init__(self) -> None:
        if self.side not in ("right", "left"):
            raise ValueError(f"HandShape.side must be 'right' or 'left', got {self.side!r}")

    @property
    def mirror(self) -> float:
        """+1 for a right hand, -1 for a left hand (the sign of the template's y)."""
        return 1.0 if self.side == "right" else -1.0

    @property
    def bone_lengths_m(self) -> np.ndarray:
        """(5, 3) bone lengths, metres."""
        return _BONE_LEN * self.scale * np.asarray(self.length_jitter)

    @property
    def bone_radii_m(self) -> np.ndarray:
        """(5, 3) capsule radii of the bones, metres."""
        return _BONE_RADIUS * self.scale

    @property
    def base_positions_m(self) -> np.ndarray:
        """(5, 3) knuckle positions (thumb CMC, finger MCPs) in the hand frame, metres."""
        p = _BASE_POS * self.scale
        return p * np.array([1.0, self.mirror, 1.0])

    @property
    def surface_offset_m(self) -> np.ndarray:
        """(21,) how far each keypoint lies beneath the skin, metres.

        Keypoints are joint centres, as in MANO, so they sit inside the hand: a finger joint
        lies one capsule radius beneath the skin, the wrist half the wrist's thickness. The
        rendered depth at a visible keypoint is its z minus about this much.
        """
        off = np.zeros(NUM_KEYPOINTS)
        off[0] = WRIST_HALF_THICKNESS * self.scale
        r = self.bone_radii_m
        # each bone tapers into the next, so the sphere at a joint has the next bone's radius
        for f, b in enumerate(FINGER_BASE):
            off[b : b + 3] = r[f]
            off[b + 3] = TIP_TAPER * r[f, 2]
        # the thumb's CMC joint lies inside the thenar eminence, under the palm's back
        off[1] = (THENAR_HALF_THICKNESS - _BASE_POS[0, 2]) * self.scale
        return off


def sample_hand_shape(rng: np.random.Generator, side: str = "right") -> HandShape:
    """A random hand: skin tone, sleeve colour, size, bone proportions and cuff position."""
    skin = SKIN_TONES[rng.integers(len(SKIN_TONES))] * rng.uniform(0.93, 1.05, 3)
    sleeve = SLEEVE_COLOURS[rng.integers(len(SLEEVE_COLOURS))] * rng.uniform(0.85, 1.1, 3)
    return HandShape(
        side=side,
        scale=float(rng.uniform(0.86, 1.07)),
        length_jitter=rng.uniform(0.96, 1.04, (5, 3)),
        skin_rgb=tuple(float(c) for c in np.clip(skin, 0, 1)),
        sleeve_rgb=tuple(float(c) for c in np.clip(sleeve, 0, 1)),
        cuff_m=float(rng.uniform(0.04, 0.14)),
    )


# From light to dark skin, sRGB in 0..1.
SKIN_TONES = np.array(
    [
        [0.96, 0.80, 0.69],
        [0.93, 0.74, 0.62],
        [0.87, 0.66, 0.53],
        [0.78, 0.57, 0.44],
        [0.66, 0.46, 0.34],
        [0.52, 0.35, 0.25],
        [0.38, 0.25, 0.18],
        [0.29, 0.19, 0.14],
    ]
)
SLEEVE_COLOURS = np.array(
    [
        [0.15, 0.20, 0.45],  # navy
        [0.55, 0.10, 0.12],  # burgundy
        [0.20, 0.20, 0.22],  # charcoal
        [0.80, 0.80, 0.78],  # light grey
        [0.15, 0.40, 0.25],  # green
        [0.85, 0.55, 0.15],  # mustard
        [0.35, 0.55, 0.80],  # light blue
        [0.45, 0.30, 0.20],  # brown
    ]
)

# --- finger poses (5, 4): thumb [opposition, cmc, mcp, ip]; fingers [abd, mcp, pip, dip] ----
POSES: dict[str, np.ndarray] = {
    "open": np.array(
        [
            [0.05, 0.05, 0.10, 0.10],
            [0.05, 0.10, 0.12, 0.08],
            [0.00, 0.10, 0.15, 0.08],
            [-0.05, 0.12, 0.15, 0.10],
            [-0.10, 0.15, 0.15, 0.10],
        ]
    ),
    # thumb tip meets the index tip (1.2 cm between the joint centres, the two tips' radii:
    # solved numerically for the template hand); the other fingers loosely curled
    "pinch": np.array(
        [
            [0.71, 0.11, 0.22, 0.26],
            [0.00, 0.91, 0.84, 0.46],
            [0.00, 0.75, 1.00, 0.55],
            [0.00, 0.85, 1.15, 0.60],
            [0.00, 0.95, 1.20, 0.60],
        ]
    ),
    # cylindrical grasp of a handle or cup about 4 cm across
    "power": np.array(
        [
            [0.85, 0.35, 0.45, 0.40],
            [0.00, 0.95, 1.25, 0.80],
            [0.00, 1.00, 1.30, 0.85],
            [0.00, 1.05, 1.30, 0.85],
            [0.00, 1.10, 1.25, 0.80],
        ]
    ),
    # hooked fingers around a bar handle, thumb alongside
    "hook": np.array(
        [
            [0.35, 0.15, 0.25, 0.20],
            [0.05, 0.55, 1.30, 0.90],
            [0.00, 0.55, 1.35, 0.90],
            [-0.05, 0.60, 1.35, 0.90],
            [-0.10, 0.65, 1.30, 0.85],
        ]
    ),
}


def blend_poses(weights: dict[str, float]) -> np.ndarray:
    """A (5, 4) finger pose as a weighted mean of named `POSES` (weights need not sum to 1)."""
    total = sum(weights.values())
    if total <= 0:
        raise ValueError(f"blend_poses needs a positive weight; got {weights}")
    unknown = set(weights) - set(POSES)
    if unknown:
        raise KeyError(f"unknown hand pose(s) {sorted(unknown)}; known: {sorted(POSES)}")
    return sum(w * POSES[name] for name, w in weights.items()) / total


def hand_chain(shape: HandShape, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics of one hand in its own frame, with the frame of every bone.

    Args:
        shape: the hand's anatomy.
        angles: (5, 4) finger angles (see the module docstring).

    Returns:
        keypoints (21, 3) in the hand frame, metres; bone rotations (15, 3, 3) in `FINGER_BONES`
        order, each with x along the bone and z on its back (nail side).
    """
    angles = np.asarray(angles, dtype=np.float64).reshape(5, 4)
    m = np.diag([1.0, shape.mirror, 1.0])
    lengths, base = shape.bone_lengths_m, shape.base_positions_m
    kp = np.zeros((NUM_KEYPOINTS, 3))
    frames = np.zeros((len(FINGER_BONES), 3, 3))
    for f, b in enumerate(FINGER_BASE):
        a = angles[f]
        if f == 0:
            R = slerp_rotation(_THUMB_REST, _THUMB_OPPOSED, float(np.clip(a[0], 0.0, 1.0))) @ rot_y(a[1])
        else:
            R = rot_z(_SPLAY[f] + a[0]) @ rot_y(a[1])
        # Mirror the right-hand chain into a left one: M R M keeps it a rotation, and
        # M rot_y(a) M = rot_y(a), so the flexions below need no change.
        R = m @ R @ m
        p = base[f].copy()
        kp[b] = p
        for i in range(3):
            frames[3 * f + i] = R
            p = p + R[:, 0] * lengths[f, i]
            kp[b + i + 1] = p
            if i < 2:
                R = R @ rot_y(a[2 + i])
    return kp, frames


def keypoints_hand_frame(shape: HandShape, angles: np.ndarray) -> np.ndarray:
    """Forward kinematics of one hand in its own frame.

    Args:
        shape: the hand's anatomy.
        angles: (5, 4) finger angles (see the module docstring).

    Returns:
        (21, 3) keypoints in the hand frame, metres.
    """
    return hand_chain(shape, angles)[0]


def keypoints_world(shape: HandShape, angles: np.ndarray, T_world_hand: np.ndarray) -> np.ndarray:
    """The 21 keypoints in the world frame, metres, for one or many frames.

    Args:
        shape: the hand's anatomy.
        angles: (5, 4) or (T, 5, 4) finger angles.
        T_world_hand: (4, 4) or (T, 4, 4) hand poses.

    Returns:
        (21, 3) or (T, 21, 3) world keypoints, metres.
    """
    angles = np.asarray(angles, dtype=np.float64)
    T = np.asarray(T_world_hand, dtype=np.float64)
    if T.ndim == 2:
        kp = keypoints_hand_frame(shape, angles)
        return kp @ T[:3, :3].T + T[:3, 3]
    angles = np.broadcast_to(angles, (len(T), 5, 4))
    return np.stack([keypoints_world(shape, a, t) for a, t in zip(angles, T)])
