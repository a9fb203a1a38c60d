"""Detection2DArray read straight from CDR: what rosbags and decode_detections give, or None (rosbags)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agrisort_logs.errors import MessageError
from agrisort_logs.recording import MessageDecoder, TopicInfo
from agrisort_logs.rosmsgs import DETECTIONS_TYPE, decode_detections, encode_detections, make_typestore
from agrisort_logs.rosmsgs.cdrread import read_detections

STORE = make_typestore(2)
finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


def _message(draw: Any) -> Any:
    """A Detection2DArray object with 0-3 results per detection (any scores, NaN too)."""
    t = STORE.types
    n = draw(st.integers(0, 8))
    stamp = t["builtin_interfaces/msg/Time"](
        sec=draw(st.integers(-(2**31), 2**31 - 1)), nanosec=draw(st.integers(0, 999_999_999))
    )
    header = t["std_msgs/msg/Header"](stamp=stamp, frame_id=draw(st.text(max_size=6)))
    pose = t["geometry_msgs/msg/PoseWithCovariance"](
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=3.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
        covariance=np.arange(36, dtype=np.float64),
    )
    dets = []
    for _ in range(n):
        results = [
            t["vision_msgs/msg/ObjectHypothesisWithPose"](
                hypothesis=t["vision_msgs/msg/ObjectHypothesis"](
                    class_id=draw(st.text(max_size=5)), score=draw(st.floats(allow_nan=True, width=64))
                ),
                pose=pose,
            )
            for _ in range(draw(st.integers(0, 3)))
        ]
        centre = t["vision_msgs/msg/Pose2D"](
            position=t["vision_msgs/msg/Point2D"](x=draw(finite), y=draw(finite)), theta=draw(finite)
        )
        bbox = t["vision_msgs/msg/BoundingBox2D"](center=centre, size_x=draw(finite), size_y=draw(finite))
        dets.append(
            t["vision_msgs/msg/Detection2D"](
                header=header, results=results, bbox=bbox, id=draw(st.text(max_size=4))
            )
        )
    return t[DETECTIONS_TYPE](header=header, detections=dets)


messages = st.composite(_message)


def _same(a: Any, b: Any) -> None:
    assert (a.stamp_ns, a.frame_id, a.class_ids, a.track_ids) == (
        b.stamp_ns,
        b.frame_id,
        b.class_ids,
        b.track_ids,
    )
    assert np.array_equal(a.boxes, b.boxes, equal_nan=True) and a.boxes.dtype == b.boxes.dtype
    assert np.array_equal(a.scores, b.scores, equal_nan=True)


@settings(max_examples=200, deadline=None)
@given(msg=messages())
def test_read_is_decode_detections(msg: Any) -> None:
    raw = bytes(STORE.serialize_cdr(msg, DETECTIONS_TYPE, little_endian=True))
    fast = read_detections(raw, STORE.max_sequence_length)
    assert fast is not None
    _same(fast, decode_detections(STORE.deserialize_cdr(raw, DETECTIONS_TYPE)))


@settings(max_examples=200, deadline=None)
@given(msg=messages(), cut=st.integers(1, 400), flip=st.integers(0, 10_000), value=st.integers(0, 255))
def test_what_rosbags_refuses_is_left_to_rosbags(msg: Any, cut: int, flip: int, value: int) -> None:
    raw = bytearray(STORE.serialize_cdr(msg, DETECTIONS_TYPE, little_endian=True))
    raw[flip % len(raw)] = value
    damaged = bytes(raw[: max(4, len(raw) - cut % len(raw))]) if cut % 3 == 0 else bytes(raw)
    fast = read_detections(damaged, STORE.max_sequence_length)
    try:
        slow = decode_detections(STORE.deserialize_cdr(damaged, DETECTIONS_TYPE))
    except Exception:  # rosbags refuses it: so must the direct reader
        assert fast is None
        return
    if fast is not None:
        _same(fast, slow)


def test_big_endian_and_the_decoder_fall_back() -> None:
    box = np.array([[1.0, 2.0, 11.0, 22.0]])
    le = encode_detections(STORE, 2, 5_000_000_123, "cam", box, np.array([0.75]), ids=["3"])
    msg = STORE.deserialize_cdr(le, DETECTIONS_TYPE)
    be = bytes(STORE.serialize_cdr(msg, DETECTIONS_TYPE, little_endian=False))
    assert read_detections(be, STORE.max_sequence_length) is None
    topic = TopicInfo(
        id=1, topic="/det", msgtype=DETECTIONS_TYPE, schema_name=DETECTIONS_TYPE, encoding="cdr"
    )
    decoder = MessageDecoder(2, make_typestore(2))
    for raw in (le, be):
        d = decoder.detections(topic, raw)
        assert d.stamp_ns == 5_000_000_123 and d.track_ids == ["3"] and d.boxes.tolist() == box.tolist()
    with pytest.raises(MessageError):
        decoder.detections(topic, le[:-40])
