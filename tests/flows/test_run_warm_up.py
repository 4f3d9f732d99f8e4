"""The kinematics warm-up starts when ik or a step upstream of it computes (`tasks.base.run_step`
calls `tasks.robot_io.warm_once`), not on a run whose steps come from the cache."""

import numpy as np

from embodiswap.storage.dataset import ClipAttrs, Dataset
from embodiswap.tasks import base, robot_io
from embodiswap.tasks.base import StepJob, run_step
from embodiswap.tasks.settings import PipelineSettings


def test_the_warm_up_starts_when_ik_or_its_upstream_computes(tmp_path, monkeypatch):
    ds = Dataset.create(tmp_path / "d.zarr", attrs={"robot": "ur10_2f85"})
    ds.create_clip("c", ClipAttrs(source="test", action="open", hand="right", fps=30.0, K=np.eye(3).tolist(),
                                  size=(8, 6), num_frames=4))
    warmed = []
    monkeypatch.setattr(robot_io, "warm_once", warmed.append)
    settings = PipelineSettings().model_dump(mode="json")

    def run(step: str, key: str = "k") -> bool:
        job = StepJob(dataset=str(ds.path), clip_id="c", step=step, key=key, settings=settings)
        return run_step(job, lambda ctx: None, "").cached

    assert base._ik_and_upstream() >= {"ik", "retarget", "camera", "segment", "hands", "ingest"}
    assert "inpaint" not in base._ik_and_upstream() and "quality" not in base._ik_and_upstream()
    assert not run("hands") and warmed == ["ur10_2f85"]  # hands computes: ik will run after it
    assert run("hands") and warmed == ["ur10_2f85"]  # from the cache: no second warm-up
    assert not run("quality") and warmed == ["ur10_2f85"]  # downstream of ik: nothing to warm for
    assert not run("ik", "k2") and warmed == ["ur10_2f85", "ur10_2f85"]  # ik itself, a new key


def test_warm_once_starts_one_thread_per_robot_and_the_run_joins_it(monkeypatch):
    started = []

    class FakeThread:
        def __init__(self, name):
            self.name, self.joined = name, False
            started.append(self)

        def join(self, timeout=None):
            self.joined = True

    monkeypatch.setattr(robot_io, "_WARMING", {})
    monkeypatch.setattr(robot_io, "warm_kinematics", FakeThread)
    robot_io.warm_once("ur10_2f85")
    robot_io.warm_once("ur10_2f85")
    robot_io.warm_once("panda")
    assert [t.name for t in started] == ["ur10_2f85", "panda"]
    robot_io.join_warm_ups()
    assert all(t.joined for t in started)
