"""A robot: a checked URDF plus its spec, with forward kinematics of the arm chain.

The arm chain runs from `base_link` to `tool_link` through movable, non-mimic joints: those are
the J joints that IK solves for and that `joints (T, J)` arrays hold. Every other movable joint
belongs to the gripper and is driven by the aperture (mimic joints follow their leaders).
"""

from __future__ import annotations

import json
import os
import threading
import warnings
from dataclasses import dataclass, field
from collections.abc import Callable
from functools import cache, cached_property, partial
from pathlib import Path

import numpy as np

from embodiswap.robots.spec import UNDERACTUATED_IK, GripperSpec, RobotSpec
from embodiswap.robots.urdf import JointInfo, ResolvedURDF, URDFError, kinematic_xml, resolve_urdf

ASSETS = Path(__file__).resolve().parent / "assets"
# Continuous joints have no limits; sampling and IK use one turn each way.
CONTINUOUS_RANGE = (-2 * np.pi, 2 * np.pi)


def builtin_robots() -> dict[str, Path]:
    """Built-in robot name -> its folder (every `robots/assets/<name>/robot.json`)."""
    return {p.parent.name: p.parent for p in sorted(ASSETS.glob("*/robot.json"))}


def is_spec_file(name_or_path: str | os.PathLike) -> bool:
    """True for a robot spec file (`robot.json`, the format of a built-in robot's folder) given by path."""
    p = Path(name_or_path)
    return p.suffix.lower() == ".json" and p.is_file()


def spec_files(name_or_path: str | os.PathLike) -> list[Path]:
    """The files that define a built-in robot or a spec file's robot (the spec and its URDF), [] for
    anything else (a URDF path, an unknown name)."""
    key = str(name_or_path)
    folder = builtin_robots().get(key)
    spec_path = folder / "robot.json" if folder is not None else Path(key) if is_spec_file(key) else None
    if spec_path is None:
        return []
    try:
        return [spec_path, read_spec_file(spec_path)[1]]
    except (ValueError, OSError):
        return [spec_path]


def read_spec_file(path: str | os.PathLike) -> tuple[RobotSpec, Path]:
    """A robot spec file and the URDF it names (relative to the file, or `pybullet_data:REL/PATH`).

    Raises:
        URDFError: not readable JSON, fields that are not a RobotSpec's, or no `urdf`.
    """
    path = Path(path)
    try:
        spec = RobotSpec.model_validate(json.loads(path.read_text()))
    except (OSError, ValueError) as e:
        errors = getattr(e, "errors", None)  # pydantic's: one line per field
        problem = "; ".join(f"{'.'.join(map(str, err['loc']))}: {err['msg']}" for err in errors()[:4]) if callable(errors) \
            else (str(e).splitlines() or [type(e).__name__])[0]
        raise URDFError(path, f"not a robot spec ({problem})",
                        "give a JSON file with the fields of a built-in robot's robot.json (see robots/assets/*/robot.json)") from None
    if spec.urdf is None:
        raise URDFError(path, "the robot spec has no 'urdf' field", "add the URDF path (relative to the spec file) to it")
    if spec.package_paths:  # relative to the spec file, as its urdf is
        spec = spec.model_copy(update={"package_paths": [str(path.parent / d) for d in spec.package_paths]})
    if spec.urdf.startswith("pybullet_data:"):
        import pybullet_data

        urdf = Path(pybullet_data.getDataPath()) / spec.urdf.split(":", 1)[1]
    else:
        urdf = path.parent / spec.urdf
    return spec, urdf


def _builtin_spec(name: str) -> tuple[RobotSpec, Path]:
    return read_spec_file(builtin_robots()[name] / "robot.json")


def _subtree_depth(urdf: ResolvedURDF, link: str, count_mimic: bool) -> int:
    """Most movable joints on any path from `link` down to a leaf."""
    best = 0
    for j in urdf.child_joints(link):
        step = int(j.movable and (count_mimic or j.mimic is None))
        best = max(best, step + _subtree_depth(urdf, j.child, count_mimic))
    return best


