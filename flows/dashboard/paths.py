"""The data root: every path the dashboard reads or writes is resolved here and must stay inside.

Names from URLs and forms are plain names (a dataset `kitchen` is `<root>/kitchen.zarr`), and
the few path settings (a video, an intrinsics file, a URDF) are paths relative to the root.
Both are resolved with symlinks followed, then checked against the resolved root, so `../`,
absolute paths, encoded separators (decoded by the time they get here) and a symlink inside the
root that points outside are all refused.
"""

from __future__ import annotations

import os
import re
from pathlib import Path, PurePosixPath

# A dataset name is one path component; no leading dot (hidden folders such as .dashboard are ours).
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_\-]*(\.[A-Za-z0-9_\-]+)*$")
DATASET_SUFFIX = ".zarr"


# A clip id: what storage accepts (letters, digits, '_', '-', '.'; no leading dot), at most 200 characters.
CLIP_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")
MAX_NAME = 200


class OutsideDataRoot(ValueError):
    """A name or path that would leave the data root, or is not a valid name."""


def check_clip_id(clip_id: str) -> str:
    """A clip id from a URL, checked (one component, storage's characters, at most 200 long)."""
    text = str(clip_id)
    if len(text) > MAX_NAME or not CLIP_RE.match(text):
        shown = text if len(text) <= 60 else text[:60] + f"... ({len(text)} characters)"
        raise OutsideDataRoot(f"clip id {shown!r} is not valid: letters, digits, '_', '-' and '.', at most {MAX_NAME} "
                              "characters, not starting with '.'")
    return text


class DataRoot:
    """The folder whose datasets the dashboard shows and creates.

    Attributes:
        root: the folder, absolute with symlinks resolved.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root).expanduser().resolve()

    def __repr__(self) -> str:
        return f"DataRoot({str(self.root)!r})"

    def inside(self, path: Path) -> bool:
        """True when `path`, with every symlink resolved, is the root or below it."""
        try:
            return Path(path).resolve().is_relative_to(self.root)
        except (OSError, RuntimeError, ValueError):  # a name too long, a symlink loop, a NUL
            return False

    def resolve(self, rel: str, *, must_exist: bool = False, what: str = "path") -> Path:
        """A relative path under the root, resolved; raises `OutsideDataRoot` where it would leave it.

        Args:
            rel: a POSIX path relative to the root, e.g. ``videos/kitchen.mp4``.
            must_exist: also require that it exists.
            what: what the path is, for the message (``video``, ``intrinsics`` ...).
        """
        text = str(rel)
        if not text or "\x00" in text or "\\" in text:
            raise OutsideDataRoot(f"{what} {text!r} is not a valid path relative to the data root {self.root}")
        p = PurePosixPath(text)
        if p.is_absolute() or ".." in p.parts:
            raise OutsideDataRoot(f"{what} {text!r} must be a path relative to the data root {self.root}, without '..'")
        try:
            full = (self.root / p).resolve()
        except (OSError, RuntimeError) as exc:
            raise OutsideDataRoot(f"{what} {text[:80]!r} cannot be resolved under the data root ({exc})") from None
        if not full.is_relative_to(self.root):
            raise OutsideDataRoot(f"{what} {text!r} leads outside the data root {self.root} (through a symlink)")
        if must_exist and not full.exists():
            raise OutsideDataRoot(f"{what} {text!r} does not exist under the data root {self.root}")
        return full

    def check_tree(self, path: Path, *, what: str = "dataset") -> None:
        """Every folder and file under ``path`` (and ``path`` itself) stays inside the root.

        Walks without following links and resolves each symlink it meets (at any level: clip
        folder, array folder, chunk file); raises `OutsideDataRoot` naming the first that leads out.
        """
        path = Path(path)
        if not path.exists():
            return
        if not self.inside(path):
            raise OutsideDataRoot(f"{what} {self._shown(path)} leads outside the data root (through a symlink)")
        todo = [path]
        while todo:
            folder = todo.pop()
            try:
                entries = list(os.scandir(folder))
            except OSError as exc:
                raise OutsideDataRoot(f"{what}: cannot read {self._shown(Path(folder))} ({exc.strerror})") from None
            for e in entries:
                if e.is_symlink():
                    if not self.inside(Path(e.path)):
                        raise OutsideDataRoot(f"{what}: {self._shown(Path(e.path))} is a symlink that leads outside the data root")
                elif e.is_dir(follow_symlinks=False):
                    todo.append(Path(e.path))

    def _shown(self, path: Path) -> str:
        """``path`` relative to the root without resolving it (the link itself, not its target)."""
        try:
            return str(Path(os.path.abspath(path)).relative_to(self.root))
        except ValueError:
            return Path(path).name

    def dataset_path(self, name: str, *, must_exist: bool = False) -> Path:
        """`<root>/<name>.zarr` for a dataset name (one component: letters, digits, _ - .)."""
        name = str(name)
        if not NAME_RE.match(name) or len(name) > 128:
            raise OutsideDataRoot(
                f"dataset name {name!r} is not valid: use letters, digits, '_', '-' and '.' (no '/', no leading '.')"
            )
        return self.resolve(name + DATASET_SUFFIX, must_exist=must_exist, what="dataset")

    def dataset_names(self) -> list[str]:
        """Names of the datasets directly under the root (folders `<name>.zarr` that stay inside)."""
        if not self.root.is_dir():
            return []
        out = []
        for p in sorted(self.root.iterdir()):
            name = p.name.removesuffix(DATASET_SUFFIX)
            if p.name.endswith(DATASET_SUFFIX) and NAME_RE.match(name) and self.inside(p) and p.is_dir():
                out.append(name)
        return out

    def relative(self, path: Path) -> str:
        """`path` relative to the root, for display (the root's own path stays private to the host)."""
        return str(path.resolve().relative_to(self.root))
