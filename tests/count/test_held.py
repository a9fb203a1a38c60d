"""HeldTracks' replay: every frame again in order, with the boxes backfilled into it later among its tracks,
from a real spool file, holding only the few frames that still wait for a backfilled box."""

from __future__ import annotations

from pathlib import Path
from types import GeneratorType

import numpy as np
import pytest

from agrisort_logs.count import HeldFrame, HeldTracks
from tracker import BackfilledBox, RowFrame, TrackerConfig, Tracks
from tracker.cmc_base import CameraMotion


def _tracks(k: int, ids: list[int], coasting: list[bool], backfill: list[BackfilledBox]) -> Tracks:
    n = len(ids)
    boxes = np.array([[10.0 * i + k, 20.0, 10.0 * i + k + 30.0, 60.0] for i in ids]).reshape(n, 4)
    return Tracks(
        frame_index=k,
        ids=np.array(ids, np.int64),
        boxes=boxes,
        scores=np.full(n, 0.9),
        coasting=np.array(coasting, bool),
        det_index=np.where(coasting, -1, np.arange(n)).astype(np.int64),
        motion=CameraMotion(np.eye(3), True),
        motion_source="estimate",
        backfill=backfill,
    )


def _box(k: int, tid: int) -> BackfilledBox:
    return BackfilledBox(k, tid, np.array([100.0 + k, 5.0, 130.0 + k, 45.0]), 0.5 + k / 100)


def _held(tmp_path: Path, frames: dict[int, Tracks]) -> HeldTracks:
    """Frames k = 0.. spooled as a run does: image frame index 10 + k (a skipped frame before them)."""
    row = RowFrame()
    held = HeldTracks(tmp_path / ".tracks-0.spool", row)
    for k in sorted(frames):
        row.add(np.eye(3), (640, 360))
        t = frames[k]
        sizes = np.full((len(t), 3), 1.5, np.float32)
        earlier = {b.frame_index: (10 + b.frame_index, 1000 * b.frame_index) for b in t.backfill}
        held.add(HeldFrame(10 + k, 5000 + k, 1000 * k, "cam", t, earlier, sizes))
    return held


@pytest.mark.parametrize("stitching", [True, False])
def test_backfilled_boxes_join_the_frames_they_belong_to(tmp_path: Path, stitching: bool) -> None:
    frames = {
        0: _tracks(0, [], [], []),
        1: _tracks(1, [], [], []),
        2: _tracks(2, [1], [False], [_box(0, 1), _box(1, 1)]),  # track 1 confirmed in frame 2
        3: _tracks(3, [1], [True], []),
        4: _tracks(4, [1], [False], []),
        5: _tracks(5, [1, 2], [False, False], [_box(3, 2), _box(4, 2)]),  # track 2 confirmed in frame 5
    }
    held = _held(tmp_path, frames)
    config = TrackerConfig.preset("default", offline_stitch=stitching)
    result = held.stitch(config)
    assert result.merges == [] and result.final_id.get(2, 2) == 2
    out = list(held.replay(result))
    held.close()
    assert not (tmp_path / ".tracks-0.spool").exists()

    assert [h.frame_index for h in out] == [10 + k for k in range(6)]
    assert [h.stamp_ns for h in out] == [1000 * k for k in range(6)]
    assert [h.tracks.ids.tolist() for h in out] == [[1], [1], [1], [1, 2], [1, 2], [1, 2]]
    assert all(h.tracks.backfill == [] for h in out)  # every box placed in its frame
    for k, tid in [(0, 1), (1, 1), (3, 2), (4, 2)]:
        t, sizes = out[k].tracks, out[k].sizes
        assert sizes is not None
        j = t.ids.tolist().index(tid)
        assert np.allclose(t.boxes[j], _box(k, tid).box) and t.scores[j] == pytest.approx(_box(k, tid).score)
        assert not t.coasting[j] and t.det_index[j] == -1
        assert np.isnan(sizes[j]).all()  # a backfilled box has no depth
    # the frames' own tracks keep their boxes, states and sizes
    assert out[3].tracks.coasting.tolist() == [True, False]
    assert np.allclose(out[3].tracks.boxes[0], frames[3].boxes[0])
    sizes5 = out[5].sizes
    assert sizes5 is not None and np.allclose(sizes5, 1.5)


