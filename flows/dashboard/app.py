"""The dashboard's web app: pages (Jinja2 templates, a little JavaScript) and a JSON API, on
FastAPI, which Prefect already brings.

Pages: `/` the datasets, `/new` start a dataset, `/datasets/{name}` a dataset (resume, retry
failed, live progress), `/datasets/{name}/clips/{clip}` a clip (thumbnails, steps, the Rerun
viewer). API: `GET /api/datasets`, `GET /api/datasets/{name}`, `GET /api/datasets/{name}/clips/{clip}`,
`GET .../frames/{kind}/{t}.jpg`, `GET /files/{name}/{clip}.rrd`, `POST /api/runs`,
`POST /api/datasets/{name}/resume`, `POST /api/datasets/{name}/retry-failed`.

Every name from a URL goes through `DataRoot`; the app serves no other file than those above.
The policy's training and evaluation pages are one more router (`flows.dashboard.policy`), in
`SECTIONS` and included in `create_app` beside the dataset routes.
"""

from __future__ import annotations

import asyncio
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from fastapi import APIRouter, FastAPI, Request
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from fastapi.templating import Jinja2Templates
from starlette.concurrency import run_in_threadpool

from embodiswap.flows.dashboard import boundaries as bnd
from embodiswap.flows.dashboard import datasets as dsv
from embodiswap.flows.dashboard.forms import FormError, form_fields, payload_from_form, request_from_payload, resume_request
from embodiswap.flows.dashboard.paths import DataRoot, OutsideDataRoot
from embodiswap.flows.dashboard.policy import PolicySection, Starter, make_router, prefect_starter
from embodiswap.flows.dashboard.runs import RunConflict, latest_run, latest_tagged_run, start_run
from embodiswap.storage.boundaries import BoundaryError
from embodiswap.storage.dataset import DatasetError

HERE = Path(__file__).resolve().parent
# The sections in the navigation bar: (title, path). Training and evaluation join here.
SECTIONS: list[tuple[str, str]] = [("Datasets", "/"), ("Start a dataset", "/new"), ("Policy", "/policy")]


@dataclass(frozen=True)
class DashboardConfig:
    """What the app needs to know about the stack around it."""

    data_root: Path
    """The only folder the app reads and writes; datasets are `<data_root>/<name>.zarr`."""
    prefect_ui_url: str | None = None
    """Prefect's UI (e.g. http://127.0.0.1:4200), for links to runs; None hides the links."""
    viewer_port: int | None = None
    """Port of the Rerun web viewer on this host; None shows no viewer."""
    prefect: bool = True
    """Whether a Prefect API is reachable (PREFECT_API_URL); without it the app only shows datasets."""
    allowed_hosts: tuple[str, ...] = ()
    """Host names a POST may be addressed to (the Host header), e.g. 127.0.0.1 and localhost;
    empty: any host, the same-origin check alone (a DNS-rebinding page then passes it)."""
    allow_network: tuple[str, ...] = ()
    """Network settings the web form may set (``dask_address`` values such as tcp://10.0.0.5:8786);
    empty: a form or JSON post that sets one is refused (403). `embodiswap dashboard --allow-dask`."""


UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
NETWORK_FIELDS = ("dask_address", "prefect_api_url", "api_url")
"""Request fields that make the flow connect somewhere; the web may set them only from the allow-list."""


def same_origin_problem(method: str, headers, allowed_hosts: tuple[str, ...] = ()) -> str | None:
    """Why a request that changes something must be refused (cross-origin, odd Host), or None.

    A browser sends ``Origin`` with every cross-origin POST (and ``Referer`` mostly); both must
    name this very server (scheme, host and port of the ``Host`` header). Clients that send
    neither (curl, scripts on this machine) are not browsers a page could drive, and pass.
    """
    if method.upper() not in UNSAFE_METHODS:
        return None
    host = (headers.get("host") or "").strip().lower()
    if allowed_hosts:
        name = host.rsplit(":", 1)[0].strip("[]") if not host.startswith("[") else host[1:].split("]")[0]
        if name not in {h.lower() for h in allowed_hosts}:
            return f"host {host!r} is not one this dashboard serves ({', '.join(allowed_hosts)})"
    origin = headers.get("origin")
    referer = headers.get("referer")
    if origin is None and referer is None:
        return None
    for label, value in (("Origin", origin), ("Referer", referer)):
        if value is None:
            continue
        try:
            parts = urlsplit(value)
            netloc = parts.netloc.lower()
        except ValueError:
            return f"{label} {value[:80]!r} is not a URL"
        if value == "null" or not netloc or netloc != host:
            return f"cross-origin request ({label} {value[:80]!r}, this server is {host!r}): refused"
    return None


