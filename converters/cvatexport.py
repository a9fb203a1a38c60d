"""A MOT ground truth written as CVAT exports a task in "MOT 1.1": the demo's labels, to try ``convert`` on.

The zip holds ``gt/gt.txt`` (``frame_id,track_id,x,y,w,h,not_ignored,class_id,visibility``, frames from 1)
and ``gt/labels.txt`` (one label, class 1), as :func:`converters.cvat.cvat_to_mot` reads them back.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

from agrisort_logs.files import write_atomic
from converters.errors import ConversionError

__all__ = ["write_cvat_export"]


def write_cvat_export(gt_txt: Path, out: Path, label: str = "grape bunch") -> int:
    """Write a MOT ``gt.txt`` as a CVAT "MOT 1.1" export zip, whole or not at all.

    Every row becomes a tracked, not-ignored, fully visible box of ``label``.

    Args:
        gt_txt: MOT ground truth rows, ``frame,id,x,y,w,h,...``.
        out: The zip to write.
        label: The one label's name.

    Returns:
        The number of boxes written.

    Raises:
        ConversionError: ``gt_txt`` cannot be read or a row has fewer than six fields.
        OutputError: ``out`` cannot be written.
    """
    try:
        lines = [line for line in gt_txt.read_text(encoding="utf-8").splitlines() if line.strip()]
    except (OSError, UnicodeDecodeError) as err:
        raise ConversionError(f"{gt_txt}: cannot read the ground truth ({err})") from err
    rows = []
    for number, line in enumerate(lines, 1):
        fields = [f.strip() for f in line.split(",")]
        if len(fields) < 6:
            raise ConversionError(f"{gt_txt}: line {number} has {len(fields)} fields, not frame,id,x,y,w,h")
        rows.append(",".join(fields[:6]) + ",1,1,1.0\n")
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("gt/gt.txt", "".join(rows))
        z.writestr("gt/labels.txt", f"{label}\n")
    write_atomic(out, buffer.getvalue(), what="the CVAT export", hint="check the output folder")
    return len(rows)
