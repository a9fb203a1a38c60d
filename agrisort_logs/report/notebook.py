"""Run the packaged yield-report notebook on processed folders, and render it as one HTML page.

The notebook (``yield_report.ipynb``, shipped in this package) reads the tables of processed recording
folders and draws the bunches per row, the bunches along each row, their sizes and a timeline of tracks,
ending with the yield table. :func:`run_notebook` fills in its parameters, executes it with nbclient on a
kernel of this very Python (so the kernel sees this environment's ``agrisort_logs``) and writes the page.

Everything here needs the ``notebook`` extra (matplotlib, pandas, nbformat, nbclient, ipykernel,
nbconvert), imported only when used: :func:`require_extra` says, in one line, what to install.
"""

from __future__ import annotations

import atexit
import copy
import importlib.util
import logging
import os
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agrisort_logs.files import write_atomic
from agrisort_logs.report.errors import NotebookExtraError, NotebookRunError
from agrisort_logs.report.folders import processed_folders

if TYPE_CHECKING:
    from nbformat import NotebookNode

__all__ = [
    "EXTRA_MODULES",
    "FIGURE_FILES",
    "INSTALL_HINT",
    "NOTEBOOK_NAME",
    "NOTEBOOK_ONLY_TAG",
    "PAGE_TITLE",
    "PARAMETERS_TAG",
    "SUMMARY_TAG",
    "execute_notebook",
    "load_notebook",
    "notebook_html",
    "require_extra",
    "run_notebook",
    "with_parameters",
    "write_notebook",
]

NOTEBOOK_NAME = "yield_report.ipynb"
"""The packaged notebook's file name (in ``agrisort_logs/report/``; ``notebooks/`` holds the same file)."""
EXTRA_MODULES = ("matplotlib", "pandas", "nbformat", "nbclient", "ipykernel", "nbconvert")
"""The modules of the ``notebook`` extra."""
INSTALL_HINT = "pip install 'agrisort-logs[notebook]'"
"""How to install the ``notebook`` extra."""
PARAMETERS_TAG = "parameters"
"""The tag of the notebook's parameters cell (papermill's convention); the values given follow it."""
SUMMARY_TAG = "summary"
"""The tag of the cell that shows the yield table."""
FIGURE_FILES = {
    "figure-bunches-per-row": "bunches_per_row.png",
    "figure-along-rows": "bunches_along_rows.png",
    "figure-sizes": "bunch_sizes.png",
    "figure-timeline": "track_timeline.png",
}
"""Each figure cell's tag -> the PNG the cell saves in ``FIGURES`` (when that parameter is set)."""

NOTEBOOK_ONLY_TAG = "notebook-only"
"""The tag of the notebook's cells that only a notebook reader needs; the HTML page leaves them out."""
PAGE_TITLE = "Yield report"
"""The HTML page's title (nbconvert's default would be "Notebook")."""

_INJECTED_TAG = "injected-parameters"
_CLIENT_LOG = logging.getLogger(f"{__name__}.nbclient")  # nbclient's messages (its warnings reach stderr)
_PAGE_TEMPLATE = "agrisort_report.html.j2"
# JupyterLab's page without the scripts it would fetch from the web (require.js, MathJax), each figure
# described by its cell's "alt" metadata
_PAGE = (
    "{%- extends 'lab/index.html.j2' -%}"
    "{%- block html_head_js_requirejs -%}{%- endblock html_head_js_requirejs -%}"
    "{%- block html_head_js_mathjax -%}{%- endblock html_head_js_mathjax -%}"
    "{%- block data_png scoped -%}"
    "{%- set alt = cell.metadata.get('alt', 'A figure') | escape_html -%}"
    "{{ super() | replace('<img ', '<img alt=\"' ~ alt ~ '\" ', 1) }}"
    "{%- endblock data_png -%}"
)


def _untyped(module: str) -> Any:
    """``module`` imported, typed Any: nbformat's and nbconvert's functions have no annotations."""
    return importlib.import_module(module)


def require_extra() -> None:
    """Check that the ``notebook`` extra is installed.

    Raises:
        NotebookExtraError: A module of :data:`EXTRA_MODULES` is missing (the message names the
            modules and :data:`INSTALL_HINT`).
    """
    missing = []
    for name in EXTRA_MODULES:
        try:
            found = importlib.util.find_spec(name) is not None
        except (ImportError, ValueError):  # a parent package that fails, a module set to None in sys.modules
            found = False
        if not found:
            missing.append(name)
    if missing:
        raise NotebookExtraError(
            f"the report needs the notebook extra (missing: {', '.join(missing)}); install it: {INSTALL_HINT}"
        )


