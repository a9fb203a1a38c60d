"""Loop closures verified by the image, on a row whose bunches are evenly spaced and alike.

The camera walks out along the row and back. On the way back the camera motion it is given drifts, by
exactly one bunch spacing at the end: the remembered bunches then sit on their neighbours, which fit them
as well as the true ones do. Re-registration by the remembered bunches alone cannot tell; the image can.
"""

from __future__ import annotations

import importlib
from dataclasses import replace

import cv2
import numpy as np
import pytest
from loopwalk import OUT, SEEN, SPACING, STEP, H, W, count_walk, scene, walk_out_and_back

from tracker import AgriSORT, Closure, KeyframeData, LoopCloser, MemoryKeyframes, TrackerConfig, align_poses
from tracker.errors import ConfigError
from tracker.loops import Correction, corrected_centres


@pytest.fixture(scope="module")
def default() -> TrackerConfig:
    return TrackerConfig.preset("default", fps=15.0)


def test_a_drift_of_one_bunch_spacing_does_not_change_the_count(default: TrackerConfig) -> None:
    tracker, motions, matched = walk_out_and_back(default, drift_px=SPACING)
    assert tracker.loops is not None and tracker.loops.stats.accepted >= 1
    for c in tracker.closures:  # each closure is the true keyframe -> frame shift (a pure translation)
        assert abs(c.matrix[0, 0] - 1) < 0.01 and abs(c.matrix[1, 1] - 1) < 0.01
    assert count_walk(tracker, motions, matched, align=True) == SEEN == 12
    assert tracker.track_count == SEEN  # the forward pass itself gave no bunch a second id


def test_the_same_walk_without_the_image_counts_wrong(default: TrackerConfig) -> None:
    """The case the test above guards: without loop closures the shift of one spacing changes the count."""
    old = replace(default, loop_closure=False)
    tracker, motions, matched = walk_out_and_back(old, drift_px=SPACING)
    assert count_walk(tracker, motions, matched, align=False) != SEEN


@pytest.mark.slow
def test_no_drift_no_harm(default: TrackerConfig) -> None:
    tracker, motions, matched = walk_out_and_back(default, drift_px=0.0)
    assert count_walk(tracker, motions, matched, align=True) == SEEN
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


def test_a_long_walk_is_solved_on_every_stride_th_frame(monkeypatch: pytest.MonkeyPatch) -> None:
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
    # the interpolated poses are made a block of frames at a time: blocks that cut node spans give the same
    monkeypatch.setattr(importlib.import_module("tracker.posegraph"), "_BLOCK", 7)
    small = align_poses(chained, closures, [(W, H)] * n, max_nodes=300)
    np.testing.assert_array_equal(small.poses, out.poses)


class _CopyingStore:
    """A keyframe store that keeps bytes only (as a file would) and counts its reads."""

    def __init__(self) -> None:
        self.kept: dict[int, tuple[bytes, bytes, bytes, int]] = {}
        self.reads = 0
        self.discarded = 0

    def put(self, data: KeyframeData) -> int:
        handle = len(self.kept) + self.discarded
        self.kept[handle] = (
            data.points.tobytes(),
            data.descriptors.tobytes(),
            data.thumb.tobytes(),
            data.descriptors.shape[1],
        )
        return handle

    def get(self, handle: int) -> KeyframeData:
        self.reads += 1
        points, desc, thumb, width = self.kept[handle]
        return KeyframeData(
            np.frombuffer(points, np.float32).reshape(-1, 2),
            np.frombuffer(desc, np.uint8).reshape(-1, width),
            np.frombuffer(thumb, np.uint8),
        )

    def discard(self, handle: int) -> None:
        del self.kept[handle]
        self.discarded += 1

    def clear(self) -> None:
        self.kept.clear()

    @property
    def nbytes(self) -> int:
        return 0


def test_keyframes_kept_in_another_store_give_the_same_closures(default: TrackerConfig) -> None:
    mine, motions, _ = walk_out_and_back(default, drift_px=SPACING)
    store = _CopyingStore()
    other, _, matched_other = walk_out_and_back(default, drift_px=SPACING, store=store)
    assert mine.loops is not None and other.loops is not None
    assert store.reads == other.loops.stats.proposed > 0  # every registration read its keyframe back
    assert len(store.kept) == other.loops.stats.keyframes > 0
    assert other.loops.keyframe_bytes < mine.loops.keyframe_bytes / 10  # nothing of the images in memory
    assert [(c.keyframe, c.frame) for c in other.closures] == [(c.keyframe, c.frame) for c in mine.closures]
    for a, b in zip(other.closures, mine.closures, strict=True):
        assert np.array_equal(a.matrix, b.matrix)
    assert count_walk(other, motions, matched_other, align=True) == SEEN


