"""agrisort_logs.process.process_recording end to end: recordings written with the real writers in tmp_path,
outputs read back with the real readers (mcap + mcap_ros2, rosbags AnyReader, pyarrow)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from recordings import (
    COLOUR,
    COMPRESSED,
    DEPTH,
    DET_TOPIC,
    DETECTIONS_TYPE,
    FPS,
    FRAMES,
    LEFT,
    ODD,
    OUTPUT_FILES,
    RIGHT,
    RIGHT_OFFSET_NS,
    SPEC,
    McapTopic,
    camera_messages,
    chunk_layout,
    convert,
    depth_recording,
    file_state,
    frame_jpegs,
    messages_of,
    multiset,
    render,
    sequence_detections,
    stamp_of,
    truncated_copy,
    two_camera_recording,
    write_mcap,
)
from rosbags.highlevel import AnyReader

from agrisort_logs import __version__
from agrisort_logs.errors import (
    AgrisortLogsError,
    DetectionFileError,
    EncodingError,
    RecordingError,
    TopicError,
    UsageError,
)
from agrisort_logs.pipeline.process import ProcessOptions, ProcessSummary, process_recording
from tracker import AgriSORT, TrackerConfig

TRACK_COLUMNS = [
    "recording",
    "image_topic",
    "frame_index",
    "stamp_ns",
    "track_id",
    "x",
    "y",
    "w",
    "h",
    "score",
    "state",
]
ROW_COLUMNS = ["row_x", "row_y"]  # the box centre in the row frame
SIZE_COLUMNS = ["depth_m", "width_cm", "height_cm"]  # from a depth topic; null without one
DET_COLUMNS = ["recording", "image_topic", "frame_index", "stamp_ns", "x", "y", "w", "h", "score", "class_id"]


@pytest.fixture(scope="module")
def seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return render(tmp_path_factory.mktemp("rowseq"))


@pytest.fixture(scope="module")
def seq2(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A second row (another seed): the other side's camera."""
    from dataclasses import replace

    return render(tmp_path_factory.mktemp("rowseq2"), replace(SPEC, name="Row2", seed=5))


class Cache:
    """Recordings and runs shared by the tests of this module (each built once)."""

    def __init__(self, root: Path, seq: Path) -> None:
        self.root, self.seq = root, seq
        self.recs: dict[str, Any] = {}
        self.runs: dict[str, tuple[ProcessSummary, Path]] = {}

    def recording(self, fmt: str, image: str, **kw: Any) -> Any:
        key = f"{fmt}-{image}-{sorted(kw.items())}"
        if key not in self.recs:
            self.recs[key] = convert(self.seq, self.root / f"rec{len(self.recs)}", fmt, image, **kw)
        return self.recs[key]

    def run(self, path: Path, **opts: Any) -> tuple[ProcessSummary, Path]:
        key = f"{path}-{sorted((k, str(v)) for k, v in opts.items())}"
        if key not in self.runs:
            out = self.root / f"out{len(self.runs)}"
            summary = process_recording(path, out, ProcessOptions(**opts))
            self.runs[key] = (summary, Path(summary.outputs["summary"]).parent)
        return self.runs[key]


@pytest.fixture(scope="module")
def cache(seq: Path, tmp_path_factory: pytest.TempPathFactory) -> Cache:
    return Cache(tmp_path_factory.mktemp("cache"), seq)


# ----------------------------------------------------------------------------------------------------------
# Reading the outputs
# ----------------------------------------------------------------------------------------------------------


def tracks_of(out_dir: Path) -> pa.Table:
    return pq.read_table(out_dir / "tracks.parquet")


def rows(table: pa.Table, topic: str | None = None) -> list[tuple[Any, ...]]:
    """Track rows without recording/topic, sorted: what must match between runs on the same frames."""
    d = table.to_pydict()
    out = []
    for i in range(table.num_rows):
        if topic is not None and d["image_topic"][i] != topic:
            continue
        out.append(tuple(d[c][i] for c in TRACK_COLUMNS[2:]))
    return sorted(out)


def assert_rows_close(a: list[tuple[Any, ...]], b: list[tuple[Any, ...]]) -> None:
    assert len(a) == len(b)
    for ra, rb in zip(a, b, strict=True):
        assert ra[:3] == rb[:3] and ra[-1] == rb[-1]  # frame, stamp, id, state
        assert np.allclose(ra[3:-1], rb[3:-1], atol=1e-3)


def summary_json(out_dir: Path) -> dict[str, Any]:
    return json.loads((out_dir / "summary.json").read_text())


def annotated_path(out_dir: Path) -> Path:
    (p,) = [out_dir / n for n in ("annotated.mcap", "annotated.bag") if (out_dir / n).exists()]
    return p


