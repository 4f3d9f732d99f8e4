"""Small synthetic clips shared by the tests of this folder (rendered once per session)."""

import pytest

from embodiswap.storage.sources.synthetic import SynthSettings, generate_clip

# 320x240 keeps fingers several pixels wide; 6 frames cover start, middle and end of an action.
SETTINGS = SynthSettings(frames=6, size="320x240", seed=11, exact_background=True)


@pytest.fixture(scope="session")
def settings() -> SynthSettings:
    return SETTINGS


@pytest.fixture(scope="session")
def clips(settings) -> dict:
    """One right-handed clip per action, with the whole background rendered (exact)."""
    return {a: generate_clip(a, 0, settings) for a in settings.actions}


@pytest.fixture(scope="session")
def left_pour(settings):
    """The left-handed twin of clips['pour'] (same seed)."""
    return generate_clip("pour", 0, settings.model_copy(update={"hand": "left"}))
