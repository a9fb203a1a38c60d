"""Remembered bunches stay where they are when only detection noise moves: the default preset carries
tracks by the camera motion alone (``refine_motion`` off), because the per-frame median residual of a few
matches is mostly detection noise and random-walks every remembered track (issue 8's gap benchmark)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tracker import AgriSORT, TrackerConfig

CENTRES = np.array([[150, 150], [450, 150], [750, 180], [200, 500], [550, 520], [900, 420]], float)
SIZE = np.array([120.0, 160.0])


def _drift(config: TrackerConfig, seed: int) -> float:
    """Six static bunches under a static camera; bunch 6 goes undetected for 10 s while the other five
    are detected with 6 px of noise. Returns how far its coasting box has drifted from the bunch."""
    rng = np.random.default_rng(seed)
    tracker = AgriSORT(replace(config, max_coast_s=20.0))
    eye = np.eye(3)
    for k in range(30 + 300):
        seen = np.arange(6) if k < 30 else np.arange(5)
        c = CENTRES[seen] + rng.normal(0.0, 6.0, (len(seen), 2))
        boxes = np.hstack([c - SIZE / 2, c + SIZE / 2])
        tracks = tracker.update(boxes, np.full(len(seen), 0.9), motion=eye, image_size=(1100, 700))
    coasting = tracks.boxes[tracks.coasting]
    assert len(coasting) == 1  # bunch 6, carried by the (static) camera motion alone
    return float(np.linalg.norm((coasting[0, :2] + coasting[0, 2:]) / 2 - CENTRES[5]))


@pytest.mark.slow
def test_the_default_preset_does_not_drift_a_remembered_bunch() -> None:
    default = TrackerConfig.preset("default", fps=30.0)
    assert not default.refine_motion
    drifts = [_drift(default, seed) for seed in range(6)]
    assert max(drifts) < 15.0  # where it was last seen, up to that detection's own noise


@pytest.mark.slow
def test_the_residual_correction_random_walks_it() -> None:
    refined = replace(TrackerConfig.preset("default", fps=30.0), refine_motion=True)
    drifts = [_drift(refined, seed) for seed in range(6)]
    assert np.median(drifts) > 25.0  # the defect the default avoids


@pytest.mark.parametrize("preset", ["default", "paper"])
def test_no_preset_refines_by_default(preset: str) -> None:
    assert not TrackerConfig.preset(preset).refine_motion
