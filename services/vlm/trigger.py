"""When the VLM is asked: SPEC's fixed period, or ours, the view-aware schedule of navpatch-plus.

Both triggers take the frame's sensor stamp and camera view (``shared.view``; None when the
robot pose at the stamp is unknown) and count what they fired: ``requests`` and ``early`` (a
request the view change brought before SPEC's period would have).

``PeriodicTrigger`` (SPEC): the first frame, then every ``period_s``; the view is ignored.

``ViewTrigger`` (ours): a phrase chosen for one image goes stale once the camera looks elsewhere,
so a frame whose view differs from the last request's image by ``heading_rad`` or ``position_m``
is asked about early, at least ``min_interval_s`` after that request; while the view stays
within both, the next request waits ``idle_period_s`` (saving the budget for when the view
changes); with no view known it waits ``period_s`` as in SPEC. Every request, early or
periodic, spends a token of a bucket on sensor time (``burst`` tokens, full at the first frame,
refilled at ``budget_hz``), so any window of T seconds holds at most ``burst + budget_hz * T``
requests: the mean rate stays within the paper's 0.2 Hz.
"""

from __future__ import annotations

from navpatch.shared.messages import CameraView
from navpatch.shared.view import view_change

from .config import ViewTriggerConfig, VlmConfig

EPS = 1e-9
"""Slack on stamp and token comparisons (5 s of 1/6 s frames, 0.4 + 0.6 tokens)."""


class PeriodicTrigger:
    """SPEC's trigger: the first frame, then every ``period_s`` of sensor time."""

    def __init__(self, period_s: float):
        self.period_s = period_s
        self.next_due: float | None = None
        self.requests = 0
        self.early = 0

    def due(self, stamp: float, view: CameraView | None = None) -> bool:
        return self.next_due is None or stamp >= self.next_due - EPS

    def fire(self, stamp: float, view: CameraView | None = None) -> None:
        self.next_due = stamp + self.period_s
        self.requests += 1


VlmTrigger = PeriodicTrigger  # the name the simulator and older code use


class ViewTrigger:
    """Ours: early on a changed view, slower on a still one, within a token-bucket budget."""

    def __init__(self, period_s: float, config: ViewTriggerConfig):
        self.period_s = period_s
        self.config = config
        self.last_stamp: float | None = None
        self.last_view: CameraView | None = None
        self.tokens = float(config.burst)
        self.tokens_at: float | None = None
        self.requests = 0
        self.early = 0

    def tokens_at_stamp(self, stamp: float) -> float:
        """Tokens the bucket holds at ``stamp`` (refilled since the last request, capped)."""
        if self.tokens_at is None:
            return self.tokens
        refill = max(0.0, stamp - self.tokens_at) * self.config.budget_hz
        return min(float(self.config.burst), self.tokens + refill)

    def moved(self, view: CameraView | None) -> bool | None:
        """Whether ``view`` left the last request's view (None: either view unknown)."""
        if view is None or self.last_view is None:
            return None
        change = view_change(view, self.last_view)
        cfg = self.config
        return change.heading_rad >= cfg.heading_rad or change.distance_m >= cfg.position_m

    def reason(self, stamp: float, view: CameraView | None) -> str | None:
        """Why a frame at ``stamp`` should be sent ("first", "periodic", "early"), or None."""
        if self.last_stamp is None:
            return "first" if self.tokens_at_stamp(stamp) >= 1.0 - EPS else None
        since = stamp - self.last_stamp
        if since < self.config.min_interval_s - EPS or self.tokens_at_stamp(stamp) < 1.0 - EPS:
            return None
        moved = self.moved(view)
        if moved:
            return "periodic" if since >= self.period_s - EPS else "early"
        interval = self.period_s if moved is None else self.config.idle_period_s
        return "periodic" if since >= interval - EPS else None

    def due(self, stamp: float, view: CameraView | None = None) -> bool:
        return self.reason(stamp, view) is not None

    def fire(self, stamp: float, view: CameraView | None = None) -> None:
        """Record a request for the frame at ``stamp`` (call it when ``due``): spend a token."""
        self.early += int(self.reason(stamp, view) == "early")
        self.tokens = self.tokens_at_stamp(stamp) - 1.0
        self.tokens_at = stamp
        self.last_stamp, self.last_view = stamp, view
        self.requests += 1


def make_trigger(config: VlmConfig) -> PeriodicTrigger | ViewTrigger:
    """The trigger ``config`` asks for; ``view_trigger.enabled`` must be resolved already
    (``VlmConfig.resolved``): null counts as off here, SPEC's schedule."""
    if config.view_trigger.enabled:
        return ViewTrigger(config.period_s, config.view_trigger)
    return PeriodicTrigger(config.period_s)