def deserialised(path: Path, topics: set[str]) -> list[tuple[str, int, Any]]:
    """The messages of ``topics`` deserialised by rosbags with the types the file itself defines."""
    with AnyReader([path]) as r:
        conns = [c for c in r.connections if c.topic in topics]
        return [(c.topic, t, r.deserialize(d, c.msgtype)) for c, t, d in r.messages(connections=conns)]


def stamp_ns(t: Any) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def image_log_times(path: Path, topic: str) -> list[int]:
    return [t for tp, t, _ in messages_of(path) if tp == topic]


def out_files(out: Path) -> list[str]:
    return sorted(str(p.relative_to(out)) for p in out.rglob("*")) if out.exists() else []


def check_run(
    rec_path: Path, image_topic: str, out_dir: Path, summary: ProcessSummary, frames: int, ros1: bool = False
) -> None:
    """Everything a good run of a one-camera recording must show."""
    annotated = "annotated.bag" if ros1 else "annotated.mcap"
    assert sorted(p.name for p in out_dir.iterdir()) == sorted(
        [annotated, *OUTPUT_FILES]
    )  # and no temporary file left beside them
    cam = summary.cameras[0]
    ann_topic, trk_topic = f"{image_topic}/agrisort/annotations", f"{image_topic}/agrisort/tracks"
    count_topic = f"{image_topic}/agrisort/track_count"
    topics = (cam.annotations_topic, cam.tracks_topic, cam.track_count_topic)
    assert topics == (ann_topic, trk_topic, count_topic)

    # every input message, byte for byte, plus exactly one annotation, tracks and count message per frame
    inp = multiset(messages_of(rec_path))
    outp = multiset(messages_of(out_dir / annotated))
    assert not inp - outp
    added = outp - inp
    assert Counter(t for t, _, _ in added.elements()) == {
        ann_topic: cam.frames_decoded,
        trk_topic: cam.frames_decoded,
        count_topic: cam.frames_decoded,
    }
    img_times = image_log_times(rec_path, image_topic)
    assert {t for tp, t, _ in added.elements()} <= set(img_times)  # logged at image log times only
    assert summary.messages_written == sum(outp.values())

    # rosbags deserialises the new channels with the definitions the file carries
    table = tracks_of(out_dir)
    d = table.to_pydict()
    per_frame_ids: dict[int, set[int]] = {}
    for fi, tid in zip(d["frame_index"], d["track_id"], strict=True):
        per_frame_ids.setdefault(fi, set()).add(tid)
    stamps = {fi: st for fi, st in zip(d["frame_index"], d["stamp_ns"], strict=True)}
    new = deserialised(out_dir / annotated, {ann_topic, trk_topic, count_topic})
    anns = [(t, m) for tp, t, m in new if tp == ann_topic]
    trks = [(t, m) for tp, t, m in new if tp == trk_topic]
    counts = [(t, m) for tp, t, m in new if tp == count_topic]
    assert len(anns) == len(trks) == len(counts) == cam.frames_decoded
    for (t_a, ann), (t_t, trk), (t_c, count) in zip(anns, trks, counts, strict=True):
        assert t_a == t_t == t_c  # logged at the image's log time
        stamp = stamp_ns(trk.header.stamp)
        assert len(ann.points) == len(ann.texts) == len(trk.detections) == count.data
        assert all(stamp_ns(p.timestamp) == stamp for p in ann.points)
        if not ros1:
            ids = {int(det.id) for det in trk.detections}
            fi = next((f for f, s in stamps.items() if s == stamp), None)
            if ids:  # every box of the frame, those backfilled into it included
                assert fi is not None and ids == per_frame_ids[fi]
    if cam.frames_decoded == len(img_times):  # nothing skipped: one per image, at its log time
        assert [t for t, _ in anns] == img_times

    # the tables
    assert table.column_names == TRACK_COLUMNS + ROW_COLUMNS + SIZE_COLUMNS
    assert all(table.column(c).null_count == table.num_rows for c in SIZE_COLUMNS)  # no depth topic
    types = dict(zip(table.column_names, table.schema.types, strict=True))
    assert all(pa.types.is_int64(types[c]) for c in ("frame_index", "stamp_ns", "track_id"))
    assert all(pa.types.is_floating(types[c]) for c in ("x", "y", "w", "h", "score", "row_x", "row_y"))
    assert all(pa.types.is_string(types[c]) for c in ("recording", "image_topic", "state"))
    assert table.num_rows == cam.track_rows > 0
    assert set(d["state"]) <= {"matched", "coasting"} and "matched" in d["state"]
    assert set(d["image_topic"]) == {image_topic}
    assert set(d["recording"]) == {
        Path(summary.recording).stem if Path(summary.recording).is_file() else Path(summary.recording).name
    }
    assert min(d["track_id"]) == 1 and min(d["w"]) > 0 and min(d["h"]) > 0
    assert set(d["frame_index"]) <= set(range(frames))
    dets = pq.read_table(out_dir / "detections.parquet")
    assert dets.column_names == DET_COLUMNS
    assert dets.num_rows == cam.detections

    s = summary_json(out_dir)
    assert s["software_version"] == __version__
    assert s["cameras"][0]["frames_read"] == cam.frames_read
    assert s["cameras"][0]["frames_decoded"] == cam.frames_decoded
    assert s["cameras"][0]["tracks"] == cam.tracks == len(set(d["track_id"]))
    assert s["tracker"]["iou_threshold"] == TrackerConfig.preset("default").iou_threshold
    assert s["timings_s"]["total"] > 0


