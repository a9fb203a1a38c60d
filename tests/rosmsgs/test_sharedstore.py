"""Type stores that share compiled (de)serialisers: the same bytes as plain stores, nothing else shared."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from agrisort_logs.rosmsgs import DETECTIONS_TYPE, decode_detections, encode_detections, make_typestore
from agrisort_logs.rosmsgs.definitions import VISION_MSGS_ROS2
from agrisort_logs.rosmsgs.sharedstore import SharingTypestore, clone_store

BOXES = np.array([[10.0, 20.0, 50.5, 80.0], [100.0, 5.0, 140.0, 45.25]])
SCORES = np.array([0.9, 0.4])


def _register(store: Typestore, text: str, name: str) -> None:
    store.register(dict(get_types_from_msg(text, name)))


def _plain_store() -> Typestore:
    """A rosbags store with vision_msgs, built without this package's sharing."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in VISION_MSGS_ROS2.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def test_stores_share_compiled_functions_but_not_registrations() -> None:
    a, b = make_typestore(2), make_typestore(2)
    assert a is not b
    raw = encode_detections(a, 2, 1_000, "cam", BOXES, SCORES, ids=["1", "2"])
    assert decode_detections(b.deserialize_cdr(raw, DETECTIONS_TYPE)).boxes.tolist() == BOXES.tolist()
    # the second store did not compile its own deserialiser
    compiled = a.get_msgdef(DETECTIONS_TYPE).deserialize_cdr_le
    assert b.get_msgdef(DETECTIONS_TYPE).deserialize_cdr_le is compiled
    _register(a, "int32 x", "test_msgs/msg/OnlyInA")
    assert "test_msgs/msg/OnlyInA" in a.fielddefs
    assert "test_msgs/msg/OnlyInA" not in b.fielddefs
    assert "test_msgs/msg/OnlyInA" not in make_typestore(2).fielddefs


def test_the_bytes_are_those_of_a_plain_store() -> None:
    shared, plain = make_typestore(2), _plain_store()
    raw = encode_detections(shared, 2, 1_700_000_000_123_456_789, "cam", BOXES, SCORES, ids=["7", "9"])
    again = encode_detections(plain, 2, 1_700_000_000_123_456_789, "cam", BOXES, SCORES, ids=["7", "9"])
    assert raw == again
    msg = plain.deserialize_cdr(raw, DETECTIONS_TYPE)
    out = shared.serialize_cdr(msg, DETECTIONS_TYPE)
    assert bytes(out) == bytes(plain.serialize_cdr(msg, DETECTIONS_TYPE))


@pytest.mark.parametrize("store_class", [SharingTypestore, Typestore])
def test_a_nested_type_defined_differently_is_compiled_for_each_store(store_class: type[Typestore]) -> None:
    """Outer's own definition is the same text in both stores; its Inner is not, so neither is its code."""
    a, b = clone_store(get_typestore(Stores.EMPTY)), clone_store(get_typestore(Stores.EMPTY))
    for store, inner in ((a, "uint8 x"), (b, "float64 x")):
        _register(store, inner, "test_msgs/msg/Inner")
        _register(store, "test_msgs/Inner inner\nuint8 tail", "test_msgs/msg/Outer")
    outer_a = a.types["test_msgs/msg/Outer"](a.types["test_msgs/msg/Inner"](x=7), tail=1)
    outer_b = b.types["test_msgs/msg/Outer"](b.types["test_msgs/msg/Inner"](x=2.5), tail=1)
    raw_a = bytes(a.serialize_cdr(outer_a, "test_msgs/msg/Outer"))
    raw_b = bytes(b.serialize_cdr(outer_b, "test_msgs/msg/Outer"))
    assert len(raw_a) == 4 + 2  # uint8 x, uint8 tail
    assert len(raw_b) == 4 + 8 + 1  # float64 x, uint8 tail
    # a plain store of either kind reads each as written
    check = store_class()
    _register(check, "float64 x", "test_msgs/msg/Inner")
    _register(check, "test_msgs/Inner inner\nuint8 tail", "test_msgs/msg/Outer")
    back = check.deserialize_cdr(raw_b, "test_msgs/msg/Outer")
    assert (back.inner.x, back.tail) == (2.5, 1)  # type: ignore[attr-defined]
    assert a.deserialize_cdr(raw_a, "test_msgs/msg/Outer").inner.x == 7  # type: ignore[attr-defined]


def test_messages_are_of_the_reading_stores_own_classes() -> None:
    a, b = clone_store(get_typestore(Stores.EMPTY)), clone_store(get_typestore(Stores.EMPTY))
    for store in (a, b):  # registered separately: the same definition, two classes
        _register(store, "int32 x\nstring name", "test_msgs/msg/Same")
    raw = bytes(a.serialize_cdr(a.types["test_msgs/msg/Same"](x=-3, name="n"), "test_msgs/msg/Same"))
    msg = b.deserialize_cdr(raw, "test_msgs/msg/Same")
    assert type(msg) is b.types["test_msgs/msg/Same"]
    assert (msg.x, msg.name) == (-3, "n")  # type: ignore[attr-defined]
    same = "test_msgs/msg/Same"
    assert b.get_msgdef(same).deserialize_cdr_le is a.get_msgdef(same).deserialize_cdr_le
