"""Clips as the runner's unit (`dataset_flow(clip_tasks=True)`, what the Dask runner uses): each
clip's steps run one after another in the clip's task, each still its own Prefect task run, with the
same arrays, cache and failure records as a task per step; the run's robot check on a Dask worker."""

from __future__ import annotations

import numpy as np
import pytest

from embodiswap.flows.commands import run as run_cmd
from embodiswap.flows.commands.run import RunInputError, check_robot, prepare
from embodiswap.flows.pipeline import _clip_outcomes, dataset_flow, largest_first
from embodiswap.flows.requests import RunRequest
from embodiswap.storage.dataset import Dataset
from embodiswap.tasks.dag import STEP_NAMES


def _threads(flow, n=2):
    from prefect.task_runners import ThreadPoolTaskRunner

    return flow.with_options(task_runner=ThreadPoolTaskRunner(max_workers=n))


def _arrays(path) -> dict[str, np.ndarray]:
    ds = Dataset.open(path)
    return {f"{c}/{n}": ds.clip(c).read_array(n) for c in ds.clip_ids() for n in ds.clip(c).array_names()}


def _run(out, clip_tasks: bool, **req):
    settings, entries = prepare(RunRequest(out=str(out), source="synthetic", actions=["open", "pour"], frames=6,
                                           size="96x72", seed=4, **req))
    state = _threads(dataset_flow)(dataset=str(out), clips=entries, settings=settings.model_dump(mode="json"),
                                   clip_tasks=clip_tasks, return_state=True)
    return state.result(), state.state_details.flow_run_id


def _task_run_names(flow_run_id) -> list[str]:
    import asyncio

    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterId

    async def read():
        async with get_client() as c:
            runs = await c.read_task_runs(flow_run_filter=FlowRunFilter(id=FlowRunFilterId(any_=[flow_run_id])), limit=200)
            return [r.name for r in runs]

    return asyncio.run(read())


def test_clip_tasks_equal_step_tasks_and_record_every_step(prefect_server, tmp_path):
    steps_out, clips_out = tmp_path / "steps.zarr", tmp_path / "clips.zarr"
    by_step, _ = _run(steps_out, clip_tasks=False)
    by_clip, flow_run_id = _run(clips_out, clip_tasks=True)
    assert by_clip["clip_states"] == by_step["clip_states"] == {"done": 2, "failed": 0, "partial": 0}
    assert by_clip["steps_ran"] == 2 * len(STEP_NAMES) and by_clip["steps_cached"] == 0 and not by_clip["errors"]
    ref, got = _arrays(steps_out), _arrays(clips_out)
    assert ref.keys() == got.keys()
    for name in ref:
        np.testing.assert_array_equal(got[name], ref[name], err_msg=name)
    # the Prefect UI shows each clip's task and, nested in it, every step of that clip
    names = _task_run_names(flow_run_id)
    clips = Dataset.open(clips_out).clip_ids()
    assert sorted(n for n in names if n.startswith("clip[")) == sorted(f"clip[{c}]" for c in clips)
    assert sorted(n for n in names if not n.startswith("clip[")) == sorted(f"{s}[{c}]" for s in STEP_NAMES for c in clips)
    again, _ = _run(clips_out, clip_tasks=True)  # resume: every step from its marker, nothing recomputed
    assert again["steps_ran"] == 0 and again["steps_cached"] == 2 * len(STEP_NAMES)


def test_a_failed_step_stays_on_its_clip_and_its_downstream_steps_wait(prefect_server, tmp_path):
    from embodiswap.storage.sources.synthetic import SynthSettings, write_clips

    path = tmp_path / "corrupt.zarr"
    bad, good = write_clips(Dataset.create(path), SynthSettings(actions=["open", "place"], frames=6, size="96x72"),
                            progress=False)
    chunk = next(p for p in sorted((path / "clips" / bad / "source" / "rgb").rglob("*")) if p.is_file() and p.name != "zarr.json")
    chunk.write_bytes(b"not a chunk" * 10)
    settings, entries = prepare(RunRequest(out=str(path), source="existing"))
    summary = _threads(dataset_flow)(dataset=str(path), clips=entries, settings=settings.model_dump(mode="json"),
                                     clip_tasks=True)
    assert summary["clips"][good]["state"] == "done"
    assert summary["clips"][bad]["state"] == "failed" and summary["clips"][bad]["failed_step"] == "ingest"
    assert "source/rgb" in summary["clips"][bad]["reason"]
    assert {s: v["status"] for s, v in summary["clips"][bad]["steps"].items() if s != "ingest"} == \
        {s: "pending" for s in STEP_NAMES if s != "ingest"}  # nothing ran on the damaged input
    assert summary["steps_ran"] == len(STEP_NAMES) and not summary["errors"]  # the failure is on the clip's marker


