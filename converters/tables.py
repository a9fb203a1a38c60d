"""tracks.parquet to MOT-format results, for scoring a processed recording with ``agrisort-logs eval``."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from agrisort_logs.errors import AgrisortLogsError
from agrisort_logs.mot import ResultRow, write_results
from converters.errors import ConversionError

__all__ = ["tracks_to_mot"]


def tracks_to_mot(tracks: Path, out: Path, image_topic: str | None = None) -> int:
    """Write the rows of ``tracks.parquet`` as a MOT results file (frame = frame_index + 1).

    Coasting rows keep their score of 0, as ``agrisort-logs track`` writes them.

    Args:
        tracks: A tracks.parquet written by ``agrisort-logs process``.
        out: The MOT results file to write (whole or not at all).
        image_topic: The camera to take (needed when the table has several).

    Returns:
        The number of rows written.

    Raises:
        ConversionError: The table cannot be read, has several cameras and none was named, or the
            results cannot be written.
    """
    try:
        table = pq.read_table(
            tracks, columns=["image_topic", "frame_index", "track_id", "x", "y", "w", "h", "score"]
        )
    except (OSError, pa.ArrowException) as err:
        raise ConversionError(f"{tracks}: cannot read the tracks table ({err})") from err
    cols = table.to_pydict()
    topics = sorted(set(cols["image_topic"]))
    if image_topic is None:
        if len(topics) > 1:
            raise ConversionError(f"{tracks}: several cameras ({', '.join(topics)}); name one")
        image_topic = topics[0] if topics else ""
    rows: list[ResultRow] = [
        (f + 1, i, x, y, w, h, s)
        for t, f, i, x, y, w, h, s in zip(
            cols["image_topic"],
            cols["frame_index"],
            cols["track_id"],
            cols["x"],
            cols["y"],
            cols["w"],
            cols["h"],
            cols["score"],
            strict=True,
        )
        if t == image_topic
    ]
    try:
        write_results(out, rows)
    except AgrisortLogsError as err:
        raise ConversionError(str(err)) from err
    return len(rows)
