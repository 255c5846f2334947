"""`phd log export --format foxglove` of a real run, read back with the mcap package's own reader.

The run is the graph in one process (the in-process executor: the same nodes, logger and log as one process
per node); what is tested is the export of its log, which `phd log export` reads as a file."""

from __future__ import annotations

import json
import math
import os
from collections import Counter

import numpy as np
import pytest
from mcap.reader import make_reader

from graphutil import REPO, phd, run_inproc
from passive_haptics.mechanism import forward_kinematics
from passive_haptics.records.frames import clock_of
from passive_haptics.records.mcaplog import LogReader

jsonschema = pytest.importorskip("jsonschema")

pytestmark = pytest.mark.process

EPOCH_2020_NS = 1_577_836_800 * 10**9
WELL_KNOWN = {"/scene": "foxglove.SceneUpdate", "/tf": "foxglove.FrameTransforms", "/joint_states": "foxglove.JointStates",
              "/log": "foxglove.Log"}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    base = tmp_path_factory.mktemp("foxexport")
    run_dir = str(base / "run")
    code, out = run_inproc(os.path.join(REPO, "launch", "virtual_wall.toml"), run_dir, "clock=lockstep", "sim_duration=2.0",
                           "seed=3")
    assert code == 0, out
    log = os.path.join(run_dir, "log.mcap")
    out_path = str(base / "run.foxglove.mcap")
    r = phd("log", "export", log, "--format", "foxglove", "--out", out_path, "--json")
    assert r.returncode == 0, r.stderr
    with open(out_path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        messages = [(schema, channel, message) for schema, channel, message in reader.iter_messages(log_time_order=True)]
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return {"log": log, "result": json.loads(r.stdout), "summary": summary, "messages": messages, "metadata": metadata}


def test_well_known_schemas_beside_the_json_topics(exported):
    channels = {c.topic: c for c in exported["summary"].channels.values()}
    schemas = exported["summary"].schemas
    for topic, name in WELL_KNOWN.items():
        assert schemas[channels[topic].schema_id].name == name and channels[topic].message_encoding == "json"
        assert schemas[channels[topic].schema_id].encoding == "jsonschema"
    source = LogReader(exported["log"]).summary()["topics"]
    counts = Counter(c.topic for _, c, _ in exported["messages"])
    for topic, info in source.items():  # every graph topic, every message, as JSON with its own schema
        assert schemas[channels[topic].schema_id].name == info["type"]
        assert counts[topic] == info["count"], topic
    assert exported["result"]["format"] == "foxglove" and exported["result"]["clock"] == "clock metadata"


def test_every_message_is_valid_json_of_its_schema_at_an_epoch_time(exported):
    validators = {}
    for schema, _channel, message in exported["messages"]:
        assert message.log_time > EPOCH_2020_NS and message.publish_time > EPOCH_2020_NS
        v = validators.get(schema.id)
        if v is None:
            v = validators[schema.id] = jsonschema.Draft202012Validator(json.loads(schema.data))
        v.validate(json.loads(message.data))


def test_one_scene_per_displayed_frame(exported):
    """Frames on the grid first message + k/30 s, from the first one after the first joint_state to the end."""
    reader = LogReader(exported["log"])
    clock = clock_of(reader)
    times = [t for _, t, _ in reader.messages()]
    first_state = next(t for topic, t, _ in reader.messages(["joint_state"]))
    period = round(1e9 / 30)
    expected = [clock.wall_ns(times[0] + k * period)
                for k in range(math.ceil((first_state - times[0]) / period), math.ceil((times[-1] - times[0]) / period) + 1)]
    for topic in ("/scene", "/tf", "/joint_states"):
        assert [m.log_time for _, c, m in exported["messages"] if c.topic == topic] == expected, topic
    assert exported["result"]["frames"] == len(expected)
    assert exported["metadata"]["foxglove_export"]["rate_hz"] == "30.0"


def test_each_scene_shows_the_newest_state_of_its_frame(exported):
    reader = LogReader(exported["log"])
    clock = clock_of(reader)
    states = [(clock.wall_ns(t), m) for _, t, m in reader.messages(["joint_state"])]
    scenes = [(m.log_time, json.loads(m.data)) for _, c, m in exported["messages"] if c.topic == "/scene"]
    for frame_ns, scene in scenes[:: max(1, len(scenes) // 10)]:
        newest = [m for t, m in states if t <= frame_ns][-1]
        arm = next(e for e in scene["entities"] if e["id"] == "arm")
        end = arm["lines"][0]["points"][-1]
        np.testing.assert_allclose([end["x"], end["y"]], forward_kinematics([0.3, 0.3], newest["q_rad"]), atol=1e-12)
        assert arm["timestamp"]["sec"] * 10**9 + arm["timestamp"]["nsec"] == frame_ns


def test_log_lines_and_attachments(exported):
    logs = [json.loads(m.data) for _, c, m in exported["messages"] if c.topic == "/log"]
    assert any(line["name"] == "events" and line["message"].startswith("experiment_start") for line in logs)
    assert any(line["name"] == "planner" and line["message"] == "running" for line in logs)
    assert "run" in exported["metadata"] and "clock" in exported["metadata"]


def _nested_arrays(schema: dict, path: str = "") -> list[str]:
    """Where a JSON Schema has an array whose items are arrays (what Foxglove's schema reader rejects)."""
    found = []
    if schema.get("type") == "array" and schema.get("items", {}).get("type") == "array":
        found.append(path)
    for key, sub in schema.get("properties", {}).items():
        found += _nested_arrays(sub, f"{path}.{key}")
    if isinstance(schema.get("items"), dict):
        found += _nested_arrays(schema["items"], path + "[]")
    return found


def test_no_viewer_schema_has_an_array_of_arrays_and_pairs_read_as_x_y(exported):
    """Foxglove's and Lichtblick's JSON Schema readers reject arrays of arrays ("Unsupported type array for array
    item"): the reference forces and cone edges go to a viewer as {x, y} objects, the log keeps [x, y] pairs."""
    from passive_haptics.messages.schema import REGISTRY
    from passive_haptics.records.foxglove import viewer_schema

    for name, mtype in REGISTRY.items():
        assert not _nested_arrays(json.loads(viewer_schema(mtype))), name
    diag = [json.loads(m.data) for _, c, m in exported["messages"] if c.topic == "planner_diagnostics"]
    logged = [m.msg for m in LogReader(exported["log"]).messages(["planner_diagnostics"])]
    assert len(diag) == len(logged) > 10 and any(m["cone_edges_N"] for m in logged)
    for viewed, msg in zip(diag, logged):
        assert viewed["reference_forces_N"] == [{"x": fx, "y": fy} for fx, fy in msg["reference_forces_N"]]
        assert viewed["cone_edges_N"] == [{"x": fx, "y": fy} for fx, fy in msg["cone_edges_N"]]
