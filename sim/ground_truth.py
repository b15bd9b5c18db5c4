"""The simulated world's ground truth as one message (``SimTruth`` on ``sim/ground_truth``).

``navpatch view`` sits below the simulator in the layers and cannot read its world, so the trial
tells it: once, when it starts, it publishes every object of the layout (name, category, action,
footprint) with its keep-out zones. A view may join at any time after that, so over Zenoh the
message goes out through a zenoh-ext advanced publisher with a cache of one and publisher
detection, as the bridge's transient-local ROS maps do: a late joiner's advanced subscriber with
history queries the cache, one that was there first hears the put (or queries when it detects
the publisher). This beats republishing at a low rate: the truth never changes during a trial,
and a late view has it at once instead of at the next period. In process it is a plain put on the
bus, which the view of ``--rerun`` has subscribed before it.

Not the truth link's ``sim/truth`` (``truth_link``): that is each frame's truth, for the
simulated perception.
"""

from __future__ import annotations

import zenoh
import zenoh.ext

from navpatch.shared.bus import Bus
from navpatch.shared.codec import encode
from navpatch.shared.keys import Keys
from navpatch.shared.sim_messages import SimTruth, TruthObject, TruthShape
from navpatch.shared.topics import T

from .collision import Disc, Shape
from .world import SimWorld

FRAME_ID = "map"


def ground_truth(world: SimWorld, stamp: float = 0.0) -> SimTruth:
    """``world``'s objects and keep-out zones as a ``SimTruth`` at sensor time ``stamp``."""
    objects = [
        TruthObject(
            name=o.name,
            category=o.category,
            action=o.action,
            footprint=_shape(footprint),
            keepout=[_shape(z) for z in world.keepout.get(i, [])],
        )
        for i, (o, footprint) in enumerate(zip(world.objects, world.footprints, strict=True))
    ]
    return SimTruth(stamp=stamp, frame_id=FRAME_ID, layout=world.layout.name, objects=objects)


def _shape(shape: Shape) -> TruthShape:
    if isinstance(shape, Disc):
        return TruthShape(center_m=(shape.x, shape.y), radius_m=shape.radius)
    return TruthShape(polygon_m=shape)


class GroundTruthPublisher:
    """Publishes a trial's ``SimTruth`` on ``bus`` and keeps it for late joiners (see the module
    doc); ``close`` before the bus closes: the cache is an entity of its Zenoh session."""

    def __init__(self, bus: Bus, keys: Keys):
        topic = T.sim_truth
        key = topic.key(keys)
        session = getattr(bus, "session", None)  # a ZenohBus's
        if session is None:
            self._cache = None
            self._put = bus.publisher(key, block_on_congestion=topic.block_on_congestion).put
            return
        cc = zenoh.CongestionControl.BLOCK if topic.block_on_congestion else None
        # miss detection (no heartbeat: one sample) sequences the cache by number; without it
        # zenoh-ext sequences by timestamp, which a session without timestamping refuses
        self._cache = zenoh.ext.declare_advanced_publisher(
            session,
            key,
            congestion_control=cc,
            cache=zenoh.ext.CacheConfig(1),
            publisher_detection=True,
            sample_miss_detection=zenoh.ext.MissDetectionConfig(),
        )
        self._put = self._cache.put

    def put(self, truth: SimTruth) -> None:
        self._put(encode(truth))

    def close(self) -> None:
        if self._cache is not None:
            self._cache.undeclare()
            self._cache = None


def publish_ground_truth(bus: Bus, keys: Keys, world: SimWorld) -> GroundTruthPublisher:
    """Publish ``world``'s ground truth once (sensor time 0, the trial's start); the returned
    publisher keeps it for late joiners until it is closed."""
    pub = GroundTruthPublisher(bus, keys)
    pub.put(ground_truth(world))
    return pub
