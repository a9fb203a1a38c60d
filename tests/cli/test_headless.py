"""The installed command line on a headless machine: no GUI OpenCV, and every subcommand starts without libGL.

A slim container image or a Ray worker has no ``libGL.so.1``. The GUI ``opencv-python`` build needs it and,
installed beside ``opencv-python-headless``, takes over ``cv2`` (TrackEval's wheel requires it, so
``scripts/setup.sh`` installs TrackEval with ``--no-deps``). Here the console script of the environment
that runs the tests is started with an unloadable ``libGL.so.1`` first on ``LD_LIBRARY_PATH``: the dynamic
loader picks it before the system's copy and fails on it, as on a machine without one.
"""

from __future__ import annotations

import importlib.metadata
import os
import subprocess
import sys
from pathlib import Path

import pytest

from agrisort_logs.cli.reference import command_helps

SCRIPT = Path(sys.executable).parent / "agrisort-logs"
SUBCOMMANDS = [name for name in command_helps() if name]


@pytest.fixture(scope="module")
def no_libgl(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """This process's environment with an unloadable libGL.so.1 first on the loader's search path."""
    folder = tmp_path_factory.mktemp("nolibgl")
    (folder / "libGL.so.1").write_bytes(b"")  # "file too short": the loader gives up, as without one
    env = dict(os.environ)
    env["LD_LIBRARY_PATH"] = os.pathsep.join(p for p in (str(folder), env.get("LD_LIBRARY_PATH", "")) if p)
    return env


def test_the_gui_opencv_is_not_installed() -> None:
    with pytest.raises(importlib.metadata.PackageNotFoundError):
        importlib.metadata.distribution("opencv-python")
    assert importlib.metadata.distribution("opencv-python-headless")
    assert importlib.metadata.distribution("trackeval").version == "1.3.0"  # installed, without its deps


def test_the_check_would_catch_the_gui_opencv(no_libgl: dict[str, str]) -> None:
    """The environment above does stop a library that links libGL.so.1 (here: loaded by name)."""
    probe = subprocess.run(
        [sys.executable, "-c", "import ctypes; ctypes.CDLL('libGL.so.1')"],
        env=no_libgl, capture_output=True, text=True, timeout=60, check=False,
    )
    assert probe.returncode == 1
    assert "libGL.so.1" in probe.stderr


@pytest.mark.parametrize("command", ["", *SUBCOMMANDS])
@pytest.mark.slow
def test_every_subcommand_starts_without_libgl(command: str, no_libgl: dict[str, str]) -> None:
    argv = [str(SCRIPT), *([command] if command else []), "--help"]
    done = subprocess.run(argv, env=no_libgl, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    assert "usage: agrisort-logs" in done.stdout


@pytest.mark.slow
def test_opencv_and_trackeval_work_without_libgl(no_libgl: dict[str, str]) -> None:
    """What ``eval`` and the image decoding load, imported and used in a process without libGL."""
    code = (
        "import cv2, numpy, trackeval; "
        "ok, png = cv2.imencode('.png', numpy.zeros((4, 4, 3), numpy.uint8)); "
        "assert ok and cv2.imdecode(png, cv2.IMREAD_COLOR).shape == (4, 4, 3); print('fine')"
    )
    done = subprocess.run([sys.executable, "-c", code], env=no_libgl, capture_output=True, text=True,
                          timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout == "fine\n"  # TrackEval's import prints nothing (its optional dependencies are met)
