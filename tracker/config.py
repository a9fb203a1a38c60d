"""Tracker settings and the named presets."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from tracker.cmc import CMC_METHODS
from tracker.errors import ConfigError

__all__ = ["PRESETS", "TrackerConfig"]

PRESETS = ("default", "paper")


@dataclass(frozen=True)
class TrackerConfig:
    """Every option of :class:`tracker.AgriSORT`.

    Times are in seconds so that 10 and 30 frames/s recordings behave alike; the tracker
    turns them into frame counts with the real time step between frames.

    Attributes:
        fps: Frame rate used for dt when frames come without timestamps. Docs: docs/presets.md#fps.
        sigma_q: Process noise (Q = diag(sigma_q**2) * dt). Docs: docs/presets.md#sigma_q.
        sigma_r: Measurement noise (R = diag(sigma_r**2) * dt). Docs: docs/presets.md#sigma_r.
        cmc: Camera-motion method, one of ``tracker.cmc.CMC_METHODS``. Docs: docs/presets.md#cmc.
        cmc_work_width: Width the frame is resized to for camera-motion estimation.
            Docs: docs/presets.md#cmc_work_width.
        cmc_fallback: Motion used when the estimate fails: "identity" or "last" (the last good one).
            Docs: docs/presets.md#cmc_fallback.
        cmc_retry: A second camera-motion method tried on the same two frames where ``cmc`` fails
            ("none": no retry); the fallback is used only where both fail. Docs: docs/presets.md#cmc_retry.
        min_score: Detections below this score are ignored. Docs: docs/presets.md#min_score.
        iou_threshold: Smallest IoU of a match in the first association pass.
            Docs: docs/presets.md#iou_threshold.
        min_hits: Matched frames before a track is confirmed and gets an ID. Docs: docs/presets.md#min_hits.
        max_coast_s: Seconds a confirmed track coasts on camera motion, reported, while unmatched.
            Docs: docs/presets.md#max_coast_s.
        tentative_max_misses: Frames a tentative track may go unmatched before it is dropped.
            Docs: docs/presets.md#tentative_max_misses.
        min_visible: Fraction of a box that must lie inside the image for it to be reported.
            Docs: docs/presets.md#min_visible.
        predict_size: Scale w and h with the camera motion's local scale (zoom); the paper keeps them.
            Docs: docs/presets.md#predict_size.
        low_score_pass: A second pass matches unmatched confirmed tracks to low-score detections.
            Docs: docs/presets.md#low_score_pass.
        high_score: Detections at or above this score go to the first pass (when low_score_pass).
            Docs: docs/presets.md#high_score.
        low_iou_threshold: Smallest IoU of a match in the low-score pass.
            Docs: docs/presets.md#low_iou_threshold.
        confirm_score: Mean detection score a track needs to be confirmed.
            Docs: docs/presets.md#confirm_score.
        instant_score: A detection at or above this score confirms its new track at once,
            whatever ``min_hits`` says (above 1: never); bunches seen briefly still count.
            Docs: docs/presets.md#instant_score.
        world_memory: Keep tracks that left the image, carried by the camera motion, and re-find
            them when the camera comes back (a U-turn along the row); bunches do not move.
            Docs: docs/presets.md#world_memory.
        memory_s: Seconds a track is remembered after its last match (world_memory).
            Docs: docs/presets.md#memory_s.
        memory_iou: Smallest IoU of a re-found match (world_memory). Docs: docs/presets.md#memory_iou.
        reregister: Before re-finding remembered tracks, shift them by the drift that several of them in
            view agree on (:func:`tracker.reregister.map_offset`): a loop closure on the remembered bunches.
            Docs: docs/presets.md#reregister.
        reregister_support: Remembered tracks that must agree on one offset for it to be applied.
            Docs: docs/presets.md#reregister_support.
        loop_closure: Keep keyframes along the walk and register the frame against an old one where the
            predicted view overlaps it (:class:`tracker.loops.LoopCloser`): an accepted closure corrects
            the remembered tracks' drift, and re-registration's offsets are only proposals that trigger
            such a registration (never applied unconfirmed). Its closures feed the offline alignment.
            Docs: docs/presets.md#loop_closure.
        loop_min_inliers: RANSAC inliers a loop closure needs. Docs: docs/presets.md#loop_min_inliers.
        loop_check_s: Seconds between two registrations against old keyframes.
            Docs: docs/presets.md#loop_check_s.
        loop_min_overlap: Fraction of an old keyframe's view that must be predicted, and measured, in the
            frame for a registration against it (a small overlap means a large change of viewpoint, whose
            parallax no single transform fits). Docs: docs/presets.md#loop_min_overlap.
        loop_min_age_s: A keyframe this many seconds old or older is a loop (a younger one the
            frame-to-frame chain covers). Docs: docs/presets.md#loop_min_age_s.
        keyframe_spacing: A new keyframe where the view has moved this fraction of its width from every
            kept one. Docs: docs/presets.md#keyframe_spacing.
        refine_motion: Correct the camera motion with the matched tracks' median residual (off in
            both presets: with a few matches that residual is mostly detection noise, and applied every
            frame it random-walks the remembered tracks, so bunches seen again get new ids).
            Docs: docs/presets.md#refine_motion.
        backfill: When a track is confirmed, also report its tentative boxes (offline runs).
            Docs: docs/presets.md#backfill.
        end_confirm: At the end of the recording (:meth:`tracker.AgriSORT.finish`, offline runs), confirm
            a tentative track first detected in its last ``min_hits - 1`` frames (the recording ended
            before it could have ``min_hits`` detections) where its mean score is at least ``end_score``.
            Its boxes are backfilled ones: without ``backfill`` nothing is confirmed.
            Docs: docs/presets.md#end_confirm.
        end_score: Mean detection score of a track confirmed at the end of the recording (end_confirm).
            Docs: docs/presets.md#end_score.
        offline_stitch: After the whole sequence, join the tracklets of one bunch in the row frame
            (:func:`tracker.stitch.stitch`); applied by ``track`` (the MOT-sequence runner).
            Docs: docs/presets.md#offline_stitch.
        stitch_distance: Largest row-frame distance of two tracklets of one bunch, in box sizes.
            Docs: docs/presets.md#stitch_distance.
        stitch_size_ratio: Largest ratio of their row-frame widths (and heights).
            Docs: docs/presets.md#stitch_size_ratio.
        align_linear_prior: Before stitching, the walk is aligned with its loop closures
            (:func:`tracker.posegraph.align_poses`); this weight keeps each frame's correction near a pure
            shift (a residual of one pixel per unit of scale or rotation change times the image width).
            Docs: docs/presets.md#align_linear_prior.
    """

    fps: float = 30.0
    sigma_q: float = 0.05
    sigma_r: float = 0.00625
    cmc: str = "lk-affine"
    cmc_work_width: int = 640
    cmc_fallback: str = "last"
    cmc_retry: str = "none"
    min_score: float = 0.0
    iou_threshold: float = 0.3
    min_hits: int = 3
    max_coast_s: float = 1.0
    tentative_max_misses: int = 0
    min_visible: float = 0.3
    predict_size: bool = False
    low_score_pass: bool = False
    high_score: float = 0.5
    low_iou_threshold: float = 0.3
    confirm_score: float = 0.0
    instant_score: float = 1.01
    world_memory: bool = False
    memory_s: float = 60.0
    memory_iou: float = 0.1
    reregister: bool = False
    reregister_support: int = 2
    loop_closure: bool = False
    loop_min_inliers: int = 40
    loop_check_s: float = 1.0
    loop_min_overlap: float = 0.6
    loop_min_age_s: float = 2.0
    keyframe_spacing: float = 0.33
    refine_motion: bool = False
    backfill: bool = False
    end_confirm: bool = False
    end_score: float = 0.7
    offline_stitch: bool = False
    stitch_distance: float = 1.0
    stitch_size_ratio: float = 2.0
    align_linear_prior: float = 0.1

    def __post_init__(self) -> None:
        if self.fps <= 0:
            raise ConfigError(f"fps must be positive, got {self.fps}")
        if self.cmc not in CMC_METHODS:
            raise ConfigError(
                f"unknown camera-motion method {self.cmc!r}; choose one of {', '.join(CMC_METHODS)}"
            )
        if self.cmc_retry not in CMC_METHODS:
            raise ConfigError(
                f"unknown camera-motion retry method {self.cmc_retry!r}; "
                f"choose one of {', '.join(CMC_METHODS)}"
            )
        if self.cmc_fallback not in ("identity", "last"):
            raise ConfigError(f"cmc_fallback must be 'identity' or 'last', got {self.cmc_fallback!r}")
        for name in ("iou_threshold", "low_iou_threshold", "memory_iou", "min_visible", "loop_min_overlap"):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise ConfigError(f"{name} must be in (0, 1], got {value}")
        if self.reregister_support < 2:
            raise ConfigError(f"reregister_support must be >= 2, got {self.reregister_support}")
        if self.loop_min_inliers < 6 or min(self.loop_check_s, self.loop_min_age_s) < 0:
            raise ConfigError("loop_min_inliers must be >= 6, loop_check_s and loop_min_age_s >= 0")
        if self.keyframe_spacing <= 0:
            raise ConfigError(f"keyframe_spacing must be > 0, got {self.keyframe_spacing}")
        if self.min_hits < 1 or self.tentative_max_misses < 0:
            raise ConfigError("min_hits must be >= 1 and tentative_max_misses >= 0")
        if self.max_coast_s < 0 or self.memory_s < 0:
            raise ConfigError("max_coast_s and memory_s must be >= 0")
        if not self.align_linear_prior > 0:
            raise ConfigError(f"align_linear_prior must be > 0, got {self.align_linear_prior}")
        if self.stitch_distance <= 0 or self.stitch_size_ratio < 1:
            raise ConfigError("stitch_distance must be > 0 and stitch_size_ratio >= 1")

    @classmethod
    def preset(cls, name: str = "default", **overrides: Any) -> TrackerConfig:
        """Build a preset, with some options overridden.

        Args:
            name: "paper" reproduces the paper's description: one IoU pass over all
                detections, fixed box sizes, the identity when camera motion fails, no memory.
                "default" adds what the benchmark shows helps (docs/presets.md).
            **overrides: Options to change, by attribute name.

        Returns:
            The configuration.
        """
        if name == "paper":
            base = cls(cmc_fallback="identity")
        elif name == "default":
            base = cls(
                iou_threshold=0.2,
                min_hits=2,
                max_coast_s=2.0,
                tentative_max_misses=10,
                predict_size=True,
                low_score_pass=True,
                high_score=0.45,
                low_iou_threshold=0.3,
                confirm_score=0.55,
                instant_score=0.8,
                world_memory=True,
                memory_iou=0.25,
                backfill=True,
                end_confirm=True,
                offline_stitch=True,
                reregister=True,
                loop_closure=True,
                cmc_retry="orb-affine",
            )
        else:
            raise ConfigError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ConfigError(f"unknown tracker option(s): {', '.join(unknown)}")
        return replace(base, **overrides)
