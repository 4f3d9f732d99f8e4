"""The "start a dataset" form, generated from `RunRequest` (the model behind `embodiswap run`) and
validated by it, so the form, the CLI and the flow accept exactly the same settings.

A field's docstring is its help text; a Literal becomes a choice, a bool a checkbox, the actions
a set of checkboxes and `backend` one choice per step among the registered backend names. Paths
(`out`, `video`, `intrinsics`, a URDF given as `robot`) are taken relative to the data root and
checked by `DataRoot`; nothing from the form ever reaches a shell.
"""

from __future__ import annotations

import typing
from pathlib import Path
from dataclasses import dataclass, field
from typing import Any, Literal, get_args, get_origin

from pydantic import ValidationError

from embodiswap.flows.cli_models import plain_annotation
from embodiswap.flows.dashboard.paths import DataRoot, OutsideDataRoot
from embodiswap.flows.requests import DEFAULT_BACKENDS, RunRequest
from embodiswap.models.registry import BACKENDS, backend_names
from embodiswap.tasks.settings import ACTIONS

# Set by the buttons of the dataset page (resume, retry failed), not by the form.
SKIP = ("only_failed",)
# Paths a request may read; taken relative to the data root.
PATH_FIELDS = ("video", "intrinsics")


class FormError(ValueError):
    """A request the form cannot run; the message names the field and the problem."""


@dataclass(frozen=True)
class FormField:
    """One input of the form."""

    name: str
    """The input's name (a RunRequest field, or `backend.<step>`)."""
    label: str
    kind: Literal["text", "number", "select", "checkbox", "checkboxes"]
    help: str
    default: Any = None
    choices: tuple[str, ...] = ()
    required: bool = False
    suggestions: tuple[str, ...] = field(default=())
    """Values offered for a text input (a datalist), e.g. the built-in robots."""


def _plain(annotation: Any) -> Any:
    return plain_annotation(annotation)[0]


def _builtin_robots() -> tuple[str, ...]:
    from embodiswap.robots.robot import builtin_robots

    return tuple(builtin_robots())


def form_fields() -> list[FormField]:
    """The form's inputs, in the order of RunRequest's fields."""
    out: list[FormField] = []
    for name, f in RunRequest.model_fields.items():
        if name in SKIP:
            continue
        ann = _plain(f.annotation)
        help_ = (f.description or "").strip()
        default = None if f.is_required() else f.get_default(call_default_factory=True)
        label = name.replace("_", " ")
        if name == "out":
            out.append(FormField("out", "dataset name", "text", "Name of the dataset: it is written to <data root>/<name>.zarr "
                                 "(an existing name is continued, like `embodiswap run --out`).", None, required=True))
        elif name == "backend":
            for stage in BACKENDS:
                out.append(FormField(f"backend.{stage}", f"{stage} backend", "select",
                                     f"Registered {stage} backends; 'default' takes the source's own "
                                     f"({', '.join(f'{s}: {d[stage]}' for s, d in DEFAULT_BACKENDS.items())}).",
                                     "", ("",) + tuple(backend_names(stage))))
        elif name == "actions":
            out.append(FormField(name, label, "checkboxes", help_, list(default), ACTIONS))
        elif name == "robot":
            out.append(FormField(name, label, "text", help_ + " A URDF is a path relative to the data root.", default,
                                 suggestions=_builtin_robots()))
        elif get_origin(ann) is Literal:
            out.append(FormField(name, label, "select", help_, default, tuple(str(a) for a in get_args(ann))))
        elif ann is bool:
            out.append(FormField(name, label, "checkbox", help_, bool(default)))
        elif ann in (int, float):
            out.append(FormField(name, label, "number", help_, default))
        else:
            extra = " (relative to the data root)" if name in PATH_FIELDS else ""
            out.append(FormField(name, label, "text", help_ + extra, default))
    return out


