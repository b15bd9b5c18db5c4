"""The CLI's enumerated options as enums, so typer lists the choices in the help and refuses
any other value as a usage error (exit 2) that names them.

The values mirror their sources of truth (``STRATEGY_NAMES``, ``launcher.PROFILES``,
``perception.PERCEPTION``); the profiles and perception modes are spelled out here so that the
CLI starts without importing zenoh or the settings, and a unit test holds them equal.
"""

from __future__ import annotations

from enum import StrEnum

from navpatch.services.patches.config import STRATEGY_NAMES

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
