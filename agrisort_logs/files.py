"""Temporary output files that become their final name only when complete."""

from __future__ import annotations

import itertools
import os
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from agrisort_logs.errors import OutputError

__all__ = [
    "atomic_path",
    "current_umask",
    "make_temp_folder",
    "temp_beside",
    "temp_folder_beside",
    "write_atomic",
]


def current_umask() -> int:
    """The process's umask, read without changing it where Linux shows it (``/proc/self/status``).

    Elsewhere it is set and put back, which another thread creating a file at that instant could notice.
    """
    try:
        for line in Path("/proc/self/status").read_text(encoding="ascii").splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o077)
    os.umask(mask)
    return mask


def _create_temp(path: Path) -> Path:
    """Create the temporary file of :func:`temp_beside`; OSError when the folder cannot be written."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~current_umask())
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return Path(tmp)


def make_temp_folder(parent: Path, prefix: str) -> Path:
    """Create a new folder ``<prefix><random>.tmp`` in ``parent`` with the permissions ``mkdir`` gives.

    ``tempfile.mkdtemp`` makes it 0700 whatever the umask; an output folder renamed into place from it
    would stay unreadable to other users (and to the other nodes of a shared file system).

    Args:
        parent: An existing folder.
        prefix: The start of the folder's name.

    Returns:
        The empty folder.

    Raises:
        OSError: It cannot be created.
    """
    folder = Path(tempfile.mkdtemp(prefix=prefix, suffix=".tmp", dir=parent))
    try:
        os.chmod(folder, 0o777 & ~current_umask())
    except BaseException:
        folder.rmdir()
        raise
    return folder


def temp_beside(path: Path) -> Path:
    """Create an empty hidden temporary file next to ``path``, with the permissions a new file would get.

    Write to it, then ``os.replace`` it onto ``path``: readers see the whole file or none.

    Args:
        path: The final file; its folder is created when missing.

    Returns:
        The temporary file, ``.<name>.<random>.tmp`` in ``path``'s folder.

    Raises:
        OutputError: The folder cannot be created or written.
    """
    try:
        return _create_temp(path)
    except OSError as err:
        raise OutputError(f"{path}: cannot write here ({err.strerror}); check the output folder") from err


@contextmanager
def _replacing(tmp: Path, path: Path) -> Iterator[Path]:
    """Yield ``tmp``; rename it onto ``path`` when the block succeeds, delete it when anything fails."""
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Give a temporary path to write ``path`` through: it becomes ``path`` only if the block succeeds.

    The temporary file comes from :func:`temp_beside`. When the block ends normally it is renamed onto
    ``path`` with ``os.replace`` (readers see the old file or the whole new one); when the block raises, or
    the rename fails, it is deleted and the exception propagates unchanged (an ``OSError`` stays an
    ``OSError``, so the caller words its own message).

    Example::

        with atomic_path(out) as tmp:
            tmp.write_text(text, encoding="utf-8")

    Args:
        path: The final file; its folder is created when missing.

    Yields:
        The empty temporary file, beside ``path``.

    Raises:
        OutputError: The temporary file cannot be created (from :func:`temp_beside`).
    """
    with _replacing(temp_beside(path), path) as tmp:
        yield tmp


def write_atomic(
    path: Path,
    data: str | bytes | Iterable[str] | Iterable[bytes],
    *,
    what: str = "output",
    hint: str = "check the output folder",
) -> None:
    """Write ``path`` whole or not at all: through a temporary file renamed onto it when complete.

    Text is written as UTF-8. When writing fails at any point (the folder cannot be created, the disk is
    full, an iterable of chunks raises midway) the temporary file is deleted and ``path`` is left as it
    was.

    Args:
        path: The file to write; its folder is created when missing.
        data: The content: one ``str`` or ``bytes``, or an iterable of ``str`` chunks or of ``bytes``
            chunks (written in order, without separators; a generator is consumed lazily).
        what: What the file holds, for the error message (``"results"``).
        hint: What the user can do, for the error message (``"check the --out folder"``).

    Raises:
        OutputError: An ``OSError`` occurred; the message is
            ``f"{path}: cannot write {what} ({err}); {hint}"`` and the ``OSError`` is its cause. Any
            other exception (one raised by ``data``'s iterator, say) propagates unchanged.
    """
    try:
        chunks: Iterable[Any]  # all str or all bytes
        if isinstance(data, (str, bytes)):
            binary, chunks = isinstance(data, bytes), [data]
        else:
            iterator = iter(data)
            first = next(iterator, "")  # peeked to choose text or binary mode
            binary, chunks = isinstance(first, bytes), itertools.chain([first], iterator)
        with _replacing(_create_temp(path), path) as tmp:
            if binary:
                with tmp.open("wb") as out:
                    out.writelines(chunks)
            else:
                with tmp.open("w", encoding="utf-8") as text:
                    text.writelines(chunks)
    except OSError as err:
        raise OutputError(f"{path}: cannot write {what} ({err}); {hint}") from err


def temp_folder_beside(path: Path) -> Path:
    """Create an empty hidden temporary folder next to ``path`` (for outputs that are folders).

    Write the output inside it, then ``os.replace`` it onto ``path`` and remove the folder.

    Raises:
        OutputError: The folder cannot be created.
    """
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return make_temp_folder(path.parent, f".{path.name}.")
    except OSError as err:
        raise OutputError(f"{path}: cannot write here ({err.strerror}); check the output folder") from err
