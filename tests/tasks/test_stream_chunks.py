"""Every step streams its clip in chunks of `pipeline.chunk_frames` frames: the chunk size
changes no array, no attribute and no cache key (issue 15).

The steps run in DAG order through `run_step` (no Prefect: the flow adds nothing here), on a
12-frame 160x120 synthetic clip, with chunks of 4 and of 7 frames (7 leaves a short last chunk
and splits the image arrays' storage chunks), and with the default.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from embodiswap.flows.pipeline import prepare_clip
from embodiswap.flows.requests import RunRequest, synthetic_clips
from embodiswap.storage.dataset import ClipAttrs, Dataset
from embodiswap.tasks.base import StepJob, run_step
from embodiswap.tasks.chunking import Plan, windows
from embodiswap.tasks.dag import STEP_NAMES, clip_keys, step_module
from embodiswap.tasks.settings import PipelineSettings

FRAMES, SIZE = 12, "160x120"


def run_steps(out: Path, chunk_frames: int | None) -> tuple[Dataset, str, dict]:
    """The whole DAG of one synthetic clip; returns (dataset, clip id, step -> StepRef)."""
    req = RunRequest(out=str(out), source="synthetic", actions=["open"], clips=1, frames=FRAMES, size=SIZE)
    entry = synthetic_clips(req)[0]
    settings = req.pipeline_settings()
    if chunk_frames is not None:
        settings = PipelineSettings.model_validate({**settings.model_dump(), "pipeline": {"chunk_frames": chunk_frames}})
    ds = Dataset.create(out)
    h = prepare_clip(ds, entry["clip_id"], entry["source"], ClipAttrs.model_validate(entry["attrs"]))
    keys = clip_keys(h, settings)
    refs = {}
    for step in STEP_NAMES:
        mod = step_module(step)
        job = StepJob(dataset=str(ds.path), clip_id=entry["clip_id"], step=step, key=keys[step],
                      settings=settings.model_dump(mode="json"), source=entry["source"] if step == "ingest" else {})
        refs[step] = run_step(job, mod.compute, mod.OUTPUTS)
    return ds, entry["clip_id"], refs


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("stream")
    return {n: run_steps(base / f"c{n}.zarr", n) for n in (4, 7)}


def test_two_chunk_sizes_give_identical_arrays_and_attributes(runs):
    (ds4, cid, _), (ds7, _, _) = runs[4], runs[7]
    a, b = ds4.clip(cid), ds7.clip(cid)
    names = a.array_names()
    assert names == b.array_names()
    for must in ("labels/relative_pose", "labels/valid", "ik/joints", "ik/valid", "composite/rgb", "render/mask",
                 "inpaint/rgb", "segment/mask", "depth/metric", "source/rgb", "annotations/background_rgb"):
        assert must in names
    for name in names:
        x, y = a.read_array(name), b.read_array(name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), f"{name} differs between chunks of 4 and of 7 frames"
        assert a.array_info(name) == b.array_info(name), name  # same storage chunks and codecs
    skip = {"steps", "recording"}  # the recordings lie beside each dataset
    assert Path(a.attrs["recording"]).stat().st_size > 10_000 and Path(b.attrs["recording"]).stat().st_size > 10_000
    assert {k: v for k, v in a.attrs.items() if k not in skip} == {k: v for k, v in b.attrs.items() if k not in skip}
    assert a.attrs["quality"]["robot_mask_iou"] == 1.0  # the annotation backends are exact through the chunks


def test_chunk_size_is_in_no_cache_key_and_reruns_nothing(runs, tmp_path):
    ds4, cid, _ = runs[4]
    h = ds4.clip(cid).attrs["content_hash"]
    base = PipelineSettings()
    other = PipelineSettings.model_validate({**base.model_dump(), "pipeline": {"chunk_frames": 3}})
    assert clip_keys(h, base) == clip_keys(h, other)
    # the finished dataset run again with another chunk size: every step comes from its marker
    _, _, refs = run_steps(Path(ds4.path), 5)
    assert all(ref.cached for ref in refs.values()), {s: r.cached for s, r in refs.items()}


def test_default_chunk_size_matches_a_whole_clip_chunk(runs, tmp_path):
    """The default (8 frames) against one chunk as long as the clip: the result of a step
    that saw the whole clip at once, as the steps did before they streamed."""
    ds4, cid, _ = runs[4]
    whole, _, _ = run_steps(tmp_path / "whole.zarr", FRAMES)
    a, b = ds4.clip(cid), whole.clip(cid)
    for name in ("composite/rgb", "labels/relative_pose", "ik/joints", "render/depth"):
        assert a.read_array(name).tobytes() == b.read_array(name).tobytes(), name
    assert PipelineSettings().pipeline.chunk_frames == 8


def test_windows_cover_every_frame_once_with_context():
    T = 23
    for plan in (Plan("frame"), Plan("window", 1), Plan("window", 5)):
        for n in (1, 4, 7, 30):
            got = windows(T, n, plan)
            if plan.mode == "window" and T <= max(n, plan.reach) + 2 * plan.reach:
                assert got == [(slice(0, T), slice(0, T))]
                continue
            kept = np.concatenate([np.arange(k.start, k.stop) for _, k in got])
            assert kept.tolist() == list(range(T))
            for win, keep in got:
                assert win.start == max(0, keep.start - plan.reach) and win.stop == min(T, keep.stop + plan.reach)
                assert keep.stop - keep.start >= min(n, T - keep.start)


def test_chunk_frames_is_a_validated_setting():
    with pytest.raises(ValueError):
        PipelineSettings.model_validate({"pipeline": {"chunk_frames": 0}})
    assert PipelineSettings.model_validate({"pipeline": {"chunk_frames": 3}}).pipeline.chunk_frames == 3


def rerun_step(ds: Dataset, cid: str, step: str, tmp: Path, chunk_frames: int, **backend) -> np.ndarray:
    """One step of a copy of a finished dataset, again with another backend and chunk size."""
    import shutil

    copy = tmp / f"{step}-{chunk_frames}.zarr"
    shutil.copytree(ds.path, copy)
    settings = PipelineSettings.model_validate({**PipelineSettings().model_dump(), step: backend,
                                                "pipeline": {"chunk_frames": chunk_frames}})
    mod = step_module(step)
    job = StepJob(dataset=str(copy), clip_id=cid, step=step, key=f"{step}-test-{chunk_frames}",
                  settings=settings.model_dump(mode="json"))
    run_step(job, mod.compute, mod.OUTPUTS)
    return Dataset.open(copy).clip(cid)


def test_grabcut_windows_give_the_whole_clips_masks(runs, tmp_path):
    """GrabCut votes over a frame's two neighbours: chunks get one frame of context on each
    side. Its k-means start is seeded per frame, and the forearm directions (one path through
    each run of a track's frames, which a window's edge would cut) are chosen once over the
    whole clip (`GrabCutMask.clip_forearms`), so every window size gives the whole clip's masks
    exactly (before the directions were, a frame's IoU fell to 0.974 on this clip)."""
    ds4, cid, _ = runs[4]
    whole = rerun_step(ds4, cid, "segment", tmp_path, FRAMES, name="grabcut")
    for n in (4, 7):
        part = rerun_step(ds4, cid, "segment", tmp_path, n, name="grabcut")
        for name in ("segment/mask", "segment/dominant_mask"):
            a, b = part.read_array(name), whole.read_array(name)
            assert (a != b).sum() == 0, (name, n, int((a != b).sum()))


def test_temporal_inpainting_windows_match_within_a_grey_level(runs, tmp_path):
    """Temporal inpainting fills a frame from frames at most `max_offset_frames` away (2 here, so
    12 frames make several windows): each chunk gets that many frames of context on each side.
    It fills from the same frames; a pair's homography may be solved the other way round and
    inverted, so a filled pixel may move by a grey level or so: the stated tolerance is at most
    0.1% of the pixels off by more than 2 grey levels, none by more than 64."""
    ds4, cid, _ = runs[4]
    opts = {"name": "temporal", "options": {"max_offset_frames": 2}}
    whole = rerun_step(ds4, cid, "inpaint", tmp_path, FRAMES, **opts).read_array("inpaint/rgb").astype(np.int16)
    for n in (4, 7):
        part = rerun_step(ds4, cid, "inpaint", tmp_path, n, **opts).read_array("inpaint/rgb").astype(np.int16)
        diff = np.abs(part - whole)
        assert diff.max() <= 64 and (diff > 2).mean() <= 1e-3, (n, int(diff.max()), float((diff > 2).mean()))
