"""Reads a holospray trial recording with the official `mcap` reader (PyPI) and checks its
channels, schemas and message counts. Used by .ci/run.

    python3 tests/python/check_mcap.py out/trial.mcap out/metrics.json [--stopped-by operator]
"""
import json
import sys

from mcap.reader import make_reader

path, metrics_path = sys.argv[1], sys.argv[2]
stopped_by = sys.argv[4] if len(sys.argv) > 4 and sys.argv[3] == "--stopped-by" else None
metrics = json.load(open(metrics_path))

with open(path, "rb") as f:
    reader = make_reader(f)
    header = reader.get_header()
    summary = reader.get_summary()
    assert summary is not None, "no summary section: the file was not finished"
    assert header.profile == "holospray", header.profile
    topics = {c.topic: c for c in summary.channels.values()}
    counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    schema = {t: summary.schemas[c.schema_id] for t, c in topics.items()}

    expected = {
        "/holospray/run": ("holospray.Run", "jsonschema", "json"),
        "/mocap/mannequin": ("foxglove.PoseInFrame", "protobuf", "protobuf"),
        "/mocap/robot": ("foxglove.PoseInFrame", "protobuf", "protobuf"),
        "/input/trigger": ("holospray.Trigger", "jsonschema", "json"),
        "/input/mode": ("holospray.Mode", "jsonschema", "json"),
        "/input/stop": ("holospray.Stop", "jsonschema", "json"),
        "/tf": ("foxglove.FrameTransforms", "protobuf", "protobuf"),
        "/output/valve": ("holospray.Valve", "jsonschema", "json"),
        "/output/score": ("holospray.Score", "jsonschema", "json"),
        "/output/dose_image": ("foxglove.CompressedImage", "protobuf", "protobuf"),
        "/output/dose": ("holospray.Doses", "jsonschema", "json"),
        "/output/metrics": ("holospray.Metrics", "jsonschema", "json"),
        "/log": ("foxglove.Log", "protobuf", "protobuf"),
    }
    for topic, (name, schema_encoding, message_encoding) in expected.items():
        assert topic in topics, f"missing channel {topic}; have {sorted(topics)}"
        assert schema[topic].name == name, (topic, schema[topic].name)
        assert schema[topic].encoding == schema_encoding, (topic, schema[topic].encoding)
        assert topics[topic].message_encoding == message_encoding, (topic, topics[topic].message_encoding)

    duration = metrics["duration_s"]
    config = metrics["config"]
    assert counts["/holospray/run"] == 1 and counts["/output/metrics"] == 1 and counts["/input/stop"] == 1
    # Mocap at its rate for the whole trial (drop-outs take a little off).
    rate = config["mocap"]["rate_hz"]
    for body in ("mannequin", "robot"):
        n = counts[f"/mocap/{body}"]
        assert 0.95 * rate * duration <= n <= rate * (duration + 0.2), (body, n, rate * duration)
    score_hz = config["record"]["score_hz"]
    assert abs(counts["/output/score"] - score_hz * duration) <= score_hz * 0.2 + 2, counts["/output/score"]
    snapshots = counts["/output/dose"]
    assert snapshots == counts["/output/dose_image"] and snapshots >= int(duration * config["record"]["dose_snapshot_hz"])

    # Decode our JSON messages and compare with metrics.json.
    last_metrics, stop = None, None
    for sch, channel, message in reader.iter_messages(topics=["/output/metrics", "/input/stop"]):
        data = json.loads(message.data)
        if channel.topic == "/output/metrics":
            last_metrics = data
        else:
            stop = data
    for key in ("score", "mse_bbox", "coverage", "volume_emitted_ml", "duration_s"):
        assert last_metrics[key] == metrics[key], (key, last_metrics[key], metrics[key])
    if stopped_by:
        assert stop["reason"] == stopped_by, stop

print(f"mcap: {path}: {len(topics)} channels, {sum(counts.values())} messages; "
      f"/mocap/robot {counts['/mocap/robot']}, /output/dose {counts['/output/dose']}; metrics agree")