# ----------------------------------------------------------------------------------------------------------
# One camera, every container and image kind
# ----------------------------------------------------------------------------------------------------------

CASES = [
    ("mcap", "jpeg"),
    ("mcap", "rgb8"),
    ("mcap", "png"),
    ("mcap", "rgb8-padded"),
    ("mcap", "bgr8"),
    ("ros2-mcap", "jpeg"),
    ("ros2-mcap", "rgb8"),
    ("ros2-db3", "jpeg"),
    ("ros2-db3", "rgb8"),
    ("ros1", "jpeg"),
    ("ros1", "rgb8"),
]
IDS = [f"{f}-{i}" for f, i in CASES]


@pytest.mark.parametrize(("fmt", "image"), CASES, ids=IDS)
@pytest.mark.slow
def test_process_end_to_end(cache: Cache, fmt: str, image: str) -> None:
    info = cache.recording(fmt, image)
    before = file_state(info.path)
    summary, out_dir = cache.run(info.path)
    assert out_dir.name == ("rec_bag" if fmt.startswith("ros2-") else "rec")
    assert summary.kind == fmt and not summary.truncated
    cam = summary.cameras[0]
    assert cam.image_topic == info.image_topic
    assert (cam.frames_read, cam.frames_decoded, cam.frames_skipped) == (FRAMES, FRAMES, 0)
    assert cam.frames_without_detections == 0
    assert (cam.width, cam.height) == (SPEC.width, SPEC.height)
    assert cam.detections_source == f"topic {DET_TOPIC}"
    check_run(info.path, info.image_topic, out_dir, summary, FRAMES, ros1=fmt == "ros1")
    d = tracks_of(out_dir).to_pydict()
    assert {fi: st for fi, st in zip(d["frame_index"], d["stamp_ns"], strict=True)} == {
        fi: stamp_of(fi) for fi in set(d["frame_index"])
    }
    assert file_state(info.path) == before  # the input is never modified


def test_annotations_decode_with_mcap_ros2(cache: Cache) -> None:
    """The annotated MCAP's new channels decode with mcap_ros2's decoder too, with the image's stamp."""
    info = cache.recording("mcap", "jpeg")
    _, out_dir = cache.run(info.path)
    with (out_dir / "annotated.mcap").open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        assert reader.get_header().profile == "ros2"
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        got = Counter()
        for schema, _channel, message, decoded in reader.iter_decoded_messages(
            topics=[f"{info.image_topic}/agrisort/annotations", f"{info.image_topic}/agrisort/tracks"]
        ):
            got[schema.name] += 1
            if schema.name == DETECTIONS_TYPE:
                assert stamp_ns(decoded.header.stamp) == message.log_time  # converter: log time = stamp
            else:
                assert all(stamp_ns(p.timestamp) == message.log_time for p in decoded.points)
    assert got == {"foxglove_msgs/msg/ImageAnnotations": FRAMES, DETECTIONS_TYPE: FRAMES}


@pytest.mark.parametrize(
    ("image", "fmts"),
    [
        ("jpeg", ["mcap", "ros2-mcap", "ros2-db3", "ros1"]),
        ("rgb8", ["mcap", "ros2-mcap", "ros2-db3", "ros1"]),
    ],
    ids=["jpeg", "rgb8"],
)
def test_same_tracks_whatever_the_container(cache: Cache, image: str, fmts: list[str]) -> None:
    results = [rows(tracks_of(cache.run(cache.recording(f, image).path)[1])) for f in fmts]
    assert results[0]
    for other in results[1:]:
        assert other == results[0]


