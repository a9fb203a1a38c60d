"""Helpers of the batch tests: the recordings' names, table comparisons, CLI runners, polling."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from agrisort_logs.cli.common import USER_ERRORS, print_error

GOOD = ("a", "b", "c", "d", "e")  # the recordings' output names; d is in a sub-folder, e a ROS 2 bag folder
TABLES = ("tracks.parquet", "detections.parquet", "motion.parquet", "bunches.parquet", "yield.parquet")
REPO = Path(__file__).resolve().parents[2]


def recording_of(recs: Path, name: str) -> Path:
    """The recording whose output name is ``name``."""
    return {"d": recs / "sub" / "d.mcap", "e": recs / "e"}.get(name, recs / f"{name}.mcap")


def table(path: Path) -> pa.Table:
    """A Parquet table without its metadata (which names paths and settings)."""
    t = pq.read_table(path)
    return t.replace_schema_metadata(None)


def assert_same_outputs(folder: Path, ref: Path) -> None:
    """Two output folders of one recording hold the same tables."""
    for name in TABLES:
        assert table(folder / name).equals(table(ref / name)), f"{folder / name} differs from {ref / name}"


def parser_with_batch() -> argparse.ArgumentParser:
    """The agrisort-logs parser with ``batch`` (registered here if the CLI does not list it yet)."""
    from agrisort_logs import cli
    from agrisort_logs.cli import batch

    p = cli.build_parser()
    subs = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    if "batch" not in subs.choices:
        batch.register(subs)
    return p


def run_cli(argv: Sequence[str]) -> int:
    """What ``agrisort-logs ARGV`` does in this process (main's one-line errors and exit code 2)."""
    args = parser_with_batch().parse_args(list(argv))
    try:
        return int(args.run(args))
    except USER_ERRORS as err:
        print_error(err)
        return 2


RUNNER = """
import argparse
import sys

from agrisort_logs import cli
from agrisort_logs.cli import batch

build = cli.build_parser


def build_parser():
    p = build()
    subs = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    if "batch" not in subs.choices:
        batch.register(subs)
    return p


if __name__ == "__main__":
    cli.build_parser = build_parser
    sys.exit(cli.main(sys.argv[1:]))
"""


def cli_command(tmp_path: Path) -> list[str]:
    """A command line running ``agrisort-logs`` (with ``batch``) in a subprocess."""
    script = tmp_path / "agrisort_logs_cli.py"
    script.write_text(RUNNER)
    return [sys.executable, str(script)]


def batch_json(out: Path) -> dict[str, Any]:
    """OUT/batch.json."""
    data: dict[str, Any] = json.loads((out / "batch.json").read_text())
    return data


def statuses(out: Path) -> dict[str, str]:
    """Each recording's status in OUT/batch.json."""
    return {e["name"]: e["status"] for e in batch_json(out)["recordings"]}


def wait_for(check: Callable[[], Any], timeout: float = 60.0, what: str = "a condition") -> Any:
    """Poll ``check`` until it returns something true."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = check()
        if got:
            return got
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def installed(out: Path) -> list[str]:
    """The recordings whose output folder is installed in OUT."""
    return sorted(n for n in GOOD if (out / n / "summary.json").is_file())


def copy_tree(src: Path, dst: Path) -> Path:
    """A copy of a folder, modification times kept."""
    shutil.copytree(src, dst, symlinks=True)
    return dst


def environment(**extra: str) -> dict[str, str]:
    """This process's environment for a subprocess, with ``extra``."""
    env = dict(os.environ)
    env.update(extra)
    return env


def run_subprocess(cmd: list[str], **kw: Any) -> subprocess.CompletedProcess[str]:
    """Run a command, capturing its output as text."""
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False, **kw)
