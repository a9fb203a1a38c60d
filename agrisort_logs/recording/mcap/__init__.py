"""MCAP recordings, read as the ``mcap`` package lays its own reader out.

:mod:`~agrisort_logs.recording.mcap.records` parses records at the byte level (with the ``mcap``
package's record classes), :mod:`~agrisort_logs.recording.mcap.index` counts what an indexed file holds,
:mod:`~agrisort_logs.recording.mcap.reader` reads one file through its summary when intact, and
:mod:`~agrisort_logs.recording.mcap.stream` from the start, record by record, when not;
:mod:`~agrisort_logs.recording.mcap.recording` makes one recording of an MCAP file or of a ROS 2 bag's
MCAP files.
"""

from agrisort_logs.recording.mcap.reader import McapFileReader
from agrisort_logs.recording.mcap.recording import McapRecording
from agrisort_logs.recording.mcap.records import MAGIC

__all__ = ["MAGIC", "McapFileReader", "McapRecording"]
