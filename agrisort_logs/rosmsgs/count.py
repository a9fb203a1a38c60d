"""``std_msgs/msg/UInt32``: how many tracks a frame's annotations draw, for Foxglove's Plot panel."""

from __future__ import annotations

from rosbags.typesys.store import Typestore

from agrisort_logs.errors import MessageError
from agrisort_logs.rosmsgs.building import new_message, serialize
from agrisort_logs.rosmsgs.definitions import check_version

__all__ = ["TRACK_COUNT_TYPE", "encode_track_count"]

TRACK_COUNT_TYPE = "std_msgs/msg/UInt32"
"""The type of the tracks-per-frame topic (a ROS 1 file spells it ``std_msgs/UInt32``)."""

_UINT32_MAX = (1 << 32) - 1


def encode_track_count(store: Typestore, ros_version: int, count: int) -> bytes:
    """Serialise a frame's number of tracks as a ``std_msgs/msg/UInt32``.

    Args:
        store: Typestore of the run (``std_msgs`` is in every ROS 1 and ROS 2 store).
        ros_version: 2 for CDR, 1 for ROS 1 serialisation.
        count: The number of tracks.

    Returns:
        The serialised message.

    Raises:
        MessageError: Bad ``ros_version``, or ``count`` outside 0 .. 2**32 - 1.
    """
    check_version(ros_version)
    n = int(count)
    if not 0 <= n <= _UINT32_MAX:
        raise MessageError(f"a track count must fit a UInt32, got {count}")
    message = new_message(store, TRACK_COUNT_TYPE, data=n)
    return serialize(store, message, TRACK_COUNT_TYPE, ros_version)
