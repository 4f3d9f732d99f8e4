"""The dashboard's Policy section: trained model folders, their loss curves and evaluation tables,
a training form generated from `TrainRequest` (+ `TrainSettings`), and an Evaluate button.

Pages: `/policy` (the model folders), `/policy/train` (the form). API: `GET /api/models`,
`GET /api/models/{name}`, `POST /api/train`, `POST /api/models/{name}/evaluate`; the loss curve is
`GET /files/models/{name}/loss.png`. A model folder is a folder directly under the data root that
holds a `PolicyRunDir`'s `config.json` or `split.json`; every name and path goes through `DataRoot`.
Training and evaluation run as the Prefect deployments `embodiswap-train/dashboard` and
`embodiswap-evaluate/dashboard`, served beside `dashboard_run` (see `deployment.py`).
"""

from __future__ import annotations

import json
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse
from pydantic import BaseModel, ValidationError
from starlette.concurrency import run_in_threadpool

from embodiswap.flows.dashboard.datasets import NotFound
from embodiswap.flows.dashboard.forms import FormError, FormField, _messages, _plain
from embodiswap.flows.dashboard.paths import DATASET_SUFFIX, NAME_RE, DataRoot, OutsideDataRoot
from embodiswap.flows.dashboard.runs import RunConflict, _describe

TRAIN_FLOW = "embodiswap-train"
EVALUATE_FLOW = "embodiswap-evaluate"
DEPLOYMENT_NAME = "dashboard"
TRAIN_DEPLOYMENT = f"{TRAIN_FLOW}/{DEPLOYMENT_NAME}"
EVALUATE_DEPLOYMENT = f"{EVALUATE_FLOW}/{DEPLOYMENT_NAME}"
# Files whose presence makes a folder a model folder (written before the first epoch).
MARKERS = ("config.json", "split.json")
# TrainRequest fields the web form does not offer: the flow server decides threads and device.
SKIP = ("threads",)

Starter = Callable[[str, dict[str, Any], list[str]], Awaitable[dict[str, Any]]]
"""`starter(deployment, parameters, tags)` -> the started run (see `start_deployment`)."""


def model_tag(name: str) -> str:
    return f"model:{name}"


# --------------------------------------------------------------------------- model folders


def model_path(root: DataRoot, name: str) -> Path:
    """`<root>/<name>` for a model folder name (one component; not a dataset's `.zarr`)."""
    name = str(name)
    if not NAME_RE.match(name) or len(name) > 128 or name.endswith(DATASET_SUFFIX):
        raise OutsideDataRoot(f"model folder name {name!r} is not valid: use letters, digits, '_', '-' and '.' "
                              "(one folder directly under the data root, no '/', no leading '.', not '*.zarr')")
    return root.resolve(name, what="model folder")


def model_names(root: DataRoot) -> list[str]:
    """Folders directly under the root that hold a model folder's files."""
    if not root.root.is_dir():
        return []
    return [p.name for p in sorted(root.root.iterdir())
            if p.is_dir() and NAME_RE.match(p.name) and not p.name.endswith(DATASET_SUFFIX) and root.inside(p)
            and any((p / m).is_file() for m in MARKERS)]


