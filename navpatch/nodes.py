"""Which node class and backend each service name runs, built from the settings.

Imports are lazy so that starting one service loads only that service's code (grounding's real
backend pulls in torch; nobody else should pay for it).
"""

from __future__ import annotations

from navpatch.settings import NavPatchSettings
from navpatch.shared.bus import Bus
from navpatch.shared.keys import Keys
from navpatch.shared.service import Service

SERVICES = ("vlm", "grounding", "geometry", "patches", "fusion", "bridge")


def build_vlm_backend(settings: NavPatchSettings):
    """The VLM backend the settings name, from its (already validated) options."""
    from navpatch.shared.backends import build_backend

    return build_backend("vlm", settings.vlm.backend, settings.vlm.backend_options)


def vlm_config(settings: NavPatchSettings):
    """The VLM's configuration with ``view_trigger.enabled: null`` decided by the patch
    strategy (on for navpatch-plus, SPEC's fixed period for the others)."""
    return settings.vlm.resolved(settings.patches.strategy)


def build_grounding_backend(settings: NavPatchSettings):
    """The grounding backend the settings name; gdino_sam2 imports torch here, not before."""
    from navpatch.shared.backends import build_backend

    cfg = settings.grounding
    return build_backend("grounding", cfg.backend, cfg.backend_options)


def static_blocked(settings: NavPatchSettings):
    """The static map's blocked cells for navpatch-plus's passage test (None otherwise, or
    without a map): the map fusion loads, lethal or unknown."""
    if settings.patches.strategy != "navpatch-plus" or settings.fusion.map_yaml is None:
        return None
    from navpatch.services.fusion.static_map import static_map_from_config
    from navpatch.services.patches.passage import StaticBlocked

    static = static_map_from_config(settings.fusion)
    return StaticBlocked(static.grid, static.costs >= 254)


def build_node(name: str, bus: Bus, settings: NavPatchSettings, worker: str = "0") -> Service:
    """The node of service ``name`` on ``bus``."""
    keys = Keys(settings.robot_id)
    kw = {"worker": worker, "heartbeat_period_s": settings.service.heartbeat_period_s}
    if name == "vlm":
        from navpatch.services.vlm.node import VlmNode

        config = vlm_config(settings)
        return VlmNode(bus, keys, config, build_vlm_backend(settings), **kw)
    if name == "grounding":
        from navpatch.services.grounding.node import GroundingNode

        return GroundingNode(bus, keys, settings.grounding, build_grounding_backend(settings), **kw)
    if name == "geometry":
        from navpatch.services.geometry.node import GeometryNode

        return GeometryNode(bus, keys, settings.geometry, **kw)
    if name == "patches":
        from navpatch.services.patches.node import PatchNode

        return PatchNode(bus, keys, settings.patches, static_blocked(settings), **kw)
    if name == "fusion":
        from navpatch.services.fusion.node import FusionNode

        return FusionNode(bus, keys, settings.fusion, **kw)
    if name == "bridge":
        from navpatch.services.bridge.node import BridgeNode

        return BridgeNode(bus, keys, settings.bridge, **kw)
    raise ValueError(f"unknown service {name!r}; known: {', '.join(SERVICES)}")