def test_the_replay_holds_only_the_frames_waiting_for_a_box(tmp_path: Path) -> None:
    """400 frames, a track confirmed every 4th frame with boxes of the 2 before: at most 3 frames held."""
    frames = {}
    for k in range(400):
        tid = k // 4 + 1
        confirm = k % 4 == 3
        frames[k] = _tracks(
            k,
            [tid] if confirm else [],
            [False] if confirm else [],
            ([_box(k - 2, tid), _box(k - 1, tid)] if confirm else []),
        )
    held = _held(tmp_path, frames)
    replay = held.replay(held.stitch(TrackerConfig.preset("default", offline_stitch=False)))
    assert isinstance(replay, GeneratorType)  # its frame's locals: what it holds between two frames
    held_at_most = 0
    n = 0
    for h in replay:
        assert h.frame_index == 10 + n
        n += 1
        frame = replay.gi_frame
        assert frame is not None
        held_at_most = max(held_at_most, len(frame.f_locals["window"]) + 1)
    held.close()
    assert n == 400
    assert held_at_most <= 3


@pytest.mark.parametrize("stitching", [True, False])
def test_the_boxes_of_the_end_join_their_frames_with_their_final_ids(tmp_path: Path, stitching: bool) -> None:
    """AgriSORT.finish's boxes (end_confirm), given to end(): stitched like the rest, in their own frames."""
    frames = {k: _tracks(k, [1], [False], []) for k in range(4)}  # track 1 seen in frames 0-3, then gone
    frames |= {k: _tracks(k, [], [], []) for k in range(4, 8)}
    held = _held(tmp_path, frames)
    near = frames[3].boxes[0] + 2.0  # where track 1 was last: one bunch, its two tracklets
    end = [BackfilledBox(6, 7, near, 0.75), BackfilledBox(7, 7, near + 1.0, 0.8), _box(7, 8)]
    held.end(end)
    result = held.stitch(TrackerConfig.preset("default", offline_stitch=stitching))
    out = list(held.replay(result))
    with pytest.raises(ValueError, match="already replayed"):
        held.end([])
    held.close()

    seven = result.final_id.get(7, 7)
    assert seven == (1 if stitching else 7)  # stitched to the tracklet it continues
    assert [h.frame_index for h in out] == [10 + k for k in range(8)]
    assert [h.tracks.ids.tolist() for h in out[4:]] == [[], [], [seven], sorted([seven, 8])]
    assert all(h.tracks.backfill == [] for h in out)
    for b in end:
        t = out[b.frame_index].tracks
        j = t.ids.tolist().index(result.final_id.get(b.track_id, b.track_id))
        assert np.allclose(t.boxes[j], b.box) and t.scores[j] == pytest.approx(b.score)
        assert not t.coasting[j] and t.det_index[j] == -1


@pytest.mark.parametrize(
    ("name", "ids", "final", "expected"),
    [
        ("no merges", [3, 1, 2], {}, [3, 1, 2]),
        ("merged and own", [5, 7, 5, 9], {7: 5, 9: 9}, [5, 5, 5, 9]),
        ("ids the map lacks, above and below its keys", [1, 40, 12], {12: 2, 20: 2}, [1, 40, 2]),
        ("no boxes", [], {4: 1}, []),
    ],
)
def test_each_box_gets_its_final_id(
    name: str, ids: list[int], final: dict[int, int], expected: list[int]
) -> None:
    from agrisort_logs.count.held import _mapped

    out = _mapped(np.array(ids, np.int64), final)
    assert out.dtype == np.int64 and out.tolist() == expected, name
