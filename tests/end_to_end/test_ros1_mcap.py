"""A ROS 1-profile MCAP (what `mcap convert` makes of a ROS 1 bag) in; a ROS 1-profile annotated.mcap out."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_ros1.decoder import DecoderFactory
from rosbags.rosbag1 import Reader as Ros1Reader

from agrisort_logs.pipeline.process import process_recording
from converters.recording import sequence_to_recording


def _bag_to_ros1_mcap(bag: Path, out: Path) -> None:
    with Ros1Reader(bag) as reader, out.open("wb") as fh:
        writer = Writer(fh)
        writer.start(profile="ros1", library="test")
        channels = {}
        for conn in reader.connections:
            name = conn.msgtype.replace("/msg/", "/")
            sid = writer.register_schema(name=name, encoding="ros1msg", data=conn.msgdef.data.encode())
            channels[conn.id] = writer.register_channel(
                topic=conn.topic, message_encoding="ros1", schema_id=sid, metadata={"md5sum": conn.digest}
            )
        for conn, stamp, data in reader.messages():
            writer.add_message(channels[conn.id], log_time=stamp, data=data, publish_time=stamp)
        writer.finish()


@pytest.mark.slow
def test_ros1_profile_mcap_round_trip(demo_seq: Path, tmp_path: Path) -> None:
    bag = sequence_to_recording(demo_seq, tmp_path / "row.bag", fmt="ros1").path
    rec = tmp_path / "row_ros1.mcap"
    _bag_to_ros1_mcap(bag, rec)
    summary = process_recording(rec, tmp_path / "out")
    assert summary.kind == "mcap" and summary.cameras[0].frames_decoded == 60
    out = Path(summary.outputs["annotated"])
    with out.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros1"
        counts: Counter[str] = Counter()
        ids: set[int] = set()
        for schema, channel, _message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] += 1
            assert schema is not None and schema.encoding == "ros1msg" and channel.message_encoding == "ros1"
            if channel.topic.endswith("/agrisort/annotations"):
                assert schema.name == "foxglove_msgs/ImageAnnotations"
                assert len(decoded.points) == len(decoded.texts)
                assert all(p.type == 2 and len(p.points) == 4 for p in decoded.points)
            if channel.topic.endswith("/agrisort/tracks"):
                assert schema.name == "vision_msgs/Detection2DArray"
                ids |= {d.results[0].id for d in decoded.detections}
    image = "/camera/color/image_raw/compressed"
    assert counts[image] == counts["/camera/detections"] == 60
    assert counts[f"{image}/agrisort/annotations"] == counts[f"{image}/agrisort/tracks"] == 60
    assert ids == set(range(1, summary.cameras[0].tracks + 1))
