"""The simulator's ground truth over Zenoh, for simulated perception running in service processes.

In one process the trial registers a ``TruthStore`` by name and both simulated backends read it
(``navpatch.sim.truth``). With every service in its own process there is no shared memory, so:

* the trial driver publishes each frame's ``FrameTruth`` (instance image, depth, camera yaw,
  objects) on ``navpatch/<robot>/sim/truth`` *before* the frame's RGB image (``TruthPublisher``);
* each simulated backend given ``truth: "zenoh"`` opens a ``ZenohTruthSource``: its own client
  session (endpoint from its options or from ``NAVPATCH_ZENOH__CONNECT``, which the launcher
  sets), a subscriber that fills a ``TruthStore``, and ``truth(seq)`` that waits a bounded time
  for a frame whose truth has not arrived yet (its own session is not ordered with the service's);
* the staleness model needs the camera yaw of the VLM answer in force, which in one process the
  backends share through ``PerceptionState``. Here the VLM's source publishes every answer record
  on ``navpatch/<robot>/sim/answers`` and the grounding's source records them into its own state
  (``LinkedPerceptionState``), whose lookup waits a bounded time for an answer still in flight.

Each source declares a liveliness token ``navpatch/<robot>/sim/truth_link/<role>`` after its
subscribers, so the driver can wait until its first truth will be heard. Payloads go through the
one codec (msgpack, numpy arrays as raw buffers) with the small schemas below.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import zenoh

from navpatch.shared.codec import MessageError, decode, encode
from navpatch.shared.keys import Keys
from navpatch.shared.schemas import Action, ExtendMode, ExtentLevel, Message, Model, ndarray
from navpatch.shared.zenoh_bus import ZenohSettings

from .truth import AnswerRecord, FrameTruth, ObjectTruth, PerceptionState, TruthStore

log = logging.getLogger(__name__)
ROLES = ("vlm", "grounding")
FRAME_ID = "sim"


def truth_key(robot: str) -> str:
    return Keys(robot).key("sim", "truth")


def answers_key(robot: str) -> str:
    return Keys(robot).key("sim", "answers")


def ready_key(robot: str, role: str = "*") -> str:
    return Keys(robot).key("sim", "truth_link", role)


# wire schemas --------------------------------------------------------------------------------


class ObjectTruthMsg(Model):
    index: int
    category: str
    phrase: str
    action: Action | None = None
    mode: ExtendMode | None = None
    extent: ExtentLevel | None = None
    distance_m: float


class FrameTruthMsg(Message):
    """``FrameTruth`` on the wire; the instance image travels as uint16 (ids are small)."""

    SCHEMA = "navpatch.sim.frame_truth"
    seq: int
    camera_yaw_rad: float
    instance: ndarray("u2", ndim=2)
    depth_m: ndarray("f4", ndim=2) | None = None
    objects: list[ObjectTruthMsg]


class AnswerMsg(Message):
    """One simulated VLM answer: ``stamp`` is the answered image's stamp."""

    SCHEMA = "navpatch.sim.vlm_answer"
    seq: int
    valid_from: float
    camera_yaw_rad: float
    categories: list[str]


def frame_to_msg(frame: FrameTruth) -> FrameTruthMsg:
    top = int(frame.instance.max(initial=0))
    if top > np.iinfo(np.uint16).max or int(frame.instance.min(initial=0)) < 0:
        raise ValueError(f"instance ids of frame {frame.seq} do not fit uint16")
    objects = [ObjectTruthMsg(**vars(o)) for o in frame.objects]
    return FrameTruthMsg(
        stamp=frame.stamp,
        frame_id=FRAME_ID,
        seq=frame.seq,
        camera_yaw_rad=frame.camera_yaw_rad,
        instance=frame.instance.astype(np.uint16),
        depth_m=frame.depth_m,
        objects=objects,
    )


def msg_to_frame(msg: FrameTruthMsg) -> FrameTruth:
    return FrameTruth(
        seq=msg.seq,
        stamp=msg.stamp,
        instance=msg.instance,
        objects=tuple(ObjectTruth(**o.model_dump()) for o in msg.objects),
        camera_yaw_rad=msg.camera_yaw_rad,
        depth_m=msg.depth_m,
    )


class TruthPublisher:
    """The driver's end: ``put(frame)`` like a ``TruthStore``, onto a bus publisher."""

    def __init__(self, publisher):
        self.publisher = publisher

    def put(self, frame: FrameTruth) -> None:
        self.publisher.put(encode(frame_to_msg(frame)))


# the backends' end ---------------------------------------------------------------------------


