"""Tests for tracker.AgriSORT's track life cycle, fed boxes directly with known camera motion."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import tracker
from tracker import AgriSORT, TrackerConfig, Tracks

SIZE = (640, 480)
EMPTY = np.zeros((0, 4))
NO_SCORES = np.zeros(0)
PRESET_NAMES = ["paper", "default"]
# a score that confirms in both presets at min_hits without the default preset's instant confirmation
SCORE = 0.7


def translation(tx: float, ty: float = 0.0) -> np.ndarray:
    return np.array([[1.0, 0.0, tx], [0.0, 1.0, ty], [0.0, 0.0, 1.0]])


def shifted(box: np.ndarray, tx: float, ty: float = 0.0) -> np.ndarray:
    return box + np.array([tx, ty, tx, ty])


def visible_fraction(box: np.ndarray, size: tuple[int, int] = SIZE) -> float:
    w, h = size
    cw = max(0.0, min(box[2], w) - max(box[0], 0.0))
    ch = max(0.0, min(box[3], h) - max(box[1], 0.0))
    return cw * ch / ((box[2] - box[0]) * (box[3] - box[1]))


def make(preset: str, **overrides: object) -> AgriSORT:
    return AgriSORT(TrackerConfig.preset(preset, **overrides))  # type: ignore[arg-type]


def step(
    trk: AgriSORT,
    boxes: np.ndarray | list[list[float]],
    scores: np.ndarray | list[float] | float | None = None,
    motion: np.ndarray | None = None,
    **kw: object,
) -> Tracks:
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if scores is None:
        s = np.full(len(b), SCORE)
    else:
        s = np.broadcast_to(np.asarray(scores, dtype=np.float64), (len(b),)).copy()
    return trk.update(b, s, motion=np.eye(3) if motion is None else motion, image_size=SIZE, **kw)  # type: ignore[arg-type]


def confirm(trk: AgriSORT, boxes: np.ndarray, scores: float = SCORE) -> Tracks:
    """Feed the same boxes until they are all confirmed; returns the first frame reporting them all."""
    for _ in range(trk.config.min_hits + 1):
        out = step(trk, boxes, scores)
        if len(out) == len(boxes):
            return out
    raise AssertionError("boxes were not confirmed within min_hits frames")


BOX = np.array([300.0, 200.0, 360.0, 260.0])


# ----------------------------------------------------------------------------- IDs


@pytest.mark.parametrize("preset", PRESET_NAMES, ids=PRESET_NAMES)
def test_ids_start_at_one_per_instance(preset: str) -> None:
    a, b = make(preset), make(preset)
    boxes_a = np.array([BOX, shifted(BOX, 150)])
    boxes_b = np.array([shifted(BOX, -200)])
    # interleave the two trackers frame by frame
    for _ in range(a.config.min_hits):
        out_a = step(a, boxes_a)
        out_b = step(b, boxes_b)
    assert sorted(out_a.ids.tolist()) == [1, 2]
    assert out_b.ids.tolist() == [1]
    assert a.track_count == 2
    assert b.track_count == 1


@pytest.mark.parametrize("preset", PRESET_NAMES, ids=PRESET_NAMES)
def test_reset_restarts_ids_and_frame_index(preset: str) -> None:
    trk = make(preset)
    out = confirm(trk, np.array([BOX, shifted(BOX, 100)]))
    assert sorted(out.ids.tolist()) == [1, 2]
    trk.reset()
    assert trk.track_count == 0
    first = step(trk, [shifted(BOX, -100, 50)])
    assert first.frame_index == 0
    assert len(first) == 0  # the old tracks are forgotten
    out = confirm(trk, np.array([shifted(BOX, -100, 50)]))
    assert out.ids.tolist() == [1]


@pytest.mark.parametrize("preset", PRESET_NAMES, ids=PRESET_NAMES)
def test_ids_are_unique_and_increasing_in_order_of_creation(preset: str) -> None:
    trk = make(preset)
    boxes = np.array([shifted(BOX, 90.0 * k - 270.0) for k in range(6)])
    out = confirm(trk, boxes)
    assert sorted(out.ids.tolist()) == list(range(1, 7))
    # same creation frame: IDs follow the detections' order; reported sorted by ID
    np.testing.assert_array_equal(out.ids, np.arange(1, 7))
    np.testing.assert_array_equal(out.det_index, np.arange(6))


def test_frame_index_counts_updates() -> None:
    trk = make("paper")
    for k in range(5):
        assert step(trk, EMPTY).frame_index == k


# ----------------------------------------------------------------------------- confirmation


@pytest.mark.parametrize("min_hits", [1, 2, 3, 5], ids=lambda n: f"min_hits={n}")
@pytest.mark.parametrize("preset", PRESET_NAMES, ids=PRESET_NAMES)
def test_reported_only_after_min_hits(preset: str, min_hits: int) -> None:
    trk = make(preset, min_hits=min_hits)
    for k in range(min_hits + 2):
        out = step(trk, [BOX])
        if k < min_hits - 1:
            assert len(out) == 0, f"reported after {k + 1} of {min_hits} matches"
        else:
            assert out.ids.tolist() == [1]
            assert not out.coasting[0]
            assert out.det_index.tolist() == [0]


def test_paper_tentative_track_dies_on_its_first_miss() -> None:
    trk = make("paper")  # min_hits 3, tentative_max_misses 0
    step(trk, [BOX])
    step(trk, [BOX])
    step(trk, EMPTY)
    # the count starts over: two more matches are not enough
    step(trk, [BOX])
    assert len(step(trk, [BOX])) == 0
    assert step(trk, [BOX]).ids.tolist() == [1]


def test_default_instant_score_confirms_at_once_and_confirm_score_blocks_weak_tracks() -> None:
    cfg = TrackerConfig.preset("default")
    trk = AgriSORT(cfg)
    strong, weak = BOX, shifted(BOX, 200)
    out = step(trk, [strong, weak], [cfg.instant_score, (cfg.high_score + cfg.confirm_score) / 2 - 0.01])
    assert out.ids.tolist() == [1]
    assert out.det_index.tolist() == [0]
    for _ in range(5):
        out = step(trk, [strong, weak], [cfg.instant_score, cfg.high_score])
    # the weak one is matched every frame but its mean score stays below confirm_score
    assert out.ids.tolist() == [1]
    assert trk.track_count == 1


def test_more_detections_than_tracks_all_start_tentative_tracks() -> None:
    trk = make("paper")
    two = np.array([BOX, shifted(BOX, 150)])
    five = np.array([shifted(BOX, -250), two[0], shifted(BOX, 0, 150), two[1], shifted(BOX, -150, -150)])
    step(trk, two)
    for _ in range(trk.config.min_hits - 1):
        out = step(trk, five)
    # the two older tracks are confirmed first
    assert sorted(out.det_index.tolist()) == [1, 3]
    assert trk.track_count == 2
    out = step(trk, five)
    assert trk.track_count == 5
    assert sorted(out.det_index.tolist()) == [0, 1, 2, 3, 4]
    np.testing.assert_allclose(out.boxes, five[out.det_index], atol=1e-6)


@pytest.mark.parametrize("preset", PRESET_NAMES, ids=PRESET_NAMES)
def test_det_index_skips_filtered_detections(preset: str) -> None:
    trk = make(preset, min_score=0.5)
    good = np.array([BOX, shifted(BOX, 150, 100)])
    low = np.array([shifted(BOX, -200, -100), shifted(BOX, 0, 150)])
    rng = np.random.default_rng(5)
    for _ in range(trk.config.min_hits + 3):
        # low-score and zero-area detections come first, and the order changes every frame
        boxes = np.concatenate([low, [[10.0, 10.0, 10.0, 50.0]], good])
        scores = np.array([0.2, 0.1, 0.9, SCORE, SCORE])
        perm = np.concatenate([[0, 1, 2], 3 + rng.permutation(2)])
        out = step(trk, boxes[perm], scores[perm])
    assert len(out) == 2
    for row, d in enumerate(out.det_index):
        # an index into the whole input, past the three filtered detections
        assert d >= 3
        np.testing.assert_allclose(out.boxes[row], boxes[perm][d], atol=1e-6)
    assert sorted(out.det_index.tolist()) == [3, 4]
    assert trk.track_count == 2


# ----------------------------------------------------------------------------- camera motion


@pytest.mark.parametrize("preset", PRESET_NAMES, ids=PRESET_NAMES)
def test_static_object_keeps_id_under_known_translation(preset: str) -> None:
    trk = make(preset)
    box = BOX.copy()
    confirm(trk, box[None])
    tx, ty = 45.0, -12.0  # far more than the box overlaps: IoU with the old place is small
    for _ in range(4):
        box = shifted(box, tx, ty)
        out = step(trk, [box], motion=translation(tx, ty))
        assert out.ids.tolist() == [1]
        assert out.motion_source == "given"
        assert not out.coasting[0]
        np.testing.assert_allclose(out.boxes[0], box, atol=1e-6)
    assert trk.track_count == 1


@pytest.mark.parametrize("use_motion", [True, False], ids=["motion-given", "identity-motion"])
@pytest.mark.parametrize("preset", PRESET_NAMES, ids=PRESET_NAMES)
def test_one_large_camera_jump_needs_the_motion(preset: str, use_motion: bool) -> None:
    trk = make(preset)
    confirm(trk, BOX[None])
    tx = 45.0  # IoU of the box with its old place: 15 * 60 / (2 * 3600 - 15 * 60) = 0.14, below both gates
    box = shifted(BOX, tx)
    jump = step(trk, [box], motion=translation(tx) if use_motion else np.eye(3))
    matched: list[int] = []
    for _ in range(trk.config.min_hits + 1):
        out = step(trk, [box])
        matched.extend(out.ids[~out.coasting].tolist())
    if use_motion:
        assert jump.ids.tolist() == [1]
        assert not jump.coasting[0]
        assert set(matched) == {1}
        assert trk.track_count == 1
    else:
        # the old track coasts in place, the detection starts a track that gets a new ID
        assert jump.ids.tolist() == [1]
        assert jump.coasting.tolist() == [True]
        assert set(matched) == {2}
        assert trk.track_count == 2


def zoom_about(s: float, cx: float = SIZE[0] / 2, cy: float = SIZE[1] / 2) -> np.ndarray:
    return translation(cx, cy) @ np.diag([s, s, 1.0]) @ translation(-cx, -cy)


@pytest.mark.parametrize("preset", PRESET_NAMES, ids=PRESET_NAMES)
def test_coasting_under_zoom_scales_size_only_with_predict_size(preset: str) -> None:
    trk = make(preset)
    box = np.array([400.0, 300.0, 460.0, 360.0])
    confirm(trk, box[None])
    s, k = 1.05, 3
    centre = (box[:2] + box[2:]) / 2
    image_centre = np.array(SIZE) / 2
    for _ in range(k):
        out = step(trk, EMPTY, motion=zoom_about(s))
    expected_centre = (centre - image_centre) * s**k + image_centre
    half = (box[2:] - box[:2]) / 2 * (s**k if trk.config.predict_size else 1.0)
    assert out.coasting.tolist() == [True]
    np.testing.assert_allclose(out.boxes[0], np.r_[expected_centre - half, expected_centre + half], atol=1e-6)


@pytest.mark.parametrize("refine", [True, False], ids=["refine", "no-refine"])
def test_refine_motion_corrects_coasting_tracks_with_the_matched_residual(refine: bool) -> None:
    trk = make("default", refine_motion=refine)
    boxes = np.array([[50, 50, 110, 110], [300, 50, 360, 110], [50, 300, 110, 360], [300, 300, 360, 360.0]])
    confirm(trk, boxes)
    true_tx, given_tx = 20.0, 15.0  # the given motion is 5 px short
    moved = shifted(boxes, true_tx)
    out = step(trk, moved[:3], motion=translation(given_tx))
    assert out.ids.tolist() == [1, 2, 3, 4]
    assert out.coasting.tolist() == [False, False, False, True]
    # three reliable matches measure the 5 px residual; the coasting track gets it too
    expected = shifted(boxes[3], true_tx if refine else given_tx)
    np.testing.assert_allclose(out.boxes[3], expected, atol=1e-6)


@pytest.mark.parametrize("preset", PRESET_NAMES, ids=PRESET_NAMES)
def test_low_score_detection_keeps_a_confirmed_track(preset: str) -> None:
    trk = make(preset)
    confirm(trk, BOX[None])
    far = shifted(BOX, -250.0)
    out = step(trk, [far, BOX], [0.9, 0.3])
    assert 1 in out.ids.tolist()
    i = out.ids.tolist().index(1)
    assert not out.coasting[i]
    assert out.det_index[i] == 1
    assert out.scores[i] == pytest.approx(0.3)


def test_motion_as_2x3_matrix_is_accepted() -> None:
    trk = make("paper")
    confirm(trk, BOX[None])
    out = step(trk, [shifted(BOX, 40)], motion=translation(40)[:2])
    assert out.ids.tolist() == [1]
    np.testing.assert_allclose(out.motion.matrix, translation(40))


# ----------------------------------------------------------------------------- coasting


@pytest.mark.parametrize("preset", PRESET_NAMES, ids=PRESET_NAMES)
def test_coasting_follows_motion_for_max_coast_s(preset: str) -> None:
    trk = make(preset)
    cfg = trk.config
    confirm(trk, BOX[None])
    tx, ty = 2.0, 1.0
    expected = BOX.copy()
    reported = 0
    frames = round(cfg.max_coast_s * cfg.fps)
    for _ in range(frames + 10):
        expected = shifted(expected, tx, ty)
        out = step(trk, EMPTY, motion=translation(tx, ty))
        if len(out) == 0:
            break
        reported += 1
        assert out.ids.tolist() == [1]
        assert out.coasting.tolist() == [True]
        assert out.det_index.tolist() == [-1]
        assert out.scores[0] == pytest.approx(SCORE)
        np.testing.assert_allclose(out.boxes[0], expected, atol=1e-6)
    # about max_coast_s seconds (one frame of slack for the floating-point sum of dt)
    assert frames - 1 <= reported <= frames
    for _ in range(5):
        assert len(step(trk, EMPTY, motion=translation(tx, ty))) == 0


COAST_FRAMES = [
    pytest.param("paper", 30, 1.0, id="paper-30fps-1s"),
    pytest.param("paper", 10, 1.0, id="paper-10fps-1s"),
    pytest.param("default", 30, 2.0, id="default-30fps-2s"),
    pytest.param("paper", 25, 1.0, id="paper-25fps-1s"),
]


@pytest.mark.parametrize(("preset", "fps", "coast_s"), COAST_FRAMES)
def test_coasting_lasts_exactly_max_coast_s_times_fps_frames(preset: str, fps: float, coast_s: float) -> None:
    trk = make(preset, fps=fps, max_coast_s=coast_s, min_hits=1)
    step(trk, [BOX], 0.9)
    reported = 0
    while len(step(trk, EMPTY)) and reported < 1000:
        reported += 1
    assert reported == round(coast_s * fps)


@pytest.mark.parametrize("preset", PRESET_NAMES, ids=PRESET_NAMES)
def test_coasting_box_leaving_the_image_is_not_reported(preset: str) -> None:
    trk = make(preset)
    cfg = trk.config
    box = np.array([40.0, 200.0, 100.0, 260.0])
    confirm(trk, box[None])
    tx = -8.0
    seen_hidden = False
    for _ in range(15):
        box = shifted(box, tx)
        out = step(trk, EMPTY, motion=translation(tx))
        vis = visible_fraction(box)
        if vis >= cfg.min_visible:
            assert out.ids.tolist() == [1], f"visible fraction {vis:.2f} but not reported"
            assert out.coasting.tolist() == [True]
            # reported boxes are clipped to the image
            np.testing.assert_allclose(out.boxes[0], np.clip(box, 0, [*SIZE, *SIZE]), atol=1e-6)
        else:
            seen_hidden = True
            assert len(out) == 0, f"visible fraction {vis:.2f} but reported"
    assert seen_hidden


def test_matched_boxes_are_clipped_to_the_image() -> None:
    trk = make("paper")
    box = np.array([-20.0, 400.0, 40.0, 500.0])  # partly outside on the left and bottom
    out = confirm(trk, box[None])
    np.testing.assert_allclose(out.boxes[0], [0.0, 400.0, 40.0, 480.0])


# ----------------------------------------------------------------------------- empty input


@pytest.mark.parametrize("preset", PRESET_NAMES, ids=PRESET_NAMES)
def test_first_frame_without_detections(preset: str) -> None:
    out = step(make(preset), EMPTY, NO_SCORES)
    assert len(out) == 0
    assert out.ids.shape == (0,)
    assert out.boxes.shape == (0, 4)
    assert out.det_index.shape == (0,)


@pytest.mark.parametrize("preset", PRESET_NAMES, ids=PRESET_NAMES)
def test_many_frames_without_frame_or_detections(preset: str) -> None:
    trk = make(preset)
    for k in range(200):
        out = trk.update(EMPTY, NO_SCORES)
        assert len(out) == 0
        assert out.frame_index == k
        assert out.motion_source == "none"
    # a detection after all that still starts a track
    assert len(confirm(trk, BOX[None])) == 1


def test_empty_lists_are_accepted() -> None:
    out = make("paper").update(np.array([]), np.array([]))
    assert len(out) == 0


# ----------------------------------------------------------------------------- world memory


def leave_and_return(preset: str, away_frames: int) -> tuple[int, list[int], AgriSORT]:
    """A bunch leaves the image on the left, the camera waits, then comes back."""
    trk = make(preset)
    box = np.array([100.0, 200.0, 160.0, 260.0])
    first = confirm(trk, box[None]).ids.tolist()
    assert first == [1]
    ids_back: list[int] = []
    steps = [-20.0] * 12 + [0.0] * away_frames + [20.0] * 12
    for k, tx in enumerate(steps):
        box = shifted(box, tx)
        det = box[None] if visible_fraction(box) >= 0.5 else EMPTY
        out = step(trk, det, motion=translation(tx))
        if k >= 12 + away_frames and len(det):
            ids_back.extend(out.ids.tolist())
    # it is back where it started
    np.testing.assert_allclose(box, [100.0, 200.0, 160.0, 260.0])
    return first[0], ids_back, trk


def test_world_memory_refinds_a_bunch_after_the_camera_returns() -> None:
    cfg = TrackerConfig.preset("default")
    away = round(cfg.max_coast_s * cfg.fps) + 30  # longer than coasting: only memory can re-find it
    first, ids_back, trk = leave_and_return("default", away)
    assert ids_back
    assert set(ids_back) == {first}
    assert trk.track_count == 1


def test_paper_preset_has_no_memory_and_gives_a_new_id() -> None:
    cfg = TrackerConfig.preset("paper")
    away = round(cfg.max_coast_s * cfg.fps) + 30
    first, ids_back, trk = leave_and_return("paper", away)
    assert ids_back
    assert first not in ids_back
    assert trk.track_count == 2


def test_world_memory_forgets_after_memory_s() -> None:
    trk = make("default", memory_s=1.0)
    box = np.array([100.0, 200.0, 160.0, 260.0])
    confirm(trk, box[None])
    steps = [-20.0] * 12 + [0.0] * 45 + [20.0] * 12  # away for more than a second
    seen: set[int] = set()
    for tx in steps:
        box = shifted(box, tx)
        det = box[None] if visible_fraction(box) >= 0.5 else EMPTY
        seen.update(step(trk, det, motion=translation(tx)).ids.tolist())
    assert 2 in seen
    assert trk.track_count == 2


# ----------------------------------------------------------------------------- backfill


@pytest.mark.parametrize("min_hits", [2, 4], ids=lambda n: f"min_hits={n}")
def test_backfill_reports_tentative_boxes_on_confirmation(min_hits: int) -> None:
    trk = make("default", min_hits=min_hits)
    other = np.array([500.0, 50.0, 560.0, 110.0])
    box = BOX.copy()
    history = []
    for k in range(min_hits):
        tx = 5.0 * (k > 0)
        box = shifted(box, tx)
        history.append(box.copy())
        # an unrelated detection appears from frame 1 on and is confirmed one frame later
        dets = [box] if k == 0 else [other, box]
        out = step(trk, dets, motion=translation(tx))
        if k < min_hits - 1:
            assert 1 not in out.ids.tolist()
            assert all(b.track_id != 1 for b in out.backfill)
    assert 1 in out.ids.tolist()
    mine = [b for b in out.backfill if b.track_id == 1]
    assert [b.frame_index for b in mine] == list(range(min_hits - 1))
    for b in mine:
        np.testing.assert_allclose(b.box, history[b.frame_index], atol=1e-6)
        assert b.score == pytest.approx(SCORE)
    # the confirming frame itself is reported normally, not backfilled
    i = out.ids.tolist().index(1)
    np.testing.assert_allclose(out.boxes[i], history[-1], atol=1e-6)
    # backfill is given once
    later = step(trk, [other, shifted(box, 0.0)], motion=np.eye(3))
    assert all(b.track_id != 1 for b in later.backfill)


def test_paper_preset_gives_no_backfill() -> None:
    trk = make("paper")
    outs = [step(trk, [BOX]) for _ in range(trk.config.min_hits + 1)]
    assert all(not o.backfill for o in outs)


# ----------------------------------------------------------------------------- time steps


def coasting_covariances(stamps: list[float], fps: float = 30.0) -> list[np.ndarray]:
    """P of one confirmed track, coasting, after each stamp."""
    trk = make("paper", min_hits=1, fps=fps, max_coast_s=10.0)
    step(trk, [BOX], 0.9, timestamp=stamps[0])
    ps = [trk._kf.p[0].copy()]
    for t in stamps[1:]:
        step(trk, EMPTY, timestamp=t)
        assert len(trk._kf) == 1
        ps.append(trk._kf.p[0].copy())
    return ps


@pytest.mark.parametrize("rate", [10.0, 30.0], ids=["10fps", "30fps"])
def test_q_follows_timestamps(rate: float) -> None:
    cfg = TrackerConfig.preset("paper")
    stamps = [100.0 + k / rate for k in range(6)]
    ps = coasting_covariances(stamps)
    for k in range(1, len(ps)):
        growth = ps[k] - ps[k - 1]
        dt = stamps[k] - stamps[k - 1]
        np.testing.assert_allclose(growth, np.eye(4) * cfg.sigma_q**2 * dt, rtol=1e-9, atol=1e-15)


def test_ten_fps_grows_covariance_three_times_faster_than_thirty() -> None:
    p10 = coasting_covariances([k / 10 for k in range(4)])
    p30 = coasting_covariances([k / 30 for k in range(4)])
    g10 = np.diag(p10[-1] - p10[0])
    g30 = np.diag(p30[-1] - p30[0])
    np.testing.assert_allclose(g10 / g30, 3.0, rtol=1e-9)


def test_dropped_frame_counts_the_real_gap() -> None:
    cfg = TrackerConfig.preset("paper")
    stamps = [0.0, 1 / 30, 2 / 30, 4 / 30, 5 / 30]  # the frame at 3/30 was dropped
    ps = coasting_covariances(stamps)
    q = cfg.sigma_q**2 / 30
    np.testing.assert_allclose(np.diag(ps[3] - ps[2]), 2 * q, rtol=1e-9)
    np.testing.assert_allclose(np.diag(ps[4] - ps[3]), q, rtol=1e-9)


def test_repeated_or_backwards_stamp_falls_back_to_fps() -> None:
    cfg = TrackerConfig.preset("paper", fps=20.0)
    ps = coasting_covariances([1.0, 1.0, 0.5], fps=20.0)
    q = cfg.sigma_q**2 / 20.0
    np.testing.assert_allclose(np.diag(ps[1] - ps[0]), q, rtol=1e-9)
    np.testing.assert_allclose(np.diag(ps[2] - ps[1]), q, rtol=1e-9)


@pytest.mark.parametrize("rate", [10.0, 30.0], ids=["10fps", "30fps"])
def test_coasting_time_is_measured_in_seconds_of_stamps(rate: float) -> None:
    # config fps stays 30: only the stamps say the recording is at 10 frames/s
    trk = make("paper", fps=30.0, min_hits=1)
    step(trk, [BOX], 0.9, timestamp=0.0)
    reported = 0
    for k in range(1, 100):
        if not len(step(trk, EMPTY, timestamp=k / rate)):
            break
        reported += 1
    expected = round(trk.config.max_coast_s * rate)
    assert expected - 1 <= reported <= expected


def test_dropped_frames_shorten_coasting_in_frames() -> None:
    trk = make("paper", min_hits=1)
    step(trk, [BOX], 0.9, timestamp=0.0)
    reported = 0
    # every other frame is missing: 15 updates span the second of coasting
    for k in range(1, 100):
        if not len(step(trk, EMPTY, timestamp=2 * k / 30)):
            break
        reported += 1
    assert 14 <= reported <= 15


# ----------------------------------------------------------------------------- frames


def texture(seed: int = 11, w: int = 640, h: int = 480) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.integers(0, 256, (h, w, 3), dtype=np.uint8), (0, 0), 2)
    for _ in range(80):
        x, y = (int(v) for v in rng.integers(0, (w, h)))
        cv2.rectangle(
            img,
            (x, y),
            (x + int(rng.integers(8, 50)), y + int(rng.integers(8, 50))),
            tuple(int(c) for c in rng.integers(0, 256, 3)),
            -1,
        )
    return img


def test_tracker_estimates_motion_from_frames() -> None:
    trk = make("paper")
    img = texture()
    h, w = img.shape[:2]
    box = BOX.copy()
    offset = 0.0
    ids: list[int] = []
    sources: list[str] = []
    for k in range(8):
        tx = 0.0 if k < 3 else 40.0
        offset += tx
        box = shifted(box, tx)
        frame = cv2.warpAffine(img, translation(offset)[:2], (w, h), borderMode=cv2.BORDER_REFLECT)
        out = trk.update(box[None], np.array([SCORE]), frame)
        sources.append(out.motion_source)
        if k >= 3:
            ids.extend(out.ids.tolist())
    assert sources[0] == "fallback-identity"
    assert set(sources[1:]) == {"estimate"}
    assert set(ids) == {1}
    np.testing.assert_allclose(out.motion.matrix[:2, 2], [40.0, 0.0], atol=0.5)


@pytest.mark.parametrize(
    ("fallback", "source"),
    [("identity", "fallback-identity"), ("last", "fallback-last")],
    ids=["identity", "last"],
)
def test_failed_estimate_uses_the_fallback(fallback: str, source: str) -> None:
    trk = make("paper", cmc_fallback=fallback)
    img = texture()
    h, w = img.shape[:2]
    trk.update(EMPTY, NO_SCORES, img)
    good = trk.update(EMPTY, NO_SCORES, cv2.warpAffine(img, translation(10.0)[:2], (w, h)))
    assert good.motion_source == "estimate"
    bad = trk.update(EMPTY, NO_SCORES, np.full_like(img, 128))
    assert bad.motion_source == source
    assert not bad.motion.ok
    assert trk.motion_failures == 1
    expected = good.motion.matrix if fallback == "last" else np.eye(3)
    np.testing.assert_allclose(bad.motion.matrix, expected)


# ----------------------------------------------------------------------------- bad input

BAD_INPUTS = {
    "boxes-3x5": (np.zeros((3, 5)), np.zeros(3)),
    "boxes-1d": (np.array([1.0, 2.0, 3.0, 4.0]), np.zeros(1)),
    "boxes-3d": (np.zeros((2, 4, 1)), np.zeros(2)),
    "nan-box": (np.array([[1.0, 2.0, np.nan, 4.0]]), np.array([0.9])),
    "inf-box": (np.array([[1.0, 2.0, np.inf, 4.0]]), np.array([0.9])),
    "nan-score": (np.array([[1.0, 2.0, 3.0, 4.0]]), np.array([np.nan])),
    "too-few-scores": (np.zeros((3, 4)), np.zeros(2)),
    "too-many-scores": (np.zeros((1, 4)), np.zeros(2)),
    "scores-without-boxes": (EMPTY, np.zeros(1)),
}


@pytest.mark.parametrize("name", list(BAD_INPUTS), ids=list(BAD_INPUTS))
def test_bad_detections_raise_input_error(name: str) -> None:
    boxes, scores = BAD_INPUTS[name]
    with pytest.raises(tracker.InputError):
        make("paper").update(boxes, scores)


@pytest.mark.parametrize(
    "motion",
    [np.eye(2), np.zeros((3, 4)), np.full((3, 3), np.nan), np.eye(3).ravel()],
    ids=["2x2", "3x4", "nan", "flat"],
)
def test_bad_motion_raises_input_error(motion: np.ndarray) -> None:
    with pytest.raises(tracker.InputError):
        make("paper").update(EMPTY, NO_SCORES, motion=motion)


@pytest.mark.parametrize(
    "frame",
    [np.zeros((48, 64, 3), np.float32), np.zeros((48, 64, 2), np.uint8)],
    ids=["float32", "two-channels"],
)
def test_bad_frame_raises_input_error(frame: np.ndarray) -> None:
    with pytest.raises(tracker.InputError):
        make("paper").update(EMPTY, NO_SCORES, frame)


@pytest.mark.parametrize("frame", [[[0, 0], [0, 0]], np.zeros(64, np.uint8)], ids=["list", "one-dim"])
def test_frame_without_two_dimensions_raises_input_error(frame: object) -> None:
    with pytest.raises(tracker.InputError):
        make("paper").update(EMPTY, NO_SCORES, frame)  # type: ignore[arg-type]


def test_bad_input_leaves_the_tracker_usable() -> None:
    trk = make("paper")
    confirm(trk, BOX[None])
    with pytest.raises(tracker.InputError):
        trk.update(np.zeros((1, 5)), np.zeros(1))
    out = step(trk, [BOX])
    assert out.ids.tolist() == [1]
    assert out.frame_index == trk.config.min_hits


# ----------------------------------------------------------------------------- configuration


def test_unknown_preset_raises_config_error() -> None:
    with pytest.raises(tracker.ConfigError, match="bogus"):
        TrackerConfig.preset("bogus")


@pytest.mark.parametrize("preset", PRESET_NAMES, ids=PRESET_NAMES)
def test_unknown_override_raises_config_error(preset: str) -> None:
    with pytest.raises(tracker.ConfigError, match="not_an_option"):
        TrackerConfig.preset(preset, not_an_option=1)


@pytest.mark.parametrize(
    "overrides",
    [
        {"fps": 0.0},
        {"cmc": "sift"},
        {"cmc_fallback": "previous"},
        {"iou_threshold": 0.0},
        {"min_visible": 1.5},
        {"min_hits": 0},
        {"tentative_max_misses": -1},
        {"max_coast_s": -1.0},
    ],
    ids=[
        "zero-fps",
        "bad-cmc",
        "bad-fallback",
        "zero-iou",
        "visible-above-1",
        "zero-hits",
        "negative-misses",
        "negative-coast",
    ],
)
def test_bad_option_values_raise_config_error(overrides: dict[str, object]) -> None:
    with pytest.raises(tracker.ConfigError):
        TrackerConfig.preset("default", **overrides)  # type: ignore[arg-type]


def test_presets_differ_as_documented() -> None:
    paper, default = TrackerConfig.preset("paper"), TrackerConfig.preset("default")
    assert paper.cmc_fallback == "identity"
    assert not paper.world_memory and not paper.backfill and not paper.predict_size
    assert default.world_memory and default.backfill
    assert paper.sigma_q == 0.05 and paper.sigma_r == 0.00625
    assert TrackerConfig.preset("paper", min_hits=7).min_hits == 7
