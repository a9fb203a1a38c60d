"""Counting variants cross-validated by vine variety: each forward pass cached, stitching redone per variant.

    python benchmarks/variants.py [--spec SPEC --cache DIR]... [--variant NAME:KEY=VALUE[,KEY=VALUE]]...

The tool the README's tables of counting rules were made with ("tuned on one variety, checked on the
other"). For each spec (default: vinesim's bench.json with the tracking benchmark's cache; the held-out
specs, ``benchmarks/xval*.json``, each with its own cache folder), rendered as ``tracking.py`` renders them,
every variant (always led by the unchanged defaults) is the default preset with some tracker options
changed. The forward pass of a sequence (rows and camera motions) depends only on the options that are not
stitching's own; it is cached under ``CACHE/variants/<hash>/<sequence>.npz``, the hash taken over those
options and the source of the tracker and of the code that feeds it (:data:`FORWARD_CODE`), so a
variant that only changes ``stitch_distance`` or ``stitch_size_ratio`` re-uses it and runs in seconds.
Then it is stitched (where ``offline_stitch`` is on) and explained as ``tracking.py`` explains the count.

Prints one markdown line per variant: per spec and variety, the summed absolute count error / (splits +
false tracks + missed bunches). Nothing goes into the repository.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from dataclasses import asdict, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from agrisort_logs.count import stitch_rows  # noqa: E402
from agrisort_logs.mot import SequenceInfo, find_sequences, read_sequence_info  # noqa: E402
from agrisort_logs.pipeline.sequence import track_sequence  # noqa: E402
from benchmarks.breakdown import Breakdown, breakdown, read_rows, variety  # noqa: E402
from tracker import Closure, ConfigError, TrackerConfig  # noqa: E402

STITCH_ONLY = ("offline_stitch", "stitch_distance", "stitch_size_ratio", "align_linear_prior")
"""Options that only the offline pass reads: changing them re-uses a cached forward pass."""

FORWARD_CODE = (REPO / "agrisort_logs" / "mot.py", REPO / "agrisort_logs" / "pipeline" / "sequence.py")
"""Besides ``tracker/``, the modules a forward pass runs (:func:`track_sequence` and the MOT readers)."""

_TYPES = {"bool": bool, "int": int, "float": float, "str": str}


def parse_variant(text: str) -> tuple[str, dict[str, Any]]:
    """``NAME:KEY=VALUE[,KEY=VALUE]`` as (name, overrides), each value of its option's type.

    Raises:
        ValueError: The text is malformed, an option is unknown or a value does not fit its type.
    """
    name, sep, body = text.partition(":")
    if not sep or not name or not body:
        raise ValueError(f"variant {text!r}: expected NAME:KEY=VALUE[,KEY=VALUE]")
    types = {f.name: str(f.type) for f in fields(TrackerConfig)}
    overrides: dict[str, Any] = {}
    for item in body.split(","):
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or key not in types:
            raise ValueError(f"variant {name!r}: {item!r} is not KEY=VALUE with a TrackerConfig option")
        kind = _TYPES.get(types[key], str)
        if kind is bool:
            if value.lower() not in ("true", "false", "1", "0"):
                raise ValueError(f"variant {name!r}: {key} takes true or false, not {value!r}")
            overrides[key] = value.lower() in ("true", "1")
        else:
            try:
                overrides[key] = kind(value)
            except ValueError as err:
                raise ValueError(f"variant {name!r}: {key}={value!r} is not a {types[key]}") from err
    TrackerConfig.preset("default", **overrides)  # raises ConfigError on values it refuses
    return name, overrides


def forward_key(config: TrackerConfig) -> str:
    """The hash of what a forward pass depends on: every option but stitching's, and the code it runs."""
    options = {k: v for k, v in asdict(config).items() if k not in STITCH_ONLY and k != "fps"}
    h = hashlib.sha256(json.dumps(options, sort_keys=True).encode())
    # the tracker, and the code that reads a sequence's frames and detections and feeds them to it
    for src in [*sorted((REPO / "tracker").glob("*.py")), *FORWARD_CODE]:
        h.update(src.read_bytes())
    return h.hexdigest()[:16]