def load_notebook() -> NotebookNode:
    """The packaged report notebook, as written (no outputs, default parameters).

    Raises:
        NotebookExtraError: The ``notebook`` extra is not installed.
    """
    require_extra()
    nbformat = _untyped("nbformat")
    text = resources.files("agrisort_logs.report").joinpath(NOTEBOOK_NAME).read_text(encoding="utf-8")
    nb: NotebookNode = nbformat.reads(text, as_version=4)
    return nb


def with_parameters(nb: NotebookNode, **values: str | None) -> NotebookNode:
    """``nb`` with a cell setting ``values`` right after its parameters cell, as papermill does.

    Args:
        nb: A notebook with a cell tagged :data:`PARAMETERS_TAG`.
        **values: Parameter name -> a string or None (written as Python literals).

    Returns:
        A copy of ``nb``; ``nb`` itself is not changed.

    Raises:
        NotebookRunError: ``nb`` has no parameters cell.
    """
    import copy

    nbformat = _untyped("nbformat")
    out = copy.deepcopy(nb)
    tagged = [i for i, c in enumerate(out.cells) if PARAMETERS_TAG in c.get("metadata", {}).get("tags", [])]
    if not tagged:
        raise NotebookRunError(
            f"the report notebook has no cell tagged {PARAMETERS_TAG!r}; reinstall agrisort-logs"
        )
    source = "\n".join(f"{name} = {value!r}" for name, value in values.items())
    cell = nbformat.v4.new_code_cell(source, metadata={"tags": [_INJECTED_TAG]})
    out.cells.insert(tagged[0] + 1, cell)
    return out


