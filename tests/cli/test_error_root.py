"""Every error raised on purpose, converters' included, reaches the user as one line and exit code 2."""

from __future__ import annotations

from pathlib import Path

import pytest

from agrisort_logs.cli import main
from agrisort_logs.errors import AgrisortLogsError
from converters import ConversionError


def test_conversion_error_derives_from_the_one_root() -> None:
    assert issubclass(ConversionError, AgrisortLogsError)


def test_demo_conversion_error_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from agrisort_logs.demo import scene as demo  # render_demo makes its default DemoSpec there

    small = demo.DemoSpec(frames=6, width=320, height=180, bunches=4)
    monkeypatch.setattr(demo, "DemoSpec", lambda: small)
    blocker = tmp_path / "recordings" / "demo_row.mcap"
    (blocker / "inside").mkdir(parents=True)  # a folder where the demo's recording must go
    assert main(["demo", "--out", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("agrisort-logs: error: ")
    assert "demo_row.mcap" in err[0] and "Traceback" not in err[0]
    assert (blocker / "inside").is_dir()  # nothing of the user's was replaced


def test_every_subcommand_registers_itself(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for name in ("track", "eval", "process", "inspect", "demo", "yield", "report", "convert", "batch"):
        assert name in out
