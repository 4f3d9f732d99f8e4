"""The segment step judges whether the other hand's track is the wearer's once, over the whole
clip, and hands every window its part of that judgement (a run of the other hand spans windows)."""

from __future__ import annotations

import dataclasses

import numpy as np

from embodiswap.flows.pipeline import prepare_clip
from embodiswap.flows.requests import RunRequest, synthetic_clips
from embodiswap.models.segmentation.grabcut import GrabCutMask
from embodiswap.storage.dataset import ClipAttrs, Dataset
from embodiswap.tasks import segment
from embodiswap.tasks.base import StepJob, run_step
from embodiswap.tasks.chunking import Plan
from embodiswap.tasks.dag import clip_keys, step_module
from embodiswap.tasks.settings import PipelineSettings

T, CHUNK = 12, 4


def test_the_other_hand_is_judged_once_over_the_whole_clip(tmp_path, monkeypatch):
    req = RunRequest(out=str(tmp_path / "d.zarr"), source="synthetic", actions=["open"], clips=1, frames=T, size="96x72")
    entry = synthetic_clips(req)[0]
    settings = PipelineSettings.model_validate({**req.pipeline_settings().model_dump(), "pipeline": {"chunk_frames": CHUNK}})
    ds = Dataset.create(req.out)
    cid = entry["clip_id"]
    keys = clip_keys(prepare_clip(ds, cid, entry["source"], ClipAttrs.model_validate(entry["attrs"])), settings)
    for step in ("ingest", "hands"):
        mod = step_module(step)
        run_step(StepJob(dataset=str(ds.path), clip_id=cid, step=step, key=keys[step], settings=settings.model_dump(mode="json"),
                         source=entry["source"] if step == "ingest" else {}), mod.compute, mod.OUTPUTS)

    flags = np.zeros(T, bool)
    flags[3:9] = True  # one run of "not the wearer" across three windows
    calls = []

    class Backend:
        other_not_wearer = GrabCutMask.other_not_wearer  # the real entry: picks the other hand's side

        def not_wearer_frames(self, clip, uv, valid, hand):
            calls.append(("judge", clip.num_frames, len(valid), hand))
            return flags.copy()

        def split_masks(self, clip, track):
            calls.append(("window", clip.num_frames, track.other_not_wearer.copy()))
            n, (W, H) = clip.num_frames, clip.size
            m = np.zeros((n, H, W), bool)
            m[track.other_not_wearer] = True  # marks the frames it was told about
            return m, m

    real_read_track = segment.read_track

    def with_other_hand(ctx):  # the synthetic source's track with an other hand in every frame
        track = real_read_track(ctx)
        return dataclasses.replace(track, other_keypoints_2d=track.keypoints_2d.copy(), other_valid=np.ones(T, bool))

    monkeypatch.setattr(segment, "load_backend", lambda *a, **k: Backend())
    monkeypatch.setattr(segment, "plan_for", lambda *a, **k: Plan("window", 1))
    monkeypatch.setattr(segment, "read_track", with_other_hand)
    run_step(StepJob(dataset=str(ds.path), clip_id=cid, step="segment", key="test", settings=settings.model_dump(mode="json")),
             segment.compute, segment.OUTPUTS)

    judged = [c for c in calls if c[0] == "judge"]
    assert judged == [("judge", T, T, "left")]  # once, on every frame; the synthetic actor is right-handed
    windows = [c for c in calls if c[0] == "window"]
    assert len(windows) == 3 and all(n <= CHUNK + 2 for _, n, _ in windows)  # chunks of 4 with a frame of context
    clip = Dataset.open(req.out).clip(cid)
    mask = clip.read_array("segment/mask")
    assert mask.any(axis=(1, 2)).tolist() == flags.tolist()  # each window got its own frames' part
    assert clip.attrs["segment_not_wearer_frames"] == 6
