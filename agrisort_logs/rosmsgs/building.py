"""Building and serialising rosbags message objects: the helpers the encoders share."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.typesys.store import Typestore

from agrisort_logs.errors import MessageError

__all__ = ["as_boxes", "as_vector", "new_message", "serialize", "time_message"]


def new_message(store: Typestore, typename: str, **fields: Any) -> Any:
    """A message object of a type registered in ``store``.

    Raises:
        MessageError: The type is not registered.
    """
    try:
        cls = store.types[typename]
    except KeyError as err:
        raise MessageError(f"type {typename!r} is not registered in this typestore") from err
    return cls(**fields)


def time_message(store: Typestore, stamp_ns: int) -> Any:
    """A ``builtin_interfaces/msg/Time`` for a time in nanoseconds.

    Raises:
        MessageError: The time is negative.
    """
    stamp_ns = int(stamp_ns)
    if stamp_ns < 0:
        raise MessageError(f"negative timestamp {stamp_ns} ns")
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return new_message(store, "builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)


def serialize(store: Typestore, message: object, typename: str, ros_version: int) -> bytes:
    """Serialise a message as CDR (ROS 2) or ROS 1 bytes.

    Raises:
        MessageError: The message does not serialise.
    """
    try:
        if ros_version == 2:
            return bytes(store.serialize_cdr(message, typename))
        return bytes(store.serialize_ros1(message, typename))
    except Exception as err:  # rosbags raises assorted errors (struct.error, SerdeError, ...)
        raise MessageError(f"cannot serialise {typename}: {err}") from err


def as_boxes(boxes: NDArray[Any]) -> NDArray[np.float64]:
    """Boxes as a float64 ``(N, 4)`` array (``(0, 4)`` when empty).

    Raises:
        MessageError: The array has another shape.
    """
    arr = np.asarray(boxes, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 4), dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise MessageError(f"boxes must have shape (N, 4), got {arr.shape}")
    return arr


def as_vector(values: NDArray[Any] | Sequence[Any], n: int, name: str, dtype: type[Any]) -> NDArray[Any]:
    """One value per box, as a flat array of ``dtype``.

    Raises:
        MessageError: There are not ``n`` values.
    """
    arr = np.asarray(values, dtype=dtype).reshape(-1)
    if arr.shape[0] != n:
        raise MessageError(f"{name} has {arr.shape[0]} entries for {n} boxes")
    return arr
