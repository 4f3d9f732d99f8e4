"""The one place that knows every optional dependency and how to install it."""

from __future__ import annotations

import importlib
import importlib.util
import sys
from types import ModuleType

# import name -> (extra that provides it, pip line)
OPTIONAL: dict[str, tuple[str, str]] = {
    "mediapipe": ("hands", "make mediapipe-model (it runs pip install --no-deps 'mediapipe>=1.2,<1.3' and builds the hand model bundle)"),
    "sam2": ("sam2", "pip install 'embodiswap[sam2]' && SAM2_BUILD_CUDA=0 pip install --no-deps --no-build-isolation 'sam2>=1.1,<1.2' (without --no-deps it pulls torchvision and a new torch; see README)"),
    "transformers": ("depth", "pip install 'embodiswap[depth]'"),
    "diffusers": ("inpaint", "pip install 'embodiswap[inpaint]'"),
    "peft": ("inpaint", "pip install 'embodiswap[inpaint]'"),
    "unidepth": ("unidepth", "git clone https://github.com/lpiccinelli-eth/UniDepth && pip install --no-deps -e UniDepth, then its requirements.txt without torch/torchvision/xformers pins (not on PyPI)"),
    "ultralytics": ("hawor", "pip install 'ultralytics>=8.1' (HaWoR's hand detector; see the HaWoR README)"),
    "timm": ("timm", "pip install 'embodiswap[timm]' (needs torch==2.14.1 torchvision==0.29.1, see README)"),
}


class MissingDependencyError(ImportError):
    """An optional package a backend needs is not installed."""


def _missing(module: str, what: str, why: str = "") -> MissingDependencyError:
    """The error for an optional package that is not installed: what needs it and the line that installs it."""
    line = OPTIONAL.get(module, (module, f"pip install {module}"))[1]
    return MissingDependencyError(f"{what} needs the Python package {module!r}, which is not installed{why}. Install it with: {line}")


def present(module: str, *, what: str) -> None:
    """Fail as `require` does when an optional package is not installed, without importing it
    (a backend's `check_ready`: the run is refused before anything is written, in a second)."""
    if module in sys.modules:
        return
    try:
        found = importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a parent package that is not there, or a broken one
        found = False
    if not found:
        raise _missing(module, what)


def require(module: str, *, what: str) -> ModuleType:
    """Import an optional package or fail with the extra to install.

    Args:
        module: the import name, e.g. "sam2".
        what: the feature that needs it, for the message, e.g. "the SAM2 segmentation backend".
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise _missing(module, what, f" ({exc})") from exc