@dataclass
class LinkedPerceptionState(PerceptionState):
    """A ``PerceptionState`` shared across processes through the truth link.

    On the VLM's side ``publish`` sends every recorded answer; on the grounding's side answers
    come in through ``receive`` (on Zenoh's thread), and ``answer_for`` waits up to ``wait_s``
    for an answer that explains the active proposals: the ProposalSet and the answer record
    travel on different sessions, so the record may arrive a moment after its proposals.
    """

    publish: Callable[[AnswerRecord], None] | None = None
    wait_s: float = 0.0
    _cond: threading.Condition = field(default_factory=threading.Condition, repr=False)

    def record_answer(self, record: AnswerRecord) -> None:
        self.receive(record)
        if self.publish is not None:
            self.publish(record)

    def receive(self, record: AnswerRecord) -> None:
        with self._cond:
            super().record_answer(record)
            self._cond.notify_all()

    def answer_for(self, stamp: float, categories: Sequence[str]) -> AnswerRecord | None:
        deadline = time.monotonic() + self.wait_s
        with self._cond:
            while True:
                found = super().answer_for(stamp, categories)
                left = deadline - time.monotonic()
                if found is not None or left <= 0:
                    if found is None and self.wait_s > 0:
                        self.counters["answer_wait_timeout"] += 1
                    return found
                self._cond.wait(left)


def _connect_from_env() -> list[str]:
    raw = os.environ.get("NAVPATCH_ZENOH__CONNECT")
    if not raw:
        raise ValueError("truth link: no connect endpoint given and NAVPATCH_ZENOH__CONNECT unset")
    endpoints = json.loads(raw)
    return [endpoints] if isinstance(endpoints, str) else list(endpoints)


class ZenohTruthSource:
    """A ``TruthSource`` filled from the truth link, on a Zenoh session of its own.

    ``role`` is ``vlm`` (publishes its answer records) or ``grounding`` (receives them);
    ``wait_s`` bounds how long ``truth(seq)`` and an answer lookup wait for data in flight.
    """

    def __init__(
        self,
        role: str,
        robot: str | None = None,
        connect: Sequence[str] | None = None,
        wait_s: float = 2.0,
        capacity: int = 32,
    ):
        if role not in ROLES:
            raise ValueError(f"truth link role {role!r}; known: {ROLES}")
        self.role = role
        self.robot = robot or os.environ.get("NAVPATCH_ROBOT_ID", "robot0")
        self.wait_s = wait_s
        self.received = 0
        self.rejected = 0
        self._store = TruthStore(capacity)
        self._cond = threading.Condition()
        endpoints = list(connect) if connect else _connect_from_env()
        self.session = zenoh.open(ZenohSettings(mode="client", connect=endpoints).to_zenoh())
        self._entities: list = []
        try:
            self._declare()
        except Exception:
            self.close()
            raise

    def _declare(self) -> None:
        s, robot = self.session, self.robot
        self._entities.append(s.declare_subscriber(truth_key(robot), self._on_frame))
        if self.role == "vlm":
            pub = s.declare_publisher(
                answers_key(robot), congestion_control=zenoh.CongestionControl.BLOCK
            )
            self._entities.append(pub)
            self.state = LinkedPerceptionState(publish=lambda r: pub.put(encode(_answer_msg(r))))
        else:
            self.state = LinkedPerceptionState(wait_s=self.wait_s)
            self._entities.append(s.declare_subscriber(answers_key(robot), self._on_answer))
        self._entities.append(s.liveliness().declare_token(ready_key(robot, self.role)))

    def _on_frame(self, sample: zenoh.Sample) -> None:
        try:
            frame = msg_to_frame(decode(sample.payload.to_bytes(), FrameTruthMsg))
        except (MessageError, ValueError) as exc:
            self.rejected += 1
            log.warning("truth link: bad frame truth (%s)", exc)
            return
        with self._cond:
            self._store.put(frame)
            self.received += 1
            self._cond.notify_all()

    def _on_answer(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(sample.payload.to_bytes(), AnswerMsg)
        except MessageError as exc:
            self.rejected += 1
            log.warning("truth link: bad answer record (%s)", exc)
            return
        self.state.receive(
            AnswerRecord(
                seq=msg.seq,
                stamp=msg.stamp,
                valid_from=msg.valid_from,
                camera_yaw_rad=msg.camera_yaw_rad,
                categories=frozenset(msg.categories),
            )
        )

    def truth(self, seq: int) -> FrameTruth:
        """The truth of frame ``seq``, waiting up to ``wait_s`` for it to arrive."""
        deadline = time.monotonic() + self.wait_s
        with self._cond:
            while True:
                try:
                    return self._store.truth(seq)
                except KeyError as exc:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise TimeoutError(f"truth link ({self.role}): {exc}") from None
                    self._cond.wait(left)

    def close(self) -> None:
        """Undeclare everything and close the session (an open one hangs the process)."""
        state = getattr(self, "state", None)
        if self._entities and state is not None:
            counters = dict(sorted(state.counters.items()))
            log.info(
                "truth link (%s): %d frames, %d rejected; perception counters %s",
                self.role,
                self.received,
                self.rejected,
                counters,
            )
        for ent in reversed(self._entities):
            try:
                ent.undeclare()
            except Exception:  # already undeclared by a closing session
                log.debug("truth link: undeclare failed", exc_info=True)
        self._entities.clear()
        if not self.session.is_closed():
            self.session.close()


def _answer_msg(record: AnswerRecord) -> AnswerMsg:
    return AnswerMsg(
        stamp=record.stamp,
        frame_id=FRAME_ID,
        seq=record.seq,
        valid_from=record.valid_from,
        camera_yaw_rad=record.camera_yaw_rad,
        categories=sorted(record.categories),
    )