def test_the_store_changes_only_before_the_first_keyframe(default: TrackerConfig) -> None:
    tracker, _, _ = walk_out_and_back(default, drift_px=0.0)
    assert tracker.loops is not None
    with pytest.raises(ValueError, match="before the first keyframe"):
        tracker.loops.use_store(MemoryKeyframes())
    closures = list(tracker.closures)
    tracker.loops.release_keyframes()  # the walk is over: the keyframes go, the closures stay
    assert tracker.loops.keyframe_bytes == 0 and tracker.closures == closures
    tracker.loops.use_store(MemoryKeyframes())


def test_capped_keyframes_leave_the_store() -> None:
    store = _CopyingStore()
    loops = LoopCloser(spacing=0.05, max_keyframes=3, store=store)
    rng = np.random.default_rng(1)
    image = np.clip(cv2.GaussianBlur(rng.normal(128, 60, (360, 640)), (0, 0), 1.5), 0, 255).astype(np.uint8)
    for k in range(8):
        loops.advance(_shift(-40.0) if k else np.eye(3), 0.1, (W, H))
        loops.check(lambda: (image, 1.0))
    assert loops.stats.keyframes == 3 and len(store.kept) == 3 and store.discarded > 0
    centres, times = loops._index()  # the arrays follow the list through the drops
    assert times.tolist() == [k.time for k in loops._keyframes]
    assert np.array_equal(centres, np.array([k.centre for k in loops._keyframes]))


def test_motion_estimated_ahead_tracks_and_closes_loops_as_the_tracker_itself(default: TrackerConfig) -> None:
    """The caller may run the tracker's own estimator ahead (another thread): the same tracks, the same
    closures, though loop closing then finds few of the frames' grey images made already."""
    pano, world = scene()
    xs = np.concatenate([np.arange(OUT) * STEP, (OUT - 1 - np.arange(OUT)) * STEP])
    frames = [np.ascontiguousarray(pano[:, int(x) : int(x) + W]) for x in xs]
    mine, ahead = AgriSORT(default), AgriSORT(default)
    estimates = [ahead.estimator.estimate(f) for f in frames]  # all of them first: far ahead
    for k, (x, frame) in enumerate(zip(xs, frames, strict=True)):
        boxes = world - [x, 0, x, 0]
        seen = (boxes[:, 0] >= 0) & (boxes[:, 2] <= W)
        args = (boxes[seen], np.full(int(seen.sum()), 0.9), frame)
        a = mine.update(*args, timestamp=k / 15)
        b = ahead.update(*args, timestamp=k / 15, estimated=estimates[k])
        assert a.motion_source == b.motion_source
        np.testing.assert_array_equal(a.motion.matrix, b.motion.matrix)
        np.testing.assert_array_equal(a.ids, b.ids)
        np.testing.assert_array_equal(a.boxes, b.boxes)
    assert mine.loops is not None and ahead.loops is not None and mine.loops.stats.keyframes > 2
    assert mine.loops.stats.proposed > 0 and mine.loops.stats.accepted == ahead.loops.stats.accepted
    assert [(c.keyframe, c.frame) for c in mine.closures] == [(c.keyframe, c.frame) for c in ahead.closures]
    assert mine.motion_failures == ahead.motion_failures


def test_the_screened_overlaps_are_the_exact_ones_to_rounding() -> None:
    from tracker.closures import SCREEN_SLACK_PX, view_overlap, view_overlaps

    rng = np.random.default_rng(4)
    mats = []
    for _ in range(300):
        m = np.eye(3)
        m[:2, :2] += rng.normal(0, 0.08, (2, 2))
        m[:2, 2] = rng.uniform(-350, 350, 2)
        if rng.random() < 0.3:
            m[2, :2] = rng.normal(0, 2e-5, 2)  # some projective
        mats.append(m)
    mats[:4] = [np.eye(3), _shift(W), _shift(0.0, -H), np.linalg.inv(_shift(3.0)) @ _shift(3.0)]  # on edges
    stacked = np.stack(mats)
    exact = np.array([view_overlap(m, (W, H)) for m in mats])
    assert np.abs(view_overlaps(stacked, (W, H)) - exact).max() <= 0.04 + 1e-9  # to rounding
    bound = view_overlaps(stacked, (W, H), SCREEN_SLACK_PX)
    assert np.all(bound >= exact)  # the screen's bound never gives less than the exact test
    assert np.abs(bound - exact).max() <= 0.04 * 16 + 1e-9  # only grid points on an edge differ
    assert (exact > 0.6).sum() > 20 and (exact < 0.6).sum() > 20  # both sides of the threshold