def test_same_tracks_for_the_same_pixels(cache: Cache) -> None:
    """rgb8, bgr8, rgb8 with padded rows and mono8 carry the same grey image: the same tracks."""
    base = rows(tracks_of(cache.run(cache.recording("mcap", "rgb8").path)[1]))
    for image in ("bgr8", "rgb8-padded"):
        assert rows(tracks_of(cache.run(cache.recording("mcap", image).path)[1])) == base, image
    mono = cache.recording("mcap", "mono8")
    summary, out_dir = cache.run(mono.path, image_topics=[mono.image_topic])
    assert summary.cameras[0].frames_decoded == FRAMES
    assert rows(tracks_of(out_dir)) == base


def test_jpeg_and_raw_tracks_are_close(cache: Cache) -> None:
    jpeg = cache.run(cache.recording("mcap", "jpeg").path)[0].cameras[0]
    raw = cache.run(cache.recording("mcap", "rgb8").path)[0].cameras[0]
    assert abs(jpeg.tracks - raw.tracks) <= 2
    assert jpeg.detections == raw.detections


def test_mono8_is_not_chosen_automatically(cache: Cache, tmp_path: Path) -> None:
    mono = cache.recording("mcap", "mono8")
    with pytest.raises(TopicError, match="no colour image topic"):
        process_recording(mono.path, tmp_path / "o")
    assert out_files(tmp_path / "o") == []


# ----------------------------------------------------------------------------------------------------------
# Detections: latency, files, and frames without them
# ----------------------------------------------------------------------------------------------------------


def test_detections_logged_late_still_pair_with_their_frames(cache: Cache) -> None:
    """Detections logged 250 ms (2.5 frames) after their image: every frame still gets its own."""
    late = cache.recording("mcap", "jpeg", detections_latency_ns=250_000_000)
    summary, out_dir = cache.run(late.path)
    cam = summary.cameras[0]
    assert cam.frames_without_detections == 0 and cam.frames_decoded == FRAMES
    assert rows(tracks_of(out_dir)) == rows(tracks_of(cache.run(cache.recording("mcap", "jpeg").path)[1]))
    check_run(late.path, late.image_topic, out_dir, summary, FRAMES)


def test_frames_waiting_too_long_go_on_without_detections(cache: Cache) -> None:
    late = cache.recording("mcap", "jpeg", detections_latency_ns=450_000_000)
    summary, _ = cache.run(late.path, max_pending=2)
    cam = summary.cameras[0]
    assert cam.frames_decoded == FRAMES
    assert 0 < cam.frames_without_detections < FRAMES


def test_detections_file_gives_the_same_tracks_as_the_topic(cache: Cache, seq: Path) -> None:
    bare = cache.recording("mcap", "jpeg", detections_topic=None)
    summary, out_dir = cache.run(bare.path, detections_files={"": seq / "det" / "det.txt"})
    assert summary.cameras[0].detections_source.startswith("file ")
    _, topic_dir = cache.run(cache.recording("mcap", "jpeg").path)
    assert_rows_close(rows(tracks_of(out_dir)), rows(tracks_of(topic_dir)))
    a = pq.read_table(out_dir / "detections.parquet").to_pydict()
    b = pq.read_table(topic_dir / "detections.parquet").to_pydict()
    assert a["frame_index"] == b["frame_index"] and a["stamp_ns"] == b["stamp_ns"]
    assert np.allclose(a["x"], b["x"], atol=1e-3) and np.allclose(a["h"], b["h"], atol=1e-3)


def test_detections_parquet_holds_the_detections_given(cache: Cache, seq: Path) -> None:
    _, out_dir = cache.run(cache.recording("mcap", "jpeg").path)
    d = pq.read_table(out_dir / "detections.parquet").to_pydict()
    expected = sequence_detections(seq, FRAMES)
    for k, (boxes, scores) in enumerate(expected):
        idx = [i for i, f in enumerate(d["frame_index"]) if f == k]
        assert len(idx) == len(scores)
        assert all(d["stamp_ns"][i] == stamp_of(k) for i in idx)
        got = np.array([[d["x"][i], d["y"][i], d["x"][i] + d["w"][i], d["y"][i] + d["h"][i]] for i in idx])
        if len(idx):
            assert np.allclose(got, boxes, atol=0.01)
            assert np.allclose([d["score"][i] for i in idx], scores, atol=1e-4)


# ----------------------------------------------------------------------------------------------------------
# Dropped frames: dt from the stamps
# ----------------------------------------------------------------------------------------------------------


