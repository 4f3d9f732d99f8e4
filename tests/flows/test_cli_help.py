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


@pytest.mark.parametrize("argv, flag", [
    (["synth", "--frames", "-3"], "--frames: frames must be >= 2"),
    (["zero-shot", "--clips", "0"], "--clips: clips must be at least 3"),
    (["zero-shot", "--batch-size", "0"], "--batch-size: must be at least 1"),
    (["zero-shot", "--held-out", "7"], "--held-out: Input should be less than 1"),
    (["zero-shot", "--location-unit-m", "inf"], "--location-unit-m: Input should be a finite number"),
    (["zero-shot", "--size", "3x"], "--size: size must be WxH"),
    (["zero-shot", "--backbone", "vjepa-l"], "may run with random weights"),
    (["zero-shot", "--robot", "no_such_robot"], "--robot no_such_robot"),
    (["zero-shot", "--device", "nonsense"], "--device nonsense: not a device"),
    (["zero-shot", "--location-frame", "world"], "invalid choice: 'world'"),
    (["train", "--data", "no.zarr", "--action", "open", "--held-out", "1.5"], "--held-out: Input should be less than 1"),
    (["train", "--data", "no.zarr", "--action", "open", "--epochs", "0"], "--epochs: Input should be greater than or equal to 1"),
    (["compare-backbones", "--data", "no.zarr", "--threads", "-1"], "--threads: Input should be greater than or equal to 0"),
])
def test_bad_options_are_named_by_their_flag(argv, flag, tmp_path, capsys):
    """A bad option value exits 2 naming the flag as typed, in our words (no pydantic type tags or
    links), and writes nothing."""
    out = tmp_path / "out"
    code = None
    try:
        code = main([argv[0], "--out", str(out), *argv[1:]])
    except SystemExit as done:  # argparse's own refusal of a value of the wrong type
        code = done.code
    err = capsys.readouterr().err
    assert code == 2
    assert flag in err, err
    assert "pydantic" not in err and "type=" not in err and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("flag, value, says", [
    ("--port", "99999", "99999 is not a port: give 1-65535"),
    ("--viewer-port", "0", "0 is not a port"),
    ("--prefect-port", "web", "'web' is not a port number"),
])
def test_dashboard_refuses_bad_ports(flag, value, says, tmp_path, capsys):
    """A port out of range exits 2 naming the option (it used to end in an OverflowError traceback
    from the socket's bind), and nothing is started or written."""
    with pytest.raises(SystemExit) as done:
        main(["dashboard", "--data-root", str(tmp_path / "data"), flag, value])
    err = capsys.readouterr().err
    assert done.value.code == 2 and f"argument {flag}: {says}" in err and "Traceback" not in err
    assert not (tmp_path / "data").exists()


def test_inspect_names_a_clip_that_is_not_there(tmp_path, capsys):
    """`inspect --clip` of a clip the dataset does not have says so and lists its clips (it used to
    say only that the clip had no recording); a bad --port is refused by argparse."""
    from embodiswap.storage.dataset import Dataset

    path = tmp_path / "d.zarr"
    Dataset.create(path)
    with pytest.raises(SystemExit) as done:
        main(["inspect", str(path), "--clip", "nosuch"])
    assert "has no clip 'nosuch'; its clips: none" in str(done.value.code)
    with pytest.raises(SystemExit) as done:
        main(["inspect", str(path), "--serve", "--port", "70000"])
    assert done.value.code == 2 and "70000 is not a port" in capsys.readouterr().err
