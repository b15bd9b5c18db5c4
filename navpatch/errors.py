"""A person's mistakes as one line: ``error: <file>:<field or line>: <what is wrong>``.

A configuration typo, a YAML syntax error, a layout that puts the goal in a wall or an output
folder that cannot be written are the user's to fix, not bugs: they are raised (or translated)
as a ``UserError`` naming the file and the field, and the CLI's one handler (``navpatch.cli``)
prints that line and exits with status 1; a traceback is for bugs, and ``--debug`` shows it.
pydantic's errors name the field by its path; this module adds the file, names a list item by
its ``name`` where it has one (``objects.chair_1.colour_rgb``, not ``objects.1.colour_rgb``),
and gives a YAML error its line and column.
"""

from __future__ import annotations

import difflib
import tempfile
import typing
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from navpatch.shared import yamlio


class UserError(ValueError):
    """A mistake in a file, a setting or an option: ``file`` and ``field`` say where (a
    ``ValueError``, so callers that refuse bad values with ``except ValueError`` still do)."""

    def __init__(self, message: str, file: str | Path | None = None, field: str | None = None):
        super().__init__(message)
        self.message, self.file, self.field = message, file, field

    def line(self) -> str:
        """The one line the CLI prints."""
        where = ":".join(str(p) for p in (self.file, self.field) if p not in (None, ""))
        text = " ".join(self.message.split())  # one line, whatever the message held
        return f"error: {where}: {text}" if where else f"error: {text}"

    def __str__(self) -> str:
        return self.line().removeprefix("error: ")


def field_path(loc: tuple[Any, ...], data: Any = None) -> str:
    """A pydantic location as a dotted name; a list index becomes the item's ``name`` when the
    input ``data`` gives the item one (layouts name their objects, walls and obstacles)."""
    parts, node = [], data
    for key in loc:
        item = None
        if isinstance(key, int) and isinstance(node, list) and 0 <= key < len(node):
            item = node[key]
            name = item.get("name") if isinstance(item, dict) else None
            parts.append(str(name) if isinstance(name, str) and name else str(key))
        else:
            if isinstance(node, dict):
                item = node.get(key)
            parts.append(str(key))
        node = item
    return ".".join(parts)


def _model_in(annotation: Any) -> type[BaseModel] | None:
    """The first pydantic model inside an annotation (``X | None``, ``list[X]``, ``Annotated``)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        if (found := _model_in(arg)) is not None:
            return found
    return None


def known_keys(model: type[BaseModel] | None, loc: tuple[Any, ...]) -> list[str]:
    """The field names of the model that holds ``loc``'s last key (empty where unknown)."""
    for key in loc[:-1]:
        if model is None:
            return []
        if not isinstance(key, int):  # a list index keeps the item's model
            field = model.model_fields.get(key)
            model = _model_in(field.annotation) if field is not None else None
    return list(model.model_fields) if model is not None else []


def from_validation(
    exc: ValidationError,
    file: str | Path | None,
    data: Any = None,
    model: type[BaseModel] | None = None,
) -> UserError:
    """The first of pydantic's errors as a ``UserError`` (the count of the others appended);
    ``model``, the validated class, lets an unknown key name the closest known one."""
    errors = exc.errors()
    first = errors[0]
    message = first["msg"].removeprefix("Value error, ")
    if first["type"] == "extra_forbidden":
        loc = tuple(first["loc"])
        close = difflib.get_close_matches(str(loc[-1]), known_keys(model, loc), n=1)
        message = f"unknown key (did you mean {close[0]}?)" if close else "unknown key (a typo?)"
    elif (
        "input" in first
        and first["type"] not in ("missing",)
        and "backend_options" not in first["loc"]  # a key pasted there must not be echoed
        and not isinstance(first["input"], dict | list)
    ):
        message += f", got {first['input']!r}"
    if len(errors) > 1:
        message += f" (and {len(errors) - 1} more)"
    return UserError(message, file, field_path(tuple(first["loc"]), data))


def from_yaml(exc: yaml.YAMLError, file: str | Path) -> UserError:
    """A YAML syntax error at ``file:line:column`` (1-based, as editors count)."""
    mark = getattr(exc, "problem_mark", None)
    where = f"{mark.line + 1}:{mark.column + 1}" if mark is not None else None
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    return UserError(f"YAML syntax: {problem}", file, where)


def read_yaml(path: str | Path, what: str = "file") -> Any:
    """The YAML document in ``path``; a missing file, a folder or bad syntax is a ``UserError``."""
    path = Path(path)
    if path.is_dir():
        raise UserError(f"is a folder, not a {what}", path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise UserError(f"no such {what}", path) from None
    except (PermissionError, UnicodeDecodeError) as exc:
        raise UserError(f"cannot read this {what}: {exc}", path) from None
    try:
        return yamlio.safe_load(text)
    except yaml.YAMLError as exc:
        raise from_yaml(exc, path) from None


def check_out_dir(out: str | Path, option: str = "--out") -> Path:
    """Refuse an output folder that is a file or cannot be created or written, before anything
    is written (a run refused at its start leaves nothing behind); creates nothing."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{option} must be a folder, and this is a file", out)
    probe = out
    while not probe.exists():  # the nearest existing ancestor decides whether it can be made
        probe = probe.parent
    if not probe.is_dir():
        raise UserError(f"{option}: {probe} is a file, so no folder can be made under it", out)
    try:  # a file made and removed at once: os.access cannot tell a read-only mount, or /proc
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as exc:
        raise UserError(f"{option}: cannot write in {probe} ({exc.strerror})", out) from None
    return out


def check_out_file(out: str | Path, option: str = "--out") -> Path:
    """Refuse an output file whose folder cannot be made or written (nothing is created)."""
    out = Path(out)
    if out.is_dir():
        raise UserError(f"{option} must name a file, and this is a folder", out)
    check_out_dir(out.parent, option)
    return out


def check_port_free(port: int, host: str = "127.0.0.1") -> None:
    """Refuse a router port another process listens on (0 asks for a free one: always fine)."""
    import socket

    if port == 0:
        return
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # TIME_WAIT is not "taken"
        try:
            sock.bind((host, port))
        except OSError:
            hint = "another router runs there? choose another with --port N (0: a free one)"
            raise UserError(f"port {port} is taken; {hint}", f"{host}:{port}", None) from None
