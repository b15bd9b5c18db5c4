"""The settings root: one section per service, from defaults, a YAML file and the environment.

Precedence, highest first: environment variables (``NAVPATCH_<SECTION>__<FIELD>``, e.g.
``NAVPATCH_PATCHES__STRATEGY=frame-wise``), then the YAML file (``--config`` or
``NAVPATCH_CONFIG``), then the defaults, which are SPEC.md's numbers. Every section forbids unknown
fields, so a typo in a file is an error at start, not a silently ignored setting.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping
from contextvars import ContextVar
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict

from navpatch.errors import UserError, from_validation, read_yaml
from navpatch.services.bridge.config import BridgeConfig
from navpatch.services.fusion.config import FusionConfig
from navpatch.services.geometry.config import GeometryConfig
from navpatch.services.grounding.config import GroundingConfig
from navpatch.services.patches.config import PatchConfig
from navpatch.services.vlm.config import VlmConfig
from navpatch.shared.zenoh_bus import ZenohSettings

log = logging.getLogger(__name__)


class ServiceSettings(BaseModel):
    model_config = ConfigDict(extra="forbid")

    heartbeat_period_s: float = Field(1.0, gt=0, description="wall-clock heartbeat period")
    router_lost_exit_s: float = Field(
        30.0,
        ge=0,
        description="a service with no router for this long exits with status 1 (0: never)",
    )
    log_level: str = "INFO"


_FILE_DATA: ContextVar[Mapping[str, Any] | None] = ContextVar("navpatch_file", default=None)
"""The configuration file's content while ``load_settings`` builds the settings from it: set and
reset around that one construction, so it is never left behind and two loads in two threads or
tasks do not see each other's file (None: no file, as for ``NavPatchSettings()`` built directly)."""


class _YamlSource(PydanticBaseSettingsSource):
    """The configuration file's mapping, as the source below the environment."""

    def __init__(self, settings_cls: type[BaseSettings], data: Mapping[str, Any]):
        super().__init__(settings_cls)
        self.data = dict(data)

    def get_field_value(self, field, field_name):  # unused: __call__ returns the whole map
        return self.data.get(field_name), field_name, False

    def __call__(self) -> dict[str, Any]:
        return self.data


class NavPatchSettings(BaseSettings):
    model_config = SettingsConfigDict(
        env_prefix="NAVPATCH_", env_nested_delimiter="__", extra="forbid"
    )

    robot_id: str = "robot0"
    zenoh: ZenohSettings = Field(default_factory=ZenohSettings)
    service: ServiceSettings = Field(default_factory=ServiceSettings)
    vlm: VlmConfig = Field(default_factory=VlmConfig)
    grounding: GroundingConfig = Field(default_factory=GroundingConfig)
    geometry: GeometryConfig = Field(default_factory=GeometryConfig)
    patches: PatchConfig = Field(default_factory=PatchConfig)
    fusion: FusionConfig = Field(default_factory=FusionConfig)
    bridge: BridgeConfig = Field(default_factory=BridgeConfig)

    @classmethod
    def settings_customise_sources(
        cls, settings_cls, init_settings, env_settings, dotenv_settings, file_secret_settings
    ):
        # highest first: keyword arguments, the environment, the file (load_settings'), defaults
        return (init_settings, env_settings, _YamlSource(settings_cls, _FILE_DATA.get() or {}))


def load_settings(path: str | Path | None = None, **overrides: Any) -> NavPatchSettings:
    """Settings from ``path`` (or ``$NAVPATCH_CONFIG``), the environment and ``overrides``."""
    what = "configuration file" if path else "configuration file (NAVPATCH_CONFIG)"
    path = path or os.environ.get("NAVPATCH_CONFIG")
    data: dict[str, Any] = {}
    if path:
        data = read_yaml(path, what) or {}
        if not isinstance(data, dict):
            raise UserError("a configuration file must hold a mapping", path)
    token = _FILE_DATA.set(data)
    try:
        return NavPatchSettings(**overrides)
    except ValidationError as exc:
        raise _config_error(exc, path, data, overrides) from None
    finally:
        _FILE_DATA.reset(token)


def _config_error(exc: ValidationError, path, data: dict, overrides: dict) -> UserError:
    """Where a bad value came from: the file, an option, or a ``NAVPATCH_...`` variable."""
    loc = tuple(exc.errors()[0]["loc"])
    source = path
    if loc and loc[0] in overrides:
        source = "option"
    elif loc and loc[0] not in data:
        source = "environment (NAVPATCH_" + "__".join(str(k).upper() for k in loc) + ")"
    return from_validation(exc, source, data, NavPatchSettings)


def effective_config(settings: NavPatchSettings) -> str:
    """The whole effective configuration as JSON (logged at start, written beside results)."""
    return json.dumps(settings.model_dump(mode="json"), indent=2, sort_keys=True)
