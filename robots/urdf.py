"""Read any URDF: resolve its mesh paths, check it, and write a clean copy the simulators accept.

Real URDFs break in a handful of ways, each of which otherwise surfaces deep inside PyBullet or
pytorch-kinematics with a message that names neither the file nor the fix:

- mesh paths as `package://NAME/...` (ROS packages), `file://...` or relative to the URDF;
- leftover xacro (`$(find pkg)`, `${expr}`, `<xacro:...>`) in a file that was never expanded;
- meshes that are not where the URDF says;
- a joint graph that is not a tree (two parents, a cycle, a joint to a missing link);
- PyBullet-specific traps: a long URDF on one line fails to parse (we pretty-print), and
  `<material name="">` turns the whole robot black (we give each empty material a name).

`resolve_urdf` fixes what can be fixed and raises `URDFError` (file, problem, fix) for the rest.
The resolved copy has absolute mesh paths, so PyBullet, pytorch-kinematics and yourdfpy all
read the same file, wherever it was written.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import re
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote, urlparse

log = logging.getLogger(__name__)
_STAND_INS: set = set()
"""(URDF, package, folder) of the `package://` meshes taken from a folder not named after their package."""

MESH_SUFFIXES = (".stl", ".obj", ".dae")
MESH_SEARCH_LEVELS = 4
"""A `package://NAME/SUB` mesh without a package.xml for NAME is looked for in the URDF's folder and
this many folders up in all: as NAME/SUB there, then as SUB in one of them named NAME, then as SUB in
any of them (a package folder under another name), nearest first in each."""
_XACRO_PATTERNS = (re.compile(r"\$\(\s*find\s+[^)]*\)"), re.compile(r"\$\([^)]*\)"), re.compile(r"\$\{[^}]*\}"))


class URDFError(ValueError):
    """A URDF that cannot be used; the message names the file, the problem and the fix."""

    def __init__(self, path: str | os.PathLike, problem: str, fix: str):
        self.path, self.problem, self.fix = str(path), problem, fix
        super().__init__(f"{path}: {problem}\n  fix: {fix}")


@dataclass(frozen=True)
class JointInfo:
    """One joint of the URDF, as the kinematics needs it.

    Attributes:
        name: joint name.
        type: revolute, continuous, prismatic, fixed (floating/planar are refused).
        parent: parent link name.
        child: child link name.
        lower: lower limit (rad or m); -inf for continuous joints.
        upper: upper limit (rad or m); +inf for continuous joints.
        mimic: name of the joint this one follows, or None.
        multiplier: mimic multiplier (value = multiplier * leader + offset).
        offset: mimic offset.
        length_m: the length of the joint's origin offset from its parent link, metres (how
            far apart the links are; an arm's joints are tens of centimetres apart, a finger's a
            few).
    """

    name: str
    type: str
    parent: str
    child: str
    lower: float
    upper: float
    mimic: str | None = None
    multiplier: float = 1.0
    offset: float = 0.0
    length_m: float = 0.0

    @property
    def movable(self) -> bool:
        """True for joints that move (not fixed)."""
        return self.type != "fixed"


@dataclass(frozen=True)
class ResolvedURDF:
    """A URDF whose mesh paths are absolute and whose joint graph is a checked tree.

    Attributes:
        source: the URDF the user gave.
        path: the cleaned copy (absolute mesh paths, pretty-printed, named materials).
        name: the robot name in the URDF.
        root: the root link.
        links: all link names, in file order.
        joints: joint name -> JointInfo.
        meshes: absolute paths of every mesh the URDF uses.
    """

    source: Path
    path: Path
    name: str
    root: str
    links: tuple[str, ...]
    joints: dict[str, JointInfo]
    meshes: tuple[Path, ...]

    def child_joints(self, link: str) -> list[JointInfo]:
        """Joints whose parent is `link`, in file order."""
        return [j for j in self.joints.values() if j.parent == link]

    def parent_joint(self, link: str) -> JointInfo | None:
        """The joint whose child is `link` (None for the root)."""
        for j in self.joints.values():
            if j.child == link:
                return j
        return None

    def path_to(self, link: str) -> list[JointInfo]:
        """Joints from the root down to `link`, root first."""
        chain = []
        j = self.parent_joint(link)
        while j is not None:
            chain.append(j)
            j = self.parent_joint(j.parent)
        return chain[::-1]


def find_package_dirs(urdf_path: Path, search_paths: list[str | os.PathLike] = ()) -> dict[str, Path]:
    """Map ROS package names to folders, from `package.xml` files.

    Looks in the user's search paths (each either a package folder or a folder of packages)
    and in every folder above the URDF (a URDF usually lives in `<pkg>/urdf/`).

    Args:
        urdf_path: the URDF file.
        search_paths: extra folders to look in; they win over folders found above the URDF.

    Returns:
        package name -> folder.
    """
    found: dict[str, Path] = {}

    def add(folder: Path) -> None:
        xml = folder / "package.xml"
        if xml.is_file():
            try:
                name = ET.parse(xml).getroot().findtext("name")
            except ET.ParseError:
                name = None
            found.setdefault((name or folder.name).strip(), folder)
            found.setdefault(folder.name, folder)

    for sp in search_paths:
        sp = Path(sp).expanduser().resolve()
        add(sp)
        if sp.is_dir():
            for child in sorted(sp.iterdir()):
                if child.is_dir():
                    add(child)
        # A search path may also be a folder named after the package without a package.xml.
        found.setdefault(sp.name, sp)
    for parent in urdf_path.resolve().parents:
        add(parent)
    return found


def _mesh_path(filename: str, urdf_path: Path, packages: dict[str, Path]) -> Path:
    """Absolute path of one mesh reference, or raise URDFError with the fix."""
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        name, _, sub = rest.partition("/")
        if name in packages:
            return (packages[name] / sub).resolve()
        # PyBullet's convention (pybullet_data's panda uses it): the package is a folder next to
        # the URDF, or next to a folder above it (a repository's urdf/ beside its <NAME>/); or the
        # URDF sits inside <NAME>/ (<NAME>/urdf/, <NAME>/urdf/robots/) of a package that has no package.xml.
        above = list(urdf_path.parents)[:MESH_SEARCH_LEVELS]
        candidates = [(c, None) for folder in above for c in ([folder / rest] + ([folder / sub] if folder.name == name else []))]
        # a package folder renamed (a GitHub download unpacks NAME as NAME-main): its meshes/... is there
        candidates += [(folder / sub, folder) for folder in above if folder.name != name]
        for candidate, stand_in in candidates:
            if candidate.exists():
                if stand_in is not None and (urdf_path, name, stand_in) not in _STAND_INS:
                    _STAND_INS.add((urdf_path, name, stand_in))  # said once per URDF and package
                    log.warning("%s: ROS package %r not found; its meshes taken from %s", urdf_path, name, stand_in)
                return candidate.resolve()
        raise URDFError(
            urdf_path,
            f"mesh {filename!r} names ROS package {name!r}, which was not found "
            f"(no package.xml named {name!r} above the URDF or in the search paths, and no {sub!r} in or beside "
            f"the {MESH_SEARCH_LEVELS} folders above it)",
            f"pass the folder that contains {name!r} as a package search path "
            f"(`embodiswap robots check --package-path DIR`; for `embodiswap run`, a robot.json beside the URDF "
            f"with \"urdf\" and \"package_paths\": [DIR]; in Python load_robot(..., package_paths=[DIR]))",
        )
    if filename.startswith("file://"):
        return Path(unquote(urlparse(filename).path)).resolve()
    p = Path(filename)
    return (p if p.is_absolute() else urdf_path.parent / p).resolve()


def _check_xacro(path: Path, text: str) -> None:
    # Commented-out xacro (common in generated files) is harmless.
    text = re.sub(r"<!--.*?-->", lambda m: "\n" * m.group(0).count("\n"), text, flags=re.S)
    for pattern in _XACRO_PATTERNS:
        m = pattern.search(text)
        if m:
            line = text.count("\n", 0, m.start()) + 1
            raise URDFError(
                path,
                f"leftover xacro {m.group(0)!r} on line {line}: this file was never expanded by xacro",
                "expand it first: `xacro robot.urdf.xacro > robot.urdf` (ROS), or `pip install xacro` "
                "and run `xacro FILE -o robot.urdf`, then load the expanded file",
            )
    if "xacro:" in text and re.search(r"<\s*xacro:", text):
        raise URDFError(path, "leftover <xacro:...> elements: this is a xacro file, not a URDF",
                        "expand it with xacro (`xacro FILE -o robot.urdf`) and load the result")


def _strip_namespaced(elem: ET.Element) -> None:
    """Remove elements from other tools' XML namespaces (drake:, gazebo plugins keep working)."""
    for child in list(elem):
        if isinstance(child.tag, str) and ":" in child.tag and not child.tag.startswith("{"):
            elem.remove(child)
        else:
            _strip_namespaced(child)


