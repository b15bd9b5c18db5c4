"""The configuration reference, ``docs/configuration.md``, generated from the settings models.

Every field of ``NavPatchSettings`` and of each section it nests (and of the backends' option
models, which live under ``<section>.backend_options``) becomes one row: its dotted key, its
``NAVPATCH_...`` environment variable, its type with constraints and choices, its default and its
description. The page is written from the models alone (no file, no environment is read), so a
test can regenerate it and compare: the committed page cannot drift from the code.

``navpatch config-doc --out docs/configuration.md`` (or ``make config-doc``) rewrites it.
"""

from __future__ import annotations

import inspect
import json
import sys
import types
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin

import annotated_types as at
from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined, to_jsonable_python

from navpatch import settings as settings_module
from navpatch.services.patches.config import STRATEGY_NAMES
from navpatch.settings import NavPatchSettings
from navpatch.shared.backends import FreeOptions, known_backends, options_model

ENV_PREFIX = "NAVPATCH_"
EXTRA_CHOICES: dict[str, tuple[str, ...]] = {"patches.strategy": STRATEGY_NAMES}
"""Choices a validator checks rather than the type (a ``str`` field checked against a list)."""
BACKEND_SECTIONS = ("vlm", "grounding")
"""The sections whose ``backend`` picks a registered backend (``shared.backends``' kinds)."""


def backend_options() -> list[tuple[str, str, type[BaseModel]]]:
    """(section, backend name, options model) of every registered backend with a model."""
    found = []
    for section in BACKEND_SECTIONS:
        for name in known_backends(section):
            model = options_model(section, name)
            if model is not FreeOptions:
                found.append((section, name, model))
    return found


_BOUNDS = ((at.Gt, "gt", ">"), (at.Ge, "ge", ">="), (at.Lt, "lt", "<"), (at.Le, "le", "<="))


@dataclass(frozen=True)
class Entry:
    """One field of the reference: what a user writes, where, and what is accepted."""

    key: str  # dotted, e.g. patches.lifetime_s
    env: str  # NAVPATCH_PATCHES__LIFETIME_S
    type: str  # float, str | null, list[str]
    default: str  # as YAML/JSON would spell it: 20.0, "navpatch", null, []
    constraints: tuple[str, ...]  # "> 0", "<= 1", "pattern `^...$`"
    choices: tuple[str, ...]  # a Literal's, an enum's or EXTRA_CHOICES' values, JSON-spelled
    description: str


@dataclass(frozen=True)
class Section:
    """One model's fields under one dotted key (``bridge.ros.ingest``)."""

    key: str
    doc: str
    entries: tuple[Entry, ...]


def sections(model: type[BaseModel], prefix: str = "") -> list[Section]:
    """``model``'s own fields first, then each nested model's, depth first, in field order."""
    own, nested = [], []
    for name, field in model.model_fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if _model_of(field.annotation) is not None:
            nested += sections(_model_of(field.annotation), key)
        else:
            own.append(entry(key, field))
    return [Section(prefix, _doc(model), tuple(own)), *nested]


def entry(key: str, field: FieldInfo) -> Entry:
    """The reference row of one field at dotted ``key``."""
    constraints = []
    for meta in field.metadata:
        for cls, attr, sign in _BOUNDS:
            if isinstance(meta, cls):
                constraints.append(f"{sign} {getattr(meta, attr)}")
        if isinstance(meta, at.MinLen):
            constraints.append(f"length >= {meta.min_length}")
        if isinstance(meta, at.MaxLen):
            constraints.append(f"length <= {meta.max_length}")
        if getattr(meta, "pattern", None):
            constraints.append(f"pattern `{meta.pattern}`")
    choices = _choices(field.annotation) or EXTRA_CHOICES.get(key, ())
    return Entry(
        key=key,
        env=ENV_PREFIX + "__".join(key.split(".")).upper(),
        type=type_name(field.annotation),
        default=_default(field),
        constraints=tuple(constraints),
        choices=tuple(json.dumps(c) for c in choices),
        description=" ".join((field.description or "").split()),
    )


def type_name(tp: Any) -> str:
    """A type as a reader of YAML thinks of it: ``float | null``, ``list[str]``."""
    origin, args = get_origin(tp), get_args(tp)
    if tp is type(None):
        return "null"
    if tp is Any:
        return "any"
    if origin is Literal:
        return " | ".join(dict.fromkeys(type(a).__name__ for a in args))
    if origin in (Union, types.UnionType):
        return " | ".join(dict.fromkeys(type_name(a) for a in args))
    if origin is not None:
        return f"{getattr(origin, '__name__', str(origin))}[{', '.join(map(type_name, args))}]"
    if isinstance(tp, type) and issubclass(tp, Enum):
        return "str" if issubclass(tp, str) else tp.__name__
    if tp is Path:
        return "path"
    return tp.__name__ if isinstance(tp, type) else str(tp)


