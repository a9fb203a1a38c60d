"""The cross-validation specs (benchmarks/xval*.json): rows of one vine variety each, on seeds no other
spec or bench.json uses, from photographs that ../shared holds, so that a setting tuned on one variety is
checked on rows it was never run on."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from benchmark_modules import load_benchmark

REPO = Path(__file__).resolve().parents[2]
SHARED = REPO.parent / "shared"
SPECS = sorted((REPO / "benchmarks").glob("xval*.json"))
BENCH = SHARED / "vinesim" / "bench.json"


def _rows(path: Path) -> list[dict]:
    rows = json.loads(path.read_text())
    assert isinstance(rows, list) and rows
    return rows


def test_the_specs_are_there() -> None:
    assert {p.name for p in SPECS} >= {"xval.json", "xval_extra.json", "xval_fresh.json"}


@pytest.mark.parametrize("spec", SPECS, ids=[p.name for p in SPECS])
def test_each_row_is_one_variety_and_both_are_there(spec: Path) -> None:
    variety = load_benchmark("breakdown").variety  # the benchmark's own, by which it sums the count
    varieties = [variety(row["photos"]) for row in _rows(spec)]
    assert "mixed" not in varieties, [r["name"] for r in _rows(spec) if variety(r["photos"]) == "mixed"]
    assert set(varieties) == {"CFR", "CSV"}


def test_names_and_seeds_are_never_reused() -> None:
    seen_seeds: dict[int, str] = {}
    seen_names: set[str] = set()
    specs = SPECS + ([BENCH] if BENCH.is_file() else [])
    for spec in specs:
        for row in _rows(spec):
            assert row["name"] not in seen_names, f"{spec.name}: {row['name']} is used twice"
            seen_names.add(row["name"])
            assert row["seed"] not in seen_seeds, (
                f"{spec.name}: {row['name']} has seed {row['seed']}, as {seen_seeds[row['seed']]} has"
            )
            seen_seeds[row["seed"]] = row["name"]


@pytest.mark.skipif(not (SHARED / "vinesim" / "rows").is_dir(), reason="../shared/vinesim/rows is not here")
@pytest.mark.parametrize("spec", SPECS, ids=[p.name for p in SPECS])
def test_the_photographs_are_in_shared(spec: Path) -> None:
    photos = {p.stem for p in (SHARED / "vinesim" / "rows").glob("*.jpg")}
    for row in _rows(spec):
        assert set(row["photos"]) <= photos, f"{row['name']}: {sorted(set(row['photos']) - photos)}"
