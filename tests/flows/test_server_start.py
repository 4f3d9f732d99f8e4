"""An embedded Prefect server that does not start in time: a longer wait by default, and a clear
message (no traceback) when it still does not."""

import os
import subprocess
import sys

import pytest

from embodiswap.flows import cli
from embodiswap.flows.prefect_env import EMBEDDED_SERVER_STARTUP_S, SERVER_START_FAILED, server_start_message


def test_the_embedded_server_gets_longer_than_prefects_20_s():
    """quiet_prefect sets the wait before Prefect reads its settings (a user's own value wins)."""
    code = ("from embodiswap.flows.prefect_env import quiet_prefect; quiet_prefect(None);"
            "from prefect.settings import get_current_settings;"
            "print(get_current_settings().server.ephemeral.startup_timeout_seconds)")
    env = {k: v for k, v in os.environ.items() if k != "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.split()[-1] == str(EMBEDDED_SERVER_STARTUP_S)
    env["PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS"] = "45"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.split()[-1] == "45"


def test_a_server_that_does_not_start_is_told_in_our_words(monkeypatch, capsys, tmp_path):
    from embodiswap.flows.commands import run as run_command

    def fail(args):
        raise RuntimeError(f"{SERVER_START_FAILED}.")

    monkeypatch.setattr(run_command, "run", fail)
    monkeypatch.setenv("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180")
    assert cli.main(["run", "--out", str(tmp_path / "d.zarr")]) == 1
    err = capsys.readouterr().err
    assert "embodiswap run: the embedded Prefect server did not start within 180 s" in err
    assert "PREFECT_API_URL" in err and "Traceback" not in err
    with pytest.raises(RuntimeError):  # --verbose shows the traceback
        cli.main(["run", "--out", str(tmp_path / "d.zarr"), "--verbose"])
    assert server_start_message(RuntimeError("something else")) is None
    assert server_start_message(ValueError(SERVER_START_FAILED)) is None