def _parse(path: Path, text: str) -> ET.Element:
    # Undeclared prefixes (e.g. `drake:collision_filter_group`) make the XML invalid; drop them.
    cleaned = re.sub(r"<(/?)([A-Za-z_][\w.-]*):([\w.-]+)", r"<\1\2__ns__\3", text)
    cleaned = re.sub(r'\sxmlns:[\w.-]+="[^"]*"', "", cleaned)
    # NUL bytes after the root element (a C string's terminator written with it, as in pybullet_data's
    # humanoid.urdf) are not XML, but PyBullet reads such files: so do we
    cleaned = cleaned.rstrip("\x00\t\r\n ")
    try:
        root = ET.fromstring(cleaned)
    except ET.ParseError as e:
        raise URDFError(path, f"not valid XML ({e})", "fix the XML syntax at the position given") from e
    if root.tag != "robot":
        raise URDFError(path, f"root element is <{root.tag}>, not <robot>", "give a URDF file (an SDF or MJCF is not a URDF)")
    for elem in root.iter():
        if "__ns__" in elem.tag:
            elem.tag = elem.tag.replace("__ns__", ":")
    _strip_namespaced(root)
    return root


def _joint_info(path: Path, j: ET.Element) -> JointInfo:
    name = j.get("name", "?")
    jtype = j.get("type", "")
    if jtype in ("floating", "planar"):
        raise URDFError(path, f"joint {name!r} is {jtype}", "make it fixed (a robot base is placed by the placement step)")
    if jtype not in ("revolute", "continuous", "prismatic", "fixed"):
        raise URDFError(path, f"joint {name!r} has unknown type {jtype!r}", "use revolute, continuous, prismatic or fixed")
    parent, child = j.find("parent"), j.find("child")
    if parent is None or child is None:
        raise URDFError(path, f"joint {name!r} lacks <parent> or <child>", "give both links of the joint")
    lim = j.find("limit")
    lower, upper = float("-inf"), float("inf")
    if jtype in ("revolute", "prismatic"):
        if lim is None or lim.get("lower") is None or lim.get("upper") is None:
            if jtype == "prismatic":
                raise URDFError(path, f"prismatic joint {name!r} has no <limit lower upper>", "add its travel limits")
        else:
            lower, upper = float(lim.get("lower")), float(lim.get("upper"))
    mim = j.find("mimic")
    origin = j.find("origin")
    try:
        xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
    except ValueError:
        raise URDFError(path, f"joint {name!r} has an <origin xyz> that is not three numbers", "write it as xyz=\"x y z\"") from None
    return JointInfo(
        length_m=math.sqrt(sum(v * v for v in xyz)),
        name=name, type=jtype, parent=parent.get("link"), child=child.get("link"), lower=lower, upper=upper,
        mimic=None if mim is None else mim.get("joint"),
        multiplier=1.0 if mim is None else float(mim.get("multiplier", 1.0)),
        offset=0.0 if mim is None else float(mim.get("offset", 0.0)),
    )


