from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agrisort_logs.count.errors import RowMetadataError, RowRangesError
from agrisort_logs.count.rows import RowTimeline, parse_time_ns, row_from_metadata
from agrisort_logs.errors import AgrisortLogsError

S = 1_000_000_000
T0 = 1_726_135_200 * S  # 2024-09-12T10:00:00Z


def write_csv(tmp_path: Path, text: str, name: str = "rows.csv") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        pytest.param("1726135200000000000", T0, id="integer-ns"),
        pytest.param("  1726135200000000001 ", T0 + 1, id="integer-ns-padded"),
        pytest.param("2024-09-12T10:00:00Z", T0, id="iso-z"),
        pytest.param("2024-09-12T10:00:00", T0, id="iso-naive-is-utc"),
        pytest.param("2024-09-12 12:00:00+02:00", T0, id="iso-offset"),
        pytest.param("2024-09-12T10:00:00.5Z", T0 + S // 2, id="iso-fraction"),
        pytest.param("2024-09-12T10:00:00.123456789Z", T0 + 123_456_789, id="iso-nanoseconds"),
        pytest.param("2024-09-12T10:00:00,25", T0 + S // 4, id="iso-comma-fraction"),
        pytest.param("2024-09-12", T0 - 10 * 3600 * S, id="date-only"),
    ],
)
def test_parse_time_ns(text: str, expected: int) -> None:
    assert parse_time_ns(text) == expected


@pytest.mark.parametrize(
    "text",
    [
        "yesterday",
        "",
        "2024-13-01T00:00:00",
        "2024-09-12T10:00:00.1234567890Z",
        "9999999999999999999",
        "2300-01-01",
    ],
)
def test_parse_time_ns_rejects(text: str) -> None:
    with pytest.raises(ValueError):
        parse_time_ns(text)


def test_a_time_of_thousands_of_digits_is_out_of_range_not_a_python_limit() -> None:
    with pytest.raises(ValueError, match=r"\(5000 digits\) is out of range") as info:
        parse_time_ns("9" * 5000)
    assert "set_int_max_str_digits" not in str(info.value) and len(str(info.value)) < 200


def test_single_row_everywhere() -> None:
    tl = RowTimeline.single(" 12 ")
    stamps = np.array([np.iinfo(np.int64).min, -5, 0, T0, np.iinfo(np.int64).max], dtype=np.int64)
    assert tl.row_at(stamps) == ["12"] * 5
    assert tl.row_ids == ["12"]


def test_single_rejects_empty() -> None:
    with pytest.raises(ValueError, match="empty"):
        RowTimeline.single("  ")


def test_from_values_latest_message_wins() -> None:
    # Int32 rows given as text, out of order; an empty String means unassigned (headland)
    tl = RowTimeline.from_values([30, 10, 20, 40], ["", "3", "4", "5"])
    assert tl.row_at([0, 9, 10, 15, 20, 29, 30, 39, 40, 10**12]) == [
        None, None, "3", "3", "4", "4", None, None, "5", "5",
    ]  # fmt: skip
    assert tl.change_points == [(10, "3"), (20, "4"), (30, None), (40, "5")]
    assert tl.row_ids == ["3", "4", "5"]


def test_from_values_same_stamp_later_one_wins_and_repeats_collapse() -> None:
    tl = RowTimeline.from_values([10, 10, 20, 30], ["a", "b", "b", "b"])
    assert tl.change_points == [(10, "b")]
    assert tl.row_at([9, 10, 35]) == [None, "b", "b"]


def test_from_values_none_and_empty() -> None:
    assert RowTimeline.from_values([], []).row_at([0, 1]) == [None, None]
    with pytest.raises(ValueError, match="2 change points but 1 rows"):
        RowTimeline.from_values([1, 2], ["a"])


@given(
    st.lists(
        st.tuples(st.integers(-1000, 1000), st.sampled_from(["", "r1", "r2", "r3"])), min_size=0, max_size=30
    ),
    st.lists(st.integers(-1100, 1100), min_size=1, max_size=50),
)
def test_row_at_matches_a_plain_loop(msgs: list[tuple[int, str]], queries: list[int]) -> None:
    tl = RowTimeline.from_values([t for t, _ in msgs], [v for _, v in msgs])
    expected: list[str | None] = []
    for q in queries:
        latest: str | None = None
        best = None
        for k, (t, v) in enumerate(msgs):  # the latest message at or before q; ties: the later one
            if t <= q and (best is None or (t, k) >= best):
                best, latest = (t, k), (v or None)
        expected.append(latest)
    assert tl.row_at(np.array(queries)) == expected


CSV = """recording,row_id,start,end,notes
walk1,R1,2024-09-12T10:00:00Z,2024-09-12T10:05:00Z,first
other,R9,0,99999999999999999999,ignored
walk10.mcap,R8,0,9999999999999999999,not walk1 though it starts so
/data/walk1.mcap,R2,1726135500000000000,2024-09-12T12:10:00+02:00,adjacent to R1
walk1.mcap, 7 ,2024-09-12T10:20:00,,open end
"""


@pytest.mark.parametrize(
    "recording", ["walk1", "walk1.mcap", "/somewhere/else/walk1.mcap", Path("walk1.mcap")]
)
def test_from_csv_ranges(tmp_path: Path, recording: str | Path) -> None:
    tl = RowTimeline.from_csv(write_csv(tmp_path, CSV), recording)
    minute = 60 * S
    stamps = [T0 - 1, T0, T0 + 5 * minute - 1, T0 + 5 * minute, T0 + 10 * minute - 1, T0 + 10 * minute]
    stamps += [T0 + 20 * minute - 1, T0 + 20 * minute, T0 + 10**6 * minute]
    assert tl.row_at(stamps) == [None, "R1", "R1", "R2", "R2", None, None, "7", "7"]
    assert tl.row_ids == ["R1", "R2", "7"]
    codes, names = tl.row_codes(stamps)  # the same rows as codes (counting's form: no string per box)
    assert [names[c] if c >= 0 else None for c in codes.tolist()] == tl.row_at(stamps)