def forward(
    info: SequenceInfo, config: TrackerConfig, cache: Path
) -> tuple[np.ndarray, np.ndarray, list[Closure]]:
    """The sequence's forward pass (no stitching): (N, 7) MOT rows, (frames, 3, 3) motions and the loop
    closures, cached."""
    path = cache / forward_key(config) / f"{info.name}.npz"
    if path.is_file():
        with np.load(path) as data:
            return data["rows"], data["motions"], _closures(data["closures"], data["closure_matrices"])
    run = track_sequence(info, None, replace(config, offline_stitch=False))
    rows = np.array([r[:7] for r in run.rows], dtype=np.float64).reshape(-1, 7)
    motions = np.array([m.matrix for m in run.motion], dtype=np.float64).reshape(-1, 3, 3)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".partial.npz")
    np.savez(
        tmp,
        rows=rows,
        motions=motions,
        closures=np.array(
            [(c.keyframe, c.frame, c.inliers, c.correction_px) for c in run.closures], np.float64
        ).reshape(-1, 4),
        closure_matrices=np.array([c.matrix for c in run.closures], np.float64).reshape(-1, 3, 3),
    )
    tmp.replace(path)
    return rows, motions, run.closures


def _closures(table: np.ndarray, matrices: np.ndarray) -> list[Closure]:
    return [
        Closure(int(k), int(f), m, int(n), float(c)) for (k, f, n, c), m in zip(table, matrices, strict=True)
    ]


def explain(info: SequenceInfo, config: TrackerConfig, cache: Path) -> Breakdown:
    """The count of one sequence under ``config``: its forward pass (cached), stitched where it is on."""
    rows, motions, closures = forward(info, config, cache)
    if config.offline_stitch:
        stitched, _ = stitch_rows(
            [tuple(r) for r in rows.tolist()], list(motions), config, (info.width, info.height), closures
        )
        rows = np.array(stitched, dtype=np.float64).reshape(-1, 7)
    return breakdown(info.name, read_rows(info.path / "gt" / "gt.txt", gt=True), rows[:, :6])


def cell(items: list[Breakdown]) -> str:
    """Summed absolute count error / (splits + false tracks + missed)."""
    err = sum(abs(b.count_error) for b in items)
    mistakes = sum(b.splits + b.false_tracks + b.missed for b in items)
    return f"{err} / {mistakes}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", type=Path, action="append", default=[], help="a vinesim spec (repeatable)")
    ap.add_argument("--cache", type=Path, action="append", default=[], help="its rendered sequences")
    ap.add_argument("--variant", action="append", default=[], help="NAME:KEY=VALUE[,KEY=VALUE]")
    ap.add_argument("--shared", type=Path, default=REPO.parent / "shared", help="the folder with vinesim/")
    args = ap.parse_args()

    from benchmarks.tracking import DEFAULT_CACHE, render

    specs = args.spec or [args.shared / "vinesim" / "bench.json"]
    caches = args.cache or ([DEFAULT_CACHE] if not args.spec else [])
    if len(caches) != len(specs):
        ap.error("give one --cache per --spec")
    try:
        variants = [("defaults", {})] + [parse_variant(v) for v in args.variant]
    except (ValueError, ConfigError) as err:
        ap.error(str(err))
    columns: list[tuple[str, str]] = []
    sequences: dict[str, list[tuple[SequenceInfo, str]]] = {}
    for spec, cache in zip(specs, caches, strict=True):
        render(args.shared, cache, spec)
        kinds = {s["name"]: variety(s["photos"]) for s in json.loads(spec.read_text())}
        infos = [read_sequence_info(p) for p in find_sequences([cache])]
        sequences[spec.stem] = [(i, kinds.get(i.name, "mixed")) for i in infos if i.name in kinds]
        columns += [(spec.stem, k) for k in sorted(set(kinds.values()))]
    print("| variant | " + " | ".join(f"{s} {k}" for s, k in columns) + " |")
    print("|---" * (len(columns) + 1) + "|")
    for name, overrides in variants:
        config = TrackerConfig.preset("default", **overrides)
        got: dict[tuple[str, str], list[Breakdown]] = {c: [] for c in columns}
        for (stem, seqs), cache in zip(sequences.items(), caches, strict=True):
            for info, kind in seqs:
                got[stem, kind].append(explain(info, config, cache / "variants"))
        print(f"| {name} | " + " | ".join(cell(got[c]) for c in columns) + " |", flush=True)


if __name__ == "__main__":
    main()