def _read(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def parse_eval_markdown(text: str) -> dict[str, Any]:
    """eval.md as {"title", "tables": [{"header": [...], "rows": [[...]]}], "notes": [lines]} for an
    HTML table (the template escapes every cell: nothing from the file is rendered as HTML)."""
    title, tables, notes, current = "", [], [], None
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("|") and s.endswith("|"):
            cells = [c.strip() for c in s[1:-1].split("|")]
            if current is None:
                current = {"header": cells, "rows": []}
                tables.append(current)
            elif not all(set(c) <= set("-: ") and c for c in cells):
                current["rows"].append(cells)
            continue
        current = None
        if s.startswith("# ") and not title:
            title = s[2:]
        elif s:
            notes.append(s)
    return {"title": title, "tables": tables, "notes": notes}


def model_info(root: DataRoot, name: str, *, detail: bool = False) -> dict[str, Any]:
    """What the Policy page shows of one model folder."""
    path = model_path(root, name)
    if not (path.is_dir() and any((path / m).is_file() for m in MARKERS)):
        raise NotFound(f"no model folder {name!r} under the data root (train one from /policy/train)")
    from embodiswap.storage.policy_data import PolicyRunDir

    run = PolicyRunDir(path)
    config = _read(run.config) or {}
    split = _read(run.split) or {}
    history = _read(run.history) or {}
    summary = _read(run.summary)
    request = config.get("request") or {}
    policy = config.get("policy") or {}
    pretrained = policy.get("pretrained")
    data = request.get("data")
    data_rel = None
    if data and root.inside(Path(data)):
        data_rel = root.relative(Path(data)).removesuffix(DATASET_SUFFIX)
    epochs = history.get("epochs") or []
    info: dict[str, Any] = {
        "name": name,
        "action": request.get("action") or split.get("action"),
        "backbone": request.get("backbone"),
        "weights": None if pretrained is None else ("pretrained" if pretrained else "random weights"),
        "synthetic": config.get("synthetic"),
        "honesty": config.get("honesty"),
        "dataset": data_rel,
        "epochs_done": len(epochs),
        "epochs_planned": (config.get("settings") or {}).get("epochs"),
        "finished": summary is not None,
        "final_train_l1": epochs[-1].get("train_l1") if epochs else None,
        "final_held_out_l1": epochs[-1].get("held_out_l1") if epochs else None,
        "held_out_clips": split.get("held_out", []),
        "loss_png": f"/files/models/{name}/loss.png" if run.loss_png.is_file() else None,
        "evaluated": run.eval_md.is_file(),
        "evaluation": parse_eval_markdown(run.eval_md.read_text()) if run.eval_md.is_file() else None,
    }
    if detail:
        info["eval"] = _read(run.eval_json)
        info["summary"] = summary
    return info


def list_models(root: DataRoot) -> list[dict[str, Any]]:
    return [model_info(root, n) for n in model_names(root)]


# --------------------------------------------------------------------------- the training form


def _fields_of(model: type[BaseModel], prefix: str, skip: tuple[str, ...]) -> list[FormField]:
    out = []
    for name, f in model.model_fields.items():
        if name in skip:
            continue
        ann = _plain(f.annotation)
        help_ = (f.description or "").strip()
        default = None if f.is_required() else f.get_default(call_default_factory=True)
        label = name.replace("_", " ")
        key = prefix + name
        if get_origin(ann) is Literal:
            out.append(FormField(key, label, "select", help_, default, tuple(str(a) for a in get_args(ann))))
        elif ann is bool:
            out.append(FormField(key, label, "checkbox", help_, bool(default)))
        elif ann in (int, float):
            out.append(FormField(key, label, "number", help_, default))
        else:
            out.append(FormField(key, label, "text", help_, default, required=f.is_required()))
    return out


def train_fields(root: DataRoot) -> list[FormField]:
    """The form's inputs: TrainRequest's fields (data a choice among the root's datasets, out a
    folder name under the root), then TrainSettings' as `settings.<name>`."""
    from embodiswap.flows.policy import TrainRequest
    from embodiswap.models.policy.backbones import BACKBONES
    from embodiswap.models.policy.policy import TrainSettings
    from embodiswap.tasks.settings import ACTIONS

    fields = []
    for f in _fields_of(TrainRequest, "", SKIP):
        if f.name == "data":
            f = FormField("data", "dataset", "select", "Dataset under the data root to train on (made by `embodiswap run` "
                          "or the Datasets page).", None, tuple(root.dataset_names()), required=True)
        elif f.name == "out":
            f = FormField("out", "model folder", "text", "Name of the model folder, written to <data root>/<name>; "
                          "an existing folder is resumed (like `embodiswap train --out`).", None, required=True)
        elif f.name == "action":
            f = FormField("action", "action", "select", f.help, None, ACTIONS, required=True)
        elif f.name == "backbone":
            f = FormField("backbone", "backbone", "text", f.help, "vjepa-tiny", suggestions=tuple(sorted(BACKBONES)))
        elif f.name == "checkpoint":
            f = FormField("checkpoint", "checkpoint", "text", f.help + " A path relative to the data root.", None)
        fields.append(f)
    return fields + _fields_of(TrainSettings, "settings.", ())


def train_payload_from_form(form: Any, root: DataRoot) -> dict[str, Any]:
    """A form submission (multi-dict) as {TrainRequest fields..., "settings": {...}}; empty inputs keep defaults."""
    payload: dict[str, Any] = {}
    settings: dict[str, Any] = {}
    for f in train_fields(root):
        target, key = (settings, f.name.split(".", 1)[1]) if f.name.startswith("settings.") else (payload, f.name)
        if f.kind == "checkbox":
            target[key] = f.name in form and form.get(f.name) not in ("", "off", "false")
        else:
            v = form.get(f.name)
            if v is not None and str(v).strip() != "":
                target[key] = str(v).strip()
    payload["settings"] = settings
    return payload


def train_request_from_payload(payload: dict[str, Any], root: DataRoot):
    """Validate {TrainRequest fields..., "settings": {TrainSettings}} with every path inside the root.

    `data` is a dataset name, `out` a model folder name, `checkpoint` a path relative to the root.
    Returns (TrainRequest, TrainSettings); raises `FormError` naming the field.
    """
    from embodiswap.flows.policy import TrainRequest
    from embodiswap.models.policy.policy import TrainSettings

    data = dict(payload)
    raw_settings = data.pop("settings", None) or {}
    try:
        if not isinstance(raw_settings, dict):
            raise FormError("settings: must be an object of TrainSettings fields")
        if not data.get("data"):
            raise FormError("data: choose a dataset under the data root")
        if not data.get("out"):
            raise FormError("out: a model folder name is required")
        data["data"] = str(root.dataset_path(str(data["data"]), must_exist=True))
        data["out"] = str(model_path(root, str(data["out"])))
        if data.get("checkpoint"):
            data["checkpoint"] = str(root.resolve(str(data["checkpoint"]), must_exist=True, what="checkpoint"))
        req = TrainRequest.model_validate(data)
        settings = TrainSettings.model_validate(raw_settings)
    except OutsideDataRoot as exc:
        raise FormError(str(exc)) from None
    except ValidationError as exc:
        raise FormError(_messages(exc)) from None
    from embodiswap.models.policy.backbones import BACKBONES

    if req.backbone not in BACKBONES:
        raise FormError(f"backbone: unknown backbone {req.backbone!r}; known: {', '.join(sorted(BACKBONES))}")
    return req, settings


def evaluate_parameters(root: DataRoot, name: str) -> dict[str, str]:
    """The evaluate flow's parameters for a model folder: the dataset it was trained on, both inside the root."""
    path = model_path(root, name)
    config = _read(path / "config.json")
    if not config:
        raise FormError(f"model folder {name!r} has no config.json yet: wait for its training to start, or train it")
    data = (config.get("request") or {}).get("data")
    if not data or not root.inside(Path(data)):
        raise FormError(f"model folder {name!r} was trained on {data!r}, which is not a dataset under the data root")
    if not Path(data).is_dir():
        raise FormError(f"model folder {name!r}: its dataset {root.relative(Path(data))} no longer exists")
    if not (path / "model.pt").is_file() and not (path / "checkpoint.pt").is_file():
        raise FormError(f"model folder {name!r} has no finished epoch to evaluate yet")
    return {"data": str(Path(data).resolve()), "model_dir": str(path)}


# --------------------------------------------------------------------------- Prefect


async def deployment_ready(deployment: str) -> bool:
    """True while a flow server serves `deployment` (registered, not paused)."""
    from prefect.client.orchestration import get_client

    async with get_client() as client:
        try:
            dep = await client.read_deployment_by_name(deployment)
        except Exception:
            return False
    return not dep.paused


async def latest_tagged_run(tag: str, ui_url: str | None = None) -> dict[str, Any] | None:
    """The newest flow run carrying `tag` (e.g. `model:<name>`), or None."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterTags
    from prefect.client.schemas.sorting import FlowRunSort

    async with get_client() as client:
        runs = await client.read_flow_runs(flow_run_filter=FlowRunFilter(tags=FlowRunFilterTags(all_=[tag])),
                                           sort=FlowRunSort.EXPECTED_START_TIME_DESC, limit=1)
    return _describe(runs[0], ui_url) if runs else None


def prefect_starter(ui_url: str | None) -> Starter:
    """The real starter: refuse while the model folder has an active run, then create a flow run and return at once."""

    async def start(deployment: str, parameters: dict[str, Any], tags: list[str]) -> dict[str, Any]:
        from prefect.deployments import arun_deployment

        if not await deployment_ready(deployment):
            raise RunConflict(f"no flow server has registered the deployment {deployment}: start `embodiswap dashboard` "
                              "(without --no-flows), or `python -m embodiswap.flows.dashboard.deployment --data-root DIR`")
        cur = await latest_tagged_run(tags[0], ui_url)
        if cur is not None and not cur["final"]:
            raise RunConflict(f"{tags[0]} already has a run in progress ({cur['state']}): {cur['url'] or cur['id']}")
        run = await arun_deployment(deployment, parameters=parameters, timeout=0, tags=tags, as_subflow=False)
        return _describe(run, ui_url)

    return start


# --------------------------------------------------------------------------- the router


@dataclass
class PolicySection:
    """What the router needs from the app: the root, a page renderer, a multi-dict form parser, the starter."""

    root: DataRoot
    page: Callable[..., HTMLResponse]
    form: Callable[[bytes], Any]
    starter: Starter | None
    """None when no Prefect API is reachable: starting is refused with a message."""
    latest: Callable[[str], Awaitable[dict[str, Any] | None]] | None = None
    """`latest(tag)` -> the newest run with that tag (shown beside each model folder); None: not shown."""


def make_router(s: PolicySection) -> APIRouter:
    """The Policy pages, JSON API and loss-curve file route."""
    router = APIRouter()
    root = s.root

    def _error(status: int, message: str) -> JSONResponse:
        return JSONResponse({"error": message}, status_code=status)

    async def _start(deployment: str, parameters: dict[str, Any], name: str, mode: str) -> dict[str, Any]:
        if s.starter is None:
            raise RunConflict("no Prefect API: start the dashboard with `embodiswap dashboard` to train or evaluate")
        run = await s.starter(deployment, parameters, [model_tag(name), f"mode:{mode}"])
        return run | {"model": name, "mode": mode}

    async def _train(payload: dict[str, Any]) -> dict[str, Any]:
        req, settings = await run_in_threadpool(train_request_from_payload, payload, root)
        name = Path(req.out).name
        return await _start(TRAIN_DEPLOYMENT, {"request": req.model_dump(mode="json"),
                                               "settings": settings.model_dump(mode="json")}, name, "train")

    async def _evaluate(name: str) -> dict[str, Any]:
        params = await run_in_threadpool(evaluate_parameters, root, name)
        return await _start(EVALUATE_DEPLOYMENT, params, name, "evaluate")

    async def _with_runs(models: list[dict[str, Any]]) -> list[dict[str, Any]]:
        if s.latest is None:
            return models
        out = []
        for m in models:
            try:
                run = await s.latest(model_tag(m["name"]))
            except Exception as exc:  # the page still shows the folder when Prefect is away
                run = {"state": "Unknown", "final": True, "error": f"Prefect API not reachable: {exc}"}
            out.append(m | {"run": run})
        return out

    async def _models() -> list[dict[str, Any]]:
        return await _with_runs(await run_in_threadpool(list_models, root))

    def _train_page(request: Request, values: dict, error: str | None, status: int = 200):
        return s.page(request, "policy_train.html", {"fields": train_fields(root), "values": values, "error": error,
                                                     "datasets": root.dataset_names()}, status)

    @router.get("/policy", response_class=HTMLResponse)
    async def policy_page(request: Request, run: str | None = None, url: str | None = None, error: str | None = None):
        models = await _models()
        return s.page(request, "policy.html", {"models": models, "started": run, "started_url": url, "error": error})

    @router.get("/policy/train", response_class=HTMLResponse)
    async def train_form(request: Request):
        return _train_page(request, {}, None)

    @router.post("/policy/train")
    async def train_submit(request: Request):
        form = s.form(await request.body())
        try:
            payload = train_payload_from_form(form, root)
            run = await _train(payload)
        except (FormError, RunConflict) as exc:
            return _train_page(request, dict(form), str(exc), 400)
        return RedirectResponse(_started_url(run), status_code=303)

    @router.post("/policy/models/{name}/evaluate")
    async def evaluate_submit(request: Request, name: str):
        try:
            run = await _evaluate(name)
        except (FormError, RunConflict) as exc:
            models = await _models()
            return s.page(request, "policy.html", {"models": models, "started": None, "started_url": None,
                                                   "error": str(exc)}, 400)
        return RedirectResponse(_started_url(run), status_code=303)

    def _started_url(run: dict[str, Any]) -> str:
        from urllib.parse import urlencode

        q = {"run": run.get("id", "")}
        if run.get("url"):
            q["url"] = run["url"]
        return f"/policy?{urlencode(q)}#model-{run['model']}"

    @router.get("/api/models")
    async def api_models():
        return await _models()

    @router.get("/api/models/{name}")
    async def api_model(name: str):
        return (await _with_runs([await run_in_threadpool(model_info, root, name, detail=True)]))[0]

    @router.post("/api/train")
    async def api_train(body: dict[str, Any]):
        try:
            return await _train(body)
        except FormError as exc:
            return _error(422, str(exc))
        except RunConflict as exc:
            return _error(409, str(exc))

    @router.post("/api/models/{name}/evaluate")
    async def api_evaluate(name: str):
        try:
            return await _evaluate(name)
        except FormError as exc:
            return _error(422, str(exc))
        except RunConflict as exc:
            return _error(409, str(exc))

    @router.get("/files/models/{name}/loss.png")
    async def loss_png(name: str):
        path = (await run_in_threadpool(model_path, root, name)) / "loss.png"
        if not path.is_file() or not root.inside(path):
            raise NotFound(f"model folder {name!r} has no loss curve yet (loss.png is written when training ends)")
        return FileResponse(path, media_type="image/png", headers={"Cache-Control": "no-store"})

    return router

