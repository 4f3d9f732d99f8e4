"""`docker/constraints.txt` (the exact versions every venv gets, see the Makefile) agrees with
pyproject.toml: each requirement the Makefile installs (the dependencies, the `test`, `dask`,
`depth`, `sam2` and `hands` extras) is pinned there to one version inside its range, and torch,
which the Makefile installs itself from this machine's disk, is not pinned there.

So a range widened or narrowed in pyproject.toml without `make constraints` fails here, not as
a resolver error on a fresh machine.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
CONSTRAINTS = ROOT / "docker" / "constraints.txt"
EXTRAS = ("test", "dask", "depth", "sam2", "hands")  # what the Makefile installs


def _pins() -> dict[str, Version]:
    pins = {}
    for line in CONSTRAINTS.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"([A-Za-z0-9_.\-]+)==([^\s;]+)", line)
        assert m, f"docker/constraints.txt: {line!r} is not NAME==VERSION"
        name = canonicalize_name(m.group(1))
        assert name not in pins, f"docker/constraints.txt pins {name} twice"
        pins[name] = Version(m.group(2))
    return pins


def _requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    for extra in EXTRAS:
        reqs += [Requirement(r) for r in project["optional-dependencies"][extra]]
    return reqs


def test_the_makefile_installs_with_the_constraints():
    make = (ROOT / "Makefile").read_text()
    assert "CONSTRAINTS := docker/constraints.txt" in make
    installs = [line for line in make.splitlines() if "pip install" in line and "torch==" not in line and "--upgrade pip" not in line]
    assert installs and all("-c $(CONSTRAINTS)" in line for line in installs), installs


@pytest.mark.parametrize("req", _requirements(), ids=lambda r: r.name)
def test_every_requirement_is_pinned_inside_its_range(req):
    pins = _pins()
    name = canonicalize_name(req.name)
    if name == "torch":
        assert name not in pins, "torch is installed by the Makefile (the CPU build on disk), not pinned here"
        return
    assert name in pins, f"{req.name} ({req}) is not in docker/constraints.txt: run make constraints"
    assert req.specifier.contains(pins[name], prereleases=True), (
        f"docker/constraints.txt pins {req.name}=={pins[name]}, outside pyproject.toml's {req}: run make constraints")
