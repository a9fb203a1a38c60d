"""The command line: ``agrisort-logs process`` and ``inspect`` on recordings written with the real writers
and on ../shared's ROS 1 bag."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest
from conftest import SHARED
from recordings import (
    COLOUR,
    DEPTH,
    DET_TOPIC,
    FRAMES,
    LEFT,
    ODD,
    OUTPUT_FILES,
    RIGHT,
    SPEC,
    chunk_layout,
    convert,
    depth_recording,
    render,
    stamp_of,
    truncated_copy,
    two_camera_recording,
)

from agrisort_logs.cli import main

ROS_NUMPY = SHARED / "recordings" / "ros1" / "ros_numpy_test.bag"
IMAGE_TOPIC = "/camera/color/image_raw/compressed"
HEADER = "| recording | camera | frames | decoded | skipped | tracks | bunches | frames/s | truncated |"


@pytest.fixture(scope="module")
def seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return render(tmp_path_factory.mktemp("rowseq"))


@pytest.fixture(scope="module")
def rec(seq: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return convert(seq, tmp_path_factory.mktemp("rec"), "mcap", "jpeg").path


@pytest.fixture(scope="module")
def two(seq: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    right = render(tmp_path_factory.mktemp("rowseq2"), replace(SPEC, name="Row2", seed=5))
    return two_camera_recording(tmp_path_factory.mktemp("two") / "two_cams.mcap", seq, right)


@pytest.fixture(scope="module")
def depth(seq: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return depth_recording(tmp_path_factory.mktemp("depth") / "depth.mcap", seq)


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith("agrisort-logs: error: ")]
    assert len(lines) == 1, err
    return lines[0]


def table_rows(out: str) -> list[list[str]]:
    lines = out.splitlines()
    assert lines[0] == HEADER
    return [[c.strip() for c in line.strip("|").split("|")] for line in lines[2:] if line.startswith("|")]


def out_files(out: Path) -> list[str]:
    return sorted(str(p.relative_to(out)) for p in out.rglob("*")) if out.exists() else []


# ----------------------------------------------------------------------------------------------------------
# process
# ----------------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_process_prints_the_table(rec: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["process", str(rec), "--out", str(tmp_path), "--no-progress"]) == 0
    captured = capsys.readouterr()
    (row,) = table_rows(captured.out)
    summary = json.loads((tmp_path / "rec" / "summary.json").read_text())
    cam = summary["cameras"][0]
    assert row[:7] == [
        "rec.mcap",
        IMAGE_TOPIC,
        str(FRAMES),
        str(FRAMES),
        "0",
        str(cam["tracks"]),
        str(summary["bunches"]),
    ]
    assert float(row[7]) > 0 and row[8] == "no"
    assert cam["tracks"] > 0
    assert str(tmp_path / "rec") in captured.err
    assert "error" not in captured.err
    assert pq.read_table(tmp_path / "rec" / "tracks.parquet").num_rows == cam["track_rows"]


def test_process_json(rec: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["process", str(rec), "--out", str(tmp_path), "--json", "--no-progress"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads((tmp_path / "rec" / "summary.json").read_text())
    assert printed["cameras"][0]["image_topic"] == IMAGE_TOPIC and printed["truncated"] is False


@pytest.mark.slow
def test_process_several_cameras_with_detections_topic_pairs(
    two: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [
        "process",
        str(two),
        "--out",
        str(tmp_path),
        "--no-progress",
        "--image-topic",
        LEFT,
        "--image-topic",
        RIGHT,
        "--detections-topic",
        f"{LEFT}=/left/detections",
        "--detections-topic",
        f"{RIGHT}=/right/detections",
    ]
    assert main(argv) == 0
    rows = table_rows(capsys.readouterr().out)
    assert [r[1] for r in rows] == [LEFT, RIGHT]
    assert all(r[2] == r[3] == str(FRAMES) for r in rows)
    summary = json.loads((tmp_path / "two_cams" / "summary.json").read_text())
    assert [c["detections_source"] for c in summary["cameras"]] == [
        "topic /left/detections",
        "topic /right/detections",
    ]
    assert [c["frames_without_detections"] for c in summary["cameras"]] == [0, 0]


def test_process_truncated_recording_says_so(
    rec: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    _, summary_start = chunk_layout(rec)
    cut = truncated_copy(rec, tmp_path / "cut.mcap", summary_start)  # the summary lost
    assert main(["process", str(cut), "--out", str(tmp_path / "o"), "--no-progress"]) == 0
    captured = capsys.readouterr()
    (row,) = table_rows(captured.out)
    assert row[8] == "yes" and row[2] == str(FRAMES)
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any("cut.mcap" in w and "cut off" in w for w in warnings), warnings
    assert json.loads((tmp_path / "o" / "cut" / "summary.json").read_text())["truncated"] is True


def _bad_invocations(rec: Path, two: Path, tmp: Path) -> dict[str, tuple[list[str], list[str]]]:
    """name -> (argv after "process", parts the one error line must contain)."""
    out = ["--out", str(tmp / "out"), "--no-progress"]
    return {
        "missing-topic": ([str(rec), *out, "--image-topic", "/nope"], [str(rec), "/nope"]),
        "missing-file": ([str(tmp / "nothing.mcap"), *out], [str(tmp / "nothing.mcap")]),
        "not-a-recording": ([str(tmp / "notes.txt"), *out], [str(tmp / "notes.txt")]),
        "missing-detections-file": (
            [str(rec), *out, "--detections", str(tmp / "det.txt")],
            [str(tmp / "det.txt")],
        ),
        "missing-detections-topic": (
            [str(rec), *out, "--detections-topic", "/nope/dets"],
            [str(rec), "/nope/dets"],
        ),
        "bad-pair": ([str(rec), *out, "--detections-topic", "=/x"], ["--detections-topic"]),
        "same-camera-twice": (
            [str(rec), *out, "--detections-topic", "/a", "--detections-topic", "/b"],
            ["--detections-topic"],
        ),
        "bare-topic-with-two-cameras": (
            [
                str(two),
                *out,
                "--image-topic",
                LEFT,
                "--image-topic",
                RIGHT,
                "--detections-topic",
                "/left/detections",
            ],
            ["IMAGE_TOPIC="],
        ),
        "several-cameras-unpicked": ([str(two), *out], [str(two), "--image-topic"]),
        "min-score-out-of-range": ([str(rec), *out, "--min-score", "3"], ["--min-score"]),
    }


# 2: the flags or the inputs are wrong, seen before any recording is processed
USAGE = [
    "missing-file",
    "missing-detections-file",
    "bad-pair",
    "same-camera-twice",
    "min-score-out-of-range",
]
# 1: the recording failed (process goes on to the next one; here there is none)
FAILED = [
    "missing-topic",
    "not-a-recording",
    "missing-detections-topic",
    "bare-topic-with-two-cameras",
    "several-cameras-unpicked",
]


@pytest.mark.parametrize(
    ("name", "code"), [(n, 2) for n in USAGE] + [(n, 1) for n in FAILED], ids=USAGE + FAILED
)
def test_process_bad_input_is_one_line(
    rec: Path, two: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, code: int
) -> None:
    (tmp_path / "notes.txt").write_text("not a recording\n")
    argv, parts = _bad_invocations(rec, two, tmp_path)[name]
    assert main(["process", *argv]) == code
    err = capsys.readouterr().err
    line = one_error_line(err)
    assert "\n" not in err.strip()  # nothing else: no traceback, no warning
    for part in parts:
        assert part in line, line
    assert [f for f in out_files(tmp_path / "out") if not f.endswith(("notes.txt",))] == []


@pytest.mark.parametrize(
    "argv",
    [
        ["process", "x.mcap", "--out", "o", "--bogus"],
        ["process", "x.mcap"],
        ["process", "--out", "o"],
        ["process", "x.mcap", "--out", "o", "--preset", "fast"],
        ["inspect"],
        ["inspect", "a", "b"],
    ],
    ids=[
        "unknown-flag",
        "missing-out",
        "missing-recording",
        "unknown-preset",
        "inspect-no-recording",
        "inspect-two-recordings",
    ],
)
def test_wrong_flags_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "error:" in capsys.readouterr().err


def test_one_broken_recording_does_not_stop_the_others(
    rec: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(rec.read_bytes()[:12])  # inside the header
    assert main(["process", str(broken), str(rec), "--out", str(tmp_path / "o"), "--no-progress"]) == 1
    captured = capsys.readouterr()
    assert str(broken) in one_error_line(captured.err)
    (row,) = table_rows(captured.out)
    assert row[0] == "rec.mcap" and row[3] == str(FRAMES)
    assert sorted(p.name for p in (tmp_path / "o" / "rec").iterdir()) == sorted(
        ["annotated.mcap", *OUTPUT_FILES]
    )
    assert not (tmp_path / "o" / "broken").exists()


# ----------------------------------------------------------------------------------------------------------
# inspect
# ----------------------------------------------------------------------------------------------------------


def _inspect(path: Path, capsys: pytest.CaptureFixture[str], as_json: bool) -> Any:
    assert main(["inspect", str(path), *(["--json"] if as_json else [])]) == 0
    out = capsys.readouterr().out
    return json.loads(out) if as_json else out


def test_inspect_json_on_a_built_recording(depth: Path, capsys: pytest.CaptureFixture[str]) -> None:
    report = _inspect(depth, capsys, True)
    assert report["kind"] == "mcap" and report["profile"] == "ros2"
    assert (report["start_ns"], report["end_ns"]) == (stamp_of(0), stamp_of(FRAMES - 1))
    assert report["duration_s"] == pytest.approx((FRAMES - 1) / 10)
    topics = {t["topic"]: t for t in report["topics"]}
    assert set(topics) == {COLOUR, DEPTH, ODD, DET_TOPIC}
    assert all(t["count"] == FRAMES for t in topics.values())
    assert topics[COLOUR]["msgtype"] == "sensor_msgs/msg/CompressedImage"
    assert topics[DEPTH]["msgtype"] == "sensor_msgs/msg/Image"
    assert topics[DET_TOPIC]["msgtype"] == "vision_msgs/msg/Detection2DArray"
    assert topics[COLOUR]["encoding"] == "cdr"
    assert report["image_topics"] == {COLOUR: "color", DEPTH: "depth", ODD: "unknown"}
    assert report["detection_topics"] == [DET_TOPIC]
    assert topics[COLOUR]["image"] == f"jpeg {SPEC.width}x{SPEC.height}"
    assert topics[DEPTH]["image"] == f"16UC1 {SPEC.width // 4}x{SPEC.height // 4}"
    assert topics[DET_TOPIC]["role"] == "detections"
    assert report["truncated"] is False


def test_inspect_text_on_a_built_recording(depth: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = _inspect(depth, capsys, False)
    assert str(depth) in text.splitlines()[0]
    lines = {line.split("|")[1].strip(): line for line in text.splitlines() if line.startswith("| /")}
    assert set(lines) == {COLOUR, DEPTH, ODD, DET_TOPIC}
    assert f"| {FRAMES} |" in lines[COLOUR] and "image (color)" in lines[COLOUR]
    assert "image (depth)" in lines[DEPTH] and "image (unknown)" in lines[ODD]
    assert "detections" in lines[DET_TOPIC]
    assert f"camera: {COLOUR} (chosen automatically by process)" in text
    assert f"detection topics: {DET_TOPIC}" in text
    assert "truncated" not in text


def test_inspect_two_cameras(two: Path, capsys: pytest.CaptureFixture[str]) -> None:
    report = _inspect(two, capsys, True)
    assert report["image_topics"] == {LEFT: "color", RIGHT: "color"}
    assert sorted(report["detection_topics"]) == ["/left/detections", "/right/detections"]
    assert {t["topic"]: t["count"] for t in report["topics"]}["/odom_like"] == FRAMES
    text = _inspect(two, capsys, False)
    assert "pick with --image-topic" in text and LEFT in text and RIGHT in text


def test_inspect_truncated_recording(rec: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _, summary_start = chunk_layout(rec)
    cut = truncated_copy(rec, tmp_path / "cut.mcap", summary_start)
    report = _inspect(cut, capsys, True)
    assert report["truncated"] is True and report["damage"]
    assert {t["topic"]: t["count"] for t in report["topics"]} == {IMAGE_TOPIC: FRAMES, DET_TOPIC: FRAMES}
    assert "truncated: yes" in _inspect(cut, capsys, False)


@pytest.mark.skipif(not ROS_NUMPY.is_file(), reason="../shared/recordings is absent")
def test_inspect_shared_ros1_bag(capsys: pytest.CaptureFixture[str]) -> None:
    report = _inspect(ROS_NUMPY, capsys, True)
    assert report["kind"] == "ros1"
    topics = {t["topic"]: t for t in report["topics"]}
    assert len(topics) == 9 and all(t["count"] == 1 and t["encoding"] == "ros1" for t in topics.values())
    assert topics["/image"]["msgtype"] == "sensor_msgs/msg/Image"
    assert topics["/image"]["image"] == "rgb8 360x240"
    assert topics["/compressedimage"]["image"].startswith("png")
    assert topics["/pointcloud"]["role"] == ""
    assert report["image_topics"] == {"/compressedimage": "color", "/image": "color"}
    assert report["detection_topics"] == []
    text = _inspect(ROS_NUMPY, capsys, False)
    assert "cameras: /compressedimage, /image (pick with --image-topic, repeatable)" in text
    assert "detection topics: none" in text
    assert "| /image | sensor_msgs/msg/Image | ros1 | 1 | image (color) | rgb8 360x240 |" in text


@pytest.mark.parametrize("case", ["missing", "not-a-recording", "empty-folder"], ids=str)
def test_inspect_bad_input_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str) -> None:
    path = (
        tmp_path / {"missing": "nothing.mcap", "not-a-recording": "notes.bag", "empty-folder": "empty"}[case]
    )
    if case == "not-a-recording":
        path.write_text("hello\n")
    elif case == "empty-folder":
        path.mkdir()
    assert main(["inspect", str(path)]) == 2
    assert str(path) in one_error_line(capsys.readouterr().err)
