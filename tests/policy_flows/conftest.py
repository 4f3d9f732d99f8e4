"""A small synthetic dataset made by the dataset flow, once per session, for the policy flow tests."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def policy_dataset(prefect_server, tmp_path_factory) -> Path:
    """Three open clips of 16 frames at 96x72 through the whole pipeline (UR10 + 2F-85): 10 labelled frames each."""
    from embodiswap.flows.commands.run import execute
    from embodiswap.flows.requests import RunRequest

    out = tmp_path_factory.mktemp("policy-data") / "d.zarr"
    summary = execute(RunRequest(out=str(out), actions=["open"], clips=3, frames="16", size="96x72", seed=1))
    assert summary["clip_states"]["done"] == 3, summary["clip_states"]
    return out
