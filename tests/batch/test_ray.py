"""The ``ray`` engine on a real local cluster bound to 127.0.0.1, its temporary and home folders in tmp."""

from __future__ import annotations

import importlib.util
import ipaddress
import os
import signal
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import psutil
import pytest
from batch.kit import (
    assert_same_outputs,
    batch_json,
    cli_command,
    environment,
    recording_of,
    run_subprocess,
    statuses,
    wait_for,
)

from agrisort_logs.batch import BatchItem, BatchOptions, EngineSettings, TaskResult, TaskSpec, run_batch
from agrisort_logs.pipeline.process import ProcessOptions

pytestmark = [
    pytest.mark.skipif(
        importlib.util.find_spec("ray") is None,
        reason="ray is not installed (pip install 'agrisort-logs[ray]')",
    ),
    pytest.mark.slow,  # a local Ray cluster: about a minute
]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Any, Path, Path]]:
    """One local cluster of 2 CPUs for the module: (ray, its HOME, its temporary folder)."""
    from agrisort_logs.batch.engines.ray import start_local_cluster

    home, temp = tmp_path_factory.mktemp("rayhome"), tmp_path_factory.mktemp("raytmp")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(home))
        ray = start_local_cluster(2, temp_dir=temp)
        try:
            yield ray, home, temp
        finally:
            ray.shutdown()


def _loopback(ip: str) -> bool:
    addr = ipaddress.ip_address(ip.split("%")[0])
    mapped = getattr(addr, "ipv4_mapped", None)
    return bool(addr.is_loopback or (mapped is not None and mapped.is_loopback))


def test_every_listener_of_the_cluster_is_on_loopback(cluster: tuple[Any, Path, Path]) -> None:
    ray, home, temp = cluster
    assert ray.get([ray.remote(lambda k: k * 2).remote(k) for k in range(4)]) == [0, 2, 4, 6]  # workers up
    ours = {p.pid: p.name() for p in psutil.Process().children(recursive=True)}
    listening = [
        (c.laddr.ip, c.laddr.port, ours[c.pid])
        for c in psutil.net_connections(kind="inet")
        if c.status == psutil.CONN_LISTEN and c.pid in ours
    ]
    names = {name for _, _, name in listening}
    assert any("gcs_server" in n for n in names) and any("raylet" in n for n in names), listening
    assert [entry for entry in listening if not _loopback(entry[0])] == []
    assert list(temp.glob("session_*")), "the session folder is in the given temporary folder"
    assert Path.home() == home and (home / ".ray").is_dir()  # Ray's own files (its auth token) in tmp too


def _items(recs: Path, *names: str) -> list[BatchItem]:
    return [BatchItem(recording_of(recs, n)) for n in names]


def test_a_batch_on_ray_gives_the_same_outputs(
    cluster: tuple[Any, Path, Path], recs: Path, tmp_path: Path, reference: Path
) -> None:
    out = tmp_path / "out"
    opts = BatchOptions(out, engine="ray", engine_settings=EngineSettings(workers=2))
    report = run_batch([*_items(recs, "a", "e"), BatchItem(recs / "bad.mcap")], ProcessOptions(), opts)
    assert statuses(out) == {"a": "done", "e": "done", "bad": "failed"}
    assert report.entries["bad"]["error_type"] == "RecordingError" and report.entries["bad"]["attempts"] == 1
    for name in ("a", "e"):
        assert_same_outputs(out / name, reference / name)
    assert cluster[0].is_initialized()  # a connection made before is used, and left open


def _killer(marker: Path) -> Callable[[TaskSpec], TaskResult]:
    """run_task, whose worker process kills itself (SIGKILL) mid-task on the first attempt."""
    flag = str(marker)

    def run(spec: TaskSpec) -> TaskResult:
        import os
        import signal
        import threading
        import time
        from pathlib import Path

        from agrisort_logs.batch.task import run_task

        if not Path(flag).exists():
            Path(flag).write_text(str(os.getpid()))

            def kill() -> None:  # once the outputs are being written
                while not list(spec.out.glob(f".{spec.name}.{os.getpid()}.*.tmp")):
                    time.sleep(0.002)
                os.kill(os.getpid(), signal.SIGKILL)

            threading.Thread(target=kill, daemon=True).start()
        return run_task(spec)

    return run


@pytest.mark.parametrize("retries", [1, 0])
def test_a_worker_killed_mid_task_is_retried_with_an_identical_result(
    cluster: tuple[Any, Path, Path], recs: Path, tmp_path: Path, reference: Path, retries: int
) -> None:
    out, marker = tmp_path / "out", tmp_path / "killed"
    settings = EngineSettings(workers=2, retries=retries, function=_killer(marker))
    report = run_batch(_items(recs, "b"), ProcessOptions(), BatchOptions(out, "ray", settings))
    entry = report.entries["b"]
    assert marker.is_file()
    if retries:
        assert entry["status"] == "done" and entry["attempts"] == 2, entry
        assert entry["worker"]["pid"] != int(marker.read_text())
        assert_same_outputs(out / "b", reference / "b")
        assert not list(out.glob(".b.*"))  # the killed attempt's staging folder was removed
    else:
        assert entry["status"] == "failed" and entry["error_type"] == "WorkerDied", entry
        assert not (out / "b").exists()


