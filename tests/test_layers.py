"""The import contracts of pyproject.toml hold, and they bite: a wrong-way import fails `lint-imports`.

The package is copied (its Python files) to a temporary folder laid out as the `embodiswap`
namespace, one wrong-way import is added to the copy, and `lint-imports` runs on the copy with
the repository's own contracts; the copy comes first on PYTHONPATH, so the copy is what it reads.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: import-linter brings tomli
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).parent / "lint-imports"
FOLDERS = ("flows", "tasks", "models", "storage", "robots")


def _lint(cwd: Path, pythonpath: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, COLUMNS="400")  # one line per contract in the report
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    return subprocess.run([str(LINT), str(ROOT / "pyproject.toml"), "--no-cache"], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def contracts() -> list[dict]:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]


@pytest.fixture()
def copy(tmp_path) -> Path:
    for folder in FOLDERS:
        shutil.copytree(ROOT / folder, tmp_path / "embodiswap" / folder,
                        ignore=shutil.ignore_patterns("__pycache__", "assets", "web", "templates", "static"))
    return tmp_path


def _add(copy: Path, module: str, line: str) -> None:
    path = copy / "embodiswap" / module
    path.write_text(path.read_text() + f"\n{line}  # the wrong way\n")


def test_the_tree_keeps_every_contract(contracts):
    kinds = {c["type"] for c in contracts}
    assert len(contracts) >= 2 and "layers" in kinds and kinds & {"forbidden", "independence"}
    out = _lint(ROOT)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    assert f"Contracts: {len(contracts)} kept, 0 broken." in out.stdout


@pytest.mark.parametrize("module,line,contract", [
    ("storage/video.py", "import embodiswap.models.registry", "storage never imports models"),
    ("robots/camera.py", "from embodiswap.tasks import base", "Layers:"),
    ("robots/geometry.py", "from embodiswap.robots import hand", "robots.geometry is the bottom"),
    ("models/policy/metrics.py", "import prefect", "Prefect stays in flows"),
    ("models/depth/none.py", "from embodiswap.models.segmentation import grabcut", "perception stages are independent"),
], ids=["storage->models", "robots->tasks", "geometry->robots", "models->prefect", "depth->segmentation"])
def test_one_wrong_way_import_breaks_its_contract(copy, module, line, contract):
    clean = _lint(copy, pythonpath=copy)
    assert clean.returncode == 0, clean.stdout[-3000:] + clean.stderr[-2000:]
    _add(copy, module, line)
    out = _lint(copy, pythonpath=copy)
    assert out.returncode != 0, out.stdout[-3000:]
    broken = re.findall(r"^(.*) BROKEN$", out.stdout, flags=re.M)
    assert any(contract in b for b in broken), (broken, out.stdout[-3000:])
    imported = module.removesuffix(".py").replace("/", ".")
    assert f"embodiswap.{imported} ->" in out.stdout  # the report names the offending import