def _reference_rows(seq: Path, kept: list[int], fps: float, use_stamps: bool = True) -> list[tuple[Any, ...]]:
    """The tracker run directly on the kept frames (grey, as process decodes rgb8), as tracks.parquet rows;
    fed the frames' stamps, or none (dt = 1 / its default 30 frames/s)."""
    tracker = AgriSORT(TrackerConfig.preset("default"))
    dets = sequence_detections(seq, FRAMES)
    paths = sorted((seq / "img1").glob("*.jpg"))
    out = []
    for i, k in enumerate(kept):
        grey = cv2.cvtColor(cv2.imread(str(paths[k])), cv2.COLOR_BGR2GRAY)
        t = stamp_of(k, fps=fps) * 1e-9 if use_stamps else None
        tr = tracker.update(*dets[k], grey, timestamp=t, image_size=(SPEC.width, SPEC.height))
        for box, tid, coast, score in zip(tr.boxes, tr.ids, tr.coasting, tr.scores, strict=True):
            x1, y1, x2, y2 = (float(v) for v in box)
            state = "coasting" if coast else "matched"
            out.append(
                (i, stamp_of(k, fps=fps), int(tid), x1, y1, x2 - x1, y2 - y1, 0.0 if coast else score, state)
            )
        for bf in tr.backfill:
            j = bf.frame_index
            x1, y1, x2, y2 = (float(v) for v in bf.box)
            out.append(
                (
                    j,
                    stamp_of(kept[j], fps=fps),
                    int(bf.track_id),
                    x1,
                    y1,
                    x2 - x1,
                    y2 - y1,
                    bf.score,
                    "matched",
                )
            )
    return sorted(out)


def test_dropped_frames_keep_their_stamps(cache: Cache, seq: Path) -> None:
    dropped = (3, 4, 8)
    info = cache.recording("mcap", "rgb8", drop_frames=dropped)
    summary, out_dir = cache.run(info.path)
    kept = [k for k in range(FRAMES) if k not in dropped]
    cam = summary.cameras[0]
    assert (cam.frames_read, cam.frames_decoded) == (len(kept), len(kept))
    got = rows(tracks_of(out_dir))
    assert {r[0]: r[1] for r in got} == {i: stamp_of(kept[i]) for i in {r[0] for r in got}}
    assert_rows_close(got, _reference_rows(seq, kept, FPS))
    check_run(info.path, info.image_topic, out_dir, summary, len(kept))