def test_the_cli_joins_a_running_cluster_by_its_address(
    cluster: tuple[Any, Path, Path], recs: Path, tmp_path: Path, reference: Path
) -> None:
    ray, home, _ = cluster
    address = ray.get_runtime_context().gcs_address
    out = tmp_path / "out"
    cmd = [*cli_command(tmp_path), "batch", str(recording_of(recs, "c")), "--out", str(out)]
    result = run_subprocess([*cmd, "--engine", "ray", "--address", address], env=environment(HOME=str(home)))
    assert result.returncode == 0, result.stderr
    assert batch_json(out)["settings"]["address"] == address and statuses(out) == {"c": "done"}
    assert_same_outputs(out / "c", reference / "c")
    assert ray.is_initialized() and ray.get(ray.remote(lambda: 1).remote()) == 1  # the cluster still runs


def test_a_task_asking_for_a_gpu_the_cluster_lacks_fails_at_once(
    cluster: tuple[Any, Path, Path], recs: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    report = run_batch(_items(recs, "c"), ProcessOptions(), BatchOptions(out, "ray", num_gpus=1))
    entry = report.entries["c"]
    assert entry["status"] == "failed" and "asks for 1 GPU(s) and the Ray cluster has 0" in entry["error"]


@pytest.mark.parametrize(
    ("signum", "code", "said"), [(signal.SIGTERM, 143, "SIGTERM"), (signal.SIGINT, 130, "Ctrl-C")]
)
def test_a_signal_to_the_whole_process_group_stops_the_batch_cleanly(
    recs: Path, tmp_path: Path, signum: int, code: int, said: str
) -> None:
    """As a scheduler stops a job: the signal reaches the driver and the local cluster's processes alike."""
    out, home = tmp_path / "out", tmp_path / "home"
    home.mkdir()
    cmd = [*cli_command(tmp_path), "batch", str(recs), "--out", str(out), "--engine", "ray", "--workers", "2"]
    proc = subprocess.Popen(
        [*cmd, "--no-progress"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=environment(HOME=str(home)),
        start_new_session=True,
    )
    try:
        # a recording's staging folder (not the temporary file of a batch.json being written)
        wait_for(lambda: [p for p in out.glob(".*.tmp") if p.is_dir()], 240, "a recording being processed")
        os.killpg(proc.pid, signum)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(30)
    assert proc.returncode == code, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert lines and lines[-1].startswith(
        f"agrisort-logs: error: interrupted ({said})"
        if code == 130
        else "agrisort-logs: error: terminated (SIGTERM)"
    ), err
    assert "Traceback" not in err and "SIGTERM received" not in err, err
    assert not [p.name for p in out.iterdir() if p.name.endswith((".tmp", ".old"))]
    assert batch_json(out)["state"] == "interrupted"


@pytest.mark.parametrize("address", ["127.0.0.1:1", "localhost"])
def test_an_address_where_no_cluster_listens_fails_at_once(recs: Path, tmp_path: Path, address: str) -> None:
    out = tmp_path / "out"
    cmd = [
        *cli_command(tmp_path),
        "batch",
        str(recording_of(recs, "c")),
        "--out",
        str(out),
        "--engine",
        "ray",
    ]
    result = run_subprocess([*cmd, "--address", address], env=environment(HOME=str(tmp_path)))
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    errors = [line for line in lines if line.startswith("agrisort-logs: ")]
    assert errors == lines[-1:] and errors[0].startswith(f"agrisort-logs: error: --address {address}: "), (
        lines
    )
    assert not (out / "c").exists()


def test_an_address_that_answers_but_is_no_ray_head_gives_up(recs: Path, tmp_path: Path) -> None:
    import socket

    with socket.socket() as listener:  # a mistyped port where something else listens
        listener.bind(("127.0.0.1", 0))
        listener.listen(8)
        address = f"127.0.0.1:{listener.getsockname()[1]}"
        out = tmp_path / "out"
        cmd = [*cli_command(tmp_path), "batch", str(recording_of(recs, "c")), "--out", str(out)]
        result = run_subprocess(
            [*cmd, "--engine", "ray", "--address", address], env=environment(HOME=str(tmp_path))
        )  # within run_subprocess's 120 s: Ray alone would retry for about ten minutes
    assert result.returncode == 2, result.stderr
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith(f"agrisort-logs: error: --address {address}: cannot join the Ray cluster"), last
    assert not (out / "c").exists()
