"""Tests for agrisort_logs.rosmsgs: definitions, typestores, encoding and decoding of ROS messages."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from recordings import FOXY_VISION_MSGS
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from agrisort_logs import rosmsgs
from agrisort_logs.errors import MessageError
from agrisort_logs.rosmsgs import (
    ANNOTATIONS_TYPE,
    DETECTIONS_TYPE,
    DetectionsMessage,
    decode_detections,
    encode_annotations,
    encode_detections,
    make_typestore,
    message_definition,
)

VERSIONS = [1, 2]
STAMP_NS = 1_700_000_123_456_789_012
BOXES = np.array([[10.0, 20.0, 50.5, 80.0], [100.0, 5.0, 140.0, 45.25], [0.0, 0.0, 1.0, 1.0]])
IDS = np.array([3, 14, 27])
COASTING = np.array([False, True, False])
SCORES = np.array([0.9, 0.4, 0.75])


def _deserialize(store: Any, ros_version: int, raw: bytes, typename: str) -> Any:
    if ros_version == 2:
        return store.deserialize_cdr(raw, typename)
    return store.deserialize_ros1(raw, typename)


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _rgba(color: Any) -> tuple[float, float, float, float]:
    return (color.r, color.g, color.b, color.a)


# --------------------------------------------------------------------------------------------------------
# Typestore
# --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("ros_version", VERSIONS)
def test_make_typestore_registers_both_packages(ros_version: int) -> None:
    store = make_typestore(ros_version)
    expected = {
        ANNOTATIONS_TYPE,
        "foxglove_msgs/msg/PointsAnnotation",
        "foxglove_msgs/msg/TextAnnotation",
        "foxglove_msgs/msg/CircleAnnotation",
        "foxglove_msgs/msg/Point2",
        "foxglove_msgs/msg/Color",
        DETECTIONS_TYPE,
        "vision_msgs/msg/Detection2D",
        "vision_msgs/msg/ObjectHypothesisWithPose",
        "vision_msgs/msg/BoundingBox2D",
    }
    assert expected <= set(store.fielddefs)
    consts = {name: value for name, _, value in store.fielddefs["foxglove_msgs/msg/PointsAnnotation"][0]}
    assert consts == {"UNKNOWN": 0, "POINTS": 1, "LINE_LOOP": 2, "LINE_STRIP": 3, "LINE_LIST": 4}


def test_make_typestore_gives_a_new_store_each_call() -> None:
    assert make_typestore(2) is not make_typestore(2)
    # The library's own stores are left untouched.
    assert ANNOTATIONS_TYPE not in get_typestore(Stores.ROS2_HUMBLE).fielddefs


@pytest.mark.parametrize(
    ("ros_version", "fields"),
    [
        (2, ["header", "results", "bbox", "id"]),
        (1, ["header", "results", "bbox", "source_img"]),
    ],
)
def test_detection2d_layout_per_version(ros_version: int, fields: list[str]) -> None:
    store = make_typestore(ros_version)
    assert [name for name, _ in store.fielddefs["vision_msgs/msg/Detection2D"][1]] == fields


@pytest.mark.parametrize("bad", [0, 3, -1, True])
def test_make_typestore_bad_version(bad: int) -> None:
    with pytest.raises(MessageError, match="ROS version"):
        make_typestore(bad)


# --------------------------------------------------------------------------------------------------------
# Definitions
# --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("ros_version", VERSIONS)
@pytest.mark.parametrize("typename", [ANNOTATIONS_TYPE, DETECTIONS_TYPE])
def test_message_definition_reparses_in_fresh_store(ros_version: int, typename: str) -> None:
    store = make_typestore(ros_version)
    text, md5sum = message_definition(store, typename, ros_version)
    assert text.count("=" * 80 + "\nMSG: ") >= 3
    if ros_version == 1:
        assert len(md5sum) == 32
        assert "builtin_interfaces" not in text
    else:
        assert md5sum == ""
        assert "MSG: builtin_interfaces/Time" in text

    parsed = get_types_from_msg(text, typename)
    for name, (consts, fields) in parsed.items():
        have_consts, have_fields = store.fielddefs[name]
        assert [(n, t, v) for n, t, v in consts] == [(n, t, v) for n, t, v in have_consts], name
        assert [(n, d) for n, d in fields] == [(n, d) for n, d in have_fields], name

    fresh = get_typestore(Stores.ROS2_HUMBLE if ros_version == 2 else Stores.ROS1_NOETIC)
    fresh.register(parsed)
    if typename == ANNOTATIONS_TYPE:
        raw = encode_annotations(store, ros_version, STAMP_NS, BOXES, IDS, COASTING, SCORES)
        again = encode_annotations(fresh, ros_version, STAMP_NS, BOXES, IDS, COASTING, SCORES)
    else:
        raw = encode_detections(store, ros_version, STAMP_NS, "cam", BOXES, SCORES, ["3", "14", "27"])
        again = encode_detections(fresh, ros_version, STAMP_NS, "cam", BOXES, SCORES, ["3", "14", "27"])
    assert again == raw
    if ros_version == 1:
        assert fresh.generate_msgdef(typename, ros_version=1)[1] == md5sum


def test_ros1_md5_of_std_header_matches_ros() -> None:
    store = make_typestore(1)
    text, md5sum = message_definition(store, "std_msgs/msg/Header", 1)
    assert md5sum == "2176decaecbce78abc3b96ef049fabed"
    assert text == "uint32 seq\ntime stamp\nstring frame_id\n"


@pytest.mark.parametrize(
    ("typename", "ros_version"),
    [("foxglove_msgs/msg/Nope", 2), (ANNOTATIONS_TYPE, 5)],
)
def test_message_definition_errors(typename: str, ros_version: int) -> None:
    with pytest.raises(MessageError):
        message_definition(make_typestore(2), typename, ros_version)


@pytest.mark.parametrize(
    ("mapping", "typename", "timestamp"),
    [
        (
            rosmsgs.FOXGLOVE_MSGS_ROS2,
            "foxglove_msgs/msg/PointsAnnotation",
            "builtin_interfaces/Time timestamp",
        ),
        (rosmsgs.FOXGLOVE_MSGS_ROS1, "foxglove_msgs/msg/TextAnnotation", "time timestamp"),
    ],
)
def test_foxglove_definitions_flavours(mapping: Any, typename: str, timestamp: str) -> None:
    assert mapping[typename].splitlines()[0] == timestamp
    with pytest.raises(TypeError):
        mapping[typename] = ""  # read-only


def test_mcap_ros2_decodes_our_annotations_with_our_schema() -> None:
    from mcap_ros2._dynamic import generate_dynamic

    store = make_typestore(2)
    text, _ = message_definition(store, ANNOTATIONS_TYPE, 2)
    raw = encode_annotations(store, 2, STAMP_NS, BOXES, IDS, COASTING, SCORES)
    decoders = generate_dynamic(ANNOTATIONS_TYPE, text)
    msg = decoders[ANNOTATIONS_TYPE](raw)
    assert len(msg.points) == 3 and len(msg.texts) == 3 and list(msg.circles) == []
    first = msg.points[0]
    assert first.type == 2
    assert [(p.x, p.y) for p in first.points] == [(10.0, 20.0), (50.5, 20.0), (50.5, 80.0), (10.0, 80.0)]
    assert first.thickness == 2.0
    assert msg.texts[1].text == "#14 (coasting)"
    assert first.timestamp.sec * 1_000_000_000 + first.timestamp.nanosec == STAMP_NS


def test_mcap_ros2_decodes_our_detections_with_our_schema() -> None:
    from mcap_ros2._dynamic import generate_dynamic

    store = make_typestore(2)
    text, _ = message_definition(store, DETECTIONS_TYPE, 2)
    raw = encode_detections(store, 2, STAMP_NS, "cam", BOXES, SCORES, ["3", "14", "27"])
    msg = generate_dynamic(DETECTIONS_TYPE, text)[DETECTIONS_TYPE](raw)
    assert msg.header.frame_id == "cam"
    assert [d.id for d in msg.detections] == ["3", "14", "27"]
    assert msg.detections[0].bbox.center.position.x == pytest.approx(30.25)


# --------------------------------------------------------------------------------------------------------
# Annotations
# --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("ros_version", VERSIONS)
def test_annotations_round_trip(ros_version: int) -> None:
    store = make_typestore(ros_version)
    raw = encode_annotations(store, ros_version, STAMP_NS, BOXES, IDS, COASTING, SCORES)
    assert isinstance(raw, bytes)
    msg = _deserialize(store, ros_version, raw, ANNOTATIONS_TYPE)
    assert msg.circles == []
    assert len(msg.points) == len(msg.texts) == 3
    for (x1, y1, x2, y2), track_id, coasting, points, label in zip(
        BOXES, IDS, COASTING, msg.points, msg.texts, strict=True
    ):
        assert points.type == 2  # LINE_LOOP
        assert [(p.x, p.y) for p in points.points] == [(x1, y1), (x2, y1), (x2, y2), (x1, y2)]
        assert points.outline_colors == []
        assert _stamp_ns(points.timestamp) == STAMP_NS
        assert _stamp_ns(label.timestamp) == STAMP_NS
        assert label.text.startswith(f"#{track_id}")
        assert (label.position.x, label.position.y) == (x1, y1)
        assert 12.0 <= label.font_size <= 16.0
        assert 0.0 < label.background_color.a < 1.0
        assert label.text_color.a == 1.0
        rgb = rosmsgs.track_color(int(track_id))
        assert _rgba(points.outline_color)[:3] == pytest.approx(rgb)
        if coasting:
            assert points.thickness == 1.0
            assert points.outline_color.a == 0.5
            assert points.fill_color.a == 0.0
            assert "coasting" in label.text
        else:
            assert points.thickness == 2.0
            assert points.outline_color.a == 1.0
            assert points.fill_color.a > 0.0
            assert label.text == f"#{track_id}"


@pytest.mark.parametrize("ros_version", VERSIONS)
def test_annotation_colour_follows_the_track_across_frames(ros_version: int) -> None:
    store = make_typestore(ros_version)
    frame1 = _deserialize(
        store,
        ros_version,
        encode_annotations(store, ros_version, 1, BOXES[:2], np.array([5, 6]), COASTING[:2] * 0, SCORES[:2]),
        ANNOTATIONS_TYPE,
    )
    frame2 = _deserialize(
        store,
        ros_version,
        encode_annotations(
            store, ros_version, 2, BOXES[1:], np.array([9, 5]), np.array([False, True]), SCORES[1:]
        ),
        ANNOTATIONS_TYPE,
    )
    colour_5_first = _rgba(frame1.points[0].outline_color)[:3]
    colour_5_second = _rgba(frame2.points[1].outline_color)[:3]  # now coasting: alpha differs, colour doesn't
    assert colour_5_first == colour_5_second
    assert _rgba(frame1.points[1].outline_color)[:3] != colour_5_first  # a different track, another colour
    assert _rgba(frame1.texts[0].background_color)[:3] == colour_5_first


@pytest.mark.parametrize("ros_version", VERSIONS)
def test_annotations_empty(ros_version: int) -> None:
    store = make_typestore(ros_version)
    empty = np.zeros((0,))
    raw = encode_annotations(store, ros_version, STAMP_NS, np.zeros((0, 4)), empty, empty, empty)
    msg = _deserialize(store, ros_version, raw, ANNOTATIONS_TYPE)
    assert (msg.circles, msg.points, msg.texts) == ([], [], [])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"boxes": np.zeros((2, 3))}, "shape"),
        ({"ids": np.array([1])}, "ids"),
        ({"coasting": np.array([True, False, True])}, "coasting"),
        ({"scores": np.array([0.5])}, "scores"),
        ({"stamp_ns": -1}, "negative"),
        ({"ros_version": 4}, "ROS version"),
    ],
)
def test_annotations_bad_input(kwargs: dict[str, Any], match: str) -> None:
    args: dict[str, Any] = {
        "store": make_typestore(2),
        "ros_version": 2,
        "stamp_ns": 0,
        "boxes": BOXES[:2],
        "ids": IDS[:2],
        "coasting": COASTING[:2],
        "scores": SCORES[:2],
    }
    args.update(kwargs)
    with pytest.raises(MessageError, match=match):
        encode_annotations(**args)


def test_annotations_store_without_foxglove_msgs() -> None:
    with pytest.raises(MessageError, match="not registered"):
        encode_annotations(get_typestore(Stores.ROS2_HUMBLE), 2, 0, BOXES, IDS, COASTING, SCORES)


# --------------------------------------------------------------------------------------------------------
# Detections
# --------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("ros_version", "ids", "class_id", "want_classes", "want_ids"),
    [
        (2, ["3", "14", "27"], "grape", ["grape"] * 3, ["3", "14", "27"]),
        (2, None, "grape", ["grape"] * 3, ["", "", ""]),
        # Noetic has no track id field: the numeric track id goes in results[0].id
        (1, ["3", "14", "27"], "grape", ["3", "14", "27"], ["", "", ""]),
        (1, None, "7", ["7"] * 3, ["", "", ""]),
    ],
)
def test_detections_round_trip(
    ros_version: int, ids: list[str] | None, class_id: str, want_classes: list[str], want_ids: list[str]
) -> None:
    store = make_typestore(ros_version)
    raw = encode_detections(store, ros_version, STAMP_NS, "camera_optical", BOXES, SCORES, ids, class_id)
    assert isinstance(raw, bytes)
    msg = _deserialize(store, ros_version, raw, DETECTIONS_TYPE)

    assert _stamp_ns(msg.header.stamp) == STAMP_NS
    det = msg.detections[0]
    assert det.header.frame_id == "camera_optical"
    assert _stamp_ns(det.header.stamp) == STAMP_NS
    assert len(det.results) == 1
    pose = det.results[0].pose
    assert (pose.pose.orientation.w, pose.pose.position.x) == (1.0, 0.0)
    assert not np.any(pose.covariance)
    if ros_version == 2:
        assert (det.bbox.center.position.x, det.bbox.center.position.y, det.bbox.center.theta) == (
            30.25,
            50.0,
            0.0,
        )
        assert det.results[0].hypothesis.class_id == class_id
        assert det.results[0].hypothesis.score == 0.9
    else:
        assert (det.bbox.center.x, det.bbox.center.y, det.bbox.center.theta) == (30.25, 50.0, 0.0)
        assert det.results[0].id == int(want_classes[0])
        assert det.results[0].score == 0.9
        assert det.source_img.data.size == 0
    assert (det.bbox.size_x, det.bbox.size_y) == (40.5, 60.0)

    decoded = decode_detections(msg)
    assert isinstance(decoded, DetectionsMessage)
    assert decoded.stamp_ns == STAMP_NS
    assert decoded.frame_id == "camera_optical"
    np.testing.assert_allclose(decoded.boxes, BOXES)
    np.testing.assert_allclose(decoded.scores, SCORES)
    assert decoded.boxes.dtype == np.float64 and decoded.scores.dtype == np.float64
    assert decoded.class_ids == want_classes
    assert decoded.track_ids == want_ids


@pytest.mark.parametrize("ros_version", VERSIONS)
def test_detections_empty(ros_version: int) -> None:
    store = make_typestore(ros_version)
    raw = encode_detections(store, ros_version, 42, "cam", np.zeros((0, 4)), np.zeros(0))
    decoded = decode_detections(_deserialize(store, ros_version, raw, DETECTIONS_TYPE))
    assert decoded.stamp_ns == 42 and decoded.frame_id == "cam"
    assert decoded.boxes.shape == (0, 4) and decoded.scores.shape == (0,)
    assert decoded.class_ids == [] and decoded.track_ids == []


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"boxes": np.zeros((3, 5))}, "shape"),
        ({"scores": np.zeros(2)}, "scores"),
        ({"ids": ["1"]}, "ids"),
        ({"stamp_ns": -5}, "negative"),
    ],
)
def test_detections_bad_input(kwargs: dict[str, Any], match: str) -> None:
    args: dict[str, Any] = {
        "store": make_typestore(2),
        "ros_version": 2,
        "stamp_ns": 0,
        "frame_id": "cam",
        "boxes": BOXES,
        "scores": SCORES,
    }
    args.update(kwargs)
    with pytest.raises(MessageError, match=match):
        encode_detections(**args)


def test_decode_detections_foxy_layout_from_a_real_typestore() -> None:
    store = get_typestore(Stores.ROS2_FOXY)
    typs: dict[str, Any] = {}
    for name, text in FOXY_VISION_MSGS.items():
        typs.update(get_types_from_msg(text, name))
    store.register(typs)
    T = store.types  # noqa: N806
    pose = T["geometry_msgs/msg/PoseWithCovariance"](
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
        covariance=np.zeros(36),
    )
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=3, nanosec=7), frame_id="f")

    def hyp(class_id: str, score: float) -> Any:
        return T["vision_msgs/msg/ObjectHypothesisWithPose"](
            hypothesis=T["vision_msgs/msg/ObjectHypothesis"](class_id=class_id, score=score), pose=pose
        )

    det = T["vision_msgs/msg/Detection2D"](
        header=header,
        results=[hyp("leaf", 0.2), hyp("grape", 0.8)],
        bbox=T["vision_msgs/msg/BoundingBox2D"](
            center=T["geometry_msgs/msg/Pose2D"](x=15.0, y=25.0, theta=0.0), size_x=10.0, size_y=30.0
        ),
        id="track-9",
    )
    built = T[DETECTIONS_TYPE](header=header, detections=[det])
    msg = store.deserialize_cdr(store.serialize_cdr(built, DETECTIONS_TYPE), DETECTIONS_TYPE)

    decoded = decode_detections(msg)
    assert decoded.stamp_ns == 3_000_000_007
    np.testing.assert_allclose(decoded.boxes, [[10.0, 10.0, 20.0, 40.0]])
    assert decoded.scores.tolist() == [0.8]  # best hypothesis wins
    assert decoded.class_ids == ["grape"]
    assert decoded.track_ids == ["track-9"]


def _ns(**kwargs: Any) -> SimpleNamespace:
    return SimpleNamespace(**kwargs)


@pytest.mark.parametrize(
    ("center", "results", "extra", "want_score", "want_class", "want_track"),
    [
        # 3.x: geometry_msgs/Pose2D centre, hypothesis sub-message.
        (
            _ns(x=5.0, y=6.0, theta=0.0),
            [_ns(hypothesis=_ns(class_id="grape", score=0.5))],
            {"id": "4"},
            0.5,
            "grape",
            "4",
        ),
        # 2.x (Foxy): string id and score directly on the result, tracking_id on the detection.
        (
            _ns(x=5.0, y=6.0, theta=0.0),
            [_ns(id="grape", score=0.25)],
            {"tracking_id": "11"},
            0.25,
            "grape",
            "11",
        ),
        # ROS 1 Noetic: int64 id.
        (_ns(x=5.0, y=6.0, theta=0.0), [_ns(id=2, score=0.75)], {}, 0.75, "2", ""),
        # 4.x centre, no results at all.
        (_ns(position=_ns(x=5.0, y=6.0), theta=0.0), [], {"id": ""}, 1.0, "", ""),
    ],
)
def test_decode_detections_duck_typed_layouts(
    center: Any,
    results: list[Any],
    extra: dict[str, Any],
    want_score: float,
    want_class: str,
    want_track: str,
) -> None:
    header = _ns(stamp=_ns(sec=1, nanosec=2), frame_id="cam")
    det = _ns(header=header, results=results, bbox=_ns(center=center, size_x=4.0, size_y=2.0), **extra)
    decoded = decode_detections(_ns(header=header, detections=[det]))
    assert decoded.stamp_ns == 1_000_000_002
    np.testing.assert_allclose(decoded.boxes, [[3.0, 5.0, 7.0, 7.0]])
    assert decoded.scores.tolist() == [want_score]
    assert decoded.class_ids == [want_class]
    assert decoded.track_ids == [want_track]


@pytest.mark.parametrize(
    "msg",
    [
        None,
        "Detection2DArray",
        _ns(header=_ns(stamp=_ns(sec=0, nanosec=0), frame_id="")),  # no detections
        _ns(detections=[]),  # no header
        _ns(header=_ns(stamp=_ns(sec=0, nanosec=0), frame_id=""), detections=[_ns(results=[])]),  # no bbox
    ],
)
def test_decode_detections_rejects_other_messages(msg: object) -> None:
    with pytest.raises(MessageError, match="Detection2DArray"):
        decode_detections(msg)


def test_decode_detections_rejects_image_annotations() -> None:
    store = make_typestore(2)
    raw = encode_annotations(store, 2, 0, BOXES, IDS, COASTING, SCORES)
    with pytest.raises(MessageError, match="ImageAnnotations"):
        decode_detections(store.deserialize_cdr(raw, ANNOTATIONS_TYPE))
