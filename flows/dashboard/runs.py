"""Start the dashboard's deployments and read their runs through the Prefect API.

Each run's first tag names what it writes (`dataset:<name>` here, `model:<name>` for the policy
pages), so the runs of a dataset are found in Prefect itself (they survive a restart of the
dashboard) and a second run is refused while one with the same first tag is active (two writers
on one clip would write the same chunks). `start_deployment` does that for every deployment.
"""

from __future__ import annotations

from typing import Any

from embodiswap.flows.dashboard.deployment import DEPLOYMENT
from embodiswap.flows.requests import RunRequest


class RunConflict(RuntimeError):
    """A run of this dataset is already scheduled or running, or no flow server serves the deployment."""


def dataset_tag(name: str) -> str:
    return f"dataset:{name}"


def run_url(ui_url: str | None, flow_run_id: str) -> str | None:
    """The run's page in Prefect's UI."""
    return f"{ui_url.rstrip('/')}/runs/flow-run/{flow_run_id}" if ui_url else None


def _describe(run: Any, ui_url: str | None) -> dict[str, Any]:
    state = run.state
    return {
        "id": str(run.id),
        "name": run.name,
        "state": state.name if state else "Unknown",
        "state_type": state.type.value if state else "UNKNOWN",
        "final": bool(state and state.is_final()),
        "message": (state.message or "") if state else "",
        "tags": list(run.tags or []),
        "created": run.created.isoformat() if run.created else None,
        "url": run_url(ui_url, str(run.id)),
    }


async def latest_tagged_run(tag: str, ui_url: str | None = None) -> dict[str, Any] | None:
    """The newest flow run carrying `tag` (e.g. `dataset:<name>`, `model:<name>`), or None."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterTags
    from prefect.client.schemas.sorting import FlowRunSort

    async with get_client() as client:
        runs = await client.read_flow_runs(flow_run_filter=FlowRunFilter(tags=FlowRunFilterTags(all_=[tag])),
                                           sort=FlowRunSort.EXPECTED_START_TIME_DESC, limit=1)
    return _describe(runs[0], ui_url) if runs else None


async def latest_run(name: str, ui_url: str | None = None) -> dict[str, Any] | None:
    """The newest dashboard run of a dataset, or None."""
    return await latest_tagged_run(dataset_tag(name), ui_url)


async def start_deployment(deployment: str, parameters: dict[str, Any], tags: list[str], ui_url: str | None = None,
                           what: str | None = None) -> dict[str, Any]:
    """Create a flow run of `deployment` and return at once (it starts within seconds).

    Refused (`RunConflict`) while no flow server serves the deployment, or while the newest run
    with the same first tag has not finished.

    Args:
        deployment: "<flow>/<deployment>".
        parameters: the flow's parameters.
        tags: the run's tags, the first naming what it writes (`dataset:<name>`, `model:<name>`).
        ui_url: Prefect's UI, for the run's link.
        what: what the first tag names, for the refusal (default: the tag).
    """
    from prefect.deployments import arun_deployment

    if not await deployment_ready(deployment):
        raise RunConflict(f"no flow server has registered the deployment {deployment}: start `embodiswap dashboard` "
                          "(without --no-flows), or `python -m embodiswap.flows.dashboard.deployment --data-root DIR`")
    current = await latest_tagged_run(tags[0], ui_url)
    if current is not None and not current["final"]:
        raise RunConflict(f"{what or tags[0]} already has a run in progress ({current['state']}): {current['url'] or current['id']}")
    run = await arun_deployment(deployment, parameters=parameters, timeout=0, tags=tags, as_subflow=False)
    return _describe(run, ui_url)


async def start_run(name: str, req: RunRequest, settings: dict | None, mode: str, ui_url: str | None = None) -> dict[str, Any]:
    """Start the dataset deployment for a dataset (see `start_deployment`).

    Args:
        name: the dataset's name (its tag).
        req: the validated request (paths already inside the data root).
        settings: pipeline settings to run with instead of the request's (resume), or None.
        mode: `new`, `resume` or `retry-failed`, kept as a tag.
    """
    run = await start_deployment(DEPLOYMENT, {"request": req.model_dump(mode="json"), "settings": settings},
                                 [dataset_tag(name), f"mode:{mode}"], ui_url, what=f"dataset {name!r}")
    return run | {"dataset": name, "mode": mode}


async def deployment_ready(deployment: str = DEPLOYMENT) -> bool:
    """True while a flow server serves `deployment` (registered and not paused: a flow server
    pauses it when it stops, so its runs would wait for nobody)."""
    from prefect.client.orchestration import get_client

    async with get_client() as client:
        try:
            dep = await client.read_deployment_by_name(deployment)
        except Exception:
            return False
    return not dep.paused
