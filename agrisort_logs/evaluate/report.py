"""The evaluation report: per-sequence and combined scores, as JSON or a Markdown table."""

from __future__ import annotations

import json
from dataclasses import dataclass, fields

from agrisort_logs.markdown import cell as md_cell

__all__ = ["EvalReport", "SequenceScores"]


@dataclass(frozen=True)
class SequenceScores:
    """Scores of one sequence (or of all sequences combined).

    Attributes:
        name: Sequence name (``"COMBINED"`` for the combined scores).
        mota: MOTA as a fraction (1.0 is perfect; can be negative).
        idf1: IDF1 as a fraction in 0..1.
        hota: HOTA as a fraction in 0..1, averaged over TrackEval's localisation thresholds.
        fp: False positives (CLEAR).
        fn: False negatives (CLEAR).
        ids: Identity switches (CLEAR IDSW).
        mt: Mostly tracked ground-truth trajectories.
        ml: Mostly lost ground-truth trajectories.
        gt_ids: Distinct ground-truth ids that were scored.
        track_ids: Distinct tracker ids.
        count_error: ``(track_ids - gt_ids) / gt_ids``, a signed fraction; positive means too many tracks.
    """

    name: str
    mota: float
    idf1: float
    hota: float
    fp: int
    fn: int
    ids: int
    mt: int
    ml: int
    gt_ids: int
    track_ids: int
    count_error: float

    def as_dict(self) -> dict[str, float | int | str]:
        """Return the scores as a flat dict keyed by field name.

        Returns:
            A new dict with one entry per dataclass field, in declaration order.
        """
        return {field.name: getattr(self, field.name) for field in fields(self)}


@dataclass(frozen=True)
class EvalReport:
    """Scores of every evaluated sequence plus the combined scores.

    Attributes:
        sequences: Per-sequence scores, sorted by sequence name.
        combined: TrackEval's combined (COMBINED_SEQ) scores; ``gt_ids`` and ``track_ids`` are summed
            over the sequences and ``count_error`` is computed from those sums.
    """

    sequences: list[SequenceScores]
    combined: SequenceScores

    def to_json(self) -> str:
        """Serialise the report as JSON.

        Returns:
            A JSON object ``{"sequences": [...], "combined": {...}}`` whose entries are
            :meth:`SequenceScores.as_dict` dicts.
        """
        payload = {
            "sequences": [scores.as_dict() for scores in self.sequences],
            "combined": self.combined.as_dict(),
        }
        return json.dumps(payload, indent=2)

    def to_markdown(self) -> str:
        """Render the report as one Markdown table, the combined row last.

        MOTA, IDF1, HOTA and count error are shown as percentages with two decimals.

        Returns:
            The table, ending with a newline.
        """
        header = (
            "| sequence | MOTA | IDF1 | HOTA | FP | FN | IDs | MT | ML | GT ids | track ids | count error |"
        )
        rule = "|" + "---|" * 12
        rows = [header, rule]
        for scores in [*self.sequences, self.combined]:
            rows.append(
                f"| {md_cell(scores.name)} | {100 * scores.mota:.2f}% | {100 * scores.idf1:.2f}% "
                f"| {100 * scores.hota:.2f}% | {scores.fp} | {scores.fn} | {scores.ids} "
                f"| {scores.mt} | {scores.ml} | {scores.gt_ids} | {scores.track_ids} "
                f"| {100 * scores.count_error:+.2f}% |"
            )
        return "\n".join(rows) + "\n"
