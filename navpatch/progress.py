"""Progress on stderr that says how far a run is and how long it has left.

``frame_bar`` counts frames (done of total), elapsed and remaining time; ``navpatch replay
--synthetic`` moves it on as the driver takes each frame. ``exit_summary`` is ``navpatch up``'s
shutdown line.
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


def exit_summary(codes: dict[str, int | None]) -> str:
    """``navpatch up``'s last line: how its services ended, in words (not a Python dict):
    ``stopped: all 6 services exited cleanly`` or ``stopped: 5 exited cleanly; fusion[0]
    exited with status 1``; a negative code is the signal that ended the process."""
    import signal

    clean = [cid for cid, rc in codes.items() if rc == 0]
    other = []
    for cid, rc in codes.items():
        if rc is None:
            other.append(f"{cid} still running")
        elif rc < 0:
            try:
                name = signal.Signals(-rc).name
            except ValueError:
                name = f"signal {-rc}"
            other.append(f"{cid} ended by {name}")
        elif rc > 0:
            other.append(f"{cid} exited with status {rc}")
    if not other:
        return f"stopped: all {len(clean)} services exited cleanly"
    return f"stopped: {len(clean)} exited cleanly; " + ", ".join(other)
