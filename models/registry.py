"""Backends by name: one table of "module:Class" strings per stage, imported only when used.

`load_backend("hands", "mediapipe", model_path=...)` imports the module, builds the class with
the given settings and returns it. An unknown name lists the known ones. Optional heavy
packages are checked in `embodiswap.models.optional`, whose error names the extra to install.
"""

from __future__ import annotations

import importlib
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
}


class UnknownBackendError(KeyError):
    """A backend name that is not in the table."""

    def __str__(self) -> str:
        return str(self.args[0])


def backend_names(stage: str) -> list[str]:
    """The registered backend names of a stage."""
    if stage not in BACKENDS:
        raise UnknownBackendError(f"unknown stage {stage!r}; stages with backends: {', '.join(BACKENDS)}")
    return sorted(BACKENDS[stage])


def backend_class(stage: str, name: str) -> type:
    """The class registered for `stage`/`name`, imported now."""
    names = backend_names(stage)
    if name not in BACKENDS[stage]:
        raise UnknownBackendError(f"unknown {stage} backend {name!r}; known: {', '.join(names)}")
    module_name, _, attr = BACKENDS[stage][name].partition(":")
    return getattr(importlib.import_module(module_name), attr)


def load_backend(stage: str, name: str, **settings: Any) -> Any:
    """Build the backend `name` of `stage` with its settings."""
    return backend_class(stage, name)(**settings)
