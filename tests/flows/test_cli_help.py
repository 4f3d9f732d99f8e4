"""Every command's --help prints its usage (argparse formats help text with %: a bare % in a
field's description made `embodiswap zero-shot --help` end in a traceback)."""

import pytest

from embodiswap.flows.cli import COMMANDS, main


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_help_prints_usage(command, capsys):
    with pytest.raises(SystemExit) as done:
        main([command, "--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: embodiswap {command}") and "Traceback" not in out
