"""``yield`` on tables with NaN and infinities (as pandas writes them, or a size over a tiny focal length),
and on row ids that would break its markdown table."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cli.test_yield_cli import processed, run_yield

from agrisort_logs.count.bunches import read_bunches


def _set(path: Path, column: str, values: list[Any]) -> None:
    """Replace a column of a Parquet table with plain floats (NaN and infinities stay as they are)."""
    t = pq.read_table(path)
    i = t.schema.get_field_index(column)
    t = t.set_column(i, t.schema.field(i), pa.array(values, t.schema.field(i).type, from_pandas=False))
    pq.write_table(t, path)


def _strict(text: str) -> Any:
    def refuse(name: str) -> None:
        raise AssertionError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_two_passes_with_nan_positions_and_an_infinite_width(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a = processed(tmp_path / "out", "pass1", {"1": 3})
    b = processed(tmp_path / "out", "pass2", {"1": 2})
    for folder in (a, b):
        n = pq.read_metadata(folder / "bunches.parquet").num_rows
        _set(folder / "bunches.parquet", "along_m", [math.nan] * n)  # NaN, not null, as pandas writes
        _set(folder / "bunches.parquet", "up_m", [math.nan] * n)
    _set(a / "bunches.parquet", "width_cm", [math.inf, 6.0, 6.0])
    assert all(v is None for v in read_bunches(a / "bunches.parquet").column("along_m").to_pylist())
    assert run_yield([str(a), str(b), "--json"]) == 0
    payload = _strict(capsys.readouterr().out)
    (row,) = payload["rows"]
    assert row["bunches"] == 5 and row["median_width_cm"] == 6.0
    assert run_yield([str(a), str(b), "--write", str(tmp_path / "merged")]) == 0
    assert "inf" not in capsys.readouterr().out.lower()
    widths = pq.read_table(tmp_path / "merged" / "bunches.parquet").column("width_cm").to_pylist()
    assert None in widths and not any(w is not None and math.isinf(w) for w in widths)


def test_a_row_id_cannot_forge_a_markdown_row(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    forged = "7 | 999 | | | | | | x | |\n| 8"
    a = processed(tmp_path / "out", "walk", {forged: 2})
    assert run_yield([str(a)]) == 0
    lines = capsys.readouterr().out.splitlines()
    body = [line for line in lines if line.startswith("| ") and not line.startswith(("| row ", "| total "))]
    cells = [c.strip() for c in re.split(r"(?<!\\)\|", body[0])] if len(body) == 1 else []
    assert cells[2] == "2", body  # the bunches column is the row's own count
    assert body[0].startswith("| 7 \\| 999 \\|")


def test_a_recording_name_cannot_forge_a_row_of_process_table(
    demo_seq: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from agrisort_logs.cli import main
    from converters.recording import sequence_to_recording

    rec = tmp_path / "a | 999 | b.mcap"
    sequence_to_recording(demo_seq, rec, max_frames=6)
    assert main(["process", str(rec), "--out", str(tmp_path / "out"), "--no-progress"]) == 0
    body = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| a")]
    cells = [c.strip() for c in re.split(r"(?<!\\)\|", body[0])] if len(body) == 1 else []
    assert cells[1] == "a \\| 999 \\| b.mcap" and len(cells) == 11, body


def test_write_into_another_processed_folder_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a = processed(tmp_path / "out", "walk-a", {"1": 2})
    other = processed(tmp_path / "elsewhere", "walk-b", {"2": 3})  # not an input
    before = (other / "bunches.parquet").read_bytes()
    assert run_yield([str(a), "--write", str(other)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a processed recording's folder" in err[0], err
    assert (other / "bunches.parquet").read_bytes() == before and not (other / "yield.parquet").exists()
