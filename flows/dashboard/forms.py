"""The "start a dataset" form, generated from `RunRequest` (the model behind `embodiswap run`) and
validated by it, so the form, the CLI and the flow accept exactly the same settings.

A field's docstring is its help text; a Literal becomes a choice, a bool a checkbox, the actions
a set of checkboxes and `backend` one choice per step among the registered backend names
(`model_field` / `fields_of` / `form_value` are shared with the training form of `policy.py`). Paths
(`out`, `video`, `intrinsics`, a URDF given as `robot`) are taken relative to the data root and
checked by `DataRoot`; nothing from the form ever reaches a shell.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo

from embodiswap.flows.cli_models import plain_annotation, validation_message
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
    kind: Literal["text", "number", "select", "checkbox", "checkboxes", "list"]
    help: str
    default: Any = None
    choices: tuple[str, ...] = ()
    required: bool = False
    suggestions: tuple[str, ...] = field(default=())
    """Values offered for a text input (a datalist), e.g. the built-in robots."""


def model_field(name: str, f: FieldInfo, key: str | None = None) -> FormField:
    """The input of one pydantic field: a Literal is a choice, a bool a checkbox, an int or a
    float a number, anything else text; the field's docstring is the help.

    Args:
        name: the field's name (its label, with spaces for underscores).
        f: the field.
        key: the input's name (default: `name`), e.g. `settings.<name>` for a nested model.
    """
    ann = plain_annotation(f.annotation)[0]
    help_ = (f.description or "").strip()
    default = None if f.is_required() else f.get_default(call_default_factory=True)
    label, key = name.replace("_", " "), key or name
    if get_origin(ann) is Literal:
        return FormField(key, label, "select", help_, default, tuple(str(a) for a in get_args(ann)))
    if ann is bool:
        return FormField(key, label, "checkbox", help_, bool(default))
    if ann in (int, float):
        return FormField(key, label, "number", help_, default)
    if get_origin(ann) is list:  # a text input of comma-separated values
        shown = ", ".join(str(v) for v in default) if default else None
        return FormField(key, label, "list", (help_ + " Comma-separated.").strip(), shown, required=f.is_required())
    return FormField(key, label, "text", help_, default, required=f.is_required())


def fields_of(model: type[BaseModel], prefix: str = "", skip: tuple[str, ...] = ()) -> list[FormField]:
    """`model_field` of each of the model's fields but `skip`, in order, input names prefixed."""
    return [model_field(name, f, prefix + name) for name, f in model.model_fields.items() if name not in skip]


def form_value(form: Any, f: FormField) -> Any:
    """What a submission (a multi-dict: `getlist`) says for one input: the list of a checkbox set,
    the bool of a checkbox, a stripped text; None for an empty input (its default applies)."""
    if f.kind == "checkboxes":
        return [v for v in form.getlist(f.name) if v]
    if f.kind == "checkbox":
        return f.name in form and form.get(f.name) not in ("", "off", "false")
    v = form.get(f.name)
    if f.kind == "list":
        items = [x.strip() for x in str(v or "").split(",") if x.strip()]
        return items or None
    return str(v).strip() if v is not None and str(v).strip() != "" else None


def _builtin_robots() -> tuple[str, ...]:
    from embodiswap.robots.robot import builtin_robots

    return tuple(builtin_robots())


def form_fields() -> list[FormField]:
    """The form's inputs, in the order of RunRequest's fields."""
    out: list[FormField] = []
    for f in fields_of(RunRequest, skip=SKIP):
        if f.name == "out":
            out.append(FormField("out", "dataset name", "text", "Name of the dataset: it is written to <data root>/<name>.zarr "
                                 "(an existing name is continued, like `embodiswap run --out`).", None, required=True))
        elif f.name == "backend":
            for stage in BACKENDS:
                out.append(FormField(f"backend.{stage}", f"{stage} backend", "select",
                                     f"Registered {stage} backends; 'default' takes the source's own "
                                     f"({', '.join(f'{s}: {d[stage]}' for s, d in DEFAULT_BACKENDS.items())}).",
                                     "", ("",) + tuple(backend_names(stage))))
        elif f.name == "actions":
            default = RunRequest.model_fields["actions"].get_default(call_default_factory=True)
            out.append(FormField(f.name, f.label, "checkboxes", f.help.removesuffix(" Comma-separated."), list(default), ACTIONS))
        elif f.name == "robot":
            out.append(replace(f, help=f.help + " A URDF or robot.json is a path relative to the data root.", suggestions=_builtin_robots()))
        elif f.name in PATH_FIELDS:
            out.append(replace(f, help=f.help + " (relative to the data root)"))
        else:
            out.append(f)
    return out


