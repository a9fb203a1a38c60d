"""Text from the inputs (file names, row ids, sequence names) as cells of the markdown tables printed.

A cell is one line with its ``|`` escaped, so that no name can end a cell early or start a row of its own.
"""

from __future__ import annotations

__all__ = ["cell"]


def cell(text: object) -> str:
    """``text`` as one markdown table cell: on one line, its backslashes and pipes escaped."""
    return " ".join(str(text).split()).replace("\\", "\\\\").replace("|", "\\|")
