"""``foxglove-layout.json``: a Foxglove layout for an output folder's annotated recording.

Imported in Foxglove (Layouts menu, "Import from file..."), it shows each camera's images with the
tracks drawn on them (an Image panel with the camera's ``<image>/agrisort/annotations`` topic switched
on) above a Plot panel of the number of tracks in view per frame (``<image>/agrisort/track_count.data``).
The topic names are the run's own, so the layout fits the folder it is written into.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agrisort_logs.files import write_atomic

if TYPE_CHECKING:
    from agrisort_logs.write.outputs import CameraTopics

__all__ = ["LAYOUT_FILE", "PLOT_LABEL", "foxglove_layout", "write_foxglove_layout"]

LAYOUT_FILE = "foxglove-layout.json"
"""The layout's name in a recording's output folder."""

PLOT_LABEL = "tracks in view"
"""The Plot panel's label of the first camera's track count (further cameras add their topic)."""

_PLOT_ID = "Plot!agrisort"
_IMAGES_PERCENT = 70  # of the height, for the images above the plot


def _image_id(index: int) -> str:
    return "Image!agrisort" if index == 0 else f"Image!agrisort{index + 1}"


def _row(ids: list[str]) -> str | dict[str, Any]:
    """A mosaic tree giving each panel the same width, left to right."""
    if len(ids) == 1:
        return ids[0]
    return {
        "first": ids[0],
        "second": _row(ids[1:]),
        "direction": "row",
        "splitPercentage": round(100 / len(ids), 2),
    }


def foxglove_layout(cameras: Sequence[CameraTopics]) -> dict[str, Any]:
    """The Foxglove layout of a processed recording's cameras.

    Args:
        cameras: The run's cameras, the first one first (each with its image and output topic names).

    Returns:
        The layout as JSON-ready values: ``configById`` (an Image panel per camera and one Plot panel),
        ``globalVariables``, ``userNodes``, ``playbackConfig`` and ``layout``, the mosaic tree of panel ids
        (the images side by side above the plot).

    Raises:
        ValueError: No camera is given.
    """
    if not cameras:
        raise ValueError("a layout needs at least one camera")
    config: dict[str, Any] = {}
    ids = []
    paths = []
    for i, cam in enumerate(cameras):
        panel = _image_id(i)
        ids.append(panel)
        config[panel] = {
            "foxglovePanelTitle": cam.image_topic,
            "imageMode": {
                "imageTopic": cam.image_topic,
                "annotations": {cam.annotations: {"visible": True}},
            },
        }
        paths.append(
            {
                "value": f"{cam.track_count}.data",
                "enabled": True,
                "timestampMethod": "receiveTime",
                "label": PLOT_LABEL if i == 0 else f"{PLOT_LABEL} ({cam.image_topic})",
            }
        )
    config[_PLOT_ID] = {
        "foxglovePanelTitle": "tracks per frame",
        "paths": paths,
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "floating",
        "isSynced": True,
        "xAxisVal": "timestamp",
        "minYValue": 0,
    }
    return {
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": {
            "first": _row(ids),
            "second": _PLOT_ID,
            "direction": "column",
            "splitPercentage": _IMAGES_PERCENT,
        },
    }


def write_foxglove_layout(path: Path, cameras: Sequence[CameraTopics]) -> None:
    """Write :func:`foxglove_layout` as indented JSON, whole or not at all.

    Raises:
        OutputError: The file cannot be written.
    """
    text = json.dumps(foxglove_layout(cameras), indent=2) + "\n"
    write_atomic(path, text, what="the Foxglove layout", hint="check free space and permissions")
