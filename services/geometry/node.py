"""Geometry service: synchronises sensors to each detection frame and emits its observations.

LiDAR, depth and pose are buffered by the core; a detection frame is processed as soon as its
sensors are known (or its wait has timed out in sensor time). One ``ObservationSet`` goes out per
``Detections`` message, in the order the frames complete.
"""

from __future__ import annotations

from collections.abc import Callable

from navpatch.shared.bus import Bus
from navpatch.shared.keys import Keys
from navpatch.shared.messages import Detections
from navpatch.shared.service import Rejected, Service
from navpatch.shared.topics import T

from .config import GeometryConfig
from .core import GeometryCore, GeometryResult
from .kernels import warm_up


class GeometryNode(Service):
    name = "geometry"

    def __init__(self, bus: Bus, keys: Keys, config: GeometryConfig, **kw):
        super().__init__(bus, keys, **kw)
        warm_up()  # the compiled loops, before the first frame waits for it
        self.core = GeometryCore(config)
        self.out = self.output_topic(T.observations)
        self.on_topic(T.lidar, self._feed(self.core.push_lidar))
        self.on_topic(T.depth, self._feed(self.core.push_depth))
        self.on_topic(T.pose, self._feed(self.core.push_pose))
        self.on_topic(T.detections, self.on_detections)
        self._push_detections = self._feed(self.core.push_detections)

    def on_detections(self, dets: Detections) -> None:
        # an empty mask carries no object: discarded (counted, logged); the frame's other
        # detections (and the frame itself, which downstream counts on) still go through
        for i, d in enumerate(dets.detections):
            if not d.mask.bits.any():
                self.discard("empty_mask", f"frame {dets.image_seq} detection {i} ({d.category})")
        self._push_detections(dets)

    def _feed(self, push: Callable[..., GeometryResult]):
        def handler(msg) -> None:
            result = push(msg)
            for obs in result.observations:
                self.last_stamp = obs.stamp
                self.out.put(obs)
            what = f"{type(msg).__name__} at stamp {msg.stamp:.3f}"
            for reason, n in result.discarded.items():
                self.discard(reason, f"in the frame(s) completed by {what}", n)
            if result.rejected is not None:  # the sync refused this message itself
                raise Rejected(result.rejected, what)

        return handler

    def extra_counters(self) -> dict[str, int]:
        return {f"frames.{k}": v for k, v in self.core.counts.items()}