class _LostClip:
    """A clip task's future whose worker was lost more often than Dask retries."""

    class state:  # noqa: N801 - Prefect's State, as much as `_clip_outcomes` reads
        message = "worker lost"

        @staticmethod
        def is_completed():
            return False

    def wait(self):
        pass

    def result(self, raise_on_failure=True):
        return RuntimeError("KilledWorker: clip task lost 3 workers")


def test_a_lost_clip_task_is_reported_at_its_first_unfinished_step(tmp_path):
    from embodiswap.storage.sources.synthetic import SynthSettings, write_clips

    ds = Dataset.create(tmp_path / "lost.zarr")
    (cid,) = write_clips(ds, SynthSettings(actions=["open"], frames=2, size="32x24"), progress=False)
    ds.clip(cid).mark_step("ingest", key="k", status="done", seconds=0.1)
    out = _clip_outcomes(ds, cid, _LostClip(), STEP_NAMES)
    assert out["hands"]["state"] == "failed" and "KilledWorker" in out["hands"]["error"]
    assert all(o["state"] == "not_ready" and not o["error"] for s, o in out.items() if s != "hands")


@pytest.fixture(scope="module")
def dask_address():
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        yield cluster.scheduler_address


def test_the_robot_is_checked_on_a_dask_worker(dask_address, tmp_path):
    check_robot("ur10_2f85", dask_address)  # a good robot passes
    missing = tmp_path / "nowhere.urdf"
    with pytest.raises(RunInputError, match="--robot .*nowhere.urdf"):
        check_robot(str(missing), dask_address)


def test_the_backends_are_checked_on_a_dask_worker_in_the_same_call(dask_address, tmp_path):
    from embodiswap.tasks.settings import PipelineSettings

    good = PipelineSettings()
    check_robot("ur10_2f85", dask_address, settings=good)
    bad = good.model_validate({**good.model_dump(), "inpaint": {"name": "lama", "options": {"checkpoint": str(tmp_path / "big-lama.pt")}}})
    with pytest.raises(RunInputError, match="inpaint backend 'lama': .*big-lama.pt' given as 'checkpoint' does not exist"):
        check_robot("ur10_2f85", dask_address, settings=bad)


def test_an_unreachable_scheduler_is_refused_clearly(monkeypatch):
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(run_cmd, "SCHEDULER_CONNECT_TIMEOUT_S", 2.0)
    with pytest.raises(RunInputError, match="cannot reach the Dask scheduler.*fix the address"):
        check_robot("ur10_2f85", f"tcp://127.0.0.1:{port}")


def test_clips_go_to_the_runner_largest_first(tmp_path):
    from embodiswap.storage.sources.synthetic import SynthSettings, write_clips

    ds = Dataset.create(tmp_path / "sizes.zarr")
    (have,) = write_clips(ds, SynthSettings(actions=["open"], frames=3, size="32x24"), progress=False)  # 3 x 32 x 24
    entries = [{"clip_id": "small", "attrs": {"num_frames": 2, "size": [32, 24]}},
               {"clip_id": have, "attrs": None},  # already in the dataset: its own attributes say
               {"clip_id": "big", "attrs": {"num_frames": 9, "size": [64, 48]}},
               {"clip_id": "small-too", "attrs": {"num_frames": 2, "size": [32, 24]}},
               {"clip_id": "unknown", "attrs": None}]
    assert [e["clip_id"] for e in largest_first(ds, entries)] == ["big", have, "small", "small-too", "unknown"]
