"""ROS 2 SQLite bags (``.db3``) cut off (a copy that stopped part way, a recorder that died): the rows that
can still be read are recovered, and the recording says it is truncated.

The bag is written with rosbags' rosbag2 Writer (sqlite3 storage), image-sized messages among small ones so
that rows spill into overflow pages; the cuts are plain prefixes of its bytes (what ``head -c`` gives).
"""

from __future__ import annotations

import random
import re
import shutil
import tempfile
from collections import Counter
from pathlib import Path

import pytest
from recordings import COMPRESSED, DET_TOPIC, FRAMES, camera_messages, db3_rows, file_state, render
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.rosbag2.enums import StoragePlugin

from agrisort_logs.errors import RecordingError
from agrisort_logs.pipeline.process import ProcessOptions, process_recording
from agrisort_logs.recording import open_recording
from agrisort_logs.rosmsgs import DETECTIONS_TYPE, make_typestore

STRING = "std_msgs/msg/String"
FRACTIONS = [0.10, 0.50, 0.90, 0.99]
IMAGE_TOPIC = "/camera/image_raw/compressed"
N = 400
"""Messages on each of /img (3 to 20 kB each) and /chatter (a few bytes)."""


def write_bag(folder: Path) -> Path:
    """A ROS 2 SQLite bag of ``N`` big /img and ``N`` small /chatter messages; returns its .db3 file."""
    store = make_typestore(2)
    rng = random.Random(8)
    string = store.types[STRING]
    with Ros2Writer(folder, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        img = writer.add_connection("/img", STRING, typestore=store)
        chatter = writer.add_connection("/chatter", STRING, typestore=store)
        for k in range(N):
            t = 1_700_000_000_000_000_000 + k * 50_000_000
            big = "".join(rng.choice("abcdef") for _ in range(rng.randint(3_000, 20_000)))
            writer.write(img, t, bytes(store.serialize_cdr(string(data=big), STRING)))
            writer.write(chatter, t + 1_000, bytes(store.serialize_cdr(string(data=f"tick {k}"), STRING)))
    (db,) = folder.glob("*.db3")
    return db


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_bag(tmp_path_factory.mktemp("db3") / "bag")


def read(path: Path) -> tuple[list[tuple[str, int, bytes]], bool, list[str], dict[str, int | None]]:
    with open_recording(path) as rec:
        topics = {tid: t.topic for tid, t in rec.topics.items()}
        msgs = [(topics[m.topic_id], m.log_time, m.data) for m in rec.messages()]
        counts = {t.topic: t.count for t in rec.topics.values()}
        return msgs, rec.truncated, [d.reason for d in rec.damage], counts


def cut_copy(db: Path, out: Path, fraction: float) -> Path:
    """A copy of the bag folder's .db3 alone (a crashed recorder writes no metadata.yaml), cut to a prefix."""
    out.mkdir(parents=True)
    cut = out / db.name
    data = db.read_bytes()
    cut.write_bytes(data[: int(len(data) * fraction)])
    return cut


@pytest.mark.parametrize("target", ["file", "folder"])
@pytest.mark.parametrize("fraction", FRACTIONS)
@pytest.mark.slow
def test_cut_db3_gives_the_readable_rows_and_says_truncated(
    bag: Path, tmp_path: Path, fraction: float, target: str
) -> None:
    original = Counter(db3_rows(bag))
    assert original.total() == 2 * N
    cut = cut_copy(bag, tmp_path / "cut", fraction)
    path = cut if target == "file" else cut.parent
    before = file_state(cut.parent)
    got, truncated, damage, counts = read(path)  # the topics are on the first pages: never refused
    assert file_state(cut.parent) == before, "reading changed the input or wrote beside it"
    assert truncated
    assert not Counter(got) - original, "a message read is not one of the original's"
    times = [t for _, t, _ in got]
    assert times == sorted(times)
    (reason,) = [r for r in damage if "recovered" in r]
    assert cut.name in reason and re.search(rf"\b{len(got)} messages\b", reason), reason
    assert counts == {
        "/img": sum(1 for m in got if m[0] == "/img"),
        "/chatter": sum(1 for m in got if m[0] == "/chatter"),
    }
    if fraction >= 0.9:  # most of the rows: at least 80% of the share of the file kept
        assert len(got) >= 0.8 * fraction * 2 * N, f"{len(got)} of {2 * N} from a {fraction:.0%} cut"
    print(f"\n{fraction:.0%} cut ({target}): {len(got)} of {2 * N} messages recovered")


def test_more_of_the_file_recovers_more(bag: Path, tmp_path: Path) -> None:
    got = []
    for f in FRACTIONS:
        msgs, truncated, _, _ = read(cut_copy(bag, tmp_path / f"cut{f}", f))
        assert truncated
        got.append(len(msgs))
    assert got == sorted(got) and got[-1] > got[0], got


def test_cut_topic_filter(bag: Path, tmp_path: Path) -> None:
    cut = cut_copy(bag, tmp_path / "cut", 0.5)
    with open_recording(cut) as rec:
        (chatter,) = [tid for tid, t in rec.topics.items() if t.topic == "/chatter"]
        some = [m.data for m in rec.messages({chatter})]
        every = [m.data for m in rec.messages() if m.topic_id == chatter]
        assert rec.truncated
    assert some == every and some


def test_cut_at_every_page_boundary_never_raises_anything_else(bag: Path, tmp_path: Path) -> None:
    """Cuts near the start too (the schema, topics and first messages pages): recovered rows or our error."""
    original = Counter(db3_rows(bag))
    data = bag.read_bytes()
    for n, size in enumerate(
        [0, 50, 100, 4096, 8192, 3 * 4096 + 7, 5 * 4096, 9 * 4096, 16 * 4096, 40 * 4096]
    ):
        cut = tmp_path / f"c{n}" / bag.name
        cut.parent.mkdir()
        cut.write_bytes(data[:size])
        try:
            got, truncated, _, _ = read(cut)
        except RecordingError as err:
            assert str(cut) in str(err) and "\n" not in str(err)
            continue
        assert truncated and not Counter(got) - original


@pytest.mark.slow
def test_cuts_inside_a_page_never_give_wrong_bytes(bag: Path, tmp_path: Path) -> None:
    """Cut inside a page, SQLite would read the page's missing end as zeros (rows with wrong bytes, 27 over
    200 such cuts of this bag when read in place): only whole pages are read."""
    original = Counter(db3_rows(bag))
    data = bag.read_bytes()
    rng = random.Random(3)
    for n in range(30):
        cut = tmp_path / f"c{n}" / bag.name
        cut.parent.mkdir()
        cut.write_bytes(data[: rng.randrange(len(data) // 20, len(data))])
        got, truncated, damage, _ = read(cut)
        assert truncated and not Counter(got) - original, f"cut at {cut.stat().st_size}: {damage}"
    assert not list(Path(tempfile.gettempdir()).glob("agrisort-db3-*")), "a recovery copy was left behind"


def test_intact_db3_is_not_truncated(bag: Path) -> None:
    got, truncated, damage, _ = read(bag)
    assert not truncated and damage == []
    assert Counter(got) == Counter(db3_rows(bag))


@pytest.mark.slow
def test_process_a_cut_db3_bag(tmp_path: Path) -> None:
    seq = render(tmp_path / "seq")
    store = make_typestore(2)
    folder = tmp_path / "full"
    with Ros2Writer(folder, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conns = [
            writer.add_connection(IMAGE_TOPIC, COMPRESSED, typestore=store),
            writer.add_connection(DET_TOPIC, DETECTIONS_TYPE, typestore=store),
        ]
        for i, t, data in camera_messages(seq, 0, 1, store=store):
            writer.write(conns[i], t, data)
    (db,) = folder.glob("*.db3")
    cut = cut_copy(db, tmp_path / "in" / "rec", 0.9)
    summary = process_recording(cut.parent, tmp_path / "out", ProcessOptions(decode_workers=0))
    assert summary.truncated and any("recovered" in d for d in summary.damage)
    (cam,) = summary.cameras
    assert 0 < cam.frames_decoded < FRAMES
    shutil.rmtree(tmp_path / "out")