def payload_from_form(form: Any) -> dict[str, Any]:
    """A form submission (a multi-dict: `getlist`) as a RunRequest-like dict; empty inputs keep their defaults."""
    payload: dict[str, Any] = {}
    backends = []
    for f in form_fields():
        v = form_value(form, f)
        if f.name.startswith("backend."):
            if v:
                backends.append(f"{f.name.split('.', 1)[1]}={v}")
        elif v is not None:
            payload[f.name] = v
    if backends:
        payload["backend"] = backends
    return payload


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
        check_paths(req, root)  # and what a robot.json names
        req.pipeline_settings()  # backend names are checked by the pipeline's settings, as `embodiswap run` does
        return req
    except OutsideDataRoot as exc:
        raise FormError(str(exc)) from None
    except ValidationError as exc:
        raise FormError(validation_message(exc)) from None
    except ValueError as exc:
        raise FormError(str(exc)) from None


def resume_request(root: DataRoot, name: str, *, only_failed: bool) -> tuple[RunRequest, dict | None]:
    """The request (and pipeline settings) that continue a dataset the way it was made.

    A dataset started by the dashboard keeps its request in its attributes (`request`): replaying
    it recreates any clip the killed run had not reached. Otherwise its existing clips are
    continued (`source=existing`) with the pipeline settings recorded in the dataset. A request
    recorded before `--source existing` and `--frame-range` is read in today's spelling.
    """
    from embodiswap.flows.dashboard.datasets import open_dataset

    ds = open_dataset(root, name)
    attrs = ds.attrs
    path = str(root.dataset_path(name))
    stored = attrs.get("request")
    try:
        if isinstance(stored, dict):
            req = RunRequest.model_validate({**RunRequest.upgraded(stored), "out": path, "only_failed": only_failed})
        else:
            req = RunRequest(out=path, source="existing", robot=attrs.get("robot") or "ur10_2f85", only_failed=only_failed)
    except ValidationError as exc:
        raise FormError(f"dataset {name!r}: its recorded request is not valid now: {validation_message(exc)}") from None
    check_paths(req, root)
    settings = attrs.get("pipeline")
    return req, (settings if isinstance(settings, dict) else None)


def _robot_paths(robot: str) -> dict[str, str]:
    """The files a robot that is not built in reads: its URDF, or a robot.json, the URDF it names and
    the folders it searches for meshes (`package_paths`)."""
    from embodiswap.robots.robot import is_spec_file, read_spec_file
    from embodiswap.robots.urdf import URDFError

    paths = {"robot": robot}
    if is_spec_file(robot):
        try:
            spec, urdf = read_spec_file(robot)
        except URDFError as exc:
            raise FormError(str(exc)) from None
        if not str(spec.urdf).startswith("pybullet_data:"):
            paths["robot spec's URDF"] = str(urdf)
        for i, folder in enumerate(spec.package_paths):  # its meshes are read from there
            paths[f"robot spec's package path {i + 1}"] = folder
    return paths


def check_paths(req: RunRequest, root: DataRoot) -> None:
    """Raise `FormError` unless every path the request reads or writes lies inside the root."""
    paths = {"out": req.out, **{f: getattr(req, f) for f in PATH_FIELDS}}
    if req.robot not in _builtin_robots():
        paths |= _robot_paths(req.robot)
    for what, value in paths.items():
        if value and not root.inside(Path(value)):
            raise FormError(f"{what} {value} is outside the data root {root.root}")
