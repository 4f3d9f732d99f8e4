"""Command-line options generated from a pydantic model: one option per field, the field's
docstring as its help, so the CLI and the dashboard form come from the same typed settings."""

from __future__ import annotations

import argparse
import typing
from collections.abc import Callable
from typing import Any, Literal, get_args, get_origin

from pydantic import BaseModel


def plain_annotation(annotation: Any) -> tuple[Any, bool]:
    """The annotation without Optional, and whether it was optional."""
    if get_origin(annotation) in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        args = [a for a in get_args(annotation) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return annotation, False


class _Extend(argparse.Action):
    """Extend a list option across repeats; the first use replaces the model's default."""

    def __call__(self, parser, namespace, values, option_string=None):
        current = getattr(namespace, self.dest, None)
        setattr(namespace, self.dest, (current if isinstance(current, list) else []) + list(values))


def _refusing(convert: Any, model: type[BaseModel], name: str) -> Any:
    """`convert`, after the model's `old_spelling(name, text)` had its say: an old spelling is refused
    with the message that names the new one (argparse prints it as the option's error)."""

    def parse(text: str) -> Any:
        why = model.old_spelling(name, text)
        if why:
            raise argparse.ArgumentTypeError(why)
        return convert(text)

    return parse


def add_model_arguments(parser: argparse.ArgumentParser, model: type[BaseModel], *, skip: tuple[str, ...] = ()) -> None:
    """Add `--field-name` options for the model's scalar, literal and list-of-str fields.

    A model with a classmethod `old_spelling(field, value) -> str | None` refuses the values it
    names before anything else is checked (e.g. `--source dataset`, now `--source existing`).
    """
    for name, field in model.model_fields.items():
        if name in skip:
            continue
        ann, _ = plain_annotation(field.annotation)
        flag = option_flag(name)
        help_ = (field.description or "").strip().replace("%", "%%")  # argparse formats help with %
        default = field.get_default(call_default_factory=True)
        kw: dict[str, Any] = {"dest": name, "default": argparse.SUPPRESS,
                              "help": f"{help_} (default: {str(default).replace('%', '%%')})"}
        if get_origin(ann) is Literal:
            kw["choices"] = list(get_args(ann))
        elif ann is bool:
            kw["action"] = argparse.BooleanOptionalAction
        elif get_origin(ann) is list:
            # repeatable and comma-separated: --backend hands=x --backend inpaint=y, or --actions open,pour
            kw["type"] = lambda s: [x for x in s.split(",") if x]
            kw["action"] = _Extend
            kw["metavar"] = "A,B,..."
        elif ann in (int, float, str):
            kw["type"] = ann
        else:
            kw["type"] = str
        if hasattr(model, "old_spelling") and "action" not in kw:
            kw["type"] = _refusing(kw.get("type", str), model, name)
        if field.is_required():
            kw.pop("default")
            kw["required"] = True
            kw["help"] = help_
        parser.add_argument(flag, **kw)


def model_from_args(model: type[BaseModel], args: argparse.Namespace, **extra: Any) -> BaseModel:
    """Build the model from the options that were given (the rest keep their defaults)."""
    given = {k: v for k, v in vars(args).items() if k in model.model_fields}
    return model.model_validate({**given, **extra})


def port_type(allow_free: bool = False) -> Callable[[str], int]:
    """An argparse `type` for a TCP port, 1-65535 (with `allow_free`, also 0: a free one); a bad one
    is refused by argparse with the option named."""
    low = 0 if allow_free else 1
    hint = "give 1-65535, or 0 for a free one" if allow_free else "give 1-65535"

    def port(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
        if not low <= value <= 65535:
            raise argparse.ArgumentTypeError(f"{value} is not a port: {hint}")
        return value

    return port


def option_flag(name: str) -> str:
    """The command-line flag of a model field, as `add_model_arguments` spells it."""
    return "--" + name.replace("_", "-")


def validation_message(exc: Exception, where: str | None = "request", flag: Callable[[str], str] | None = None) -> str:
    """pydantic's errors as one line in our words, `field: problem; ...` (no pydantic type tags or
    links); any other exception as its own message.

    An error without a field is put at `where` (or given alone with None); with `flag`, the
    field's first part is named as the command-line flag `flag(name)` gives (e.g. `option_flag`)."""
    errors = getattr(exc, "errors", None)
    if not callable(errors):
        return str(exc)
    lines = []
    for e in errors():
        loc = [str(p) for p in e.get("loc", ())]
        if loc and flag is not None:
            loc[0] = flag(loc[0])
        at = ".".join(loc) or where
        msg = e.get("msg", "").removeprefix("Value error, ")
        lines.append(f"{at}: {msg}" if at else msg)
    return "; ".join(lines)