AUTO_CALIBRATION = "2"
"""Version of what `load_robot` reads off a URDF that its spec does not give (the tool link, the
hand-to-tool transform, the gripper curve): part of a URDF's or a spec file's identity
(`tasks.robot_io.robot_identity`), so results made under older rules are recomputed: change it
with the rules. 2: a single moving jaw is the gripper (`jaw_joint`) and the
hand-to-tool transform comes from the gripper's meshes (`auto_T_tool_hand`); 1: identity."""


MIN_ARM_LENGTH_M = 0.25
"""`auto_tool_link`: equally deep branches at least this long (joint offsets summed along the
longest path, `_subtree_length`) are arms (a two-armed robot, a humanoid), not a gripper's
fingers (a few centimetres; an Allegro finger about 0.15 m)."""


def _subtree_length(urdf: ResolvedURDF, link: str) -> float:
    """The longest sum of joint offsets on any path from `link` down to a leaf, metres."""
    return max((j.length_m + _subtree_length(urdf, j.child) for j in urdf.child_joints(link)), default=0.0)


JAW_WORDS = ("gripper", "jaw", "finger", "claw", "grasp", "pinch")
"""Words that name a gripper's moving jaw in a URDF (in the joint's or its child link's name)."""


def jaw_joint(urdf: ResolvedURDF, joint: JointInfo) -> bool:
    """True when `joint` is a single moving jaw: movable, nothing movable below it, and named as a
    gripper part (`JAW_WORDS`, in its own or its child link's name).

    A gripper with one moving jaw against a fixed one (the SO-100/SO-101, the Unitree Z1, many
    low-cost arms) has no pair of symmetric finger branches, so without this the longest chain
    runs into the jaw and the jaw would be driven as the arm's last joint.
    """
    if not joint.movable or _subtree_depth(urdf, joint.child, count_mimic=True) > 0:
        return False
    names = f"{joint.name} {joint.child}".lower()
    return any(w in names for w in JAW_WORDS)


def auto_tool_link(urdf: ResolvedURDF, base_link: str | None = None) -> str:
    """The end of the longest movable chain: where the arm stops and the gripper begins.

    Walk down from the base, always into the child with the most movable joints below it, and
    stop at a link whose two deepest movable branches are equally deep (fingers of a gripper
    are symmetric; the arm against a side branch is not), below which nothing moves, or whose
    only movable joint below is a single moving jaw (`jaw_joint`).
    """
    link = base_link or urdf.root
    while True:
        branches = []
        for j in urdf.child_joints(link):
            depth = int(j.movable) + _subtree_depth(urdf, j.child, count_mimic=True)
            if depth > 0:
                branches.append((depth, j))
        if not branches:
            break
        branches.sort(key=lambda b: -b[0])
        if len(branches) >= 2 and branches[0][0] == branches[1][0]:
            arms = [j for d, j in branches if d == branches[0][0] and j.length_m + _subtree_length(urdf, j.child) >= MIN_ARM_LENGTH_M]
            if len(arms) >= 2:  # not a gripper's fingers: two arms (or legs)
                ends = []
                for j in arms:
                    try:
                        ends.append(auto_tool_link(urdf, j.child))
                    except URDFError:  # arms on arms: name the branch
                        ends.append(j.child)
                raise URDFError(urdf.source, f"several limbs (arms or legs) branch at {link!r} ({', '.join(j.name for j in arms)}: "
                                f"{branches[0][0]} movable joints each), so which one is the arm to drive is not clear",
                                f"name the arm's hand link, e.g. {' or '.join(repr(e) for e in ends)}, as \"tool_link\" in a "
                                "robot.json beside the URDF (with \"urdf\" naming it; `embodiswap robots check --tool-link` "
                                "tries one first)")
            break
        if branches[0][0] == 1 and jaw_joint(urdf, branches[0][1]) and \
                any(j.movable and j.mimic is None for j in urdf.path_to(link)):
            break  # the jaw belongs to the gripper; the arm ends where it hinges
        link = branches[0][1].child
    path = [j for j in urdf.path_to(link) if j.movable and j.mimic is None]
    if not path:
        raise URDFError(urdf.source, "no movable joint between the root and any link: nothing for IK to move",
                        "give a URDF of an arm (revolute/prismatic joints), or pass --tool-link")
    # The gripper's base, not a point between the fingertips: a URDF rarely has a TCP link, and
    # where it has one (or the hand frame sits elsewhere) the spec or --tool-link names it.
    return link