def _check_tree(path: Path, links: list[str], joints: dict[str, JointInfo]) -> str:
    link_set = set(links)
    parents: dict[str, str] = {}
    for j in joints.values():
        for end in (j.parent, j.child):
            if end not in link_set:
                raise URDFError(path, f"joint {j.name!r} refers to link {end!r}, which is not defined",
                                f"add <link name={end!r}/> or fix the joint's parent/child")
        if j.child in parents:
            raise URDFError(path, f"not a tree: link {j.child!r} has two parent joints ({parents[j.child]!r} and {j.name!r})",
                            "a URDF must be a tree: remove one of the joints (close kinematic loops with a mimic joint)")
        parents[j.child] = j.name
    roots = [lk for lk in links if lk not in parents]
    if len(roots) != 1:
        problem = "no root link (the joints form a cycle)" if not roots else f"{len(roots)} root links {roots[:6]}"
        raise URDFError(path, f"not a tree: {problem}", "connect every link to one root by exactly one chain of joints")
    # A cycle not containing the root leaves links unreachable from it.
    seen, stack = {roots[0]}, [roots[0]]
    while stack:
        lk = stack.pop()
        for j in joints.values():
            if j.parent == lk and j.child not in seen:
                seen.add(j.child)
                stack.append(j.child)
    if seen != link_set:
        raise URDFError(path, f"not a tree: links {sorted(link_set - seen)[:6]} are not reachable from root {roots[0]!r} (a cycle)",
                        "remove the joint that closes the loop")
    for j in joints.values():
        if j.mimic is not None and j.mimic not in joints:
            raise URDFError(path, f"joint {j.name!r} mimics {j.mimic!r}, which does not exist", "fix the <mimic joint=...> name")
    return roots[0]


def _indent(elem: ET.Element, level: int = 0) -> None:
    pad = "\n" + "  " * level
    if len(elem):
        if not (elem.text or "").strip():
            elem.text = pad + "  "
        for child in elem:
            _indent(child, level + 1)
        if not (child.tail or "").strip():
            child.tail = pad
    if level and not (elem.tail or "").strip():
        elem.tail = pad


# What the kinematics reads of a joint; everything else (dynamics, safety controllers,
# calibration) and every other element (transmissions, gazebo, visuals) it does not need.
_KINEMATIC_JOINT_TAGS = ("parent", "child", "origin", "axis", "mimic")


