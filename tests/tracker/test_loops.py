"""Loop closures verified by the image, on a row whose bunches are evenly spaced and alike.

The camera walks out along the row and back. On the way back the camera motion it is given drifts, by
exactly one bunch spacing at the end: the remembered bunches then sit on their neighbours, which fit them
as well as the true ones do. Re-registration by the remembered bunches alone cannot tell; the image can.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from tracker import AgriSORT, Closure, LoopCloser, RowFrame, TrackerConfig, align_poses, stitch
from tracker.errors import ConfigError
from tracker.loops import Correction, corrected_centres

W, H = 640, 360
SPACING = 150.0
BUNCH = (70.0, 110.0)
STEP = 12.0  # pixels per frame along the row
OUT = 120  # frames out; as many back
N_BUNCHES = 16  # in the row; the walk sees SEEN of them whole
SEEN = int((STEP * (OUT - 1) + W - 200 - BUNCH[0]) // SPACING) + 1


def _scene(seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A textured canopy panorama with ``N_BUNCHES`` identical bunches every ``SPACING`` px; their boxes."""
    rng = np.random.default_rng(seed)
    pano_w = int(W + STEP * OUT + 200)
    coarse = cv2.resize(rng.normal(0, 1, (H // 16 + 2, pano_w // 16 + 2)).astype(np.float32), (pano_w, H))
    fine = cv2.GaussianBlur(rng.normal(0, 1, (H, pano_w)).astype(np.float32), (0, 0), 1.2)
    grey = np.clip(100 + 30 * coarse + 45 * fine, 0, 255).astype(np.uint8)
    pano = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    xs = 200 + SPACING * np.arange(N_BUNCHES)
    top = np.full(N_BUNCHES, 120.0)
    boxes = np.column_stack([xs, top, xs + BUNCH[0], top + BUNCH[1]])
    for x1, y1, x2, y2 in boxes:  # every bunch the same purple ellipse
        cv2.ellipse(pano, (int((x1 + x2) / 2), int((y1 + y2) / 2)), (35, 55), 0, 0, 360, (110, 40, 90), -1)
    return pano, boxes


def _walk(config: TrackerConfig, drift_px: float) -> tuple[AgriSORT, list[np.ndarray], list[tuple]]:
    """Out and back along the row; on the way back the given motion drifts by ``drift_px`` in all.

    Returns the tracker, each frame's given motion and every matched box (frame, id, box).
    """
    pano, world = _scene()
    tracker = AgriSORT(config)
    xs = np.concatenate([np.arange(OUT) * STEP, (OUT - 1 - np.arange(OUT)) * STEP])
    motions, matched = [], []
    for k, x in enumerate(xs):
        frame = np.ascontiguousarray(pano[:, int(x) : int(x) + W])
        truth = np.eye(3)
        if k:
            truth[0, 2] = xs[k - 1] - x  # the image moves against the camera
        given = truth.copy()
        if k >= OUT:
            given[0, 2] += drift_px / OUT
        boxes = world - [x, 0, x, 0]
        seen = (boxes[:, 0] >= 0) & (boxes[:, 2] <= W)
        t = tracker.update(boxes[seen], np.full(int(seen.sum()), 0.9), frame, timestamp=k / 15, motion=given)
        motions.append(given)
        for i, box, c in zip(t.ids, t.boxes, t.coasting, strict=True):
            if not c:
                matched.append((k, int(i), box))
        matched.extend((b.frame_index, b.track_id, b.box) for b in t.backfill)
    return tracker, motions, matched


def _count(tracker: AgriSORT, motions: list[np.ndarray], matched: list[tuple], align: bool) -> int:
    row = RowFrame()
    for m in motions:
        row.add(m, (W, H))
    if align:
        row.align(tracker.closures)
    frames = np.array([f for f, _, _ in matched])
    ids = np.array([i for _, i, _ in matched])
    boxes = np.array([b for _, _, b in matched])
    return stitch(frames, ids, boxes, row).tracks_after


@pytest.fixture(scope="module")
def default() -> TrackerConfig:
    return TrackerConfig.preset("default", fps=15.0)


def test_a_drift_of_one_bunch_spacing_does_not_change_the_count(default: TrackerConfig) -> None:
    tracker, motions, matched = _walk(default, drift_px=SPACING)
    assert tracker.loops is not None and tracker.loops.stats.accepted >= 1
    for c in tracker.closures:  # each closure is the true keyframe -> frame shift (a pure translation)
        assert abs(c.matrix[0, 0] - 1) < 0.01 and abs(c.matrix[1, 1] - 1) < 0.01
    assert _count(tracker, motions, matched, align=True) == SEEN == 12
    assert tracker.track_count == SEEN  # the forward pass itself gave no bunch a second id


def test_the_same_walk_without_the_image_counts_wrong(default: TrackerConfig) -> None:
    """The case the test above guards: without loop closures the shift of one spacing changes the count."""
    old = replace(default, loop_closure=False)
    tracker, motions, matched = _walk(old, drift_px=SPACING)
    assert _count(tracker, motions, matched, align=False) != SEEN


@pytest.mark.slow
def test_no_drift_no_harm(default: TrackerConfig) -> None:
    tracker, motions, matched = _walk(default, drift_px=0.0)
    assert _count(tracker, motions, matched, align=True) == SEEN
    for c in tracker.closures:
        assert c.correction_px < 3.0


def test_a_frame_without_texture_is_not_a_closure() -> None:
    loops = LoopCloser(min_age_s=0.0, check_s=0.0)
    flat = np.full((H, W), 128, np.uint8)
    for _ in range(5):
        loops.advance(np.eye(3), 1.0, (W, H))
        assert loops.check(lambda: (flat, 1.0)) is None
    assert loops.closures == [] and loops.stats.accepted == 0


def test_corrections_are_shared_by_how_long_ago_a_track_was_seen() -> None:
    shift = np.eye(3)
    shift[0, 2] = 100.0
    centres = np.array([[10.0, 10.0], [20.0, 20.0], [30.0, 30.0]])
    got = corrected_centres(centres, np.array([0.0, 2.0, 10.0]), Correction(shift, 4.0))
    np.testing.assert_allclose(got[:, 0] - centres[:, 0], [0.0, 50.0, 100.0])
    np.testing.assert_allclose(got[:, 1], centres[:, 1])


@pytest.mark.parametrize(
    "kwargs",
    [{"spacing": 0.0}, {"min_age_s": -1.0}, {"min_inliers": 3}, {"min_overlap": 0.0}],
    ids=["spacing", "age", "inliers", "overlap"],
)
def test_bad_settings_are_refused(kwargs: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        LoopCloser(**kwargs)  # type: ignore[arg-type]


def _shift(dx: float, dy: float = 0.0) -> np.ndarray:
    m = np.eye(3)
    m[:2, 2] = dx, dy
    return m


def test_alignment_honours_a_closure_and_spreads_the_drift() -> None:
    """A straight chain of 11 frames whose last pose drifted 10 px; one closure says frame 10 = frame 0."""
    true = [_shift(5.0 * k) for k in range(11)]
    chained = [_shift(5.0 * k + (1.0 * k)) for k in range(11)]  # 1 px of drift a frame
    closure = Closure(0, 10, np.linalg.inv(true[10]) @ true[0], 100, 10.0)
    out = align_poses(chained, [closure], [(W, H)] * 11)
    assert out.used == 1 and out.dropped == []
    # the closure weighs as one frame-to-frame motion: 10 px of drift over 10 motions, 10/11 px left
    np.testing.assert_allclose(out.poses[10][:2, 2], true[10][:2, 2], atol=1.2)
    np.testing.assert_allclose(out.poses[5][:2, 2], true[5][:2, 2], atol=1.0)  # the drift spread
    np.testing.assert_allclose(out.poses[0], np.eye(3), atol=1e-6)  # the row frame's origin stays


def test_alignment_drops_a_closure_the_others_contradict() -> None:
    true = [_shift(5.0 * k) for k in range(21)]
    good = [Closure(k, k + 10, np.linalg.inv(true[k + 10]) @ true[k], 100, 0.0) for k in range(0, 10, 2)]
    bad = Closure(3, 15, np.linalg.inv(true[15]) @ _shift(150.0) @ true[3], 100, 0.0)  # one spacing off
    out = align_poses(true, [*good, bad], [(W, H)] * 21)
    assert out.dropped == [len(good)]
    for p, t in zip(out.poses, true, strict=True):
        np.testing.assert_allclose(p, t, atol=1e-3)


def test_alignment_without_closures_changes_nothing() -> None:
    chained = [_shift(3.0 * k, 1.0) for k in range(5)]
    out = align_poses(chained, [], [(W, H)] * 5)
    for a, b in zip(out.poses, chained, strict=True):
        np.testing.assert_array_equal(a, b)


def test_the_paper_preset_keeps_no_keyframes() -> None:
    assert AgriSORT(TrackerConfig.preset("paper")).loops is None


def test_a_long_walk_is_solved_on_every_stride_th_frame() -> None:
    """3000 frames on 300 nodes: out 1500 frames, back 1500, 0.05 px of drift a frame on the way back;
    closures every 100 frames of the way back; the frames between nodes take interpolated corrections."""
    n = 3000
    x = np.concatenate([np.arange(1500) * 4.0, (1499 - np.arange(1500)) * 4.0])
    drift = np.concatenate([np.zeros(1500), np.arange(1500) * 0.05])
    true = [_shift(v) for v in x]
    chained = [_shift(v + d) for v, d in zip(x, drift, strict=True)]
    closures = [
        Closure(2999 - t, t, np.linalg.inv(true[t]) @ true[2999 - t], 100, 0.0) for t in range(1600, n, 100)
    ]
    out = align_poses(chained, closures, [(W, H)] * n, max_nodes=300)

    def loop_error(poses: list[np.ndarray]) -> float:  # frame t against the frame of the way out there
        return max(abs((p[0, 2] - poses[2999 - t][0, 2]) - (x[t] - x[2999 - t])) for t, p in enumerate(poses))

    assert loop_error(chained) > 70.0 and loop_error(out.poses) < 6.0  # the turn itself has no closure