_CHAIN_LOCK = threading.Lock()
"""Serialises building kinematic chains (`Robot.chain`) between threads."""


@dataclass
class Robot:
    """A loaded robot. Build with `load_robot`.

    Attributes:
        spec: its settings (with the tool link and gripper curve filled in).
        urdf: the resolved URDF.
        base_link: root of the arm chain.
        tool_link: the link IK drives.
        arm_joints: the J joints of the chain, base to tool.
        gripper_joints: driven gripper joints (spec.gripper.joints).
    """

    spec: RobotSpec
    urdf: ResolvedURDF
    base_link: str
    tool_link: str
    arm_joints: list[JointInfo]
    gripper_joints: list[str]
    hand_calibration: dict = field(default_factory=lambda: {"source": "spec"})
    """Where `T_tool_hand` came from: {"source": "spec"} (the robot's spec, or identity), or
    {"source": "auto", ...} with what `auto_T_tool_hand` read from the gripper's meshes."""
    _chain: object = field(default=None, repr=False)

    def __getstate__(self) -> dict:
        # A Robot crosses process boundaries (process pools, Dask): drop the per-process
        # PyBullet client and torch chain; they are rebuilt on first use.
        state = {k: v for k, v in self.__dict__.items() if k not in ("_ik_solver",)}
        state["_chain"] = None
        return state

    @property
    def name(self) -> str:
        """Display name."""
        return self.spec.name or self.urdf.name

    @property
    def dof(self) -> int:
        """J, the number of arm joints."""
        return len(self.arm_joints)

    @property
    def joint_names(self) -> list[str]:
        """Names of the J arm joints, base to tool."""
        return [j.name for j in self.arm_joints]

    @cached_property
    def joint_limits(self) -> np.ndarray:
        """(J, 2) lower and upper limits (rad or m); continuous joints get one turn each way."""
        lim = np.array([[j.lower, j.upper] for j in self.arm_joints], dtype=np.float64)
        lim[~np.isfinite(lim[:, 0]), 0] = CONTINUOUS_RANGE[0]
        lim[~np.isfinite(lim[:, 1]), 1] = CONTINUOUS_RANGE[1]
        return lim

    @cached_property
    def T_root_base(self) -> np.ndarray:
        """(4, 4) pose of `base_link` in the URDF root link (identity when they are the same link)."""
        if self.base_link == self.urdf.root:
            return np.eye(4)
        if any(j.movable for j in self.urdf.path_to(self.base_link)):
            raise URDFError(self.urdf.source, f"base link {self.base_link!r} sits below a movable joint",
                            "choose a base link connected to the root by fixed joints")
        import yourdfpy

        model = yourdfpy.URDF.load(str(self.urdf.path), load_meshes=False, build_collision_scene_graph=False)
        return model.get_transform(self.base_link, self.urdf.root)

    @property
    def T_tool_hand(self) -> np.ndarray:
        """(4, 4) pose of the hand frame in the tool frame."""
        return np.asarray(self.spec.T_tool_hand, dtype=np.float64)

    def tool_from_hand(self, T_x_hand: np.ndarray) -> np.ndarray:
        """Tool poses (..., 4, 4) that put the robot's hand frame on the given hand poses.

        T_x_tool = T_x_hand @ inv(T_tool_hand), in whatever frame x the hand poses are given.
        """
        return np.asarray(T_x_hand, dtype=np.float64) @ np.linalg.inv(self.T_tool_hand)

    @property
    def gripper(self) -> GripperSpec:
        """The calibrated gripper map."""
        return self.spec.gripper

    def gripper_joint_values(self, aperture_m: float) -> dict[str, float]:
        """Values of every gripper joint (driven and mimic) for one aperture, metres."""
        values = dict(zip(self.gripper_joints, self.gripper.joint_values(aperture_m).tolist()))
        for j in self.urdf.joints.values():
            if j.mimic is not None and j.name not in values:
                leader = j.mimic
                if leader in values:
                    values[j.name] = j.multiplier * values[leader] + j.offset
        return values

    @property
    def chain(self):
        """The pytorch-kinematics serial chain base -> tool (float64, CPU); built once, under a
        lock (a warm-up thread may be building it while a step asks for it)."""
        if self._chain is not None:
            return self._chain
        with _CHAIN_LOCK:
            return self._build_chain()

    def _build_chain(self):
        if self._chain is None:
            import pytorch_kinematics as pk
            import torch

            from pytorch_kinematics.urdf_parser_py.xml_reflection import core

            # Its parser reports every tag it does not model (PyBullet's <contact>, ...) on stdout.
            saved, core.on_error = core.on_error, lambda *a, **k: None
            try:
                chain = pk.build_serial_chain_from_urdf(
                    kinematic_xml(self.urdf.path), end_link_name=self.tool_link, root_link_name=self.base_link
                )
            except Exception as e:  # noqa: BLE001 - its parser raises its own types; name the file
                raise URDFError(self.urdf.source, f"pytorch-kinematics cannot read its links and joints ({type(e).__name__}: "
                                f"{str(e).strip().splitlines()[0] if str(e).strip() else e!r})",
                                "check the joints' <origin> and <axis> values are numbers; report the URDF as a bug "
                                "if `embodiswap robots check` passes it otherwise") from e
            finally:
                core.on_error = saved
            chain = chain.to(dtype=torch.float64)
            # Continuous joints come with infinite limits, which turn the solver's limit
            # handling into NaNs; give it the same one-turn range the sampler uses.
            lim = torch.from_numpy(self.joint_limits)
            chain.low, chain.high = lim[:, 0].clone(), lim[:, 1].clone()
            names = chain.get_joint_parameter_names(exclude_fixed=True)
            if list(names) != self.joint_names:
                raise URDFError(self.urdf.source, f"pytorch-kinematics reads the chain joints as {names}, expected {self.joint_names}",
                                "report this URDF as a bug")
            # published last, whole: `chain` reads it without the lock
            self._chain = chain
        return self._chain

    def fk(self, q: np.ndarray) -> np.ndarray:
        """Tool poses in the base frame, T_base_tool (N, 4, 4), for joints q (N, J)."""
        import torch

        q = np.atleast_2d(np.asarray(q, dtype=np.float64))
        with torch.no_grad():
            m = self.chain.forward_kinematics(torch.from_numpy(q)).get_matrix()
        return m.numpy().astype(np.float64)

    def sample_joints(self, n: int, rng: np.random.Generator, shrink: float = 0.0) -> np.ndarray:
        """(n, J) joint configurations uniform inside the limits (pulled in by `shrink` of the range)."""
        lo, hi = self.joint_limits.T
        pad = shrink * (hi - lo) / 2
        return rng.uniform(lo + pad, hi - pad, size=(n, self.dof))


