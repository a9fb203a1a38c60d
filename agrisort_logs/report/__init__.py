"""The yield report: a notebook drawing processed recordings' bunches, rows, sizes and tracks.

- :mod:`~agrisort_logs.report.folders`: which processed folders a report covers (and the demo's);
- :mod:`~agrisort_logs.report.notebook`: run the packaged ``yield_report.ipynb`` and write it as HTML
  (needs the ``notebook`` extra: ``pip install 'agrisort-logs[notebook]'``);
- :mod:`~agrisort_logs.report.errors`: its exceptions.
"""

from agrisort_logs.report.errors import (
    NotebookExtraError,
    NotebookRunError,
    ProcessedFolderError,
    ReportError,
)
from agrisort_logs.report.folders import DEMO_OUT, DEMO_PROCESSED, find_demo, processed_folders
from agrisort_logs.report.notebook import (
    FIGURE_FILES,
    INSTALL_HINT,
    NOTEBOOK_NAME,
    execute_notebook,
    load_notebook,
    notebook_html,
    require_extra,
    run_notebook,
    write_notebook,
)

__all__ = [
    "DEMO_OUT",
    "DEMO_PROCESSED",
    "FIGURE_FILES",
    "INSTALL_HINT",
    "NOTEBOOK_NAME",
    "NotebookExtraError",
    "NotebookRunError",
    "ProcessedFolderError",
    "ReportError",
    "execute_notebook",
    "find_demo",
    "load_notebook",
    "notebook_html",
    "processed_folders",
    "require_extra",
    "run_notebook",
    "write_notebook",
]