def payload_from_form(form: Any) -> dict[str, Any]:
    """A form submission (a multi-dict: `getlist`) as a RunRequest-like dict; empty inputs keep their defaults."""
    payload: dict[str, Any] = {}
    backends = []
    for f in form_fields():
        if f.kind == "checkboxes":
            payload[f.name] = [v for v in form.getlist(f.name) if v]
        elif f.kind == "checkbox":
            payload[f.name] = f.name in form and form.get(f.name) not in ("", "off", "false")
        elif f.name.startswith("backend."):
            v = (form.get(f.name) or "").strip()
            if v:
                backends.append(f"{f.name.split('.', 1)[1]}={v}")
        else:
            v = form.get(f.name)
            if v is not None and str(v).strip() != "":
                payload[f.name] = str(v).strip()
    if backends:
        payload["backend"] = backends
    return payload


def _messages(exc: ValidationError) -> str:
    lines = []
    for e in exc.errors():
        where = ".".join(str(p) for p in e.get("loc", ())) or "request"
        msg = e.get("msg", "")
        lines.append(f"{where}: {msg.removeprefix('Value error, ')}")
    return "; ".join(lines)


def request_from_payload(payload: dict[str, Any], root: DataRoot) -> RunRequest:
    """Validate a RunRequest-like dict from the form or the JSON API, with its paths inside the root.

    `out` is a dataset name; `video`, `intrinsics` and a `robot` that is not built in are paths
    relative to the root. Raises `FormError` with pydantic's message (or the path's) on errors.
    """
    data = dict(payload)
    try:
        if not data.get("out"):
            raise FormError("out: a dataset name is required")
        data["out"] = str(root.dataset_path(str(data["out"])))
        for name in PATH_FIELDS:
            if data.get(name):
                data[name] = str(root.resolve(str(data[name]), must_exist=True, what=name))
        robot = data.get("robot")
        if robot and str(robot) not in _builtin_robots():
            data["robot"] = str(root.resolve(str(robot), must_exist=True, what="robot URDF"))
        if "only_failed" in data and not isinstance(data["only_failed"], bool):
            raise FormError("only_failed: must be true or false")
        req = RunRequest.model_validate(data)
        req.pipeline_settings()  # backend names are checked by the pipeline's settings, as `embodiswap run` does
        return req
    except OutsideDataRoot as exc:
        raise FormError(str(exc)) from None
    except ValidationError as exc:
        raise FormError(_messages(exc)) from None
    except ValueError as exc:
        raise FormError(str(exc)) from None


def resume_request(root: DataRoot, name: str, *, only_failed: bool) -> tuple[RunRequest, dict | None]:
    """The request (and pipeline settings) that continue a dataset the way it was made.

    A dataset started by the dashboard keeps its request in its attributes (`request`): replaying
    it recreates any clip the killed run had not reached. Otherwise its existing clips are
    continued (`source=dataset`) with the pipeline settings recorded in the dataset.
    """
    from embodiswap.flows.dashboard.datasets import open_dataset

    ds = open_dataset(root, name)
    attrs = ds.attrs
    path = str(root.dataset_path(name))
    stored = attrs.get("request")
    try:
        if isinstance(stored, dict):
            req = RunRequest.model_validate({**stored, "out": path, "only_failed": only_failed})
        else:
            req = RunRequest(out=path, source="dataset", robot=attrs.get("robot") or "ur10_2f85", only_failed=only_failed)
    except ValidationError as exc:
        raise FormError(f"dataset {name!r}: its recorded request is not valid now: {_messages(exc)}") from None
    check_paths(req, root)
    settings = attrs.get("pipeline")
    return req, (settings if isinstance(settings, dict) else None)


def check_paths(req: RunRequest, root: DataRoot) -> None:
    """Raise `FormError` unless every path the request reads or writes lies inside the root."""
    paths = {"out": req.out, **{f: getattr(req, f) for f in PATH_FIELDS}}
    if req.robot not in _builtin_robots():
        paths["robot"] = req.robot
    for what, value in paths.items():
        if value and not root.inside(Path(value)):
            raise FormError(f"{what} {value} is outside the data root {root.root}")