def load_meshes(urdf_path: str | os.PathLike):
    """A yourdfpy model of the URDF with its meshes, and the scene to read shapes from: the visual
    one, or the collision one for a URDF without visual geometry (PyBullet draws its collision
    shapes then, so the calibration and the placement's silhouettes follow what is drawn)."""
    import yourdfpy

    model = yourdfpy.URDF.load(str(urdf_path), load_meshes=True, build_collision_scene_graph=False, load_collision_meshes=False)
    if model.scene.graph.nodes_geometry:
        return model, model.scene
    with warnings.catch_warnings():  # yourdfpy's collision scene calls a trimesh function trimesh deprecates
        warnings.simplefilter("ignore", DeprecationWarning)
        model = yourdfpy.URDF.load(str(urdf_path), load_meshes=True, build_collision_scene_graph=True, load_collision_meshes=True)
    scene = model.collision_scene
    return model, scene if scene is not None and scene.graph.nodes_geometry else model.scene


def visual_hulls(scene, links: set[str] | None = None) -> dict[str, list[np.ndarray]]:
    """Convex-hull vertices (n, 3) of each geometry of `links` (default all) in a yourdfpy scene
    (`load_meshes`), in its link's own frame, per link; links without geometry are left out."""
    parents = scene.graph.transforms.parents
    out: dict[str, list[np.ndarray]] = {}
    for node in scene.graph.nodes_geometry:
        link = parents.get(node)
        if links is not None and link not in links:
            continue
        T_root_geom, geom_name = scene.graph.get(node)
        T_link_geom = np.linalg.inv(scene.graph.get(link)[0]) @ T_root_geom
        v = np.asarray(scene.geometry[geom_name].convex_hull.vertices, dtype=np.float64)
        out.setdefault(link, []).append(v @ T_link_geom[:3, :3].T + T_link_geom[:3, 3])
    return out


