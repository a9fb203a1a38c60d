"""ROS 2 bag folders (MCAP or SQLite storage), written with rosbags' ROS 2 writer."""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path
from typing import Final, Literal

from rosbags.interfaces import Connection
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2 import WriterError as Rosbag2WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys.store import Typestore

from agrisort_logs.errors import OutputError
from agrisort_logs.files import temp_folder_beside
from agrisort_logs.write.annotated import RecordingWriter

__all__ = ["BAG_VERSION", "Rosbag2Storage", "Rosbag2Writer"]

BAG_VERSION: Final = 8
"""metadata.yaml version written: the oldest rosbags writes (v9 stores QoS as a YAML list, Humble wants a
string)."""

Rosbag2Storage = Literal["mcap", "sqlite3"]
"""The storage plugins of a ROS 2 bag."""


class Rosbag2Writer(RecordingWriter):
    """A ROS 2 bag folder of new topics (no input topics are copied into it).

    Args:
        path: The final folder (a bag folder already there is replaced at :meth:`commit`).
        storage: ``mcap`` or ``sqlite3``.
        compression: ``zstd`` (MCAP storage: chunks; SQLite: each message) or "" (none).
    """

    def __init__(self, path: Path, storage: Rosbag2Storage = "mcap", compression: str = "") -> None:
        super().__init__(path)
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self._writer = Writer(self.tmp, version=BAG_VERSION, storage_plugin=plugin)
        if compression == "zstd":
            mode = CompressionMode.STORAGE if storage == "mcap" else CompressionMode.MESSAGE
            self._writer.set_compression(mode, CompressionFormat.ZSTD)
        self._writer.open()
        self._conns: list[Connection] = []
        self._closed = False

    def _temp(self) -> Path:
        """A fresh hidden folder beside ``path``; the bag is written inside it under the final name."""
        return temp_folder_beside(self.path) / self.path.name

    def add_output_topic(self, topic: str, msgtype: str, store: Typestore) -> int:
        """Register a new connection with the type's definition from ``store``."""
        self._conns.append(self._writer.add_connection(topic, msgtype, typestore=store))
        return len(self._conns) - 1

    def write(self, out_id: int, log_time: int, data: bytes, sequence: int = 0) -> None:
        """Write one message (ROS 2 bags keep no sequence number)."""
        self._writer.write(self._conns[out_id], log_time, data)
        self.messages += 1

    def _close(self) -> None:
        if not self._closed:
            self._closed = True
            self._writer.close()

    def commit(self) -> None:
        """Finish the bag and move its folder to ``path``, replacing a folder there.

        Raises:
            OutputError: The bag cannot be finished or moved.
        """
        try:
            self._close()
            if self.path.is_dir():
                os.replace(self.path, self.tmp.parent / ".old")  # removed with the temporary folder
            os.replace(self.tmp, self.path)
        except (OSError, Rosbag2WriterError) as err:
            self.abort()
            raise OutputError(f"{self.path}: cannot write ({err}); check free space and permissions") from err
        shutil.rmtree(self.tmp.parent, ignore_errors=True)

    def abort(self) -> None:
        """Drop the partial bag."""
        if not self._closed:
            self._closed = True
            with contextlib.suppress(OSError, Rosbag2WriterError):  # the folder is removed below
                self._writer.abort()
        shutil.rmtree(self.tmp.parent, ignore_errors=True)
