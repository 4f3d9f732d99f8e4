"""Collect the benchmark files, named ``bench_*.py``, when `make bench` runs this folder."""

from __future__ import annotations

import fnmatch

import pytest


def pytest_collect_file(file_path, parent):
    if parent.session.isinitpath(file_path):
        return None  # a file named on the command line is collected by pytest itself
    patterns = parent.config.getini("python_files")
    if file_path.name.startswith("bench_") and file_path.suffix == ".py" and not any(
        fnmatch.fnmatch(file_path.name, p) for p in patterns
    ):
        return pytest.Module.from_parent(parent, path=file_path)
    return None
