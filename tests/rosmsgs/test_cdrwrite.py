"""The directly packed CDR of ImageAnnotations and Detection2DArray: rosbags' serialisation, byte for byte."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agrisort_logs.errors import MessageError
from agrisort_logs.rosmsgs import (
    annotations,
    detections,
    encode_annotations,
    encode_detections,
    make_typestore,
)
from agrisort_logs.rosmsgs.cdrwrite import fits

STORE = make_typestore(2)

coords = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
texts = st.text(max_size=12)


@st.composite
def frames(draw: Any) -> dict[str, Any]:
    n = draw(st.integers(0, 12))
    boxes = np.array([draw(st.lists(coords, min_size=4, max_size=4)) for _ in range(n)]).reshape(n, 4)
    return {
        "stamp": draw(st.integers(0, (2**31 - 1) * 1_000_000_000 + 999_999_999)),
        "boxes": boxes,
        "ids": np.array(draw(st.lists(st.integers(-(2**40), 2**40), min_size=n, max_size=n)), np.int64),
        "coasting": np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)), bool),
        "scores": np.array(draw(st.lists(st.floats(0, 1), min_size=n, max_size=n)), np.float64),
        "frame_id": draw(texts),
        "track_ids": draw(st.lists(texts, min_size=n, max_size=n)),
        "classes": draw(st.lists(texts, min_size=n, max_size=n)),
    }


def _both(monkeypatch: pytest.MonkeyPatch, encode: Any, module: Any) -> tuple[bytes, bytes]:
    fast = encode()
    with monkeypatch.context() as m:
        m.setattr(module, "fits", lambda store, msgtype: False)
        slow = encode()
    return fast, slow


def test_the_run_store_fits() -> None:
    assert fits(STORE, "foxglove_msgs/msg/ImageAnnotations")
    assert fits(STORE, "vision_msgs/msg/Detection2DArray")
    foxy = make_typestore(2)
    name, fields = foxy.fielddefs["vision_msgs/msg/Detection2D"]
    foxy.fielddefs["vision_msgs/msg/Detection2D"] = (name, fields[:3])  # no ``id``: another layout
    assert not fits(foxy, "vision_msgs/msg/Detection2DArray")


@settings(max_examples=150, deadline=None)
@given(frame=frames())
def test_annotations_bytes_are_rosbags(frame: dict[str, Any]) -> None:
    with pytest.MonkeyPatch.context() as mp:
        fast, slow = _both(
            mp,
            lambda: encode_annotations(
                STORE, 2, frame["stamp"], frame["boxes"], frame["ids"], frame["coasting"], frame["scores"]
            ),
            annotations,
        )
    assert fast == slow
    assert STORE.deserialize_cdr(fast, "foxglove_msgs/msg/ImageAnnotations") is not None


@settings(max_examples=150, deadline=None)
@given(frame=frames(), with_classes=st.booleans())
def test_detections_bytes_are_rosbags(frame: dict[str, Any], with_classes: bool) -> None:
    with pytest.MonkeyPatch.context() as mp:
        fast, slow = _both(
            mp,
            lambda: encode_detections(
                STORE,
                2,
                frame["stamp"],
                frame["frame_id"],
                frame["boxes"],
                frame["scores"],
                ids=frame["track_ids"],
                class_ids=frame["classes"] if with_classes else None,
            ),
            detections,
        )
    assert fast == slow


def test_out_of_range_stamps_are_refused_as_before() -> None:
    late = 2**31 * 1_000_000_000  # past int32 seconds
    box = np.array([[0.0, 0.0, 1.0, 1.0]])
    with pytest.raises(MessageError):
        encode_annotations(STORE, 2, late, box, np.array([1]), np.array([False]), np.array([0.5]))
    with pytest.raises(MessageError):
        encode_detections(STORE, 2, late, "cam", box, np.array([0.5]))
    with pytest.raises(MessageError):
        encode_detections(STORE, 2, -1, "cam", box, np.array([0.5]))