def test_from_csv_bom_and_spaces(tmp_path: Path) -> None:
    path = tmp_path / "rows.csv"
    path.write_bytes("\ufeffrecording, row_id, start, end\nwalk1, A, 10, 20\n".encode())
    assert RowTimeline.from_csv(path, "walk1").row_at([9, 10, 19, 20]) == [None, "A", "A", None]


def test_from_csv_no_range_for_recording(tmp_path: Path) -> None:
    path = write_csv(tmp_path, "recording,row_id,start,end\nwalk2,A,10,20\n")
    with pytest.raises(RowRangesError, match=r"no range for recording 'walk1'.*walk2"):
        RowTimeline.from_csv(path, "walk1")
    assert RowTimeline.from_csv(path, "walk1", required=False).row_at([15]) == [None]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        pytest.param(
            "recording,row_id,start,end\nwalk1,A,10,20\nwalk1,B,30,40\nwalk1,C,19,25\n",
            r"line 4 \(row C\) overlaps line 2 \(row A\)",
            id="overlap",
        ),
        pytest.param(
            "recording,row_id,start,end\nwalk1,A,10,\nwalk1,B,30,40\n",
            r"line 3 \(row B\) overlaps line 2 \(row A\)",
            id="overlap-open-end",
        ),
        pytest.param(
            "recording,row,start,end\nwalk1,A,10,20\n", r"missing column\(s\) row_id", id="no-row-id"
        ),
        pytest.param(
            "recording;row_id;start;end\nwalk1;A;10;20\n", "missing column.*comma-separated", id="semicolons"
        ),
        pytest.param("", r"missing column\(s\) recording, row_id, start, end", id="empty-file"),
        pytest.param("recording,row_id,start,end\nwalk1,A,soon,20\n", "line 2: bad start", id="bad-start"),
        pytest.param("recording,row_id,start,end\n\nwalk1,A,10,later\n", "line 3: bad end", id="bad-end"),
        pytest.param(
            "recording,row_id,start,end\nwalk1,A,20,20\n", "line 2: end is not after start", id="empty"
        ),
        pytest.param("recording,row_id,start,end\nwalk1,,10,20\n", "line 2: empty row_id", id="no-row"),
    ],
)
def test_from_csv_errors(tmp_path: Path, text: str, match: str) -> None:
    path = write_csv(tmp_path, text)
    with pytest.raises(RowRangesError, match=match) as info:
        RowTimeline.from_csv(path, "walk1.mcap")
    assert str(path) in str(info.value)
    assert "\n" not in str(info.value)
    assert isinstance(info.value, AgrisortLogsError)


def test_from_csv_overlap_in_other_recording_is_not_ours(tmp_path: Path) -> None:
    path = write_csv(tmp_path, "recording,row_id,start,end\nwalk2,A,10,20\nwalk2,B,15,25\nwalk1,C,10,20\n")
    assert RowTimeline.from_csv(path, "walk1").row_at([15]) == ["C"]


def test_from_csv_unreadable(tmp_path: Path) -> None:
    with pytest.raises(RowRangesError, match="cannot read the rows CSV"):
        RowTimeline.from_csv(tmp_path / "missing.csv", "walk1")
    binary = tmp_path / "rows.csv"
    binary.write_bytes(b"\xff\xfe\x00\x01recording")
    with pytest.raises(RowRangesError, match="not a UTF-8"):
        RowTimeline.from_csv(binary, "walk1")


META = {
    "row": "R4",
    "session": {"row_number": 12, "operator": "x"},
    "rosbag2": {"custom_data": {"row_number": 12, "field": "north"}},
    "a": {"side": "left"},
    "b": {"side": "right"},
    "blank": {"row": " "},
}


@pytest.mark.parametrize(
    ("key", "expected"),
    [
        pytest.param("row", "R4", id="top-level"),
        pytest.param("session/row_number", "12", id="path-number"),
        pytest.param("rosbag2/custom_data/field", "north", id="deep-path"),
        pytest.param("row_number", "12", id="leaf-same-value-twice"),
        pytest.param("field", "north", id="leaf"),
    ],
)
def test_row_from_metadata(key: str, expected: str) -> None:
    assert row_from_metadata(META, key) == expected


@pytest.mark.parametrize(
    ("key", "match"),
    [
        pytest.param(
            "vine_row", r"walk1.mcap: no metadata key 'vine_row'.*a/side.*session/row_number", id="missing"
        ),
        pytest.param("side", r"'side' is ambiguous \(a/side, b/side\)", id="ambiguous"),
        pytest.param("blank/row", "'blank/row' is empty", id="empty"),
        pytest.param("session", "no metadata key 'session'", id="not-a-leaf"),
    ],
)
def test_row_from_metadata_errors(key: str, match: str) -> None:
    with pytest.raises(RowMetadataError, match=match):
        row_from_metadata(META, key, source="walk1.mcap")


def test_row_from_metadata_empty_metadata() -> None:
    with pytest.raises(RowMetadataError, match=r"^no metadata key 'row' for the row \(keys: none\)"):
        row_from_metadata({}, "row")
