"""The patch service's snapshot on disk: its instances and patches survive its own restart.

``PatchCore.snapshot`` is the whole state as plain data (tracks with their evidence windows,
patches with their stamps, counters, sequence numbers, the newest stamps seen); it is written as
JSON to a temporary file beside the target and renamed over it (``os.replace`` is atomic), so a
SIGKILL at any moment leaves either the previous snapshot or the new one, never half a file.
At start the node reloads it; a snapshot taken under another configuration (a different strategy
or lifetime would read the state differently) or one that does not parse is set aside, logged,
and the service starts empty.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

from .config import PatchConfig
from .core import PatchCore

log = logging.getLogger(__name__)


def save_snapshot(core: PatchCore, path: str | Path) -> None:
    """Write ``core``'s snapshot to ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(core.snapshot(), f, separators=(",", ":"))
    os.replace(tmp, path)


def _algorithm(config: PatchConfig | dict) -> dict:
    """The configuration that decides how a state is read: everything but the snapshot path."""
    data = config.model_dump() if isinstance(config, PatchConfig) else dict(config)
    data.pop("snapshot_path", None)
    return data


def load_snapshot(path: str | Path, config: PatchConfig, static=None) -> PatchCore | None:
    """The core saved at ``path`` under ``config``; None when there is none or it cannot be used."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if _algorithm(data.get("config", {})) != _algorithm(config):
            raise ValueError("taken under another configuration")
        data["config"] = config.model_dump()
        core = PatchCore.restore(data, static)
    except (ValueError, KeyError, TypeError) as exc:
        aside = path.with_name(path.name + ".rejected")
        os.replace(path, aside)
        log.error("patch snapshot %s not used (%s); moved to %s", path, exc, aside)
        return None
    return core
