"""``agrisort-logs report``: the yield report notebook run for real on the demo's processed recording.

The demo runs once for the module (into ``<tmp>/out/demo``, where the notebook looks when ``OUT`` is None);
beside its recording's folder the module writes two more from the same tracks, one with rows, sizes and GNSS
positions and one with none of them, so both the "rows, sizes, map" and the "no depth, no rows" paths are
drawn whatever sensors the demo records.
"""

from __future__ import annotations

import _thread
import re
import shutil
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import nbformat
import numpy as np
import psutil
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from agrisort_logs.cli import demo as demo_cli
from agrisort_logs.cli import main
from agrisort_logs.cli import report as report_cli
from agrisort_logs.cli.common import USER_ERRORS, Parser, print_error
from agrisort_logs.count import build_bunches, write_table, yield_table
from agrisort_logs.report import (
    DEMO_OUT,
    FIGURE_FILES,
    INSTALL_HINT,
    NOTEBOOK_NAME,
    NotebookExtraError,
    NotebookRunError,
    ProcessedFolderError,
    execute_notebook,
    find_demo,
    load_notebook,
    notebook_html,
    processed_folders,
    run_notebook,
)
from agrisort_logs.report.notebook import SUMMARY_TAG, with_parameters

pytestmark = pytest.mark.slow  # the notebook run by a Jupyter kernel

REPO = Path(__file__).resolve().parents[2]
ROWS = ("row-A3", "row-B7")
VARIANT = "demo_row_rows"  # two rows, sizes, positions
BARE = "demo_row_bare"  # no rows, no sizes, no positions


def run_report(argv: Sequence[str]) -> int:
    """What ``agrisort-logs report ...`` does: the subcommand's parser and main's error handling."""
    parser = Parser(prog="agrisort-logs")
    report_cli.register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["report", *argv])
    try:
        return int(args.run(args))
    except USER_ERRORS as err:
        print_error(err)
        return 2


def ensure_tables(folder: Path, tracks: pa.Table, recording: str) -> None:
    """bunches.parquet and yield.parquet from the tracks, where process did not write them."""
    if (folder / "bunches.parquet").is_file() and (folder / "yield.parquet").is_file():
        return
    bunches = build_bunches(tracks, recording=recording)
    write_table(bunches, folder / "bunches.parquet", {"test": "report"})
    write_table(yield_table(bunches), folder / "yield.parquet", {"test": "report"})


_PER_BOX = ("row_id", "latitude", "longitude", "depth_m", "width_cm", "height_cm")


def as_recording(tracks: pa.Table, name: str, rows_and_depth: bool) -> pa.Table:
    """The tracks as another recording: walking two rows (by time), each box with a size and a position;
    or with none of these (no row, no depth, no GNSS), whatever the demo itself records."""
    n = tracks.num_rows
    added: dict[str, pa.Array] = {
        c: pa.nulls(n, pa.string() if c == "row_id" else pa.float64()) for c in _PER_BOX
    }
    if rows_and_depth:
        stamp = tracks.column("stamp_ns").to_numpy()
        later = stamp >= np.median(stamp)
        x = tracks.column("row_x").to_numpy(zero_copy_only=False).astype(np.float64)
        added = {
            "row_id": pa.array(np.where(later, ROWS[1], ROWS[0])),
            "latitude": pa.array(45.0 + 3e-5 * later),
            "longitude": pa.array(7.0 + 1e-7 * x),
            "depth_m": pa.array(np.full(n, 0.8)),
            "width_cm": pc.multiply(tracks.column("w").cast(pa.float64()), 0.05),
            "height_cm": pc.multiply(tracks.column("h").cast(pa.float64()), 0.05),
        }
    out = tracks.drop_columns([c for c in (*_PER_BOX, "recording") if c in tracks.column_names])
    out = out.append_column("recording", pa.array([name] * n))
    for column, values in added.items():
        out = out.append_column(column, values)
    return out