def _link_vertices(scene, links: set[str]) -> dict[str, np.ndarray]:
    """`visual_hulls` of `links`, each link's parts in one array."""
    return {k: np.concatenate(v) for k, v in visual_hulls(scene, links).items()}


def _moved_by(urdf: ResolvedURDF, joints: list[str]) -> list[str]:
    """The links (in URDF order) that the gripper `joints`, or mimic joints following them, move."""
    return [lk for lk in urdf.links if any(j.name in joints or j.mimic in joints for j in urdf.path_to(lk))]


def _jaw_gap(urdf: ResolvedURDF, joints: list[str], tool_link: str, cfgs: list[np.ndarray],
             meshes: Callable[[], tuple] | None = None) -> np.ndarray | None:
    """(S,) opening of a single moving jaw at each of the joint configurations `cfgs`, from its
    meshes: the jaw point that travels farthest over the sweep (its tip), measured from where it
    is at the sweep's closed end, the configuration where the tip comes nearest to the gripper's
    fixed parts (the links under `tool_link` that the gripper joints do not move). None without
    readable meshes. `meshes`: the URDF's `load_meshes`, if the caller has it."""
    try:
        model, scene = meshes() if meshes is not None else load_meshes(urdf.path)
    except (OSError, ValueError):
        return None
    below = {lk for lk in urdf.links if lk == tool_link or tool_link in {j.child for j in urdf.path_to(lk)}}
    moved = below & set(_moved_by(urdf, joints))
    try:
        verts = _link_vertices(scene, below)
    except (ValueError, KeyError, AttributeError):
        return None
    if not any(lk in verts for lk in moved):
        return None
    tips, fixed = [], None
    for cfg in cfgs:
        model.update_cfg(cfg)
        pos = [verts[lk] @ T[:3, :3].T + T[:3, 3] for lk in sorted(moved & set(verts))
               for T in [model.get_transform(lk, tool_link)]]
        tips.append(np.concatenate(pos))
        if fixed is None:
            fixed = [verts[lk] @ T[:3, :3].T + T[:3, 3] for lk in sorted(set(verts) - moved)
                     for T in [model.get_transform(lk, tool_link)]]
    P = np.stack(tips)  # (S, N, 3)
    tip = int(np.argmax(np.linalg.norm(P - P[:1], axis=-1).max(axis=0)))
    path = P[:, tip]
    if fixed:
        F = np.concatenate(fixed)
        closed = int(np.argmin([np.linalg.norm(F - p, axis=1).min() for p in path]))
    else:
        closed = 0
    return np.linalg.norm(path - path[closed], axis=1)


