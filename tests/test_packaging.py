"""The wheel installs one namespace, `embodiswap`, with every source folder as a subpackage.

The wheel is built from a copy of the project in tmp_path, so the build's ``build/`` and
``*.egg-info`` folders never land in the working tree (other tests may be running from it).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("flows", "tasks", "models", "robots", "storage")
PROJECT_FILES = ("pyproject.toml", "setup.py", "README.md")
IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build", "dist")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("src")
    for name in PROJECT_FILES:
        shutil.copy2(ROOT / name, src / name)
    for folder in FOLDERS:
        shutil.copytree(ROOT / folder, src / folder, ignore=IGNORE)
    out = tmp_path_factory.mktemp("dist")
    # --no-isolation: the venv already has setuptools and wheel; an isolated build would fetch them
    result = subprocess.run(
        [sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", str(out), str(src)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, f"wheel build failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    (path,) = out.glob("embodiswap-*.whl")
    return path


def source_modules() -> set[str]:
    """Every .py file of the source folders as its path inside the installed namespace."""
    found = set()
    for folder in FOLDERS:
        for py in (ROOT / folder).rglob("*.py"):
            rel = py.relative_to(ROOT / folder)
            if "__pycache__" not in rel.parts:
                found.add(f"embodiswap/{folder}/{rel.as_posix()}")
    return found


def test_wheel_holds_only_the_embodiswap_namespace(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    dist_info = [n for n in names if n.split("/")[0].endswith(".dist-info")]
    assert {n.split("/")[0] for n in dist_info} == {wheel.name.split("-")[0] + "-" + wheel.name.split("-")[1] + ".dist-info"}
    strays = [n for n in names if not n.startswith("embodiswap/") and n not in dist_info]
    assert strays == [], f"the wheel installs files outside embodiswap/: {strays[:10]}"
    tops = {n.split("/")[1] for n in names if n.startswith("embodiswap/") and n.count("/") >= 2}
    assert tops == set(FOLDERS), f"subpackages of embodiswap: {sorted(tops)}"


def test_wheel_holds_every_subpackage_and_module(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = source_modules()
    assert expected, "no source modules found"
    missing = sorted(expected - names)
    assert missing == [], f"modules missing from the wheel: {missing[:20]}"
    subpackages = {Path(m).parent.as_posix() for m in expected if m.endswith("/__init__.py")}
    assert {f"embodiswap/{f}" for f in FOLDERS} <= subpackages
    assert len(subpackages) > len(FOLDERS), "the nested subpackages (models/hands, ...) were not found"


def test_wheel_declares_the_console_script(wheel):
    archive = zipfile.ZipFile(wheel)
    (entry_points,) = [n for n in archive.namelist() if n.endswith(".dist-info/entry_points.txt")]
    text = archive.read(entry_points).decode()
    assert "[console_scripts]" in text and "embodiswap = embodiswap.flows.cli:main" in text
