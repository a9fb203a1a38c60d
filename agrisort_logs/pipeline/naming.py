"""Output folder names: one per recording, unique among the recordings of one run."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from agrisort_logs.recording import recording_stem

__all__ = ["output_names", "outputs_of_another", "same_path", "summary_recording"]


def _kind(path: Path) -> str:
    return "bag-folder" if path.is_dir() else (path.suffix.lstrip(".").lower() or "file")


def output_names(paths: Sequence[str | Path]) -> list[tuple[str, str]]:
    """The output folder name of each recording, and how it was made unique ("" where it is the stem).

    Paths are resolved first, so ``.`` is named after the folder it stands for. Recordings that share a
    stem are told apart by their kind (``rec-mcap``, ``rec-bag``), then by their parent folder
    (``a-rec``, ``b-rec``), then by a number (``rec-2``).

    Args:
        paths: The recordings, in the order given.

    Returns:
        ``(name, reason)`` per recording.
    """
    resolved = [Path(p).resolve() for p in paths]
    stems = [recording_stem(p) or "recording" for p in resolved]
    names = list(stems)
    counts = Counter(stems)
    for stem in [s for s, n in counts.items() if n > 1]:
        group = [i for i, s in enumerate(stems) if s == stem]
        kinds = [_kind(resolved[i]) for i in group]
        if len(set(kinds)) == len(kinds):
            for i, kind in zip(group, kinds, strict=True):
                names[i] = f"{stem}-{kind}"
            continue
        parents = [resolved[i].parent.name or "root" for i in group]
        for i, parent in zip(group, parents, strict=True):
            names[i] = f"{parent}-{stem}"
    taken: Counter[str] = Counter()
    for i, name in enumerate(names):
        taken[name] += 1
        if taken[name] > 1:
            names[i] = f"{name}-{taken[name]}"
    out = []
    for i, name in enumerate(names):
        if name == stems[i]:
            out.append((name, ""))
            continue
        others = [str(resolved[j]) for j in range(len(resolved)) if j != i and stems[j] == stems[i]]
        out.append(
            (name, f"shares the name {stems[i]} with {', '.join(others)}; its outputs are named {name}")
        )
    return out


def same_path(a: str | Path, b: str | Path) -> bool:
    """Whether two paths name the same file once resolved (compared as given where they cannot be)."""
    try:
        return Path(a).resolve() == Path(b).resolve()
    except (OSError, RuntimeError, ValueError):
        return str(a) == str(b)


def summary_recording(folder: Path) -> str | None:
    """The recording a processed folder's summary.json names, or None (no summary, or none named)."""
    try:
        summary = json.loads((Path(folder) / "summary.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    named = summary.get("recording") if isinstance(summary, dict) else None
    return named if isinstance(named, str) and named else None


def outputs_of_another(folder: Path, recording: str | Path) -> str:
    """The recording whose outputs ``folder`` holds, where that is not ``recording`` ("" otherwise).

    The folder's summary.json names the recording it was made from; a folder without one (or none at all)
    holds nobody's outputs.

    Args:
        folder: A recording's output folder, ``OUT/<name>``.
        recording: The recording about to be processed into it.

    Returns:
        The other recording's path as its summary gives it, or "".
    """
    named = summary_recording(folder)
    return "" if named is None or same_path(named, recording) else named
