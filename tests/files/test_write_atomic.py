"""Tests for agrisort_logs.files: outputs appear whole or not at all."""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from pathlib import Path

import pytest

from agrisort_logs.errors import OutputError
from agrisort_logs.files import atomic_path, temp_beside, write_atomic
from agrisort_logs.mot import write_results

CONTENTS: dict[str, tuple[str | bytes | list[str] | list[bytes], bytes]] = {
    "str": ("héllo\nworld\n", "héllo\nworld\n".encode()),
    "bytes": (b"\x00\xff raw", b"\x00\xff raw"),
    "str-chunks": (["a,", "b\n", "", "c\n"], b"a,b\nc\n"),
    "bytes-chunks": ([b"\x01", b"", b"\x02\x03"], b"\x01\x02\x03"),
    "no-chunks": ([], b""),
    "empty-str": ("", b""),
}


@pytest.mark.parametrize("name", list(CONTENTS), ids=list(CONTENTS))
def test_writes_text_or_bytes(tmp_path: Path, name: str) -> None:
    data, expected = CONTENTS[name]
    path = tmp_path / "sub" / "dir" / "out.bin"  # missing folders are created
    write_atomic(path, data)
    assert path.read_bytes() == expected
    assert sorted(p.name for p in path.parent.iterdir()) == ["out.bin"]


def test_generator_is_consumed_lazily(tmp_path: Path) -> None:
    path = tmp_path / "lines.txt"
    write_atomic(path, (f"{k}\n" for k in range(3)))
    assert path.read_text(encoding="utf-8") == "0\n1\n2\n"


def test_replaces_an_existing_file(tmp_path: Path) -> None:
    path = tmp_path / "out.txt"
    path.write_text("old", encoding="utf-8")
    write_atomic(path, "new")
    assert path.read_text(encoding="utf-8") == "new"
    assert list(tmp_path.iterdir()) == [path]


def test_new_file_gets_the_permissions_of_a_plain_new_file(tmp_path: Path) -> None:
    path = tmp_path / "out.txt"
    write_atomic(path, "x")
    plain = tmp_path / "plain.txt"
    plain.write_text("x", encoding="utf-8")
    assert path.stat().st_mode & 0o777 == plain.stat().st_mode & 0o777


def failing_midway(exc: BaseException) -> Iterator[str]:
    yield "first line\n"
    yield "second line\n"
    raise exc


def test_writer_failing_midway_leaves_no_file_and_no_temp(tmp_path: Path) -> None:
    path = tmp_path / "out" / "results.txt"
    with pytest.raises(RuntimeError, match="boom"):  # not an OSError: propagates unchanged
        write_atomic(path, failing_midway(RuntimeError("boom")))
    assert not path.exists()
    assert list(path.parent.iterdir()) == []


def test_writer_failing_midway_keeps_the_old_file(tmp_path: Path) -> None:
    path = tmp_path / "results.txt"
    path.write_text("old results\n", encoding="utf-8")
    with pytest.raises(KeyboardInterrupt):
        write_atomic(path, failing_midway(KeyboardInterrupt()))
    assert path.read_text(encoding="utf-8") == "old results\n"
    assert list(tmp_path.iterdir()) == [path]


def test_os_error_midway_is_an_output_error_naming_the_file(tmp_path: Path) -> None:
    path = tmp_path / "results.txt"
    with pytest.raises(OutputError) as info:
        write_atomic(
            path, failing_midway(OSError(28, "No space left on device")), what="results", hint="free space"
        )
    assert str(info.value) == f"{path}: cannot write results ([Errno 28] No space left on device); free space"
    assert isinstance(info.value.__cause__, OSError)
    assert list(tmp_path.iterdir()) == []


def test_unwritable_folder_is_an_output_error_naming_the_path(tmp_path: Path) -> None:
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("a file where a folder should be", encoding="utf-8")
    path = blocker / "out.txt"
    with pytest.raises(OutputError) as info:
        write_atomic(path, "x")
    message = str(info.value)
    assert message.startswith(f"{path}: cannot write output (")
    assert message.endswith("); check the output folder")
    assert isinstance(info.value.__cause__, OSError)
    assert blocker.read_text(encoding="utf-8") == "a file where a folder should be"


def test_write_results_keeps_its_message(tmp_path: Path) -> None:
    blocker = tmp_path / "out"
    blocker.write_text("", encoding="utf-8")
    path = blocker / "seq.txt"
    with pytest.raises(OutputError, match=re.escape(f"{path}: cannot write results (")) as info:
        write_results(path, [(1, 1, 1.0, 2.0, 3.0, 4.0, 0.5)])
    assert str(info.value).endswith("; check the --out folder")
    cause = info.value.__cause__
    assert isinstance(cause, OSError)
    assert str(info.value) == f"{path}: cannot write results ({cause}); check the --out folder"


# ----------------------------------------------------------------------------- atomic_path


def test_atomic_path_commits_on_success(tmp_path: Path) -> None:
    path = tmp_path / "new" / "table.json"
    with atomic_path(path) as tmp:
        assert tmp.parent == path.parent
        assert tmp.name.startswith(".table.json.")
        assert not path.exists()
        tmp.write_text("{}", encoding="utf-8")
    assert path.read_text(encoding="utf-8") == "{}"
    assert list(path.parent.iterdir()) == [path]


def test_atomic_path_removes_the_temp_when_the_block_fails(tmp_path: Path) -> None:
    path = tmp_path / "table.json"
    path.write_text("old", encoding="utf-8")
    with pytest.raises(OSError, match="disk full"), atomic_path(path) as tmp:  # OSError stays OSError
        tmp.write_text("half", encoding="utf-8")
        raise OSError("disk full")
    assert path.read_text(encoding="utf-8") == "old"
    assert list(tmp_path.iterdir()) == [path]


def test_atomic_path_and_temp_beside_report_an_unwritable_folder(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("", encoding="utf-8")
    path = blocker / "out.json"
    with pytest.raises(OutputError, match=re.escape(f"{path}: cannot write here (")):
        temp_beside(path)
    with pytest.raises(OutputError, match=re.escape(f"{path}: cannot write here (")), atomic_path(path):
        pass
    assert os.listdir(tmp_path) == ["file"]