def render(root: type[BaseModel] = NavPatchSettings) -> str:
    """The whole page, Markdown, from the settings root and the backends' option models."""
    out = [
        "# Configuration reference",
        "",
        "<!-- Generated by `navpatch config-doc --out docs/configuration.md` (`make config-doc`)"
        " from the settings models; do not edit by hand. -->",
        "",
        *_intro(),
    ]
    top, *rest = sections(root)
    out += _section("Top level", top)
    options: dict[str, list[tuple[str, type[BaseModel]]]] = {}
    for section, name, model in backend_options():
        options.setdefault(section, []).append((name, model))
    for sec in rest:
        head = sec.key.split(".")[0]
        out += _section(f"`{sec.key}`", sec, level=2 if sec.key == head else 3)
        for name, model in options.get(sec.key, []):
            for sub in sections(model, f"{head}.backend_options"):
                title = f"`{sub.key}` (backend `{name}`, `{model.__name__}`)"
                out += _section(title, sub, level=3)
    return "\n".join(out).rstrip() + "\n"


def write(out: Path | None = None) -> None:
    """Write the page to ``out``, or to standard output."""
    text = render()
    if out is None:
        sys.stdout.write(text)
    else:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text, encoding="utf-8")


def _intro() -> list[str]:
    precedence = _doc_text(settings_module.__doc__.split("\n\n", 1)[1])
    return [
        "Every setting of NavPatch, section by section: the key a YAML file uses, the environment",
        "variable that sets it, its type and accepted values, its default and where the value",
        'comes from ("paper" or "SPEC": the NavPatch paper\'s number, see [method.md](method.md);',
        '"Nav2": a stock Nav2 default kept; "ours": this project\'s decision).',
        "",
        "## Where a value comes from",
        "",
        precedence,
        "",
        "- A nested key joins its parts with `__`: `bridge.ros.domain_id` is",
        "  `NAVPATCH_BRIDGE__ROS__DOMAIN_ID`. A list or a mapping is given as JSON:",
        "  `NAVPATCH_ZENOH__CONNECT='[\"tcp/10.0.0.2:7447\"]'`.",
        "- A command's own options (`--strategy`, `--perception`, `--model-dir`) win over all",
        "  three.",
        "- A backend's options go under `<section>.backend_options`; they are checked by the",
        "  backend's model below when the configuration loads (an unknown backend or option is an",
        "  error at start) and the effective configuration holds every option with its default.",
        "  `navpatch up` also checks that a real backend's model folder or API key is there.",
        "- Besides the per-field rules below, a section may check fields against each other",
        "  (for example `patches.instance_timeout_s >= patches.evidence_window_s`).",
        "",
        "## Checking a file",
        "",
        "`navpatch config --config FILE` validates `FILE` with the environment applied and prints",
        "the effective configuration as JSON; a mistake is one line, `error: FILE:<field>: ...`,",
        "with exit status 1. `navpatch up --config FILE` refuses the same file at start, before",
        "any service runs. [`deploy/navpatch.example.yaml`](../deploy/navpatch.example.yaml) is a",
        "working example.",
        "",
    ]


def _section(title: str, sec: Section, level: int = 2) -> list[str]:
    lines = ["#" * level + " " + title, ""]
    if sec.doc:
        lines += [sec.doc, ""]
    if not sec.entries:
        return lines
    lines += [
        "| key (environment variable) | type | default | description |",
        "| --- | --- | --- | --- |",
    ]
    for e in sec.entries:
        kind = f"`{e.type}`"
        if e.choices:
            kind += ", one of " + ", ".join(f"`{c}`" for c in e.choices)
        if e.constraints:
            kind += ", " + ", ".join(c if "`" in c else f"`{c}`" for c in e.constraints)
        cells = [f"`{e.key}`<br>`{e.env}`", kind, f"`{e.default}`", e.description]
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return [*lines, ""]


def _model_of(tp: Any) -> type[BaseModel] | None:
    return tp if isinstance(tp, type) and issubclass(tp, BaseModel) else None


def _choices(tp: Any) -> tuple[Any, ...]:
    if get_origin(tp) is Literal:
        return get_args(tp)
    if get_origin(tp) in (Union, types.UnionType):
        return tuple(c for a in get_args(tp) for c in _choices(a))
    if isinstance(tp, type) and issubclass(tp, Enum):
        return tuple(m.value for m in tp)
    return ()


def _default(field: FieldInfo) -> str:
    if field.default_factory is not None:
        value = field.default_factory()
    elif field.default is PydanticUndefined:
        return "(required)"
    else:
        value = field.default
    return json.dumps(to_jsonable_python(value))


def _doc(model: type[BaseModel]) -> str:
    return _doc_text(model.__dict__.get("__doc__") or "")


def _doc_text(text: str) -> str:
    """A docstring as Markdown: paragraphs kept, ``code`` as `code`."""
    paragraphs = inspect.cleandoc(text).split("\n\n")
    return "\n\n".join(" ".join(p.split()) for p in paragraphs if p.strip()).replace("``", "`")


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


if __name__ == "__main__":
    write(Path(sys.argv[1]) if len(sys.argv) > 1 else None)