def _calibrate_gripper(urdf: ResolvedURDF, joints: list[str], kind: str, tool_link: str | None = None,
                       meshes: Callable[[], tuple] | None = None) -> GripperSpec:
    """Aperture curve from forward kinematics: sweep the gripper joints from lower to upper limit
    and take the distance between the two moving leaf links whose distance changes most. A single
    moving jaw (nothing to measure it against but fixed parts) is measured on its meshes
    (`_jaw_gap`)."""
    if not joints:
        return GripperSpec(kind=kind, joints=[], curve=[(0.0, []), (0.1, [])])
    import yourdfpy

    model = yourdfpy.URDF.load(str(urdf.path), load_meshes=False, build_collision_scene_graph=False)
    moved = _moved_by(urdf, joints)
    leaves = [lk for lk in moved if not urdf.child_joints(lk)] or list(moved)
    if len(leaves) < 2:
        leaves = list(moved)
    lims = np.array([[urdf.joints[n].lower, urdf.joints[n].upper] for n in joints])
    lims[~np.isfinite(lims)] = np.sign(lims[~np.isfinite(lims)]) * np.pi
    ts = np.linspace(0.0, 1.0, 17)
    names = model.actuated_joint_names
    pos = np.zeros((len(ts), len(leaves), 3))
    cfgs = []
    for i, t in enumerate(ts):
        cfg = np.zeros(len(names))
        for n, (lo, hi) in zip(joints, lims):
            cfg[names.index(n)] = lo + t * (hi - lo)
        cfgs.append(cfg)
        model.update_cfg(cfg)
        for k, lk in enumerate(leaves):
            pos[i, k] = model.get_transform(lk, urdf.root)[:3, 3]
    best, best_range, best_d = None, -1.0, None
    for a in range(len(leaves)):
        for b in range(a + 1, len(leaves)):
            d = np.linalg.norm(pos[:, a] - pos[:, b], axis=-1)
            if d.max() - d.min() > best_range:
                best, best_range, best_d = (a, b), d.max() - d.min(), d
    if (best_d is None or best_range < 1e-4) and tool_link is not None:
        best_d = _jaw_gap(urdf, joints, tool_link, cfgs, meshes)
        best_range = -1.0 if best_d is None else float(best_d.max() - best_d.min())
    if best_d is None or best_range < 1e-4:
        raise URDFError(urdf.source, f"gripper joints {joints} do not move any two links apart",
                        "give the gripper curve in the robot spec (gripper.curve)")
    curve = [(float(d), [float(lo + t * (hi - lo)) for lo, hi in lims]) for d, t in zip(best_d, ts)]
    # Keep a monotonic curve (a four-bar linkage can turn back near its ends).
    curve.sort(key=lambda p: p[0])
    mono = [curve[0]]
    for p in curve[1:]:
        if p[0] > mono[-1][0] + 1e-6:
            mono.append(p)
    return GripperSpec(kind=kind, joints=joints, curve=mono)


PALM_BEHIND_GRASP_M = 0.04
"""`auto_T_tool_hand`: the palm centre lies this far behind the grasp point along the approach (as
in the built-in robots' calibrations)."""
PALM_BELOW_GRASP_M = 0.02
"""`auto_T_tool_hand`: and this far from it against the palm normal."""


def auto_T_tool_hand(urdf: ResolvedURDF, tool_link: str, gripper: GripperSpec,
                     meshes: Callable[[], tuple] | None = None) -> tuple[np.ndarray, dict] | None:
    """The hand frame's pose in the tool frame from the gripper's own geometry, for a robot whose
    spec gives none, with what it was made from; None without gripper joints or readable meshes.

    The built-in robots are calibrated by hand the same way (robots/assets/*/robot.json): the
    hand's forward axis (x, thumb base to finger knuckles) on the gripper's approach, the palm
    normal (z) on its closing axis, the palm centre `PALM_BEHIND_GRASP_M` behind and
    `PALM_BELOW_GRASP_M` below the grasp point. From the visual meshes of the links the
    gripper joints move (in the tool frame), closed and opened a twentieth of its range:

    - closing axis c: the main direction in which the points that move most (the fingertips' end
      of the fingers) move as it starts to open;
    - grasp point g: their centroid, closed (where the fingertips, or the jaws, meet);
    - approach a: from the gripper joints' origins (where the fingers hinge or slide) to g, made
      square to c. Not from the tool frame's origin, which may be a TCP link at the fingertips.

    c's sign: for two fingers that move apart (either sign fits) its largest component is made
    positive; for one moving jaw it points the way the jaw opens (the fixed jaw plays the palm,
    the moving one the fingers). `meshes`: the URDF's `load_meshes`, if the caller has it.
    """
    if not gripper.joints or not gripper.curve:
        return None
    try:
        model, scene = meshes() if meshes is not None else load_meshes(urdf.path)
        verts = _link_vertices(scene, set(_moved_by(urdf, gripper.joints)))
    except (OSError, ValueError, KeyError, AttributeError):
        return None
    if not verts:
        return None
    names = model.actuated_joint_names
    lo, hi = gripper.aperture_range_m
    hinges = [j for j in urdf.joints.values() if j.name in gripper.joints or (j.mimic in gripper.joints)]

    def pose(aperture: float) -> tuple[np.ndarray, np.ndarray]:
        """The moved points and the gripper joints' origins in the tool frame at an aperture."""
        cfg = np.zeros(len(names))
        for n, q in zip(gripper.joints, gripper.joint_values(aperture).tolist()):
            if n in names:
                cfg[names.index(n)] = q
        model.update_cfg(cfg)
        pts = np.concatenate([v @ T[:3, :3].T + T[:3, 3] for lk, v in sorted(verts.items())
                              for T in [model.get_transform(lk, tool_link)]])
        return pts, np.array([model.get_transform(j.child, tool_link)[:3, 3] for j in hinges])

    P0, mounts = pose(lo)
    P1, _ = pose(lo + 0.05 * (hi - lo))  # a small step: a hinged jaw moves along its tangent
    D = P1 - P0
    mag = np.linalg.norm(D, axis=1)
    if mag.max() < 1e-4:
        return None
    distal = mag >= np.quantile(mag, 0.7)  # the fingertips' end: what moves most as it opens
    c = np.linalg.svd(D[distal], full_matrices=False)[2][0]
    along = D[distal] @ c
    one_jaw = abs(along.mean()) > 0.5 * np.abs(along).mean()  # the tips move one way, not apart
    if one_jaw:
        c = c if along.mean() > 0 else -c
    elif c[np.argmax(np.abs(c))] < 0:
        c = -c
    grasp = P0[distal].mean(axis=0)  # where the fingertips meet as it closes
    a = grasp - mounts.mean(axis=0)  # the fingers run from their joints towards it
    a = a - np.dot(a, c) * c
    if np.linalg.norm(a) < 0.01:  # fingers that do not reach past their joints: no approach to read
        return None
    x = a / np.linalg.norm(a)
    z = c
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = grasp - PALM_BEHIND_GRASP_M * x - PALM_BELOW_GRASP_M * z
    info = {"approach": x.round(4).tolist(), "closing_axis": z.round(4).tolist(), "grasp_point_m": grasp.round(4).tolist(),
            "one_moving_jaw": bool(one_jaw)}
    return T, info


