"""YAML reading with libyaml's C loader where PyYAML was built with it.

The C loader parses the same safe subset about ten times faster than the pure-Python one; a
closed-loop trial reads four files (settings, layout, error models, map), which made YAML a
tenth of a short trial's start. Without libyaml the pure-Python ``SafeLoader`` is used.
"""

from __future__ import annotations

from typing import Any

import yaml

LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def safe_load(text: str) -> Any:
    """``yaml.safe_load`` of ``text`` through ``LOADER``."""
    return yaml.load(text, Loader=LOADER)
