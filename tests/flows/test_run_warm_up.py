"""`embodiswap run` warms the kinematics only when some clip has its ik step to do
(`flows/commands/run.ik_may_run`): a rerun whose steps all come from the cache does not pay for it."""

import numpy as np

from embodiswap.flows.commands.run import ik_may_run
from embodiswap.storage.dataset import ClipAttrs, Dataset


def test_a_run_warms_only_when_some_clip_has_its_ik_step_to_do(tmp_path):
    out = tmp_path / "d.zarr"
    entries = [{"clip_id": "a"}, {"clip_id": "b"}]
    assert ik_may_run(out, entries)  # a new dataset
    ds = Dataset.create(out, attrs={"robot": "ur10_2f85"})
    for cid in ("a", "b"):
        ds.create_clip(cid, ClipAttrs(source="test", action="open", hand="right", fps=30.0, K=np.eye(3).tolist(), size=(8, 6), num_frames=4))
    ds.clip("a").mark_step("ik", key="k", status="done")
    assert ik_may_run(out, entries)  # b has it to do
    ds.clip("b").mark_step("ik", key="k", status="failed", reason="out of reach")
    assert ik_may_run(out, entries)  # a failed step runs again
    ds.clip("b").mark_step("ik", key="k", status="done")
    assert not ik_may_run(out, entries)  # everything from the cache: no warm-up
    assert ik_may_run(out, [*entries, {"clip_id": "c"}])  # a clip not in the dataset yet
    (out / "clips" / "a" / "zarr.json").write_text("{ garbled")
    assert ik_may_run(out, entries)  # a damaged clip: the run reports it; warming does no harm