def _check_with_yourdfpy(urdf: ResolvedURDF) -> None:
    """Parse the resolved copy with yourdfpy too: the URDF model the rest of the ecosystem reads."""
    import yourdfpy

    try:
        model = yourdfpy.URDF.load(str(urdf.path), build_scene_graph=False, load_meshes=False)
    except Exception as e:  # yourdfpy raises plain exceptions from its XML layer
        raise URDFError(urdf.source, f"yourdfpy cannot read it ({type(e).__name__}: {e})",
                        "fix the element named in the message (the URDF spec: wiki.ros.org/urdf/XML)") from e
    missing = {j.name for j in model.robot.joints} ^ set(urdf.joints)
    if missing:
        raise URDFError(urdf.source, f"joints {sorted(missing)} read differently by yourdfpy", "check those joints' XML")


def load_robot(
    name_or_urdf: str | os.PathLike,
    spec: RobotSpec | None = None,
    *,
    tool_link: str | None = None,
    package_paths: list[str | os.PathLike] = (),
) -> Robot:
    """Load a built-in robot by name or any URDF by path.

    Args:
        name_or_urdf: a name from `builtin_robots()`, a robot spec file (`robot.json`: the URDF
            and its calibration, as in a built-in robot's folder) or a URDF path.
        spec: settings. For a built-in robot, the fields set in `spec` override its own
            `robot.json` and the others are kept (so `RobotSpec(ik=IKSettings(...))` changes
            only the IK settings).
        tool_link: overrides `spec.tool_link`.
        package_paths: extra folders for `package://` meshes.

    Returns:
        The robot, with its tool link and gripper curve resolved.

    Raises:
        URDFError: the URDF cannot be used (the message names the file and the fix).
    """
    key = str(name_or_urdf)
    if key in builtin_robots() or is_spec_file(key):
        base_spec, urdf_path = _builtin_spec(key) if key in builtin_robots() else read_spec_file(key)
        # Fields the caller set override the built-in spec; the rest (tool link, gripper curve,
        # hand-to-tool transform) stay as the robot folder defines them.
        spec = base_spec if spec is None else base_spec.model_copy(
            update={k: getattr(spec, k) for k in spec.model_fields_set if k != "urdf"})
        pkg = list(base_spec.package_paths)
    else:
        urdf_path = Path(key)
        if not urdf_path.exists() and not key.endswith(".urdf"):
            raise URDFError(key, "neither a built-in robot nor a file",
                            f"use one of {sorted(builtin_robots())} or the path of a .urdf file")
        spec = spec or RobotSpec()
        pkg = []
    pkg += list(spec.package_paths) + [str(p) for p in package_paths]
    urdf = resolve_urdf(urdf_path, pkg)
    _check_with_yourdfpy(urdf)
    if tool_link is not None:
        spec = spec.model_copy(update={"tool_link": tool_link})

    base = spec.base_link or urdf.root
    if base not in urdf.links:
        raise URDFError(urdf.source, f"base link {base!r} is not in the URDF", f"use one of {list(urdf.links)[:8]}...")
    moving = [j.name for j in urdf.path_to(base) if j.movable]
    if moving:  # the base is placed in the world: nothing may move it
        raise URDFError(urdf.source, f"base link {base!r} sits below the movable joint(s) {', '.join(moving)}",
                        f"choose a base link connected to the root by fixed joints (the root is {urdf.root!r}); the "
                        "joints between become arm joints")
    tool = spec.tool_link or auto_tool_link(urdf, base)
    if tool not in urdf.links:
        raise URDFError(urdf.source, f"tool link {tool!r} is not in the URDF",
                        f"pass --tool-link with one of: {', '.join(urdf.links)}")
    full = urdf.path_to(tool)
    base_path = urdf.path_to(base)
    if full[: len(base_path)] != base_path:
        raise URDFError(urdf.source, f"tool link {tool!r} is not below base link {base!r}", "choose a tool link under the base")
    chain = full[len(base_path):]
    for j in chain:
        if j.mimic is not None:
            raise URDFError(urdf.source, f"arm joint {j.name!r} (between base and tool) is a mimic joint",
                            "choose a tool link whose chain has only independent joints")
    arm = [j for j in chain if j.movable]
    if not arm:
        raise URDFError(urdf.source, f"no movable joint between {base!r} and tool link {tool!r}: no movable chain to the tool",
                        f"pass --tool-link with a link at the end of the arm (auto-detection would pick {auto_tool_link(urdf, base)!r})"
                        if spec.tool_link else "give an arm URDF with revolute or prismatic joints")

    arm_names = {j.name for j in arm}
    meshes = cache(partial(load_meshes, urdf.path))  # read once, by the jaw's opening and the calibration
    gripper = spec.gripper
    # a gripper's joints hang below the arm's last moving link (a TCP link given as the tool may be
    # their sibling): not the wheels, head or other arm of a larger robot
    after_arm = arm[-1].child
    joints = list(gripper.joints) or [j.name for j in urdf.joints.values() if j.movable and j.mimic is None
                                      and j.name not in arm_names and after_arm in {k.parent for k in urdf.path_to(j.child)}]
    for n in joints:
        if n not in urdf.joints:
            raise URDFError(urdf.source, f"gripper joint {n!r} is not in the URDF", "fix gripper.joints in the robot spec")
    if not gripper.curve:
        gripper = _calibrate_gripper(urdf, joints, gripper.kind, tool, meshes)
    elif not gripper.joints:
        gripper = gripper.model_copy(update={"joints": joints})
    for a, q in gripper.curve:
        if len(q) != len(gripper.joints):
            raise URDFError(urdf.source, f"gripper curve point at {a} m has {len(q)} values for {len(gripper.joints)} joints",
                            "give one value per gripper joint in each curve point")
    calibration: dict = {"source": "spec"}
    update = {"tool_link": tool, "base_link": base, "gripper": gripper}
    if len(arm) < 6 and "ik" not in spec.model_fields_set:
        update["ik"] = spec.ik.model_copy(update=UNDERACTUATED_IK)
    if "T_tool_hand" not in spec.model_fields_set:  # no calibration given: read one off the gripper
        auto = auto_T_tool_hand(urdf, tool, gripper, meshes)
        if auto is not None:
            update["T_tool_hand"] = auto[0].tolist()
            calibration = {"source": "auto", **auto[1]}
    spec = spec.model_copy(update=update)
    return Robot(spec=spec, urdf=urdf, base_link=base, tool_link=tool, arm_joints=arm, gripper_joints=list(gripper.joints),
                 hand_calibration=calibration)
