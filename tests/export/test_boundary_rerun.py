"""Changing one clip's Therblig boundary reruns only labels and what follows, on that clip only."""

from __future__ import annotations

import shutil

from conftest import run_cli

from embodiswap.storage import boundaries as B
from embodiswap.storage.dataset import Dataset
from embodiswap.tasks.dag import downstream


def test_changing_a_boundary_reruns_only_labels_and_after(epic_dataset, tmp_path):
    src, args, _ = epic_dataset
    ds_path = tmp_path / "copy.zarr"
    shutil.copytree(src, ds_path)
    args = [a if a != str(src) else str(ds_path) for a in args]
    ds = Dataset.open(ds_path)
    before = {c: {s: m.finished_at for s, m in ds.clip(c).steps().items()} for c in ds.clip_ids()}
    B.update(ds_path, {"epic-P01_11_0": B.ClipBoundary(start=1, end=6, hand="right")}, num_frames={"epic-P01_11_0": 8})
    assert B.load(ds_path).clips["epic-P01_11_0"].end == 6  # the file round-trips
    second = run_cli(args)
    after = {c: {s: m.finished_at for s, m in ds.clip(c).steps().items()} for c in ds.clip_ids()}
    rerun = {(c, s) for c in after for s in after[c] if after[c][s] != before[c][s]}
    assert rerun == {("epic-P01_11_0", s) for s in {"labels"} | downstream("labels")}
    assert second["steps_ran"] == len(rerun)
    clip = ds.clip("epic-P01_11_0")
    reasons = clip.read_array("labels/reason")
    assert reasons[0] == 6 and reasons[7] == 7 and clip.attrs["labels_boundary"] == [1, 6]
    # the same boundary again: nothing reruns
    assert run_cli(args)["steps_ran"] == 0
