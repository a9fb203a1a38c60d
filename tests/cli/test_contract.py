"""The command line's contract: each subcommand's exit codes (0 done, 1 some inputs failed, 2 usage or input
error) and its ``--json`` output (one JSON document on standard output; ``process``: one per line), run for
real on small recordings, in this process and through the installed ``agrisort-logs`` script."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from recordings import FRAMES, convert, render

from agrisort_logs.cli import main
from agrisort_logs.cli.common import EXIT_CODES, EXIT_CODES_INPUTS, EXIT_CODES_MAIN

SCRIPT = Path(sys.executable).parent / "agrisort-logs"


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Small real inputs: a MOT sequence and a broken one, a recording and a corrupt one, outputs of each."""
    root = tmp_path_factory.mktemp("contract")
    seqs = root / "seqs"
    seq = render(seqs)  # seqs/Row
    broken_seq = shutil.copytree(seq, seqs / "Broken")
    (broken_seq / "seqinfo.ini").write_text("[Sequence]\nname=Broken\n", encoding="utf-8")  # no seqLength
    rec = convert(seq, root / "recs", "mcap", "jpeg").path  # recs/rec.mcap
    bad = root / "recs" / "bad.mcap"
    bad.write_bytes(rec.read_bytes()[:12])  # cut inside the header: not a recording
    processed = root / "processed"
    results = root / "results"
    with_tables = [
        ["process", str(rec), "--out", str(processed), "--no-progress"],
        ["track", str(seq), "--out", str(results), "--no-progress"],
    ]
    for argv in with_tables:
        assert main(argv) == 0
    return {
        "seq": seq,
        "seqs": seqs,
        "rec": rec,
        "bad": bad,
        "processed": processed / "rec",
        "results": results,
    }


def in_process(argv: list[str]) -> int:
    """``agrisort-logs ARGV``'s exit code, run by main in this process (argparse's exits included)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)


def via_script(argv: list[str]) -> int:
    """``agrisort-logs ARGV``'s exit code, run as the installed console script."""
    assert SCRIPT.is_file(), f"{SCRIPT}: the console script is not installed (pip install -e .)"
    done = subprocess.run([str(SCRIPT), *argv], capture_output=True, text=True, timeout=300, check=False)
    assert "Traceback" not in done.stderr, done.stderr
    return done.returncode


def expand(argv: list[str], inputs: dict[str, Path], tmp: Path) -> list[str]:
    return [a.format(tmp=tmp, **{k: str(v) for k, v in inputs.items()}) for a in argv]