@pytest.fixture(scope="module")
def slow_seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The row at 1 frame/s, detections only in its first 6 frames: the tracks then coast."""
    from dataclasses import replace

    seq = render(tmp_path_factory.mktemp("slow"), replace(SPEC, name="RowSlow", fps=1.0))
    det = seq / "det" / "det.txt"
    det.write_text(
        "".join(f"{line}\n" for line in det.read_text().splitlines() if int(line.split(",")[0]) <= 6)
    )
    return seq


@pytest.mark.slow
def test_dt_comes_from_the_stamps(slow_seq: Path, tmp_path: Path) -> None:
    """At 1 frame/s with a dropped frame, tracks coast at most max_coast_s (2 s) of stamps after their last
    detection; with dt = 1/30 s (no stamps) they would coast to the end of the recording."""
    info = convert(slow_seq, tmp_path, "mcap", "rgb8", drop_frames=(2,))
    kept = [k for k in range(FRAMES) if k != 2]
    summary = process_recording(info.path, tmp_path / "out", ProcessOptions())
    got = rows(tracks_of(Path(summary.outputs["summary"]).parent))
    assert_rows_close(got, _reference_rows(slow_seq, kept, 1.0))
    last_detected = max(i for i, k in enumerate(kept) if k <= 5)
    coasting_until = max(r[0] for r in got)
    assert coasting_until > last_detected  # they do coast ...
    assert stamp_of(kept[coasting_until], fps=1.0) - stamp_of(kept[last_detected], fps=1.0) <= 2_000_000_000
    without_stamps = _reference_rows(slow_seq, kept, 1.0, use_stamps=False)
    assert max(r[0] for r in without_stamps) > coasting_until  # ... and the stamps are what stops them


# ----------------------------------------------------------------------------------------------------------
# Corrupt frames, truncated recordings
# ----------------------------------------------------------------------------------------------------------

BAD_FRAMES = {4: "garbage", 7: "cut-short", 9: "empty"}


def _corrupt_jpegs(seq: Path) -> list[bytes]:
    jpegs = frame_jpegs(seq)
    for k, how in BAD_FRAMES.items():
        if how == "garbage":
            jpegs[k] = bytes(range(256)) * 20
        elif how == "cut-short":
            jpegs[k] = jpegs[k][: len(jpegs[k]) // 2]
        else:
            jpegs[k] = b""
    return jpegs


def test_corrupt_jpegs_are_skipped_counted_and_named(seq: Path, tmp_path: Path) -> None:
    topic = "/camera/color/image_raw/compressed"
    path = write_mcap(
        tmp_path / "corrupt.mcap",
        [McapTopic(topic, COMPRESSED), McapTopic(DET_TOPIC, DETECTIONS_TYPE)],
        camera_messages(seq, 0, 1, jpegs=_corrupt_jpegs(seq)),
    )
    before = file_state(path)
    summary = process_recording(path, tmp_path / "out", ProcessOptions())
    out_dir = tmp_path / "out" / "corrupt"
    cam = summary_json(out_dir)["cameras"][0]
    assert cam["frames_read"] == FRAMES
    assert cam["frames_skipped"] == len(BAD_FRAMES)
    assert cam["frames_decoded"] == FRAMES - len(BAD_FRAMES)
    assert sorted(s["frame_index"] for s in cam["skipped"]) == sorted(BAD_FRAMES)
    assert all(s["reason"] for s in cam["skipped"])
    assert {s["frame_index"]: s["log_time"] for s in cam["skipped"]} == {k: stamp_of(k) for k in BAD_FRAMES}
    d = tracks_of(out_dir).to_pydict()
    assert not set(d["frame_index"]) & set(BAD_FRAMES)
    assert set(d["frame_index"]) >= set(range(FRAMES)) - set(BAD_FRAMES) - {0}
    check_run(path, topic, out_dir, summary, FRAMES)
    anns = [t for tp, t, _ in messages_of(out_dir / "annotated.mcap") if tp.endswith("/agrisort/annotations")]
    assert anns == [stamp_of(k) for k in range(FRAMES) if k not in BAD_FRAMES]
    assert file_state(path) == before


def test_many_corrupt_frames_are_named_five_times_then_only_counted(
    seq: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    topic = "/camera/color/image_raw/compressed"
    jpegs = [b"" if k % 3 else j for k, j in enumerate(frame_jpegs(seq))]  # two of every three empty
    bad = [k for k in range(len(jpegs)) if k % 3]
    assert len(bad) > 5
    path = write_mcap(
        tmp_path / "corrupt.mcap",
        [McapTopic(topic, COMPRESSED), McapTopic(DET_TOPIC, DETECTIONS_TYPE)],
        camera_messages(seq, 0, 1, jpegs=jpegs),
    )
    with caplog.at_level("WARNING"):
        process_recording(path, tmp_path / "out", ProcessOptions())
    named = [r.getMessage() for r in caplog.records if " skipped: " in r.getMessage()]
    assert len(named) == 5, named
    assert "further skipped frames of this topic are not named here" in named[-1]
    cam = summary_json(tmp_path / "out" / "corrupt")["cameras"][0]
    assert cam["frames_skipped"] == len(bad)
    assert sorted(s["frame_index"] for s in cam["skipped"]) == bad


def test_truncated_recording_is_processed_up_to_the_cut(
    cache: Cache, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    info = cache.recording("mcap", "jpeg", chunk_size=8000, compression=None)
    chunks, _ = chunk_layout(info.path)
    c = chunks[len(chunks) // 2]
    bad = truncated_copy(info.path, tmp_path / "cut.mcap", c.start + c.length // 2)
    images_before_cut = sum(
        1
        for x in chunks
        if x.start + x.length <= c.start + c.length // 2
        for tp, _, _ in x.messages
        if tp == info.image_topic
    )
    summary = process_recording(bad, tmp_path / "out", ProcessOptions())
    out_dir = tmp_path / "out" / "cut"
    s = summary_json(out_dir)
    assert s["truncated"] is True and summary.truncated and s["damage"]
    assert any("cut.mcap" in r.getMessage() and r.levelname == "WARNING" for r in caplog.records)
    cam = summary.cameras[0]
    assert images_before_cut <= cam.frames_read < FRAMES
    assert cam.frames_decoded == cam.frames_read
    assert sorted(p.name for p in out_dir.iterdir()) == sorted(["annotated.mcap", *OUTPUT_FILES])
    out_msgs = messages_of(out_dir / "annotated.mcap")
    assert sum(1 for tp, _, _ in out_msgs if tp == info.image_topic) == cam.frames_read
    assert sum(1 for tp, _, _ in out_msgs if tp.endswith("/agrisort/tracks")) == cam.frames_read
    assert max(tracks_of(out_dir).to_pydict()["frame_index"]) < cam.frames_read


# ----------------------------------------------------------------------------------------------------------
# Two cameras in one recording
# ----------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def two_cameras(seq: Path, seq2: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return two_camera_recording(tmp_path_factory.mktemp("two") / "two_cams.mcap", seq, seq2)


@pytest.mark.parametrize(
    "mapping",
    [{}, {LEFT: "/left/detections", RIGHT: "/right/detections"}],
    ids=["paired-by-namespace", "explicit"],
)
def test_two_cameras_in_one_pass(
    cache: Cache, two_cameras: Path, tmp_path: Path, mapping: dict[str, str]
) -> None:
    summary = process_recording(
        two_cameras, tmp_path, ProcessOptions(image_topics=[LEFT, RIGHT], detections_topics=mapping)
    )
    out_dir = tmp_path / "two_cams"
    cams = {c.image_topic: c for c in summary.cameras}
    assert set(cams) == {LEFT, RIGHT}
    assert cams[LEFT].detections_source == "topic /left/detections"
    assert cams[RIGHT].detections_source == "topic /right/detections"
    table = tracks_of(out_dir)
    d = table.to_pydict()
    for topic, cam in cams.items():
        assert (cam.frames_read, cam.frames_decoded, cam.frames_without_detections) == (FRAMES, FRAMES, 0)
        ids = {t for t, tp in zip(d["track_id"], d["image_topic"], strict=True) if tp == topic}
        assert sorted(ids) == list(range(1, cam.tracks + 1))  # each camera's own tracker numbers from 1
        st = {s for s, tp in zip(d["stamp_ns"], d["image_topic"], strict=True) if tp == topic}
        offset = RIGHT_OFFSET_NS if topic == RIGHT else 0
        assert st <= {stamp_of(k) + offset for k in range(FRAMES)}
    assert cams[LEFT].track_rows + cams[RIGHT].track_rows == table.num_rows
    # each camera has its own channels, one message per frame, at its images' log times
    msgs = messages_of(out_dir / "annotated.mcap")
    assert not multiset(messages_of(two_cameras)) - multiset(msgs)
    for topic, offset in ((LEFT, 0), (RIGHT, RIGHT_OFFSET_NS)):
        for suffix in ("annotations", "tracks"):
            times = [t for tp, t, _ in msgs if tp == f"{topic}/agrisort/{suffix}"]
            assert times == [stamp_of(k) + offset for k in range(FRAMES)]
    # the left camera tracks exactly as it does alone (the converter copies the same JPEG bytes)
    _, alone = cache.run(cache.recording("mcap", "jpeg").path)
    assert rows(table, LEFT) == rows(tracks_of(alone))
    assert rows(table, RIGHT) != rows(table, LEFT)


@pytest.mark.slow
def test_two_cameras_mapping_is_honoured(two_cameras: Path, tmp_path: Path) -> None:
    """Swapping the detections topics changes the tracks: the mapping is what pairs them."""
    right = process_recording(two_cameras, tmp_path / "a", ProcessOptions(image_topics=[RIGHT]))
    assert right.cameras[0].detections_source == "topic /right/detections"
    swapped = process_recording(
        two_cameras,
        tmp_path / "b",
        ProcessOptions(image_topics=[RIGHT], detections_topics={RIGHT: "/left/detections"}),
    )
    assert swapped.cameras[0].detections_source == "topic /left/detections"
    # detections stamped for the left camera never match the right camera's stamps
    assert swapped.cameras[0].frames_without_detections == FRAMES
    a = rows(tracks_of(tmp_path / "a" / "two_cams"))
    assert a and a != rows(tracks_of(tmp_path / "b" / "two_cams"))


# ----------------------------------------------------------------------------------------------------------
# Depth and unknown encodings
# ----------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def with_depth(seq: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return depth_recording(tmp_path_factory.mktemp("depth") / "depth.mcap", seq)


def test_depth_and_unknown_topics_are_left_alone(with_depth: Path, tmp_path: Path) -> None:
    summary = process_recording(with_depth, tmp_path, ProcessOptions())
    assert [c.image_topic for c in summary.cameras] == [COLOUR]
    out = messages_of(tmp_path / "depth" / "annotated.mcap")
    assert not multiset(messages_of(with_depth)) - multiset(out)  # depth frames copied as they are
    assert {tp for tp, _, _ in out if "agrisort" in tp} == {
        f"{COLOUR}/agrisort/annotations",
        f"{COLOUR}/agrisort/tracks",
        f"{COLOUR}/agrisort/track_count",
    }


def test_unknown_raw_encoding_is_one_clear_outcome(with_depth: Path, tmp_path: Path) -> None:
    """A topic picked with an encoding this tool cannot decode: either one EncodingError naming the file
    and the encoding, or every frame skipped with that reason (what the code does today)."""
    try:
        summary = process_recording(with_depth, tmp_path, ProcessOptions(image_topics=[ODD]))
    except EncodingError as err:
        assert str(with_depth) in str(err) and "weird8" in str(err)
        assert out_files(tmp_path) == []
        return
    cam = summary.cameras[0]
    assert (cam.frames_read, cam.frames_decoded, cam.frames_skipped) == (FRAMES, 0, FRAMES)
    assert all("weird8" in s["reason"] and "not supported" in s["reason"] for s in cam.skipped)
    assert tracks_of(tmp_path / "depth").num_rows == 0


# ----------------------------------------------------------------------------------------------------------
# Errors: one clear error class, nothing written
# ----------------------------------------------------------------------------------------------------------


def _err_case(name: str, cache: Cache, two: Path, depth: Path, tmp: Path) -> tuple[Path, ProcessOptions]:
    jpeg = cache.recording("mcap", "jpeg").path
    return {
        "missing-image-topic": lambda: (jpeg, ProcessOptions(image_topics=["/nope/image"])),
        "not-an-image-topic": lambda: (jpeg, ProcessOptions(image_topics=[DET_TOPIC])),
        "several-colour-topics": lambda: (two, ProcessOptions()),
        "depth-topic-picked": lambda: (depth, ProcessOptions(image_topics=[DEPTH])),
        "no-detections-source": lambda: (
            cache.recording("mcap", "jpeg", detections_topic=None).path,
            ProcessOptions(),
        ),
        "missing-detections-topic": lambda: (
            jpeg,
            ProcessOptions(detections_topics={"": "/nope/detections"}),
        ),
        "detections-topic-not-detections": lambda: (
            jpeg,
            ProcessOptions(detections_topics={"": "/camera/color/image_raw/compressed"}),
        ),
        "detections-topic-for-unprocessed-camera": lambda: (
            two,
            ProcessOptions(image_topics=[LEFT], detections_topics={RIGHT: "/right/detections"}),
        ),
        "bare-detections-topic-with-two-cameras": lambda: (
            two,
            ProcessOptions(image_topics=[LEFT, RIGHT], detections_topics={"": "/left/detections"}),
        ),
        "missing-detections-file": lambda: (
            cache.recording("mcap", "jpeg", detections_topic=None).path,
            ProcessOptions(detections_files={"": tmp / "none" / "det.txt"}),
        ),
        "missing-recording": lambda: (tmp / "nothing.mcap", ProcessOptions()),
    }[name]()


ERRORS: dict[str, tuple[type[AgrisortLogsError], list[str]]] = {
    "missing-image-topic": (TopicError, ["/nope/image", "{rec}"]),
    "not-an-image-topic": (TopicError, [DET_TOPIC, "not an image topic", "{rec}"]),
    "several-colour-topics": (TopicError, [LEFT, RIGHT, "--image-topic", "{rec}"]),
    "depth-topic-picked": (EncodingError, [DEPTH, "depth", "{rec}"]),
    "no-detections-source": (UsageError, ["--detections", "{rec}"]),
    "missing-detections-topic": (TopicError, ["/nope/detections", "{rec}"]),
    "detections-topic-not-detections": (TopicError, ["not a Detection2DArray", "{rec}"]),
    "detections-topic-for-unprocessed-camera": (UsageError, [RIGHT]),
    "bare-detections-topic-with-two-cameras": (UsageError, ["IMAGE_TOPIC=DETECTIONS_TOPIC"]),
    "missing-detections-file": (DetectionFileError, ["det.txt"]),
    "missing-recording": (RecordingError, ["{rec}"]),
}


@pytest.mark.parametrize("name", list(ERRORS), ids=list(ERRORS))
def test_errors_are_one_clear_class_and_leave_nothing(
    cache: Cache, two_cameras: Path, with_depth: Path, tmp_path: Path, name: str
) -> None:
    rec, opts = _err_case(name, cache, two_cameras, with_depth, tmp_path)
    cls, parts = ERRORS[name]
    before = file_state(rec) if rec.exists() else {}
    with pytest.raises(cls) as exc:
        process_recording(rec, tmp_path / "out", opts)
    msg = str(exc.value)
    for part in parts:
        assert part.format(rec=rec) in msg, msg
    assert "\n" not in msg
    assert out_files(tmp_path / "out") == []  # a failed run leaves no output, not even a folder
    if rec.exists():
        assert file_state(rec) == before


def test_output_folder_blocked_by_a_file_is_an_output_error(cache: Cache, tmp_path: Path) -> None:
    from agrisort_logs.errors import OutputError

    info = cache.recording("mcap", "jpeg")
    (tmp_path / "rec").write_text("in the way\n")
    with pytest.raises(OutputError, match="rec"):
        process_recording(info.path, tmp_path, ProcessOptions())
    assert (tmp_path / "rec").read_text() == "in the way\n"
