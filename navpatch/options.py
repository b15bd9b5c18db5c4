"""The CLI's enumerated options as enums, so typer lists the choices in the help and refuses
any other value as a usage error (exit 2) that names them.

The values mirror their sources of truth (``STRATEGY_NAMES``, ``launcher.PROFILES``,
``perception.PERCEPTION``); the profiles and perception modes are spelled out here so that the
CLI starts without importing zenoh or the settings, and a unit test holds them equal.
"""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from navpatch.services.patches.config import STRATEGY_NAMES

if TYPE_CHECKING:
    from navpatch.settings import NavPatchSettings

Strategy = StrEnum("Strategy", {name: name for name in STRATEGY_NAMES})
"""A patch-update strategy of the ablation (or ours, ``navpatch-plus``)."""


class Transport(StrEnum):
    """How the services talk: processes over Zenoh, or in one process."""

    ZENOH = "zenoh"
    INPROC = "inproc"


class Perception(StrEnum):
    """The VLM and grounding backends: scripted, or real (openai VLM + GroundingDINO/SAM 2.1)."""

    SCRIPTED = "scripted"
    REAL = "real"


class Profile(StrEnum):
    """The services one machine runs: all, the robot's or the edge's."""

    ALL = "all"
    ROBOT = "robot"
    EDGE = "edge"


def plain(choice: StrEnum | None) -> str | None:
    """The plain string of an option's choice (None stays None)."""
    return None if choice is None else str(choice.value)


# the options of the commands that join a running pipeline (record, view) -------------------

ConfigOpt = Annotated[
    Path | None,
    typer.Option("--config", "-c", help="YAML configuration file", exists=True, dir_okay=False),
]
ConnectOpt = Annotated[
    str | None,
    typer.Option(help="router endpoint, e.g. tcp/127.0.0.1:7447 (default: the config's)"),
]
WaitOpt = Annotated[float, typer.Option(min=0.0, help="seconds to wait for the router to appear")]
DurationOpt = Annotated[
    float | None, typer.Option(min=0.0, help="seconds to run (default: until Ctrl-C)")
]


def joining_settings(
    config: Path | None, connect: str | None, robot: str | None = None
) -> NavPatchSettings:
    """The settings of a command that joins a running pipeline: ``config``'s, as a client of
    the router at ``connect`` when given, on ``robot``'s keys when given."""
    from navpatch.settings import load_settings  # the CLI starts without the settings

    settings = load_settings(config)
    if connect:
        zenoh = settings.zenoh.model_copy(update={"mode": "client", "connect": [connect]})
        settings = settings.model_copy(update={"zenoh": zenoh})
    if robot:
        settings = settings.model_copy(update={"robot_id": robot})
    return settings