P = ["--no-progress"]
CASES = [
    # track: goes on past a sequence that fails (a malformed seqinfo.ini)
    ("track-ok", ["track", "{seq}", "--out", "{tmp}/r", *P], 0),
    ("track-broken-among-good", ["track", "{seqs}", "--out", "{tmp}/r", *P], 1),
    ("track-bad-flag", ["track", "{seq}", "--out", "{tmp}/r", "--cmc", "sift"], 2),
    ("track-missing", ["track", "{tmp}/nope", "--out", "{tmp}/r", *P], 2),
    # eval: one ground truth, one results folder
    ("eval-ok", ["eval", "--gt", "{seq}", "--results", "{results}"], 0),
    ("eval-bad-flag", ["eval", "--gt", "{seq}"], 2),
    ("eval-missing", ["eval", "--gt", "{tmp}/nope", "--results", "{results}"], 2),
    # process: goes on past a recording that fails; every one failing is still 1
    ("process-ok", ["process", "{rec}", "--out", "{tmp}/o", *P], 0),
    ("process-corrupt-among-good", ["process", "{bad}", "{rec}", "--out", "{tmp}/o", *P], 1),
    ("process-all-corrupt", ["process", "{bad}", "--out", "{tmp}/o", *P], 1),
    ("process-bad-flag", ["process", "{rec}", "--out", "{tmp}/o", "--bogus"], 2),
    ("process-bad-value", ["process", "{rec}", "--out", "{tmp}/o", "--min-score", "3"], 2),
    ("process-missing", ["process", "{rec}", "{tmp}/none.mcap", "--out", "{tmp}/o", *P], 2),
    # inspect and convert: one input; a corrupt one stops the command
    ("inspect-ok", ["inspect", "{rec}"], 0),
    ("inspect-corrupt", ["inspect", "{bad}"], 2),
    ("inspect-bad-flag", ["inspect", "{rec}", "--bogus"], 2),
    ("inspect-missing", ["inspect", "{tmp}/none.mcap"], 2),
    ("convert-ok", ["convert", "{processed}", "{tmp}/rec.txt"], 0),
    ("convert-corrupt", ["convert", "{bad}", "{tmp}/x.bag"], 2),
    ("convert-bad-flag", ["convert", "{rec}", "{tmp}/x.bag", "--to", "avi"], 2),
    ("convert-missing", ["convert", "{tmp}/none.mcap", "{tmp}/x.bag"], 2),
    # yield: a total that missed an input would be wrong, so a bad folder stops it
    ("yield-ok", ["yield", "{processed}"], 0),
    ("yield-unprocessed-folder", ["yield", "{processed}", "{seqs}"], 2),
    ("yield-bad-flag", ["yield", "{processed}", "--bogus"], 2),
    ("yield-missing", ["yield", "{tmp}/nope"], 2),
    # batch: goes on past a recording that fails
    ("batch-ok", ["batch", "{rec}", "--out", "{tmp}/b", "--workers", "1", *P], 0),
    ("batch-corrupt-among-good", ["batch", "{bad}", "{rec}", "--out", "{tmp}/b", "--workers", "1", *P], 1),
    ("batch-bad-flag", ["batch", "{rec}", "--out", "{tmp}/b", "--workers", "0"], 2),
    ("batch-missing", ["batch", "{tmp}/none.mcap", "--out", "{tmp}/b", *P], 2),
    # demo and report: their 0 is in test_json_output (the demo at a small size)
    ("demo-bad-flag", ["demo", "--out", "{tmp}/d", "--preset", "fast"], 2),
    ("demo-bad-value", ["demo", "--out", "{tmp}/d", "--min-score", "-1"], 2),
    ("report-bad-flag", ["report", "{processed}", "--bogus"], 2),
    ("report-missing", ["report", "{tmp}/nope", "--html", "{tmp}/r.html"], 2),
    ("completion-ok", ["completion", "bash"], 0),
    ("completion-bad-shell", ["completion", "tcsh"], 2),
    ("no-command", [], 0),  # the help, as --help
    ("unknown-command", ["frobnicate"], 2),
]


@pytest.mark.parametrize(("argv", "code"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
@pytest.mark.slow
def test_exit_code(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], code: int
) -> None:
    assert in_process(expand(argv, inputs, tmp_path)) == code
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("agrisort-logs: error: ")]
    if code == 0:
        assert not errors, err
    elif code == 1:  # one line per failed input, naming it
        assert len(errors) == 1 and ("bad.mcap" in errors[0] or "Broken" in errors[0]), err
    else:
        assert len(errors) == 1 and "Traceback" not in err, err


SCRIPT_CASES = [
    ("inspect-ok", ["inspect", "{rec}", "--json"], 0),
    ("process-corrupt-among-good", ["process", "{bad}", "{rec}", "--out", "{tmp}/o", *P], 1),
    ("process-bad-flag", ["process", "{rec}", "--out", "{tmp}/o", "--bogus"], 2),
    ("inspect-corrupt", ["inspect", "{bad}"], 2),
]


@pytest.mark.parametrize(("argv", "code"), [c[1:] for c in SCRIPT_CASES], ids=[c[0] for c in SCRIPT_CASES])
@pytest.mark.slow
def test_exit_code_of_the_installed_script(
    inputs: dict[str, Path], tmp_path: Path, argv: list[str], code: int
) -> None:
    assert via_script(expand(argv, inputs, tmp_path)) == code


