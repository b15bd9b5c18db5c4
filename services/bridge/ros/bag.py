"""rosbag2 bags (sqlite3 or MCAP) read and written with rosbags, no ROS installation needed.

* ``BagWriter``: a rosbag2 of the typestore's types. Given a path ending in ``.mcap`` it writes
  one self-contained MCAP file (schemas, channels with their offered QoS, the rosbag2 metadata
  record): what Foxglove opens and ``ros2 bag play FILE.mcap`` plays. Any other path is a
  rosbag2 folder (``metadata.yaml`` + storage file), sqlite3 unless ``storage="mcap"``.
* ``read_bag``: ``(topic, typename, log time ns, CDR)`` of a bag folder or a single ``.mcap`` /
  ``.db3`` file, in log-time order, optionally only some topics.
"""

from __future__ import annotations

import shutil
from collections.abc import Collection, Iterable, Iterator
from pathlib import Path

from rosbags.interfaces import Qos as BagQos
from rosbags.interfaces import QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Reader, StoragePlugin, Writer

from .rmw import Qos
from .types import serialize, typestore


def bag_qos(qos: Qos) -> BagQos:
    """The rosbag2 offered-QoS record of a QoS (what ``ros2 bag play`` republishes with)."""
    infinite = QosTime(sec=0x7FFFFFFF, nsec=0xFFFFFFFF)
    return BagQos(
        history=QosHistory.KEEP_LAST,
        depth=qos.depth,
        reliability=QosReliability.RELIABLE if qos.reliable else QosReliability.BEST_EFFORT,
        durability=QosDurability.TRANSIENT_LOCAL if qos.transient_local else QosDurability.VOLATILE,
        deadline=infinite,
        lifespan=infinite,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=infinite,
        avoid_ros_namespace_conventions=False,
    )


class BagWriter:
    """Writes CDR messages into a bag; ``close`` (or the context manager) finishes it."""

    def __init__(self, path: str | Path, storage: str = "sqlite3"):
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"{self.path} exists already; not overwriting it")
        self.single_file = self.path.suffix == ".mcap"
        plugin = StoragePlugin.MCAP if self.single_file or storage == "mcap" else None
        if plugin is None and storage != "sqlite3":
            raise ValueError(f"bag storage {storage!r}: use sqlite3 or mcap")
        self._dir = self.path
        if self.single_file:  # rosbags writes a folder; its .mcap is moved out at close
            self._dir = self.path.with_name(f".{self.path.name}.rosbag2")
        self._writer = Writer(self._dir, version=9, storage_plugin=plugin or StoragePlugin.SQLITE3)
        self._writer.open()
        self._connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}

    def add_topic(self, topic: str, typename: str, qos: Qos | None = None) -> None:
        if topic in self._connections:
            return
        profiles = [bag_qos(qos)] if qos is not None else []
        self._connections[topic] = self._writer.add_connection(
            topic, typename, typestore=typestore(), offered_qos_profiles=profiles
        )
        self.counts[topic] = 0

    def set_custom_data(self, key: str, value: str) -> None:
        """A string in the bag's metadata (rosbag2 ``custom_data``; in MCAP, the ``rosbag2``
        metadata record), e.g. the wall time a recording started."""
        self._writer.set_custom_data(key, value)

    def write(self, topic: str, stamp_ns: int, cdr: bytes) -> None:
        """One message (its topic added before) at log time ``stamp_ns``."""
        self._writer.write(self._connections[topic], int(stamp_ns), cdr)
        self.counts[topic] += 1

    def close(self) -> Path:
        """Finish the bag; a single ``.mcap`` is moved into place. Returns the bag's path."""
        if self._writer is None:
            return self.path
        self._writer.close()
        self._writer = None
        if self.single_file:
            (self._dir / f"{self._dir.name}.mcap").replace(self.path)
            shutil.rmtree(self._dir)
        return self.path

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_bag(
    path: str | Path, topics: Collection[str] | None = None
) -> Iterator[tuple[str, str, int, bytes]]:
    """``(topic, typename, log time ns, CDR)`` of every message (of ``topics``) in a bag."""
    with Reader(Path(path)) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        for conn, stamp_ns, raw in reader.messages(connections=conns):
            yield conn.topic, conn.msgtype, stamp_ns, raw


def bag_info(path: str | Path) -> dict[str, object]:
    """Topics (name -> (type, count)), message count and duration of a bag."""
    with Reader(Path(path)) as reader:
        topics = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        return {
            "topics": topics,
            "message_count": reader.message_count,
            "duration_s": reader.duration / 1e9,
            "start_ns": reader.start_time,
        }


def write_sensor_bag(
    path: str | Path,
    frames: Iterable,
    topics,
    *,
    base_frame: str = "base_link",
    storage: str = "sqlite3",
    depth_encoding: str = "32FC1",
) -> Path:
    """A bag of the pipeline's sensor frames as a robot would record them.

    ``frames`` are objects with ``pose``, ``lidar``, ``depth`` and ``rgb`` (the synthetic
    scenario's or the simulator's); ``topics`` a ``RosInputTopics``. The sensors' extrinsics go
    to ``/tf_static`` once, the pose to ``/tf`` (map -> base) and, when configured, to the
    odometry topic in the map frame, then per frame the camera info, cloud, depth and image, all
    at the frame's stamp.
    """
    from . import build
    from .ingest import ROLES

    with BagWriter(path, storage) as bag:
        static_done = False
        for frame in frames:
            ns = round(frame.stamp * 1e9)
            if not static_done:
                static = [(base_frame, frame.rgb.frame_id, 0.0, frame.rgb.extrinsic)]
                if frame.lidar is not None:
                    static.append((base_frame, frame.lidar.frame_id, 0.0, frame.lidar.extrinsic))
                _put(bag, topics.tf_static, ROLES["tf_static"], ns, build.tf_message(static))
                static_done = True
            pose = frame.pose
            tf = build.tf_message([(pose.frame_id, base_frame, pose.stamp, pose.pose)])
            _put(bag, topics.tf, ROLES["tf"], ns, tf)
            _put(bag, topics.odometry, ROLES["odometry"], ns, build.odometry(pose))
            info = build.camera_info(frame.rgb.intrinsics, frame.rgb.stamp, frame.rgb.frame_id)
            _put(bag, topics.camera_info, ROLES["camera_info"], ns, info)
            if frame.lidar is not None:
                cloud = build.pointcloud2(frame.lidar)
                _put(bag, topics.pointcloud, ROLES["pointcloud"], ns, cloud)
            if frame.depth is not None:
                depth = build.depth_image(frame.depth, depth_encoding)
                _put(bag, topics.depth, ROLES["depth"], ns, depth)
            _put(bag, topics.image, ROLES["image"], ns, build.color_image(frame.rgb))
    return Path(path)


def _put(bag: BagWriter, topic: str | None, role: tuple[str, Qos], ns: int, msg) -> None:
    if topic is None:
        return
    typename, qos = role
    bag.add_topic(topic, typename, qos)
    bag.write(topic, ns, serialize(msg, typename))
