"""Progress on stderr that says how far a run is and how long it has left.

``frame_bar`` counts frames (done of total), elapsed and remaining time; ``navpatch replay
--synthetic`` moves it on as the driver takes each frame.
"""

from __future__ import annotations

import contextlib


@contextlib.contextmanager
def frame_bar(enabled: bool, total: int, description: str):
    """A rich progress bar (frames, elapsed, remaining) that ``advance(frame)`` moves on."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn())
    bar = Progress(
        *columns,
        TextColumn("frames"),
        TimeElapsedColumn(),
        TextColumn("left"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        disable=not enabled,
    )
    with bar:
        task = bar.add_task(description, total=total)

        def advance(frame):
            bar.advance(task)
            return frame

        yield advance
