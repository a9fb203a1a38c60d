"""Tests for tracker.association: IoU, box conversions and the gated Hungarian assignment."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from tracker import assign, iou_matrix, xywh_to_xyxy, xyxy_to_cxcywh


def box(x: float, y: float, w: float, h: float) -> list[float]:
    """An [x1, y1, x2, y2] box from its top-left corner and size."""
    return [x, y, x + w, y + h]


def pairs(result_rows: np.ndarray, result_cols: np.ndarray) -> set[tuple[int, int]]:
    return {(int(r), int(c)) for r, c in zip(result_rows, result_cols, strict=True)}


# ----------------------------------------------------------------------------- iou_matrix

IOU_CASES = [
    # (a, b, expected IoU) worked out by hand
    (box(0, 0, 10, 10), box(0, 0, 10, 10), 1.0),
    (box(0, 0, 10, 10), box(5, 0, 10, 10), 50 / 150),
    (box(0, 0, 10, 10), box(5, 5, 10, 10), 25 / 175),
    (box(0, 0, 10, 10), box(2, 2, 5, 5), 25 / 100),
    (box(0, 0, 10, 10), box(10, 0, 10, 10), 0.0),
    (box(0, 0, 10, 10), box(20, 20, 5, 5), 0.0),
    (box(0, 0, 4, 10), box(0, 0, 10, 4), 16 / (40 + 40 - 16)),
    (box(0.5, 0.5, 1.0, 1.0), box(1.0, 1.0, 1.0, 1.0), 0.25 / 1.75),
    (box(3, 3, 0, 0), box(0, 0, 10, 10), 0.0),
    (box(3, 3, 0, 5), box(0, 0, 10, 10), 0.0),
    (box(3, 3, 0, 0), box(3, 3, 0, 0), 0.0),
    ([5, 5, 0, 0], box(0, 0, 10, 10), 0.0),
]
IOU_IDS = [
    "identical",
    "half-shift-x",
    "diagonal-shift",
    "contained",
    "touching-edge",
    "disjoint",
    "cross-shaped",
    "fractional",
    "zero-area-point-inside",
    "zero-width-line-inside",
    "both-zero-area",
    "inverted-box",
]


@pytest.mark.parametrize(("a", "b", "expected"), IOU_CASES, ids=IOU_IDS)
def test_iou_hand_computed(a: list[float], b: list[float], expected: float) -> None:
    m = iou_matrix(np.array([a]), np.array([b]))
    assert m.shape == (1, 1)
    assert m[0, 0] == pytest.approx(expected, abs=1e-12)
    # IoU is symmetric
    assert iou_matrix(np.array([b]), np.array([a]))[0, 0] == pytest.approx(expected, abs=1e-12)


def test_iou_matrix_shape_and_entries() -> None:
    a = np.array([a_ for a_, _, _ in IOU_CASES])
    b = np.array([b_ for _, b_, _ in IOU_CASES])
    m = iou_matrix(a, b)
    assert m.shape == (len(a), len(b))
    np.testing.assert_allclose(np.diag(m), [e for _, _, e in IOU_CASES], atol=1e-12)
    assert np.all(np.isfinite(m))
    assert np.all((m >= 0) & (m <= 1))


@pytest.mark.parametrize(("n", "m"), [(0, 0), (0, 3), (4, 0)], ids=["both-empty", "no-a", "no-b"])
def test_iou_matrix_empty(n: int, m: int) -> None:
    out = iou_matrix(np.zeros((n, 4)), np.zeros((m, 4)))
    assert out.shape == (n, m)


def test_iou_is_scale_invariant() -> None:
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 100, (6, 2))
    wh = rng.uniform(5, 50, (6, 2))
    boxes = np.concatenate([xy, xy + wh], axis=1)
    others = boxes + rng.uniform(-10, 10, boxes.shape)
    np.testing.assert_allclose(iou_matrix(boxes * 3.7, others * 3.7), iou_matrix(boxes, others), atol=1e-12)


# ----------------------------------------------------------------------------- conversions


def test_xywh_to_xyxy_hand_computed() -> None:
    out = xywh_to_xyxy(np.array([[10.0, 20.0, 30.0, 40.0], [0.5, 1.5, 2.25, 3.0]]))
    np.testing.assert_allclose(out, [[10, 20, 40, 60], [0.5, 1.5, 2.75, 4.5]])


def test_xyxy_to_cxcywh_hand_computed() -> None:
    out = xyxy_to_cxcywh(np.array([[10.0, 20.0, 40.0, 60.0], [0.0, 0.0, 1.0, 3.0]]))
    np.testing.assert_allclose(out, [[25, 40, 30, 40], [0.5, 1.5, 1.0, 3.0]])


def test_conversions_round_trip() -> None:
    rng = np.random.default_rng(1)
    xywh = np.concatenate([rng.uniform(-50, 1000, (20, 2)), rng.uniform(0.5, 300, (20, 2))], axis=1)
    xyxy = xywh_to_xyxy(xywh)
    cxcywh = xyxy_to_cxcywh(xyxy)
    # width and height survive, and the centre is the top-left corner plus half the size
    np.testing.assert_allclose(cxcywh[:, 2:], xywh[:, 2:], rtol=1e-12)
    np.testing.assert_allclose(cxcywh[:, :2], xywh[:, :2] + xywh[:, 2:] / 2, rtol=1e-12)
    # and back to xyxy from the centre form
    back = np.concatenate([cxcywh[:, :2] - cxcywh[:, 2:] / 2, cxcywh[:, :2] + cxcywh[:, 2:] / 2], axis=1)
    np.testing.assert_allclose(back, xyxy, rtol=1e-12, atol=1e-9)


def test_conversions_accept_a_single_flat_box_and_empty_input() -> None:
    assert xywh_to_xyxy(np.array([1.0, 2.0, 3.0, 4.0])).shape == (1, 4)
    assert xyxy_to_cxcywh(np.array([1.0, 2.0, 3.0, 4.0])).shape == (1, 4)
    assert xywh_to_xyxy(np.zeros((0, 4))).shape == (0, 4)
    assert xyxy_to_cxcywh(np.zeros(0)).shape == (0, 4)


# ----------------------------------------------------------------------------- assign


@dataclass(frozen=True)
class Case:
    tracks: list[list[float]]
    dets: list[list[float]]
    threshold: float
    matches: set[tuple[int, int]]


A = box(0, 0, 10, 10)
B = box(100, 0, 10, 10)
C = box(200, 0, 10, 10)
D = box(300, 0, 10, 10)

ASSIGN_CASES = {
    "identical-boxes": Case([A, B, C], [A, B, C], 0.3, {(0, 0), (1, 1), (2, 2)}),
    "identical-boxes-permuted": Case([A, B, C], [C, A, B], 0.3, {(0, 1), (1, 2), (2, 0)}),
    "more-detections-than-tracks": Case([A, C], [D, C, B, A], 0.3, {(0, 3), (1, 1)}),
    "more-tracks-than-detections": Case([A, B, C, D], [box(201, 1, 10, 10)], 0.3, {(2, 0)}),
    # a zero-overlap pair is never matched, even with a zero gate
    "zero-overlap-threshold-0": Case([A], [box(10, 0, 10, 10)], 0.0, set()),
    "zero-overlap-beside-a-match-threshold-0": Case(
        [A, B], [box(100, 0, 10, 10), box(50, 50, 5, 5)], 0.0, {(1, 0)}
    ),
    # IoU 50/150 = 0.333 is below a 0.4 gate
    "below-gate": Case([A], [box(5, 0, 10, 10)], 0.4, set()),
    "at-gate": Case([A], [box(5, 0, 10, 10)], 50 / 150, {(0, 0)}),
    "one-above-one-below-gate": Case([A, B], [box(5, 0, 10, 10), box(101, 0, 10, 10)], 0.4, {(1, 1)}),
    "empty-tracks": Case([], [A, B], 0.3, set()),
    "empty-detections": Case([A, B], [], 0.3, set()),
    "both-empty": Case([], [], 0.3, set()),
}


@pytest.mark.parametrize("name", list(ASSIGN_CASES), ids=list(ASSIGN_CASES))
def test_assign_table(name: str) -> None:
    case = ASSIGN_CASES[name]
    tracks = np.array(case.tracks, dtype=np.float64).reshape(-1, 4)
    dets = np.array(case.dets, dtype=np.float64).reshape(-1, 4)
    res = assign(iou_matrix(tracks, dets), case.threshold)
    got = pairs(res.rows, res.cols)
    assert got == case.matches
    n, m = len(tracks), len(dets)
    # every track and every detection ends up exactly once in a match or the unmatched list
    assert sorted([*res.rows.tolist(), *res.unmatched_rows.tolist()]) == list(range(n))
    assert sorted([*res.cols.tolist(), *res.unmatched_cols.tolist()]) == list(range(m))
    for arr in (res.rows, res.cols, res.unmatched_rows, res.unmatched_cols):
        assert np.issubdtype(arr.dtype, np.integer)
        assert arr.ndim == 1
    sim = iou_matrix(tracks, dets)
    for r, c in got:
        assert sim[r, c] >= case.threshold
        assert sim[r, c] > 0


def test_crossing_case_hungarian_beats_greedy() -> None:
    # track 0 overlaps det 0 a bit more than det 1; track 1 overlaps only det 0.
    # greedy (best IoU first) takes (0, 0) and leaves track 1 unmatched;
    # the Hungarian optimum takes (0, 1) and (1, 0), a larger total IoU.
    sim = np.array([[0.6, 0.5], [0.5, 0.0]])
    res = assign(sim, 0.3)
    assert pairs(res.rows, res.cols) == {(0, 1), (1, 0)}
    total = sim[res.rows, res.cols].sum()
    greedy_total = 0.6
    assert total > greedy_total
    assert res.unmatched_rows.size == 0
    assert res.unmatched_cols.size == 0


def test_crossing_case_with_boxes() -> None:
    # the same situation made of boxes: two tracks side by side, two detections offset so
    # that the left detection overlaps both tracks and the left track best
    tracks = np.array([box(0, 0, 10, 10), box(8, 0, 10, 10)])
    dets = np.array([box(3, 0, 10, 10), box(-4, 0, 10, 10)])
    sim = iou_matrix(tracks, dets)
    # greedy would pick the overall best pair first
    best = np.unravel_index(np.argmax(sim), sim.shape)
    assert best == (0, 0)
    res = assign(sim, 0.1)
    got = pairs(res.rows, res.cols)
    assert got == {(0, 1), (1, 0)}
    assert sim[res.rows, res.cols].sum() > sim[0, 0]


def test_shuffled_input_indices_refer_to_original_arrays() -> None:
    rng = np.random.default_rng(7)
    base = np.array([box(100.0 * k, 50.0 * (k % 3), 30, 40) for k in range(8)])
    jitter = rng.uniform(-2, 2, base.shape)
    perm_t = rng.permutation(len(base))
    perm_d = rng.permutation(len(base))
    tracks = base[perm_t]
    dets = (base + jitter)[perm_d]
    res = assign(iou_matrix(tracks, dets), 0.3)
    assert len(res.rows) == len(base)
    for r, c in zip(res.rows, res.cols, strict=True):
        # the matched track and detection come from the same underlying object
        assert perm_t[r] == perm_d[c]
        np.testing.assert_allclose(tracks[r], dets[c], atol=2.0)


def test_extra_detections_are_all_unmatched_and_none_dropped() -> None:
    tracks = np.array([box(0, 0, 10, 10)])
    dets = np.array([box(500 + 20 * k, 0, 10, 10) for k in range(6)] + [box(1, 1, 10, 10)])
    res = assign(iou_matrix(tracks, dets), 0.3)
    assert pairs(res.rows, res.cols) == {(0, 6)}
    np.testing.assert_array_equal(np.sort(res.unmatched_cols), np.arange(6))


def test_gate_is_respected_for_every_threshold() -> None:
    sim = np.array([[0.9, 0.2, 0.0], [0.25, 0.45, 0.1], [0.0, 0.05, 0.31]])
    for threshold in (0.0, 0.1, 0.3, 0.5, 0.95):
        res = assign(sim, threshold)
        matched = sim[res.rows, res.cols]
        assert np.all(matched >= threshold)
        assert np.all(matched > 0)
        # any pair left out with both ends free must be below the gate or zero
        for r in res.unmatched_rows:
            for c in res.unmatched_cols:
                assert sim[r, c] < threshold or sim[r, c] == 0


def test_assign_maximises_total_similarity_as_documented() -> None:
    # one strong pair (0.9) against two weak ones (0.3 + 0.3 = 0.6), all above the gate
    sim = np.array([[0.9, 0.3], [0.3, 0.0]])
    res = assign(sim, 0.2)
    assert sim[res.rows, res.cols].sum() == pytest.approx(0.9)
    assert pairs(res.rows, res.cols) == {(0, 0)}
