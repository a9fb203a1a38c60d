"""``requires-python`` promises only what CI tests: the version mypy checks and ruff targets."""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def test_requires_python_is_the_checked_version() -> None:
    found = re.fullmatch(r">=3\.(\d+)", PYPROJECT["project"]["requires-python"])
    assert found, PYPROJECT["project"]["requires-python"]
    minor = int(found.group(1))
    assert PYPROJECT["tool"]["mypy"]["python_version"] == f"3.{minor}"
    assert PYPROJECT["tool"]["ruff"]["target-version"] == f"py3{minor}"
    assert sys.version_info >= (3, minor)