def write_processed(folder: Path, tracks: pa.Table, summary: Path) -> None:
    """A processed folder of one recording's tracks, as process writes it (bunches and yield from them)."""
    folder.mkdir()
    shutil.copy(summary, folder / "summary.json")
    pq.write_table(tracks, folder / "tracks.parquet")
    bunches = build_bunches(tracks, recording=folder.name)
    write_table(bunches, folder / "bunches.parquet", {"test": "report"})
    write_table(yield_table(bunches), folder / "yield.parquet", {"test": "report"})


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with ``out/demo`` (the demo's default layout) and three processed recordings under it."""
    root = tmp_path_factory.mktemp("report")
    assert main(["demo", "--out", str(root / DEMO_OUT), "--no-progress"]) == 0
    processed = root / DEMO_OUT / "processed"
    (demo,) = processed_folders(processed)
    tracks = pq.read_table(demo / "tracks.parquet")
    ensure_tables(demo, tracks, demo.name)
    write_processed(processed / VARIANT, as_recording(tracks, VARIANT, True), demo / "summary.json")
    write_processed(processed / BARE, as_recording(tracks, BARE, False), demo / "summary.json")
    return root


@pytest.fixture(scope="module")
def demo_folder(root: Path) -> Path:
    return root / DEMO_OUT / "processed" / "demo_row"


@pytest.fixture(scope="module")
def bare_folder(root: Path) -> Path:
    return root / DEMO_OUT / "processed" / BARE


@pytest.fixture(scope="module")
def cli_run(root: Path, bare_folder: Path) -> Path:
    """``agrisort-logs report`` on one recording's folder (no rows, no sizes): page, figures, notebook."""
    out = root / "cli"
    argv = [str(bare_folder), "--html", str(out / "report.html"), "--figures", str(out / "figures")]
    assert run_report([*argv, "--notebook", str(out / "executed.ipynb")]) == 0
    return out


@pytest.fixture(scope="module")
def default_run(root: Path) -> nbformat.NotebookNode:
    """The notebook with ``OUT = None``, from the folder where the demo ran: both recordings."""
    nb = with_parameters(load_notebook(), RECORDING=VARIANT)
    return execute_notebook(nb, root)


def live_children() -> list[psutil.Process]:
    """This process's kernels still running (other tests' workers, Ray's say, are not counted)."""
    out = []
    for p in psutil.Process().children(recursive=True):
        try:
            if p.status() != psutil.STATUS_ZOMBIE and "ipykernel" in " ".join(p.cmdline()):
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def tagged(nb: nbformat.NotebookNode, tag: str) -> nbformat.NotebookNode:
    (cell,) = [c for c in nb.cells if tag in c.get("metadata", {}).get("tags", [])]
    return cell


def images(cell: nbformat.NotebookNode) -> list[str]:
    return [o["data"]["image/png"] for o in cell.outputs if "image/png" in o.get("data", {})]


def text(cell: nbformat.NotebookNode) -> str:
    return "".join(o.get("text", "") for o in cell.outputs if o.output_type == "stream")


def row_ids(folder: Path) -> list[str]:
    """The yield table's row ids, as the report shows them."""
    return [r or "(unassigned)" for r in pq.read_table(folder / "yield.parquet").column("row_id").to_pylist()]


def summary_html(nb: nbformat.NotebookNode) -> str:
    (result,) = [o for o in tagged(nb, SUMMARY_TAG).outputs if o.output_type == "execute_result"]
    return str(result["data"]["text/html"])


def test_the_notebook_in_notebooks_is_the_packaged_one() -> None:
    packaged = REPO / "agrisort_logs" / "report" / NOTEBOOK_NAME
    assert (REPO / "notebooks" / NOTEBOOK_NAME).read_bytes() == packaged.read_bytes()
    nb = nbformat.reads(packaged.read_text(encoding="utf-8"), as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(not c.outputs and c.execution_count is None for c in code)  # no outputs in git
    assert "OUT = None" in tagged(nb, "parameters").source
    assert {t for c in code for t in c.metadata.get("tags", [])} >= {*FIGURE_FILES, SUMMARY_TAG}


def test_the_demo_folder_is_the_demo_commands_default() -> None:
    parser = Parser(prog="agrisort-logs")
    demo_cli.register(parser.add_subparsers(dest="command", required=True))
    assert parser.parse_args(["demo"]).out == DEMO_OUT


def test_report_draws_each_figure_and_the_summary(cli_run: Path, bare_folder: Path) -> None:
    nb = nbformat.read(cli_run / "executed.ipynb", as_version=4)
    for tag, name in FIGURE_FILES.items():
        assert len(images(tagged(nb, tag))) == 1, tag
        assert (cli_run / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in (cli_run / "figures").iterdir()) == sorted(FIGURE_FILES.values())
    assert "no bunch has a size" in text(tagged(nb, "figure-sizes"))
    assert row_ids(bare_folder) == ["(unassigned)"]
    assert "(unassigned)" in summary_html(nb)
    assert f"timeline of {BARE}:" in text(tagged(nb, "figure-timeline"))


def test_report_page_is_self_contained(cli_run: Path, bare_folder: Path) -> None:
    page = (cli_run / "report.html").read_text(encoding="utf-8")
    embedded = re.findall(r'<img[^>]+src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert len(embedded) == len(FIGURE_FILES)
    assert not re.search(r'(src|href)="(https?:)?//', page)  # nothing fetched from the web
    assert "(unassigned)" in page
    assert "import matplotlib" not in page  # outputs, not code
    assert "No description has been provided" not in page  # each figure has its alt text
    assert re.search(r"<title>\s*Yield report\s*</title>", page), page[:400]  # not nbconvert's "Notebook"
    assert "open it in Jupyter" not in page and "OUT = None" not in page  # notebook-only cells left out
    assert "Bunches per row" in page
    assert [p.name for p in cli_run.iterdir() if p.name.startswith(".")] == []  # no temporary file left
    executed = nbformat.read(cli_run / "executed.ipynb", as_version=4)
    assert str(bare_folder.resolve()) in tagged(executed, "injected-parameters").source


def test_default_out_is_the_demos_and_rows_sizes_and_map_are_drawn(
    default_run: nbformat.NotebookNode, root: Path
) -> None:
    for tag in FIGURE_FILES:
        assert len(images(tagged(default_run, tag))) == 1, tag
    assert "no bunch has a size" not in text(tagged(default_run, "figure-sizes"))
    assert f"timeline of {VARIANT}:" in text(tagged(default_run, "figure-timeline"))
    page = notebook_html(default_run)
    processed = root / DEMO_OUT / "processed"
    rows = {*row_ids(processed / "demo_row"), *ROWS, "(unassigned)"}
    assert all(row in summary_html(default_run) and row in page for row in rows)


def test_without_the_demo_the_notebook_stops_with_a_message(tmp_path: Path) -> None:
    if find_demo(tmp_path) is not None:
        pytest.skip(f"a demo output lies above {tmp_path}")
    with pytest.raises(NotebookRunError, match=r"stopped: no demo output: .*run `agrisort-logs demo` first"):
        execute_notebook(load_notebook(), tmp_path)


def test_an_unknown_recording_names_the_recordings(demo_folder: Path) -> None:
    with pytest.raises(NotebookRunError, match=r"RECORDING 'nope': no tracks of it .* recordings: demo_row"):
        run_notebook(demo_folder, None, None, recording="nope")
    assert live_children() == []  # the kernel stopped with the notebook


def test_a_cell_that_fails_is_named(tmp_path: Path, demo_folder: Path) -> None:
    broken = tmp_path / "broken"
    shutil.copytree(demo_folder, broken, ignore=shutil.ignore_patterns("*.mcap"))
    (broken / "bunches.parquet").write_bytes(b"not parquet")
    with pytest.raises(NotebookRunError, match=r"failed in cell \d+: BunchesFileError: .*bunches.parquet"):
        run_notebook(broken, tmp_path / "report.html", None)
    assert not (tmp_path / "report.html").exists()


@pytest.mark.parametrize(
    ("kind", "message"),
    [
        ("missing", r"nope: no such folder"),
        ("empty", r"not processed: no tracks.parquet here or in its sub-folders"),
        ("file", r"nope: not a folder"),
    ],
)
def test_out_that_is_not_processed_is_one_line_naming_it(
    tmp_path: Path, kind: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path if kind == "empty" else tmp_path / "nope"
    if kind == "file":
        out.write_text("not a folder")
    with pytest.raises(ProcessedFolderError, match=message):
        run_notebook(out, None, None)
    assert run_report([str(out), "--html", str(tmp_path / "r.html")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(out) in err and re.search(message, err)
    assert not (tmp_path / "r.html").exists()


def test_a_processed_folder_without_bunches_is_named(tmp_path: Path, demo_folder: Path) -> None:
    old = tmp_path / "runs" / "old_run"
    old.mkdir(parents=True)
    shutil.copy(demo_folder / "tracks.parquet", old / "tracks.parquet")
    for out in (old, old.parent):
        with pytest.raises(ProcessedFolderError, match=rf"{re.escape(str(old))}: .*bunches.parquet missing"):
            run_notebook(out, None, None)


def test_html_that_is_a_folder_is_a_usage_error(
    tmp_path: Path, demo_folder: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert run_report([str(demo_folder), "--html", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--html", "{folder}/tracks.parquet"], "--html {folder}/tracks.parquet: is in the processed folder"),
        (["--notebook", "{folder}/summary.json"], "--notebook {folder}/summary.json: is in the processed"),
        (["--figures", "{folder}"], "--figures {folder}: is in the processed folder"),
        (["--html", "{tmp}/r.x", "--notebook", "{tmp}/r.x"], "--notebook {tmp}/r.x: --html writes the same"),
    ],
)
def test_report_never_writes_over_what_it_reads_or_twice_over_one_file(
    tmp_path: Path, demo_folder: Path, capsys: pytest.CaptureFixture[str], flags: list[str], message: str
) -> None:
    folder = tmp_path / "processed"
    shutil.copytree(demo_folder, folder)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    argv = [f.format(folder=folder, tmp=tmp_path) for f in flags]
    assert run_report([str(folder), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message.format(folder=folder, tmp=tmp_path) in err, err
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    assert not (tmp_path / "r.x").exists()


def test_without_the_extra_report_names_it(
    monkeypatch: pytest.MonkeyPatch, demo_folder: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "nbclient", None)  # as if not installed
    with pytest.raises(NotebookExtraError, match="missing: nbclient"):
        run_notebook(demo_folder, None, None)
    assert run_report([str(demo_folder)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and INSTALL_HINT in err


def test_ctrl_c_stops_the_kernel_and_goes_on_up(tmp_path: Path) -> None:
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("import time\ntime.sleep(60)")])
    timer = threading.Timer(3.0, _thread.interrupt_main)  # Ctrl-C while the cell runs
    timer.start()
    started = time.monotonic()
    try:
        with pytest.raises(KeyboardInterrupt):
            execute_notebook(nb, tmp_path)
    finally:
        timer.cancel()
    assert time.monotonic() - started < 30
    assert live_children() == []
