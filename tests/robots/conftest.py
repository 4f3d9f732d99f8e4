"""Fixtures for the robots tests: the fixture URDF folder and robots loaded once per session."""

from pathlib import Path

import pytest
import torch

torch.set_num_threads(1)

FIXTURES = Path(__file__).resolve().parent / "fixtures"


@pytest.fixture(scope="session")
def fixtures() -> Path:
    """Folder of the small test URDFs (working and broken ones)."""
    return FIXTURES


@pytest.fixture(scope="session")
def robots():
    """name -> Robot, loaded on first use and shared by every test in the session."""
    from embodiswap.robots.robot import load_robot

    cache = {}

    def get(name: str):
        if name not in cache:
            cache[name] = load_robot(name)
        return cache[name]

    return get