def test_many_passes_over_one_place_pick_the_keyframe_the_exact_search_picks(monkeypatch) -> None:
    import importlib

    loops_module = importlib.import_module("tracker.loops")
    rng = np.random.default_rng(2)
    loops = LoopCloser()
    loops.advance(np.eye(3), 0.1, (W, H))
    for k in range(400):  # keyframes of many passes over the same 600 px of row, a little off each time
        pose = np.eye(3)
        pose[:2, :2] += rng.normal(0, 0.02, (2, 2))
        pose[:2, 2] = (rng.uniform(-300, 300), rng.normal(0, 20))
        centre = pose[:2, :2] @ [W / 2, H / 2] + pose[:2, 2]
        loops._keep(loops_module._Keyframe(k, 0.01 * k, pose, centre, k, 1.0))
    for k, x in enumerate((-250.0, -40.0, 0.0, 130.0, 290.0, 0.0, 130.0)):  # exactly the frame's: ties
        pose = _shift(x)
        centre = pose[:2, :2] @ [W / 2, H / 2] + pose[:2, 2]
        loops._keep(loops_module._Keyframe(400 + k, 4.0 + 0.01 * k, pose, centre, 400 + k, 1.0))
    loops._time = 100.0  # every keyframe old enough
    for x in (-250.0, -40.0, 0.0, 130.0, 290.0, -111.0, 37.5):
        loops._set_pose(_shift(x))
        screened = loops._candidate()
        with monkeypatch.context() as m:
            m.setattr(loops_module, "SCREEN_ABOVE", 10**9)  # every near keyframe tested exactly
            exact = loops._candidate()
        assert screened is not None and exact is not None
        assert screened[0] is exact[0] and np.array_equal(screened[1], exact[1])


ROW_FRAME_SHAPES = {  # the row frame's shape against the first frame's pixels: any, after a long walk
    "the-first-frame": np.eye(3),
    "squashed-1e4": np.diag([100.0, 0.01, 1.0]),
    "sheared": np.array([[1.0, 40.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
    "shrunk-and-turned": np.array([[0.0, -1e-3, 5e3], [2e-3, 0.0, -7e3], [0.0, 0.0, 1.0]]),
}


@pytest.mark.parametrize("shape", ROW_FRAME_SHAPES.values(), ids=ROW_FRAME_SHAPES.keys())
def test_keyframes_follow_the_views_own_pixels_whatever_the_row_frames_shape(shape: np.ndarray) -> None:
    """A keyframe where the view has moved by ``spacing`` of its own width, and the same old keyframe
    proposed on the way back, however the chained row frame is stretched or sheared (a long walk's
    chained pose drifts far from a similarity)."""
    rng = np.random.default_rng(5)
    image = np.clip(cv2.GaussianBlur(rng.normal(128, 60, (360, 640)), (0, 0), 1.5), 0, 255).astype(np.uint8)
    loops = LoopCloser(min_age_s=1e9)  # keyframes only: no registration (the image is one still)
    steps = [-10.0] * 100 + [10.0] * 100  # 10 px a frame out, then back
    kept, proposed = [], []
    for k, dx in enumerate([0.0, *steps]):
        loops.advance(_shift(dx) if k else np.eye(3), 0.1, (W, H))
        if k == 0:
            loops._set_pose(shape.copy())
        before = loops.stats.keyframes
        loops.check(lambda: (image, 1.0))
        if loops.stats.keyframes > before:
            kept.append(k)
        if k in (150, 190):
            loops.min_age_s = 2.0
            candidate = loops._candidate()
            proposed.append(None if candidate is None else candidate[0].frame)
            loops.min_age_s = 1e9
    assert kept[:4] == [0, 22, 44, 66]  # 0.33 of 640 px: a keyframe every 22 frames of 10 px
    assert kept[-1] <= 100  # none on the way back: the view is where keyframes are
    assert proposed == [44, 0]  # the old keyframe nearest the view (150: 50 frames back out -> x 500)
