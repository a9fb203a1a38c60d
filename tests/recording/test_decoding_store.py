"""MessageDecoder with the run's one type store: the inputs' types and the types the run writes."""

from __future__ import annotations

from typing import Any

import numpy as np
from recordings import FOXY_VISION_MSGS
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from agrisort_logs.recording import MessageDecoder, TopicInfo
from agrisort_logs.rosmsgs import DETECTIONS_TYPE, decode_detections, encode_detections, make_typestore


def _foxy_message() -> tuple[bytes, bytes]:
    """A Foxy-layout Detection2DArray (one box centred at 15, 25, 10 x 30) and its embedded definition."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    typs: dict[str, Any] = {}
    for name, text in FOXY_VISION_MSGS.items():
        typs.update(get_types_from_msg(text, name))
    store.register(typs)
    t = store.types
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=3, nanosec=7), frame_id="f")
    pose = t["geometry_msgs/msg/PoseWithCovariance"](
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
        covariance=np.zeros(36),
    )
    det = t["vision_msgs/msg/Detection2D"](
        header=header,
        results=[
            t["vision_msgs/msg/ObjectHypothesisWithPose"](
                hypothesis=t["vision_msgs/msg/ObjectHypothesis"](class_id="grape", score=0.8), pose=pose
            )
        ],
        bbox=t["vision_msgs/msg/BoundingBox2D"](
            center=t["geometry_msgs/msg/Pose2D"](x=15.0, y=25.0, theta=0.0), size_x=10.0, size_y=30.0
        ),
        id="7",
    )
    data = bytes(store.serialize_cdr(t[DETECTIONS_TYPE](header=header, detections=[det]), DETECTIONS_TYPE))
    text, _ = store.generate_msgdef(DETECTIONS_TYPE, ros_version=2)
    return data, text.encode()


def _topic(definition: bytes, tid: int = 1) -> TopicInfo:
    return TopicInfo(
        id=tid,
        topic=f"/det{tid}",
        msgtype=DETECTIONS_TYPE,
        schema_name=DETECTIONS_TYPE,
        encoding="cdr",
        schema_encoding="ros2msg",
        definition=definition,
    )


def test_a_foxy_layout_is_read_with_its_own_definition_beside_the_run_store() -> None:
    data, definition = _foxy_message()
    store = make_typestore(2)
    decoder = MessageDecoder(2, store)
    d = decode_detections(decoder.decode(_topic(definition), data))
    np.testing.assert_allclose(d.boxes, [[10.0, 10.0, 20.0, 40.0]])
    assert d.scores.tolist() == [0.8] and d.track_ids == ["7"]
    # the run's store still encodes (and defines) the 4.x layout the outputs are written in
    out = encode_detections(store, 2, 5, "f", np.array([[1.0, 2.0, 3.0, 4.0]]), np.array([0.5]), ids=["1"])
    again = decode_detections(store.deserialize_cdr(out, DETECTIONS_TYPE))
    np.testing.assert_allclose(again.boxes, [[1.0, 2.0, 3.0, 4.0]])


def test_our_own_layout_embedded_uses_the_run_store() -> None:
    store = make_typestore(2)
    text, _ = store.generate_msgdef(DETECTIONS_TYPE, ros_version=2)
    data = encode_detections(store, 2, 9, "f", np.array([[1.0, 2.0, 5.0, 8.0]]), np.array([0.9]), ids=["3"])
    decoder = MessageDecoder(2, store)
    topic = _topic(text.encode())
    d = decode_detections(decoder.decode(topic, data))
    np.testing.assert_allclose(d.boxes, [[1.0, 2.0, 5.0, 8.0]])
    assert decoder._ready[topic.id][0] is store  # no second store was built


def test_a_decoder_without_a_store_builds_its_own() -> None:
    data, definition = _foxy_message()
    d = decode_detections(MessageDecoder(2).decode(_topic(definition), data))
    np.testing.assert_allclose(d.boxes, [[10.0, 10.0, 20.0, 40.0]])