def _kernel_manager(sockets: Path) -> Any:
    """A kernel manager whose kernel is this Python's ipykernel, whatever kernel specs are installed.

    A ``python3`` kernel spec in the user's Jupyter folder (it comes before this environment's) could
    name another Python, without agrisort_logs; the report always runs on this one. Where Unix sockets
    exist the kernel talks over them, in the private folder ``sockets``, rather than over local TCP.
    """
    from jupyter_client.kernelspec import KernelSpec, KernelSpecManager
    from jupyter_client.manager import AsyncKernelManager

    class ThisPython(KernelSpecManager):
        def get_kernel_spec(self, kernel_name: str) -> KernelSpec:
            return KernelSpec(
                argv=[sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
                display_name="Python 3 (agrisort-logs)",
                language="python",
                resource_dir="",
            )

    km = AsyncKernelManager(kernel_name="python3", kernel_spec_manager=ThisPython())
    if os.name == "posix":
        km.transport, km.ip = "ipc", str(sockets / "kernel")
    return km


def _failure(nb: NotebookNode, err: BaseException) -> NotebookRunError:
    """The one-line error for a notebook that stopped: the failing cell's tag and its exception."""
    ename, evalue = getattr(err, "ename", type(err).__name__), getattr(err, "evalue", str(err))
    if ename == "SystemExit":  # the notebook's own clean stop: its message says it all
        return NotebookRunError(f"the report notebook stopped: {evalue}")
    where = ""
    for i, cell in enumerate(nb.cells):
        if any(o.get("output_type") == "error" for o in cell.get("outputs", [])):
            tags = cell.get("metadata", {}).get("tags", [])
            where = f" in cell {i}" + (f" ({tags[0]})" if tags else "")
            break
    return NotebookRunError(f"the report notebook failed{where}: {ename}: {evalue}")


def execute_notebook(nb: NotebookNode, cwd: Path, *, timeout_s: int = 600) -> NotebookNode:
    """Execute ``nb`` in place, on a kernel of this Python started in ``cwd``.

    Args:
        nb: The notebook; its outputs are replaced.
        cwd: The kernel's working folder (where relative paths in the notebook start).
        timeout_s: Longest a cell may run.

    Returns:
        ``nb``, executed.

    Raises:
        NotebookExtraError: The ``notebook`` extra is not installed.
        NotebookRunError: A cell raised or timed out, or the kernel died or did not start.
    """
    require_extra()
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError

    with tempfile.TemporaryDirectory(prefix="agrisort-report-") as sockets:
        km = _kernel_manager(Path(sockets))
        client = NotebookClient(
            nb, km=km, timeout=timeout_s, resources={"metadata": {"path": str(cwd)}}, log=_CLIENT_LOG
        )
        try:
            _in_worker(lambda: client.execute(cleanup_kc=True), km)  # cleanup_kc: the kernel stops after
        except (CellExecutionError, CellTimeoutError, DeadKernelError) as err:
            raise _failure(nb, err) from err
        except RuntimeError as err:  # jupyter_client: the kernel did not start or did not answer
            raise NotebookRunError(f"the report notebook's kernel failed: {err}") from err
        finally:
            # nbclient leaves its exit-time kernel cleanup registered when the kernel fails to start;
            # the kernel is gone by now, and that cleanup would fail with a traceback at exit
            cleanup = getattr(client, "_cleanup_kernel", None)
            if cleanup is not None:
                atexit.unregister(cleanup)
    return nb


def _in_worker(job: Callable[[], object], km: Any) -> None:
    """Run ``job`` in a thread, so that Ctrl-C and SIGTERM stay this thread's (the command line's) to handle.

    nbclient, run in the main thread, takes both signals over to shut its kernel down and then fails with
    a traceback. Here a signal interrupts the wait instead: the kernel (in a session of its own, so the
    terminal's Ctrl-C does not reach it) is killed and the KeyboardInterrupt (or the command line's
    Terminated) goes on up, once the worker has ended (a kernel that starts meanwhile is killed too). An
    exception of ``job`` is raised here.
    """
    failed: list[BaseException] = []
    done = threading.Event()  # not Thread.join: one interrupted leaves is_alive() False for a live thread

    def work() -> None:
        try:
            job()
        except BaseException as err:  # handed over to the caller's thread
            failed.append(err)
        finally:
            done.set()

    threading.Thread(target=work, name="agrisort-report-notebook", daemon=True).start()
    try:
        while not done.wait(0.1):
            pass
    except BaseException:
        _CLIENT_LOG.setLevel(logging.CRITICAL)  # the kernel is killed on purpose: no "kernel died" warning
        deadline = time.monotonic() + 30
        while not done.is_set() and time.monotonic() < deadline:  # a kernel still starting is killed too
            process = getattr(getattr(km, "provisioner", None), "process", None)
            if process is not None and process.poll() is None:
                process.kill()
            done.wait(0.1)
        _CLIENT_LOG.setLevel(logging.NOTSET)
        raise
    if failed:
        raise failed[0]


def notebook_html(nb: NotebookNode) -> str:
    """``nb`` as one self-contained HTML page: outputs only, figures inline as base64 PNG.

    The page is titled :data:`PAGE_TITLE`; cells tagged :data:`NOTEBOOK_ONLY_TAG` (how to run the
    notebook, what its parameters do) are left out.

    Raises:
        NotebookExtraError: The ``notebook`` extra is not installed.
    """
    require_extra()
    from jinja2 import DictLoader

    exporter = _untyped("nbconvert").HTMLExporter(
        template_name="lab",
        template_file=_PAGE_TEMPLATE,
        extra_loaders=[DictLoader({_PAGE_TEMPLATE: _PAGE})],
        exclude_input=True,
        exclude_input_prompt=True,
        exclude_output_prompt=True,
        embed_images=True,
    )
    page = copy.deepcopy(nb)
    page.cells = [c for c in nb.cells if NOTEBOOK_ONLY_TAG not in c.get("metadata", {}).get("tags", [])]
    body, _ = exporter.from_notebook_node(page, resources={"metadata": {"name": PAGE_TITLE}})
    return str(body)


def write_notebook(nb: NotebookNode, path: Path) -> None:
    """Write ``nb`` as an ``.ipynb`` file, whole or not at all.

    Raises:
        OutputError: The file cannot be written.
    """
    write_atomic(path, _untyped("nbformat").writes(nb), what="the notebook", hint="check the --notebook path")


def run_notebook(
    out: Path,
    html: Path | None,
    figures: Path | None,
    *,
    recording: str | None = None,
    timeout_s: int = 600,
) -> NotebookNode:
    """Execute the report notebook on processed folders; write its HTML page and figures.

    Args:
        out: A processed recording's folder (``agrisort-logs process REC --out OUT`` writes
            ``OUT/<name>/``) or a folder of them.
        html: Where to write the page (atomically); None writes none.
        figures: A folder for the figures as PNG (:data:`FIGURE_FILES`); None saves none.
        recording: The recording whose tracks the timeline draws; None: the first folder's.
        timeout_s: Longest a cell may run.

    Returns:
        The executed notebook (with its outputs).

    Raises:
        NotebookExtraError: The ``notebook`` extra is not installed.
        ProcessedFolderError: ``out`` is missing, not processed, or lacks a table (naming the folder).
        NotebookRunError: The notebook stopped (a cell raised, timed out, or the kernel failed).
        OutputError: The page cannot be written.
    """
    require_extra()
    out = out.resolve()
    processed_folders(out)  # the same check the notebook makes, before a kernel starts
    nb = with_parameters(
        load_notebook(),
        OUT=str(out),
        FIGURES=None if figures is None else str(figures.resolve()),
        RECORDING=recording,
    )
    execute_notebook(nb, Path.cwd(), timeout_s=timeout_s)
    if html is not None:
        write_atomic(html, notebook_html(nb), what="the report", hint="check the --html path")
    return nb
