"""The flows the dashboard starts, and the process that serves them as Prefect deployments.

Three deployments, one `serve` process: `dashboard_run` (datasets), and the policy's `train_flow`
and `evaluate_flow` (`flows.policy`; the web app checks their paths against the data root).

`dashboard_run(request)` takes a RunRequest as a dict and calls the same code as `embodiswap
run` (`flows.commands.run.execute`), so a dataset started from the browser is made exactly as
one started from the terminal; the dataset flow is its subflow in Prefect's UI.

Why `flow.serve` and not a process work pool with `prefect worker start`: serving needs no work
pool, no code storage and no deployment step; the deployment lives exactly as long as the
dashboard (it is a child process that one Ctrl-C stops), and its flow runs are subprocesses of
it, so stopping its process group stops them. A work pool earns its place when workers run on
other machines; the Docker compose file runs this same module as its "worker" service.

Run as `python -m embodiswap.flows.dashboard.deployment --data-root DIR`; requests whose paths
leave the data root are refused here too, not only by the web app.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

from prefect import flow

FLOW_NAME = "embodiswap-dashboard-run"
DEPLOYMENT_NAME = "dashboard"
DEPLOYMENT = f"{FLOW_NAME}/{DEPLOYMENT_NAME}"
DATA_ROOT_ENV = "EMBODISWAP_DATA_ROOT"
# The policy's flows, served beside dashboard_run under the same deployment name (flows.dashboard.policy).
POLICY_FLOWS = ("embodiswap-train", "embodiswap-evaluate")


@flow(name=FLOW_NAME, log_prints=True)
def dashboard_run(request: dict[str, Any], settings: dict[str, Any] | None = None) -> dict[str, Any]:
    """Make or continue a dataset, like `embodiswap run`.

    Args:
        request: a `RunRequest` as a dict (`out` an absolute path inside the data root).
        settings: pipeline settings that replace the request's (resuming a dataset with the
            settings it was made with), or None.

    Returns:
        The run's summary (clips per state, steps that ran and came from the cache).
    """
    from embodiswap.flows.commands.run import execute
    from embodiswap.flows.dashboard.forms import check_paths
    from embodiswap.flows.dashboard.paths import DataRoot
    from embodiswap.flows.requests import RunRequest
    from embodiswap.storage.dataset import Dataset

    req = RunRequest.model_validate(request)
    root = os.environ.get(DATA_ROOT_ENV)
    if root:
        check_paths(req, DataRoot(root))
    if req.source != "existing":
        # Kept so that resuming replays the request: a killed run may not have created every clip.
        Dataset.create(req.out, attrs={"request": req.model_dump(mode="json")})
    summary = execute(req, settings)
    st = summary["clip_states"]
    print(f"{req.out}: {st['done']} done, {st['failed']} failed, {st['partial']} partial; "
          f"{summary['steps_ran']} steps ran, {summary['steps_cached']} from the cache")
    return {k: summary[k] for k in ("dataset", "clip_states", "per_step", "steps_ran", "steps_cached") if k in summary}


async def crash_orphans() -> list[str]:
    """Mark as Crashed the runs of this deployment left Pending or Running by a flow server that
    died without stopping them (SIGKILL, power loss): nobody runs them any more, and an active
    run blocks the dashboard from starting another on its dataset. Call it before serving; one
    flow server serves this deployment (the dashboard's own, or the compose file's worker)."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import (DeploymentFilter, DeploymentFilterName, FlowFilter, FlowFilterName,
                                                FlowRunFilter, FlowRunFilterState, FlowRunFilterStateType)
    from prefect.client.schemas.objects import StateType
    from prefect.states import Crashed

    async with get_client() as client:
        runs = await client.read_flow_runs(
            flow_filter=FlowFilter(name=FlowFilterName(any_=[FLOW_NAME, *POLICY_FLOWS])),
            deployment_filter=DeploymentFilter(name=DeploymentFilterName(any_=[DEPLOYMENT_NAME])),
            flow_run_filter=FlowRunFilter(state=FlowRunFilterState(type=FlowRunFilterStateType(
                any_=[StateType.PENDING, StateType.RUNNING]))),
        )
        for run in runs:
            await client.set_flow_run_state(run.id, Crashed(message="its flow server stopped without ending it"), force=True)
    return [str(r.id) for r in runs]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="serve the dashboard's flow as a Prefect deployment")
    parser.add_argument("--data-root", required=True, help="the only folder runs may read and write")
    parser.add_argument("--limit", type=int, default=4, help="runs at most this many flow runs at once")
    args = parser.parse_args(argv)
    os.environ[DATA_ROOT_ENV] = str(args.data_root)
    import asyncio

    for run_id in asyncio.run(crash_orphans()):
        print(f"marked flow run {run_id} Crashed: its flow server had stopped without ending it", flush=True)
    from prefect import serve

    from embodiswap.flows.policy import evaluate_flow, train_flow

    serve(dashboard_run.to_deployment(name=DEPLOYMENT_NAME, description="Start or resume a dataset from the EmbodiSwap dashboard"),
          train_flow.to_deployment(name=DEPLOYMENT_NAME, description="Train a policy from the EmbodiSwap dashboard"),
          evaluate_flow.to_deployment(name=DEPLOYMENT_NAME, description="Evaluate a model folder from the EmbodiSwap dashboard"),
          limit=args.limit, print_starting_message=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
