"""Tests for AgriSORT.finish: tentative tracks the end of the recording cut short (end_confirm)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from tracker import AgriSORT, TrackerConfig

SIZE = (640, 480)
BUNCH = np.array([100.0, 100.0, 160.0, 200.0])  # seen all along: confirmed during the run
LATE = np.array([400.0, 150.0, 460.0, 260.0])  # another bunch, far from the first


@dataclass(frozen=True)
class Case:
    name: str
    preset: str
    late_frames: tuple[int, ...]  # frames (0-based, of FRAMES) where LATE is detected
    late_score: float
    confirmed: bool  # whether finish() confirms LATE
    overrides: tuple[tuple[str, object], ...] = ()


FRAMES = 8
CASES = [
    Case("first seen in the last frame, scoring above end_score", "default", (7,), 0.72, True),
    Case("first seen in the last frame, scoring below end_score", "default", (7,), 0.65, False),
    Case("seen once two frames before the end: it had a chance", "default", (6,), 0.75, False),
    Case("seen once long before the end", "default", (2,), 0.75, False),
    Case("end_score lowered", "default", (7,), 0.65, True, (("end_score", 0.6),)),
    Case("min_hits 3: the last two frames count", "default", (6, 7), 0.7, True, (("min_hits", 3),)),
    Case("end_confirm off", "default", (7,), 0.75, False, (("end_confirm", False),)),
    Case("no backfill: no boxes to confirm", "default", (7,), 0.75, False, (("backfill", False),)),
    Case("paper preset", "paper", (7,), 0.75, False),
]


def run(case: Case) -> tuple[AgriSORT, list[int]]:
    trk = AgriSORT(TrackerConfig.preset(case.preset, **dict(case.overrides)))  # type: ignore[arg-type]
    ids_seen: set[int] = set()
    for k in range(FRAMES):
        boxes = [BUNCH] + ([LATE] if k in case.late_frames else [])
        scores = [0.9] + ([case.late_score] if k in case.late_frames else [])
        out = trk.update(np.array(boxes), np.array(scores), motion=np.eye(3), image_size=SIZE)
        ids_seen.update(out.ids.tolist())
        ids_seen.update(b.track_id for b in out.backfill)
    return trk, sorted(ids_seen)


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_finish_confirms_only_tracks_the_end_cut_short(case: Case) -> None:
    trk, ids_seen = run(case)
    assert ids_seen == [1]  # LATE was never confirmed during the run
    boxes = trk.finish()
    if not case.confirmed:
        assert boxes == []
        assert trk.track_count == 1
        return
    assert {b.track_id for b in boxes} == {2}  # the next id
    assert trk.track_count == 2
    assert [b.frame_index for b in boxes] == list(case.late_frames)
    for b in boxes:
        np.testing.assert_allclose(b.box, LATE, atol=1e-6)
        assert b.score == pytest.approx(case.late_score)


def test_finish_twice_confirms_once() -> None:
    trk, _ = run(CASES[0])
    assert len(trk.finish()) == 1
    assert trk.finish() == []
    assert trk.track_count == 2
