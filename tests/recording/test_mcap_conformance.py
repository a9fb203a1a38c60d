"""The MCAP format's conformance suite (../shared/conformance/mcap): every file read as its ``.json`` says.

Each ``.mcap`` of the suite has beside it the records a reader must find. As the suite's own runners
compare (foxglove/mcap ``tests/conformance/scripts/run-tests``), a reader must give every distinct
Schema and Channel (by id), every Message in log-time order (ties in file order), and every Attachment
and Metadata record. Here they are read through the project's reader (``open_recording``), and
``inspect --json`` (the command line, in-process) must count every topic's messages and give its type.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from conftest import SHARED

from agrisort_logs.cli import main
from agrisort_logs.recording.mcap.reader import McapFileReader
from agrisort_logs.recording.model import normalise_type
from agrisort_logs.recording.opening import open_recording

SUITE = SHARED / "conformance" / "mcap"
FILES = sorted(SUITE.glob("*/*.mcap")) if SUITE.is_dir() else []
pytestmark = pytest.mark.skipif(not FILES, reason=f"the MCAP conformance suite is not at {SUITE}")


def _fields(record: dict[str, Any]) -> dict[str, Any]:
    return dict(record["fields"])


def _bytes(values: list[str]) -> bytes:
    return bytes(int(v) for v in values)


def _expected(mcap: Path) -> dict[str, Any]:
    """What the suite says a reader must find, in the runners' terms."""
    records = json.loads(mcap.with_suffix(".json").read_text())["records"]
    schemas: dict[int, tuple[str, str, bytes]] = {}
    channels: dict[int, tuple[str, str, int, dict[str, str]]] = {}
    messages, attachments, metadata = [], [], []
    for rec in records:
        f = _fields(rec)
        if rec["type"] == "Schema":
            schemas.setdefault(int(f["id"]), (f["name"], f["encoding"], _bytes(f["data"])))
        elif rec["type"] == "Channel":
            channels.setdefault(
                int(f["id"]), (f["topic"], f["message_encoding"], int(f["schema_id"]), f["metadata"])
            )
        elif rec["type"] == "Message":
            messages.append(
                (
                    int(f["channel_id"]),
                    int(f["sequence"]),
                    int(f["log_time"]),
                    int(f["publish_time"]),
                    _bytes(f["data"]),
                )
            )
        elif rec["type"] == "Attachment":
            attachments.append(
                (f["name"], f["media_type"], int(f["log_time"]), int(f["create_time"]), _bytes(f["data"]))
            )
        elif rec["type"] == "Metadata":
            metadata.append((f["name"], f["metadata"]))
    messages.sort(key=lambda m: m[2])  # stable: ties keep their file order
    return {
        "schemas": schemas,
        "channels": channels,
        "messages": messages,
        "attachments": attachments,
        "metadata": metadata,
    }


def _check_file(mcap: Path, capsys: pytest.CaptureFixture[str]) -> None:
    want = _expected(mcap)
    reader = McapFileReader(mcap)
    try:
        used = {c[2] for c in want["channels"].values()}
        assert {
            sid: (s.name, s.encoding, bytes(s.data)) for sid, s in reader.schemas.items() if sid in used
        } == {sid: s for sid, s in want["schemas"].items() if sid in used}
        assert {
            cid: (c.topic, c.message_encoding, c.schema_id, dict(c.metadata))
            for cid, c in reader.channels.items()
        } == want["channels"]
    finally:
        reader.fh.close()
    with open_recording(mcap) as rec:
        got = [(m.topic_id, m.sequence, m.log_time, m.publish_time, m.data) for m in rec.messages()]
        assert got == want["messages"]
        assert [(a.name, a.media_type, a.log_time, a.create_time, a.data) for a in rec.attachments()] == want[
            "attachments"
        ]
        assert list(rec.metadata()) == want["metadata"]
        assert not rec.damage, [d.reason for d in rec.damage]
        times = [m[2] for m in want["messages"]]
        assert rec.time_range == ((min(times), max(times)) if times else None)
    assert main(["inspect", "--json", str(mcap)]) == 0
    report = json.loads(capsys.readouterr().out)
    counts: dict[str, int] = {}
    for m in want["messages"]:
        topic = want["channels"][m[0]][0]
        counts[topic] = counts.get(topic, 0) + 1
    types = {}
    for topic, _enc, sid, _meta in want["channels"].values():
        types[topic] = normalise_type(want["schemas"][sid][0]) if sid in want["schemas"] else ""
    assert {t["topic"]: t["count"] for t in report["topics"]} == {t: counts.get(t, 0) for t in types}
    assert {t["topic"]: t["msgtype"] for t in report["topics"]} == types
    assert report["start_ns"] == (min(times) if times else None)


@pytest.mark.parametrize("group", sorted({f.parent.name for f in FILES}) or ["none"])
@pytest.mark.slow
def test_conformance_suite(group: str, capsys: pytest.CaptureFixture[str]) -> None:
    """Every file of one input group (OneMessage, TenMessages...): its records, and inspect's counts."""
    failures = []
    files = [f for f in FILES if f.parent.name == group]
    for mcap in files:
        try:
            _check_file(mcap, capsys)
        except Exception as err:  # collect every failing file, then report them all
            failures.append(f"{mcap.name}: {type(err).__name__}: {str(err)[:300]}")
    assert not failures, f"{len(failures)} of {len(files)} files fail:\n" + "\n".join(failures)