def kinematic_xml(path: str | os.PathLike) -> str:
    """The links and joints of a URDF, nothing else: what a kinematics library needs.

    pytorch-kinematics parses every element it knows (its copy of urdf_parser_py) and fails on
    any it cannot read, such as a `<transmission>` whose `<mechanicalReduction>` is a leftover
    name, or a visual it does not model, though none of them moves a joint. Links keep only
    their name, joints their parent, child, origin, axis and mimic. Joint limits are left out
    too: the robot sets the chain's limits from its own (`Robot.joint_limits`).
    """
    root = ET.fromstring(Path(path).read_text(encoding="utf-8"))
    for child in list(root):
        if child.tag not in ("link", "joint"):
            root.remove(child)
        else:
            keep = _KINEMATIC_JOINT_TAGS if child.tag == "joint" else ()
            for part in list(child):
                if part.tag not in keep:
                    child.remove(part)
    return ET.tostring(root, encoding="unicode")


def cache_dir() -> Path:
    """Folder for resolved URDF copies (EMBODISWAP_CACHE, else the system temp folder)."""
    base = os.environ.get("EMBODISWAP_CACHE") or os.path.join(tempfile.gettempdir(), "embodiswap")
    d = Path(base) / "urdf"
    d.mkdir(parents=True, exist_ok=True)
    return d


def resolve_urdf(path: str | os.PathLike, package_paths: list[str | os.PathLike] = ()) -> ResolvedURDF:
    """Check a URDF and write a resolved copy (absolute meshes, named materials, pretty-printed).

    Args:
        path: the URDF file.
        package_paths: folders to search for `package://NAME/` packages, besides the folders
            above the URDF that hold a `package.xml`.

    Returns:
        The resolved URDF with its joint tree.

    Raises:
        URDFError: missing file or meshes, leftover xacro, not a tree, bad joints.
    """
    src = Path(path).expanduser()
    if not src.is_file():
        raise URDFError(src, "file not found", "give the path of an existing .urdf file or a built-in robot name (`embodiswap robots list`)")
    src = src.resolve()
    text = src.read_text(encoding="utf-8", errors="replace")
    _check_xacro(src, text)
    root = _parse(src, text)
    packages = find_package_dirs(src, list(package_paths))

    meshes, missing = [], []
    for mesh in root.iter("mesh"):
        fn = (mesh.get("filename") or "").strip()
        if not fn:
            raise URDFError(src, "a <mesh> has no filename", "give each <mesh> a filename")
        p = _mesh_path(fn, src, packages)
        if p.suffix.lower() not in MESH_SUFFIXES:
            raise URDFError(src, f"mesh {fn!r} has format {p.suffix!r}", f"convert it to one of {MESH_SUFFIXES} (e.g. with trimesh)")
        if not p.is_file():
            missing.append(f"{fn!r} (looked for {p})")
        mesh.set("filename", str(p))
        meshes.append(p)
    if missing:
        raise URDFError(
            src, f"{len(missing)} mesh file(s) missing: " + "; ".join(missing[:4]) + (" ..." if len(missing) > 4 else ""),
            "put the meshes where the URDF says, fix the paths, or give the package folder (robots check --package-path DIR; "
            "for embodiswap run, \"package_paths\" in a robot.json beside the URDF)",
        )

    # PyBullet turns a robot black when a material has an empty name, and shares one colour
    # between same-named materials: give every inline material its own name.
    for i, mat in enumerate(root.iter("material")):
        if not (mat.get("name") or "").strip():
            mat.set("name", f"embodiswap_material_{i}")

    links = [lk.get("name") for lk in root.findall("link")]
    if len(set(links)) != len(links):
        dup = sorted({lk for lk in links if links.count(lk) > 1})
        raise URDFError(src, f"duplicate link names {dup}", "give every link a unique name")
    joints = {}
    for j in root.findall("joint"):
        info = _joint_info(src, j)
        if info.name in joints:
            raise URDFError(src, f"duplicate joint name {info.name!r}", "give every joint a unique name")
        joints[info.name] = info
    if not links:
        raise URDFError(src, "no <link> elements", "a URDF needs at least one link")
    root_link = _check_tree(src, links, joints)

    _indent(root)
    out_text = ET.tostring(root, encoding="unicode")
    digest = hashlib.sha1((str(src) + out_text).encode()).hexdigest()[:16]
    out = cache_dir() / f"{src.stem}-{digest}.urdf"
    if not out.exists():
        tmp = out.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text('<?xml version="1.0"?>\n' + out_text + "\n", encoding="utf-8")
        os.replace(tmp, out)
    return ResolvedURDF(
        source=src, path=out, name=root.get("name", src.stem), root=root_link, links=tuple(links),
        joints=joints, meshes=tuple(dict.fromkeys(meshes)),
    )
