"""The inpaint step grows an estimated actor mask by a share of the frame width before filling it;
an exact mask (the source's annotations) and a growth the run sets are left as they are."""

import numpy as np
import pytest

from embodiswap.tasks.inpaint import backend_options
from embodiswap.tasks.settings import PipelineSettings


def _settings(segment: str, inpaint: str, **options) -> PipelineSettings:
    return PipelineSettings.model_validate({"segment": {"name": segment}, "inpaint": {"name": inpaint, "options": options}})


@pytest.mark.parametrize("segment, inpaint, width, options, expected", [
    ("grabcut", "temporal", 640, {}, {"dilate_px": 8}),
    ("grabcut", "temporal", 1280, {}, {"dilate_px": 16}),
    ("sam2", "opencv", 320, {"radius_px": 4}, {"radius_px": 4, "dilate_px": 4}),
    ("grabcut", "temporal", 640, {"dilate_px": 3}, {"dilate_px": 3}),  # the run's own value
    ("annotations", "temporal", 640, {}, {}),  # an exact mask: the backend's default
    ("grabcut", "annotations", 640, {}, {}),  # a backend without the option
])
def test_backend_options(segment, inpaint, width, options, expected):
    assert backend_options(_settings(segment, inpaint, **options), width) == expected


def test_the_grown_hole_is_what_the_backend_fills():
    """The option reaches the backend: a one-pixel mask becomes a 17 x 17 hole at 640 wide."""
    from embodiswap.models.registry import load_backend

    inpaint = load_backend("inpaint", "temporal", **backend_options(_settings("grabcut", "temporal"), 640))
    mask = np.zeros((1, 480, 640), bool)
    mask[0, 100, 200] = True
    hole = inpaint._holes(mask)[0]
    ys, xs = np.nonzero(hole)
    assert hole.sum() == 17 * 17 and np.ptp(ys) == np.ptp(xs) == 16
