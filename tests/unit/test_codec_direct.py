"""``encode`` packs a model's own field dict where that gives ``model_dump``'s bytes, and dumps it
with pydantic wherever it would not: the bytes are those of the dump in every case."""

import importlib.util
from pathlib import Path
from typing import Annotated

import msgpack
import numpy as np
from hypothesis import given, settings
from pydantic import Field, PlainSerializer, computed_field, field_serializer

from navpatch.shared import codec
from navpatch.shared.codec import decode, encode
from navpatch.shared.messages import LidarScan, Pose
from navpatch.shared.schemas import Message, Model, Transform

_spec = importlib.util.spec_from_file_location(
    "codec_strategies", Path(__file__).parents[1] / "property" / "test_codec_properties.py"
)
_strategies = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_strategies)


def dumped(msg: Message) -> bytes:
    """The codec's bytes as pydantic's dump gives them (the wire format)."""
    body = msg.model_dump()
    envelope = {"schema": msg.SCHEMA, "v": msg.VERSION, "body": body}
    return msgpack.packb(envelope, default=codec._default, use_bin_type=True)


@settings(max_examples=300, deadline=None)
@given(_strategies.messages())
def test_every_message_encodes_to_its_dump(msg):
    assert encode(msg) == dumped(msg)


def test_the_message_schemas_take_the_direct_path():
    scan = LidarScan(stamp=1.0, frame_id="lidar", extrinsic=Transform(), points=np.zeros((2, 3)))
    assert encode(scan) == dumped(scan)
    assert codec._TOP[LidarScan] == ("stamp", "frame_id", "extrinsic", "points")
    assert Transform in codec._NESTED


def test_a_constructed_message_missing_a_field_or_out_of_order_is_dumped():
    pose = Pose.model_construct(stamp=1.0, frame_id="map", pose=Transform())
    assert encode(pose) == dumped(pose)
    late = Pose.model_construct(frame_id="map", pose=Transform())
    late.stamp = 2.0  # joins __dict__ last: the dump's order is the fields' order
    assert list(late.__dict__)[-1] == "stamp"
    assert encode(late) == dumped(late)
    assert decode(encode(late), Pose).stamp == 2.0


class _Shown(Message):
    SCHEMA = "test.shown"
    x: int = 1

    @field_serializer("x")
    def _twice(self, v):
        return 2 * v


class _Computed(Message):
    SCHEMA = "test.computed"
    x: int = 1

    @computed_field
    @property
    def y(self) -> int:
        return self.x + 1


class _Inner(Model):
    v: Annotated[float, PlainSerializer(lambda v: -v)] = 1.0


class _Wrapped(Message):
    SCHEMA = "test.wrapped"
    inner: list[_Inner] = Field(default_factory=lambda: [_Inner()])
    hidden: int = Field(3, exclude=True)


def test_models_whose_dump_differs_from_their_fields_are_dumped():
    for msg in (_Shown(stamp=0.0, frame_id="f"), _Computed(stamp=0.0, frame_id="f"),
                _Wrapped(stamp=0.0, frame_id="f")):  # fmt: skip
        assert encode(msg) == dumped(msg)
        assert codec._TOP[type(msg)] == codec._SLOW
    assert msgpack.unpackb(encode(_Shown(stamp=0.0, frame_id="f")))["body"]["x"] == 2


class _Base(Model):
    a: int = 1


class _More(_Base):
    b: int = 2


class _Holds(Message):
    SCHEMA = "test.holds"
    part: _Base
    more: _More | None = None


def test_a_subclass_in_a_field_of_its_base_sends_the_base_fields_only():
    msg = _Holds(stamp=0.0, frame_id="f", part=_More())  # kept as given: pydantic dumps the base
    assert msgpack.unpackb(encode(msg))["body"]["part"] == {"a": 1}
    assert encode(msg) == dumped(msg)
    assert _More not in codec._NESTED  # declared itself, but a subclass of a declared model
    msg = _Holds(stamp=0.0, frame_id="f", part=_Base(), more=_More())
    assert encode(msg) == dumped(msg)