def network_problem(payload: dict[str, Any] | None, allowed: tuple[str, ...]) -> str | None:
    """Why a request's network settings may not come from the web (not on the allow-list), or None."""
    for key in NETWORK_FIELDS:
        value = (payload or {}).get(key)
        if value and str(value) not in allowed:
            return (f"{key}={str(value)[:100]!r} makes the run connect to the network and cannot be set from the web; "
                    f"start the dashboard with --allow-dask {str(value)[:100]} to allow it")
    return None


class _Form(dict):
    """An urlencoded form as {name: [values]} with the multi-dict methods the form code uses
    (the form has no file inputs, so the standard library parses it; no python-multipart)."""

    def getlist(self, key: str) -> list[str]:
        return list(super().get(key, []))

    def get(self, key: str, default=None):
        values = super().get(key)
        return values[0] if values else default


class NetworkRefused(Exception):
    """A web request asked for a network setting that is not on the dashboard's allow-list."""


def _origin_port(origin: str) -> int | None:
    try:
        return urlsplit(origin).port
    except ValueError:
        return None


def _error(status: int, message: str) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status)


def create_app(config: DashboardConfig, policy_starter: Starter | None = None) -> FastAPI:
    """The FastAPI app for one data root.

    Args:
        config: the stack around the app.
        policy_starter: starts the training and evaluation deployments (`flows.dashboard.policy.Starter`);
            None: Prefect's (`prefect_starter`) when `config.prefect`, else starting is refused.
    """
    root = DataRoot(config.data_root)
    app = FastAPI(title="EmbodiSwap dashboard", docs_url="/api/docs", redoc_url=None, openapi_url="/api/openapi.json")
    templates = Jinja2Templates(directory=str(HERE / "templates"))
    templates.env.filters["tojson_pretty"] = lambda v: json.dumps(v, indent=2, sort_keys=True, default=str)
    app.mount("/static", StaticFiles(directory=str(HERE / "static")), name="static")
    start_lock = asyncio.Lock()

    @app.exception_handler(dsv.NotFound)
    async def _not_found(request: Request, exc: dsv.NotFound):
        return _error(404, str(exc)) if _wants_json(request) else _page(request, "error.html", {"message": str(exc)}, 404)

    @app.exception_handler(OutsideDataRoot)
    async def _outside(request: Request, exc: OutsideDataRoot):
        return _error(400, str(exc)) if _wants_json(request) else _page(request, "error.html", {"message": str(exc)}, 400)

    @app.exception_handler(FormError)
    async def _form_error(request: Request, exc: FormError):  # a request that cannot run as given
        return _error(422, str(exc)) if _wants_json(request) else _page(request, "error.html", {"message": str(exc)}, 400)

    @app.exception_handler(RunConflict)
    async def _run_conflict(request: Request, exc: RunConflict):  # a run already active, or no flow server
        return _error(409, str(exc)) if _wants_json(request) else _page(request, "error.html", {"message": str(exc)}, 409)

    @app.exception_handler(OSError)
    async def _os_error(request: Request, exc: OSError):  # a name too long for the file system, a bad byte
        msg = f"cannot use that name or path ({exc.strerror or type(exc).__name__})"
        return _error(400, msg) if _wants_json(request) else _page(request, "error.html", {"message": msg}, 400)

    @app.exception_handler(DatasetError)
    async def _dataset_error(request: Request, exc: DatasetError):
        return _error(404, str(exc)) if _wants_json(request) else _page(request, "error.html", {"message": str(exc)}, 404)

    @app.middleware("http")
    async def _same_origin(request: Request, call_next):
        problem = same_origin_problem(request.method, request.headers, config.allowed_hosts)
        if problem:
            return _error(403, problem) if _wants_json(request) or request.method != "GET" else Response(problem, 403)
        return await call_next(request)

    def _wants_json(request: Request) -> bool:
        p = request.url.path
        return p.startswith("/api/") or p.startswith("/files/")

    def _page(request: Request, template: str, ctx: dict[str, Any], status: int = 200) -> HTMLResponse:
        base = {"sections": SECTIONS, "prefect_ui_url": config.prefect_ui_url, "viewer_port": config.viewer_port,
                "data_root": str(root.root)}
        return templates.TemplateResponse(request, template, base | ctx, status_code=status)

    async def _with_run(summary: dict[str, Any]) -> dict[str, Any]:
        run = None
        if config.prefect:
            try:
                run = await latest_run(summary["name"], config.prefect_ui_url)
            except Exception as exc:  # the page still shows the dataset when Prefect is away
                run = {"state": "Unknown", "final": True, "error": f"Prefect API not reachable: {exc}"}
        return summary | {"run": run}

    async def _start(name: str, req, settings, mode: str) -> dict[str, Any]:
        problem = network_problem(req.model_dump(), config.allow_network)
        if problem:
            raise NetworkRefused(problem)
        await run_in_threadpool(dsv.check_writable_tree, root, name)
        if not config.prefect:
            raise RunConflict("no Prefect API: start the dashboard with `embodiswap dashboard` to run flows")
        async with start_lock:
            return await start_run(name, req, settings, mode, config.prefect_ui_url)

    # -- pages ------------------------------------------------------------------------------

    pages = APIRouter()

    @pages.get("/favicon.ico", include_in_schema=False)
    async def favicon():
        return Response(status_code=204)

    @pages.get("/", response_class=HTMLResponse)
    async def index(request: Request):
        items = await run_in_threadpool(dsv.list_datasets, root)
        return _page(request, "index.html", {"datasets": items})

    @pages.get("/new", response_class=HTMLResponse)
    async def new_form(request: Request):
        return _page(request, "new.html", {"fields": form_fields(), "values": {}, "error": None})

    @pages.post("/new")
    async def new_submit(request: Request):
        form = _Form(parse_qs((await request.body()).decode("utf-8", "replace"), keep_blank_values=True))
        payload = payload_from_form(form)
        try:
            req = request_from_payload(payload, root)
            name = str(payload["out"])
            run = await _start(name, req, None, "new")
        except (FormError, RunConflict, NetworkRefused, OutsideDataRoot) as exc:
            values = dict(form)
            return _page(request, "new.html", {"fields": form_fields(), "values": values, "error": str(exc)},
                         403 if isinstance(exc, NetworkRefused) else 400)
        return RedirectResponse(f"/datasets/{name}?run={run['id']}", status_code=303)

    async def _summary_or_run(name: str) -> dict[str, Any]:
        """The dataset's summary with its latest run; a dataset not made yet needs a run that makes it."""
        if root.dataset_path(name).is_dir():
            return await _with_run(await run_in_threadpool(dsv.dataset_summary, root, name) | {"exists": True})
        found = await _with_run({"name": name, "exists": False})
        if not found["run"] or found["run"].get("error"):
            raise dsv.NotFound(f"no dataset {name!r} under the data root, and no run making it")
        return found

    @pages.get("/datasets/{name}", response_class=HTMLResponse)
    async def dataset_page(request: Request, name: str):
        d = await _summary_or_run(name)
        if not d["exists"]:  # a run just started from the form has not created it yet
            d |= {"clips": {}, "clip_states": {"done": 0, "failed": 0, "partial": 0}, "progress":
                  {"finished_steps": 0, "total_steps": 0}, "pending": True}
        return _page(request, "dataset.html", {"d": d})

    @pages.get("/datasets/{name}/clips/{clip_id}", response_class=HTMLResponse)
    async def clip_page(request: Request, name: str, clip_id: str):
        detail = await run_in_threadpool(dsv.clip_detail, root, name, clip_id)
        return _page(request, "clip.html", {"c": detail})

    # -- JSON API -----------------------------------------------------------------------------

    api = APIRouter(prefix="/api")

    @api.get("/health")
    async def health():
        return {"ok": True}

    @api.get("/datasets")
    async def api_datasets():
        return await run_in_threadpool(dsv.list_datasets, root)

    @api.get("/datasets/{name}")
    async def api_dataset(name: str):
        return await _summary_or_run(name)

    @api.get("/datasets/{name}/clips/{clip_id}")
    async def api_clip(name: str, clip_id: str):
        return await run_in_threadpool(dsv.clip_detail, root, name, clip_id)

    # the clip page's Therblig boundary editor (flows/dashboard/boundaries.py; boundaries.json)
    @api.get("/datasets/{name}/clips/{clip_id}/boundary")
    async def api_boundary(name: str, clip_id: str):
        return await run_in_threadpool(bnd.boundary_detail, root, name, clip_id)

    @api.post("/datasets/{name}/clips/{clip_id}/boundary")
    async def api_boundary_save(name: str, clip_id: str, body: dict[str, Any]):
        try:
            return await run_in_threadpool(bnd.save_boundary, root, name, clip_id, body)
        except BoundaryError as exc:
            return _error(422, str(exc))

    @api.get("/datasets/{name}/clips/{clip_id}/frames/{kind}/{t}.jpg")
    async def api_frame(name: str, clip_id: str, kind: str, t: int, w: int = 320):
        data = await run_in_threadpool(dsv.frame_jpeg, root, name, clip_id, kind, t, w)
        return Response(data, media_type="image/jpeg", headers={"Cache-Control": "no-store"})

    @api.post("/runs")
    async def api_runs(body: dict[str, Any]):
        try:
            problem = network_problem(body, config.allow_network)
            if problem:
                raise NetworkRefused(problem)
            req = request_from_payload(body, root)
            return await _start(str(body["out"]), req, None, "new")
        except NetworkRefused as exc:
            return _error(403, str(exc))

    async def _resume(name: str, only_failed: bool):
        try:
            req, settings = await run_in_threadpool(resume_request, root, name, only_failed=only_failed)
            return await _start(name, req, settings, "retry-failed" if only_failed else "resume")
        except NetworkRefused as exc:
            return _error(403, str(exc))

    @api.post("/datasets/{name}/resume")
    async def api_resume(name: str):
        return await _resume(name, False)

    @api.post("/datasets/{name}/retry-failed")
    async def api_retry(name: str):
        return await _resume(name, True)

    # -- recordings for the Rerun viewer (another origin: it needs the CORS header) -------------

    files = APIRouter(prefix="/files")

    @files.get("/{name}/{clip_id}.rrd")
    async def rrd(request: Request, name: str, clip_id: str):
        path = await run_in_threadpool(dsv.recording_file, root, name, clip_id)
        headers = {"Cache-Control": "no-store", "Vary": "Origin"}
        origin = request.headers.get("origin", "")
        # Only the viewer may read recordings cross-origin, not any page the browser has open.
        if config.viewer_port and _origin_port(origin) == config.viewer_port:
            headers["Access-Control-Allow-Origin"] = origin
        return FileResponse(path, media_type="application/octet-stream", headers=headers)

    app.include_router(pages)
    app.include_router(api)
    app.include_router(files)
    if policy_starter is None and config.prefect:
        policy_starter = prefect_starter(config.prefect_ui_url)
    app.include_router(make_router(PolicySection(
        root, _page, lambda body: _Form(parse_qs(body.decode("utf-8", "replace"), keep_blank_values=True)), policy_starter,
        (lambda tag: latest_tagged_run(tag, config.prefect_ui_url)) if config.prefect else None)))
    return app