def test_corrupt_among_good_leaves_the_good_ones_outputs(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["process", str(inputs["bad"]), str(inputs["rec"]), "--out", str(tmp_path), "--no-progress"]
    assert main(argv) == 1
    (error,) = [line for line in capsys.readouterr().err.splitlines() if "error:" in line]
    assert str(inputs["bad"]) in error
    assert (tmp_path / "rec" / "summary.json").is_file() and not (tmp_path / "bad").exists()


def test_a_missing_recording_stops_before_any_is_processed(
    inputs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    gone = tmp_path / "typo.mcap"
    argv = ["process", str(inputs["rec"]), str(gone), "--out", str(tmp_path / "o"), "--no-progress"]
    assert main(argv) == 2
    assert f"{gone}: no such file or folder" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_help_says_the_exit_codes(capsys: pytest.CaptureFixture[str]) -> None:
    several = {"process", "batch", "track"}
    for command in ["", "track", "eval", "process", "inspect", "demo", "yield", "report", "convert", "batch",
                    "completion"]:
        with pytest.raises(SystemExit):
            main([command, "--help"] if command else ["--help"])
        text = " ".join(capsys.readouterr().out.split())
        want = EXIT_CODES_MAIN if not command else EXIT_CODES_INPUTS if command in several else EXIT_CODES
        assert " ".join(want.split()) in text, command


# ----------------------------------------------------------------------------------------------------------
# --json: one document on standard output
# ----------------------------------------------------------------------------------------------------------


def _check_track(doc: Any, inputs: dict[str, Path], tmp: Path) -> None:
    (row,) = doc["sequences"]
    assert row["name"] == "Row" and row["frames"] == FRAMES and row["tracks"] > 0
    assert row["tracker_fps"] > 0 and row["skipped_frames"] == 0 and row["skipped_files"] == []
    assert row["tracks_before_stitching"] >= row["tracks"] and row["motion_failures"] >= 0
    assert Path(row["results"]).is_file() and doc["results"] == str(tmp / "r")
    assert [f["sequence"] for f in doc["failed"]] == [str(inputs["seqs"] / "Broken")]


def _check_process(docs: list[Any], inputs: dict[str, Path], tmp: Path) -> None:
    assert [Path(d["recording"]).name for d in docs] == ["rec.mcap", "again.mcap"]
    for d in docs:
        assert d == json.loads(Path(d["outputs"]["summary"]).read_text(encoding="utf-8"))


def _check_demo(doc: Any, inputs: dict[str, Path], tmp: Path) -> None:
    (row,) = doc["yield"]
    assert row["row_id"] == "row-1" and row["true_bunches"] > 0 and row["bunches"] > 0
    assert row["true_median_width_cm"] > 0
    assert doc["scores"]["combined"]["idf1"] > 0.5 and doc["processed"]["frames"] == 40
    assert Path(doc["recording"]).is_file() and Path(doc["outputs"]["tracks"]).is_file()
    assert Path(doc["results"]).is_file()


def _check_report(doc: Any, inputs: dict[str, Path], tmp: Path) -> None:
    assert doc["html"] == str(tmp / "r.html") and (tmp / "r.html").is_file()
    assert doc["notebook"] is None and doc["figures"] and all(Path(f).is_file() for f in doc["figures"])


JSON_CASES = [
    ("track", ["track", "{seqs}", "--out", "{tmp}/r", "--json", *P], 1, _check_track),
    ("eval", ["eval", "--gt", "{seq}", "--results", "{results}", "--json"], 0,
     lambda d, i, t: d["combined"]["gt_ids"] > 0),
    ("process-json-lines", ["process", "{rec}", "{tmp}/again.mcap", "--out", "{tmp}/o", "--json", *P], 0,
     _check_process),
    ("inspect", ["inspect", "{rec}", "--json"], 0, lambda d, i, t: d["path"] == str(i["rec"])),
    ("convert", ["convert", "{processed}", "{tmp}/rec.txt", "--json"], 0,
     lambda d, i, t: d["target"] == "mot" and d["output"] == str(t / "rec.txt")),
    ("yield", ["yield", "{processed}", "--json"], 0, lambda d, i, t: d["bunches"] >= 0 and "rows" in d),
    ("batch", ["batch", "{rec}", "--out", "{tmp}/b", "--workers", "1", "--json", *P], 0,
     lambda d, i, t: d["totals"]["done"] == 1),
    ("demo", ["demo", "--out", "{tmp}/d", "--json", *P], 0, _check_demo),
    ("report", ["report", "{processed}", "--html", "{tmp}/r.html", "--figures", "{tmp}/f", "--json"], 0,
     _check_report),
]


@pytest.mark.parametrize(
    ("argv", "code", "check"), [c[1:] for c in JSON_CASES], ids=[c[0] for c in JSON_CASES]
)
@pytest.mark.slow
def test_json_output(
    inputs: dict[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    argv: list[str],
    code: int,
    check: Any,
) -> None:
    from agrisort_logs.demo import scene as demo  # render_demo makes its default DemoSpec there

    small = demo.DemoSpec(frames=40, width=480, height=270, bunches=8)
    monkeypatch.setattr(demo, "DemoSpec", lambda: small)
    shutil.copy(inputs["rec"], tmp_path / "again.mcap")
    assert in_process(expand(argv, inputs, tmp_path)) == code
    out = capsys.readouterr().out
    if argv[0] == "process":  # JSON lines: one summary per recording
        docs = [json.loads(line) for line in out.splitlines()]
        assert len(docs) == 2
        check(docs, inputs, tmp_path)
    else:
        doc = json.loads(out)
        assert check(doc, inputs, tmp_path) in (None, True)  # the _check functions assert; lambdas say
