"""One registry of swappable backends: (kind, name) -> factory and a pydantic model of its options.

A backend family (``kind``: "vlm", "grounding") has an abstract base in its service; each backend
is registered under a name with the model of its ``backend_options``. The configuration section
that picks a backend (``<section>.backend`` and ``<section>.backend_options``) validates the
options with that model when the settings load (``validate_backend_options``), so a typo is an
error at start that names the field, and the effective configuration shows every option with its
default. The service later builds the backend from the same options (``build_backend``).

Registering is cheap: an entry holds the options model and either the backend class or a
``"module:attribute"`` string imported only when the backend is built (torch, an HTTP client).
A backend not yet registered is found by ``ensure_backend_registered``: it imports the module
named for it with ``declare_backend_module`` or by an entry point of group ``navpatch.backends``
named ``<kind>.<name>``, and that module registers it on import.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, ValidationInfo, field_validator

ENTRY_POINT_GROUP = "navpatch.backends"


class FreeOptions(BaseModel):
    """The options of a backend registered without a model: any keyword arguments, unchecked
    (every backend in this repository has a model; this keeps a plug-in without one working)."""

    model_config = ConfigDict(extra="allow")


class UnknownBackendError(ValueError):
    """A backend name nobody registered or declared; the message lists the known ones."""


@dataclass(frozen=True)
class BackendEntry:
    """One registered backend: its options model and what builds it."""

    kind: str
    name: str
    options: type[BaseModel]
    factory: Callable[..., Any] | str  # a callable, or "module:attribute" imported at build

    def resolve(self) -> Callable[..., Any]:
        """The callable that builds the backend from its options as keyword arguments."""
        if not isinstance(self.factory, str):
            return self.factory
        module, _, attr = self.factory.partition(":")
        target = getattr(importlib.import_module(module), attr)
        return getattr(target, "from_options", target)


_ENTRIES: dict[tuple[str, str], BackendEntry] = {}
_MODULES: dict[tuple[str, str], str] = {}


def register_backend(
    kind: str,
    name: str,
    options: type[BaseModel] | None = None,
    factory: Callable[..., Any] | str | None = None,
):
    """Register backend ``name`` of ``kind`` with its options model.

    With ``factory`` (a callable or a ``"module:attribute"`` string) the entry is added at once;
    without it this is a class decorator: the class (its ``from_options`` where it has one) is
    the factory and its ``name`` attribute is set. ``options`` None keeps the model of an entry
    registered before under that name (a lazy one), else ``FreeOptions``.
    """
    if options is None:
        earlier = _ENTRIES.get((kind, name))
        options = earlier.options if earlier is not None else FreeOptions
    if factory is not None:
        _ENTRIES[(kind, name)] = BackendEntry(kind, name, options, factory)
        return factory

    def deco(cls):
        cls.name = name
        _ENTRIES[(kind, name)] = BackendEntry(
            kind, name, options, getattr(cls, "from_options", cls)
        )
        return cls

    return deco


def declare_backend_module(kind: str, name: str, module: str) -> None:
    """Say that importing ``module`` registers backend ``name`` of ``kind`` (loaded on demand)."""
    _MODULES.setdefault((kind, name), module)


def _entry_point_module(kind: str, name: str) -> str | None:
    for ep in entry_points(group=ENTRY_POINT_GROUP, name=f"{kind}.{name}"):
        return ep.value.partition(":")[0]
    return None


def known_backends(kind: str) -> list[str]:
    """Every backend name of ``kind``: registered, declared or offered by an entry point."""
    names = {n for k, n in (*_ENTRIES, *_MODULES) if k == kind}
    prefix = f"{kind}."
    names |= {
        ep.name.removeprefix(prefix)
        for ep in entry_points(group=ENTRY_POINT_GROUP)
        if ep.name.startswith(prefix)
    }
    return sorted(names)


def ensure_backend_registered(kind: str, name: str) -> BackendEntry:
    """The entry of backend ``name``, importing the module that registers it where needed."""
    entry = _ENTRIES.get((kind, name))
    if entry is not None:
        return entry
    module = _MODULES.get((kind, name)) or _entry_point_module(kind, name)
    if module is not None:
        importlib.import_module(module)
        entry = _ENTRIES.get((kind, name))
        if entry is not None:
            return entry
        raise UnknownBackendError(f"module {module} does not register {kind} backend {name!r}")
    known = ", ".join(known_backends(kind)) or "none"
    raise UnknownBackendError(f"unknown {kind} backend {name!r}; known: {known}")


def options_model(kind: str, name: str) -> type[BaseModel]:
    """The pydantic model of backend ``name``'s ``backend_options``."""
    return ensure_backend_registered(kind, name).options


def validate_backend_options(kind: str, name: str, options: Mapping[str, Any]) -> BaseModel:
    """``options`` validated by backend ``name``'s model (pydantic's ``ValidationError``, with
    each field's location, when they do not fit)."""
    model = options_model(kind, name)
    if isinstance(options, model):
        return options
    return model.model_validate(dict(options))


def build_backend(kind: str, name: str, options: Mapping[str, Any] | BaseModel | None = None):
    """Backend ``name`` of ``kind`` built from ``options`` (validated first)."""
    entry = ensure_backend_registered(kind, name)
    valid = validate_backend_options(kind, name, options if options is not None else {})
    return entry.resolve()(**dict(valid))


class BackendSection(BaseModel):
    """A configuration section that names a registered backend (``backend``) and its options
    (``backend_options``): both are checked when the configuration loads, against the registry
    of ``backend_kind`` (the subclass sets it and defines the two fields)."""

    backend_kind: ClassVar[str]

    @field_validator("backend", check_fields=False)
    @classmethod
    def _known_backend(cls, value: str) -> str:
        ensure_backend_registered(cls.backend_kind, value)
        return value

    @field_validator("backend_options", check_fields=False)
    @classmethod
    def _check_options(cls, value: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        if "backend" not in info.data:  # the name failed already
            return value
        return dict(validate_backend_options(cls.backend_kind, info.data["backend"], value))
