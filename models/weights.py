"""Local weight files for the paper-model adapters: checked at once, never downloaded.

Every adapter takes the path of a file or folder the user downloaded; a missing one fails
with the file's official source and the setting that takes its path, before anything loads.
"""

from __future__ import annotations

import os
from pathlib import Path


class MissingWeightsError(FileNotFoundError):
    """A weight file or folder an adapter needs is not where its setting points."""


def require_weights(path: str | os.PathLike | None, *, what: str, setting: str, source: str, folder: bool = False) -> Path:
    """The path of a local weight file (or folder), or a clear error saying how to get it.

    Args:
        path: the value of the setting, None or "" when the user gave none.
        what: the adapter, for the message, e.g. "the SAM2 segmentation backend".
        setting: the setting that takes the path, e.g. "checkpoint".
        source: where the official file comes from (repository and file name).
        folder: the weights are a folder (a Hugging Face model directory), not a file.
    """
    kind = "folder" if folder else "file"
    if not path:
        raise MissingWeightsError(f"{what} needs the local weight {kind} in the setting {setting!r} (none given). Get it from {source}, then pass {setting}=PATH.")
    p = Path(path).expanduser()
    if not (p.is_dir() if folder else p.is_file()):
        raise MissingWeightsError(f"{what}: the {kind} {str(p)!r} given as {setting!r} does not exist. Get it from {source}, then pass {setting}=PATH.")
    return p


def offline_hub() -> None:
    """Forbid the Hugging Face libraries from reaching the network (nothing downloads at run time)."""
    os.environ["HF_HUB_OFFLINE"] = "1"
    os.environ["TRANSFORMERS_OFFLINE"] = "1"
    os.environ["HF_DATASETS_OFFLINE"] = "1"
