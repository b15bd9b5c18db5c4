"""Reading a NavPatch Rerun recording (.rrd) back with Rerun's own dataframe API.

``Recording(path)`` loads the file with ``rr.chunk.RrdReader`` and queries it through
``ChunkStore.reader`` (a DataFusion dataframe): on ``log_time``, where every log call is its own
row (on ``sensor_time`` two logs of one entity at the same stamp would be one row), and static
data through the static-only view. ``rows(path)`` gives an entity's rows in logging order, each
with its ``sensor_time`` in seconds and its components by name.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import rerun as rr


class Recording:
    def __init__(self, path: str | Path):
        store = rr.chunk.RrdReader(path).store().stream().collect()
        self.summary = rr.chunk.RrdReader(path).store().summary()
        self.table = store.reader("log_time").to_arrow_table().sort_by("log_time")
        self.static = store.reader(None).to_arrow_table()
        columns = [*self.table.column_names, *self.static.column_names]
        self.entities = sorted({c.split(":", 1)[0] for c in columns if ":" in c})
        self.static_entities = sorted(
            {c.split(":", 1)[0] for c in self.static.column_names if ":" in c}
        )

    def components(self, entity: str) -> list[str]:
        prefix = f"{entity}:"
        return [c for c in self.table.column_names if c.startswith(prefix)]

    def rows(self, entity: str) -> list[dict]:
        """The entity's rows on ``log_time`` in order: ``{"t": sensor seconds or None,
        "<Archetype:component>": value}``; static entities have no rows here."""
        names = self.components(entity)
        if not names or entity in self.static_entities:
            return []
        present = np.zeros(self.table.num_rows, bool)
        for name in names:
            present |= ~np.asarray(self.table.column(name).is_null())
        sub = self.table.filter(pa.array(present))
        if "sensor_time" in sub.column_names:
            ns = sub.column("sensor_time").cast(pa.int64()).to_pylist()
        else:
            ns = [None] * sub.num_rows
        values = {n.split(":", 1)[1]: sub.column(n).to_pylist() for n in names}
        return [
            {"t": None if t is None else t / 1e9, **{n: v[i] for n, v in values.items()}}
            for i, t in enumerate(ns)
        ]

    def static_value(self, entity: str, component: str):
        """A static entity's component: its first instance."""
        return self.static.column(f"{entity}:{component}").to_pylist()[0][0]


def grid_values(row: dict, archetype: str = "GridMap") -> np.ndarray:
    """A GridMap row's cells as (height, width) uint8, rows back in the grid's order (row 0 at
    the origin: the buffer is an image, row 0 drawn at the top)."""
    fmt = row[f"{archetype}:format"][0]
    data = np.array(row[f"{archetype}:data"][0], np.uint8)
    return data.reshape(fmt["height"], fmt["width"])[::-1]
