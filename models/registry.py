"""Classes by name, imported only when used: one `Registry` for every kind of backend.

A registry maps names to "module:Class" strings, or to ("module:Class", fixed settings) pairs,
so listing the names imports nothing heavy. `BACKENDS` holds one table per pipeline stage:
`load_backend("hands", "mediapipe", model_path=...)` imports the module, builds the class with
the given settings and returns it. The policy's backbones are a `Registry` too
(`models.policy.backbones.BACKBONES`). An unknown name lists the known ones. Optional heavy
packages are checked in `embodiswap.models.optional`, whose error names the extra to install.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from types import UnionType as _UnionType
from typing import Any

BACKENDS: dict[str, dict[str, str]] = {
    "hands": {
        "annotations": "embodiswap.models.hands.annotations:AnnotationHands",
        "mediapipe": "embodiswap.models.hands.mediapipe:MediaPipeHands",
        "hawor": "embodiswap.models.hands.hawor:HaWoRHands",
    },
    "segment": {
        "annotations": "embodiswap.models.segmentation.annotations:AnnotationMask",
        "grabcut": "embodiswap.models.segmentation.grabcut:GrabCutMask",
        "sam2": "embodiswap.models.segmentation.sam2:SAM2Mask",
    },
    "depth": {
        "annotations": "embodiswap.models.depth.annotations:AnnotationDepth",
        "none": "embodiswap.models.depth.none:NoDepth",
        "hand-anchored": "embodiswap.models.depth.anchored:HandAnchoredDepth",
        "unidepth": "embodiswap.models.depth.unidepth:UniDepthV2Depth",
        "depth-anything": "embodiswap.models.depth.depth_anything:DepthAnythingMetric",
    },
    "inpaint": {
        "annotations": "embodiswap.models.inpainting.annotations:AnnotationBackground",
        "opencv": "embodiswap.models.inpainting.opencv:OpenCVInpaint",
        "temporal": "embodiswap.models.inpainting.temporal:TemporalInpaint",
        "lama": "embodiswap.models.inpainting.lama:LamaInpaint",
        "omnieraser": "embodiswap.models.inpainting.omnieraser:OmniEraserInpaint",
    },
    "camera": {
        "annotations": "embodiswap.models.camera.simple:AnnotationCamera",
        "static": "embodiswap.models.camera.simple:StaticCamera",
        "hands": "embodiswap.models.camera.simple:HandsCamera",
        "vo": "embodiswap.models.camera.vo:VisualOdometry",
    },
}


class UnknownBackendError(KeyError):
    """A name that is not in its registry (a stage, a stage's backend, a backbone)."""

    def __str__(self) -> str:
        return str(self.args[0])


Entry = str | tuple[str, Mapping[str, Any]]


class Registry(Mapping[str, tuple[str, dict[str, Any]]]):
    """Names -> ("module:Class", fixed settings), the class imported only by `resolve`/`build`.

    A read-only view of its table: `registry[name]` is the (target, fixed settings) pair and
    `name in registry`, `sorted(registry)` list the names without importing anything.
    """

    def __init__(self, what: str, table: Mapping[str, Entry]):
        """
        Args:
            what: what a name names, for messages ("hands backend", "backbone").
            table: name -> "module:Class" or ("module:Class", {setting: value}); kept, not copied.
        """
        self.what = what
        self._table = table

    def __getitem__(self, name: str) -> tuple[str, dict[str, Any]]:
        entry = self._table[name]
        return (entry, {}) if isinstance(entry, str) else (entry[0], dict(entry[1]))

    def __iter__(self) -> Iterator[str]:
        return iter(self._table)

    def __len__(self) -> int:
        return len(self._table)

    def names(self) -> list[str]:
        """The registered names, sorted."""
        return sorted(self._table)

    def resolve(self, name: str, /) -> tuple[type, dict[str, Any]]:
        """The class registered as `name` (imported now) and its fixed settings."""
        if name not in self._table:
            raise UnknownBackendError(f"unknown {self.what} {name!r}; known: {', '.join(self.names())}")
        target, fixed = self[name]
        module_name, _, attr = target.partition(":")
        return getattr(importlib.import_module(module_name), attr), fixed

    def build(self, name: str, /, **settings: Any) -> Any:
        """An instance of `name`'s class: its fixed settings, overridden by `settings`."""
        cls, fixed = self.resolve(name)
        return cls(**{**fixed, **settings})


def registry(stage: str) -> Registry:
    """The backends of one pipeline stage."""
    if stage not in BACKENDS:
        raise UnknownBackendError(f"unknown stage {stage!r}; stages with backends: {', '.join(BACKENDS)}")
    return Registry(f"{stage} backend", BACKENDS[stage])


def backend_names(stage: str) -> list[str]:
    """The registered backend names of a stage."""
    return registry(stage).names()


def backend_class(stage: str, name: str) -> type:
    """The class registered for `stage`/`name`, imported now."""
    return registry(stage).resolve(name)[0]


def backend_parameters(stage: str, name: str) -> Mapping[str, Any]:
    """The constructor parameters (`inspect.Parameter` by name) of the class registered for
    `stage`/`name`: the options it takes."""
    import inspect

    return inspect.signature(backend_class(stage, name)).parameters


def check_backend_options(stage: str, name: str, options: Mapping[str, Any]) -> None:
    """Refuse options of `stage`/`name` that its class could not take, before any step runs.

    Unknown names (unless the constructor takes **kwargs), values of the wrong type for a plain
    annotation (int, float, bool, str, or one of them or None), and, for a class that says its
    constructor loads nothing (`CHEAP_TO_BUILD = True`), any value its constructor refuses (it is
    built once and dropped). Classes that load weights when built get the first two checks only.

    Raises:
        ValueError: naming the backend and the option, and listing its options where one is unknown.
    """
    import typing

    cls, fixed = registry(stage).resolve(name)
    params = backend_parameters(stage, name)
    if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        unknown = sorted(set(options) - set(params))
        if unknown:
            raise ValueError(f"{stage} backend {name!r} has no option {', '.join(map(repr, unknown))}; "
                             f"its options: {', '.join(params)}")
    try:
        hints = typing.get_type_hints(cls.__init__)
    except Exception:  # noqa: BLE001 - an annotation that does not resolve here: no type check
        hints = {}
    plain = (int, float, bool, str)
    for key, value in options.items():
        want = hints.get(key)
        kinds = [a for a in typing.get_args(want) if a is not type(None)] if typing.get_origin(want) in (typing.Union, _UnionType) else [want]
        if value is None or not kinds or not all(k in plain for k in kinds):
            continue
        ok = any(isinstance(value, k) and not (k is int and isinstance(value, bool)) for k in kinds) or (
            float in kinds and isinstance(value, int) and not isinstance(value, bool))
        if not ok:
            names = " or ".join(k.__name__ for k in kinds)
            raise ValueError(f"{stage} backend {name!r}: option {key!r} must be {names}, not {value!r}")
    if getattr(cls, "CHEAP_TO_BUILD", False):
        try:
            cls(**{**fixed, **options})
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{stage} backend {name!r}: {exc}") from None


def backend_problem(stage: str, name: str, options: Mapping[str, Any]) -> str | None:
    """What keeps backend `stage`/`name` with `options` from being built here, found without
    loading anything: for a class with a `check_ready` classmethod (the adapters that load weights),
    the checks its constructor makes first (option values, optional packages installed, weight files
    and folders where the options point), or None. Paths are checked on this machine, so unlike
    `check_backend_options` this runs where the steps will run (`embodiswap run` calls it, and on a
    Dask worker for a cluster run), not whenever settings are read.

    Returns:
        The problem, naming the backend and the option to set (`--set STAGE.options.NAME=...`), or None.
    """
    import inspect

    from embodiswap.models.optional import MissingDependencyError
    from embodiswap.models.weights import MissingWeightsError

    cls, fixed = registry(stage).resolve(name)
    check = getattr(cls, "check_ready", None)
    if check is None:
        return None
    bound = inspect.signature(cls).bind_partial(**{**fixed, **options})
    bound.apply_defaults()
    wanted = inspect.signature(check).parameters
    try:
        check(**{k: v for k, v in bound.arguments.items() if k in wanted})
    except (MissingWeightsError, MissingDependencyError, ValueError, TypeError) as exc:
        return f"{stage} backend {name!r}: {exc} (options are given as --set {stage}.options.NAME=VALUE)"
    return None


def load_backend(stage: str, name: str, **settings: Any) -> Any:
    """Build the backend `name` of `stage` with its settings."""
    return registry(stage).build(name, **settings)
