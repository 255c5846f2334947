"""The live Foxglove view: virtual_wall with viz=foxglove, read by a Foxglove WebSocket client.

The client speaks the Foxglove WebSocket protocol (subprotocol foxglove.websocket.v1, or its
successor name foxglove.sdk.v1, which is the one foxglove-sdk 0.30 accepts):
it reads the advertised channels, subscribes, and decodes the binary message frames
(op 0x01, subscription id u32, log time u64, payload); every payload is checked
against the JSON Schema its channel advertised.
"""

from __future__ import annotations

import json
import os
import socket
import struct
import time

import pytest

from graphutil import REPO, Graph, node_status

jsonschema = pytest.importorskip("jsonschema")
websockets_sync = pytest.importorskip("websockets.sync.client")
pytest.importorskip("foxglove")

pytestmark = pytest.mark.process

# The Foxglove WebSocket protocol: foxglove.websocket.v1, called foxglove.sdk.v1 by foxglove-sdk ≥ 0.30 (same ops)
SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
VIRTUAL_WALL = os.path.join(REPO, "launch", "virtual_wall.toml")
FOXGLOVE_TOPICS = {"/scene": "foxglove.SceneUpdate", "/tf": "foxglove.FrameTransforms",
                   "/joint_states": "foxglove.JointStates", "/log": "foxglove.Log"}
GRAPH_TOPICS = {"joint_state": "JointState", "wall_contact": "WallContact", "brake_command": "BrakeCommand",
                "planner_diagnostics": "PlannerDiagnostics", "events": "Event", "node_status": "NodeStatus"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def connect(port: int, deadline: float):
    while True:
        try:
            return websockets_sync.connect(f"ws://127.0.0.1:{port}", subprotocols=list(SUBPROTOCOLS),
                                           open_timeout=5, max_size=None)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


# Published now and then: events; planner_diagnostics only in contact, at ~35 Hz of simulated time, sampled at 30 Hz
# of wall time while a lockstep run outruns the clock (once the run's contact ended before a fifth one reached the
# viewer, 1 run in 25 with two CPU burners)
SOMETIMES = {"events", "planner_diagnostics"}


def read_live(port: int, want: set[str], deadline: float) -> tuple[dict, dict[str, list], dict]:
    """(channels by topic, decoded messages by topic, serverInfo) until every topic in ``want`` has 5 messages
    (one of those in SOMETIMES)."""
    with connect(port, deadline) as ws:
        assert ws.subprotocol in SUBPROTOCOLS
        channels, info, subscribed = {}, {}, {}
        got: dict[str, list] = {}
        while time.monotonic() < deadline:
            try:
                frame = ws.recv(timeout=1.0)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "serverInfo":
                    info = op
                elif op["op"] == "advertise":
                    subs = []
                    for ch in op["channels"]:
                        channels[ch["topic"]] = ch
                        if ch["topic"] in want and ch["id"] not in subscribed.values():
                            sid = len(subscribed) + 1
                            subscribed[sid] = ch["id"]
                            subs.append({"id": sid, "channelId": ch["id"]})
                    if subs:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            assert frame[0] == 0x01, f"unexpected binary opcode {frame[0]}"
            sid, log_time_ns = struct.unpack_from("<IQ", frame, 1)
            topic = next(t for t, ch in channels.items() if ch["id"] == subscribed[sid])
            got.setdefault(topic, []).append((log_time_ns, json.loads(frame[13:])))
            if all(len(got.get(t, ())) >= (1 if t in SOMETIMES else 5) for t in want):
                break
        return channels, got, info


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    port = free_port()
    run_dir = str(tmp_path_factory.mktemp("fox") / "run")
    want = set(FOXGLOVE_TOPICS) | set(GRAPH_TOPICS)
    # a long simulated run, stopped as soon as the client has what it wants
    with Graph(VIRTUAL_WALL, run_dir, "clock=lockstep", "viz=foxglove", f"viz_port={port}", "sim_duration=120") as g:
        # connected before the graph starts (the server is up from the bridge's setup): the first events are seen
        channels, got, info = read_live(port, want, time.monotonic() + 90)
        # the viewer has left: stop once the bridge's own status says so (its unsubscribe is asynchronous)
        bridge = next(n for n in g.wait_running()["nodes"] if n["name"] == "foxglove_bridge")
        node_status(bridge["endpoint"], "foxglove_bridge", timeout=30,
                    predicate=lambda s: s["counters"].get("watched_states", -1) == 0)
        code, out, err = g.interrupt()
        manifest = g.manifest()
    return {"channels": channels, "got": got, "info": info, "code": code, "out": out, "err": err, "manifest": manifest,
            "run_dir": run_dir}


def test_channels_are_advertised_with_their_schemas(live):
    ch = live["channels"]
    for topic, name in {**FOXGLOVE_TOPICS, **GRAPH_TOPICS}.items():
        assert ch[topic]["schemaName"] == name and ch[topic]["encoding"] == "json", topic
        assert ch[topic]["schemaEncoding"] == "jsonschema"
        jsonschema.Draft202012Validator.check_schema(json.loads(ch[topic]["schema"]))
    assert "passive-haptics" in live["info"]["name"]


def test_every_message_matches_its_advertised_schema(live):
    for topic, msgs in live["got"].items():
        validator = jsonschema.Draft202012Validator(json.loads(live["channels"][topic]["schema"]))
        for log_time_ns, msg in msgs:
            validator.validate(msg)
            assert log_time_ns > 1_577_836_800 * 10**9, "log times are wall-clock (after 2020)"
    missing = (set(FOXGLOVE_TOPICS) | set(GRAPH_TOPICS)) - set(live["got"])
    assert not missing, (f"no messages on {missing} (got {sorted(live['got'])}); the bridge's last counters: "
                         f"{(bridge_counters(live['run_dir']) or [None])[-1]}\n{live['err']}")


def test_scene_shows_the_arm_and_the_wall(live):
    _, scene = live["got"]["/scene"][-1]
    entities = {e["id"]: e for e in scene["entities"]}
    assert set(entities) == {"arm", "walls", "forces", "passive_fme"}
    arm = entities["arm"]["lines"][0]["points"]
    assert arm[0] == {"x": 0.0, "y": 0.0, "z": 0.0} and len(arm) == 3
    for a, b in zip(arm, arm[1:]):  # link lengths 0.3 m
        assert abs(((a["x"] - b["x"]) ** 2 + (a["y"] - b["y"]) ** 2) ** 0.5 - 0.3) < 1e-9
    wall = entities["walls"]["lines"][0]["points"]
    assert all(abs(p["y"] - 0.45) < 1e-12 for p in wall)  # the half-plane y = 0.45 m of virtual_wall.toml
    assert entities["walls"]["metadata"][0]["key"] == "wall"
    assert all(e["frame_id"] == "world" for e in scene["entities"])
    tf = live["got"]["/tf"][-1][1]["transforms"]
    assert [(t["parent_frame_id"], t["child_frame_id"]) for t in tf] == [("world", "link1"), ("link1", "link2"), ("link2", "endpoint")]
    joints = live["got"]["/joint_states"][-1][1]["joints"]
    assert [j["name"] for j in joints] == ["joint1", "joint2"]


def test_log_lines_carry_node_states_and_events(live):
    lines = [m for _, m in live["got"]["/log"]]
    assert any(m["name"] == "events" for m in lines), lines
    assert any(m["message"].startswith("running") for m in lines)


def test_the_bridge_decimates(live):
    """A 1 kHz topic arrives at about rate_hz (30 Hz): at most one message per frame of the stamps' span."""
    stamps = [m["stamp_ns"] for _, m in live["got"]["joint_state"]]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    span_s = (stamps[-1] - stamps[0]) / 1e9
    per_frame = len(stamps) / (span_s * 30.0 + 1)
    assert per_frame <= 1.5, f"{len(stamps)} joint states in {span_s:.3f} s"


def test_the_graph_stops_cleanly(live):
    assert live["code"] == 0, live["err"]
    bridge = next(n for n in live["manifest"]["nodes"] if n["name"] == "foxglove_bridge")
    assert bridge["exit_codes"] == [0]


def bridge_statuses(run_dir: str) -> list[dict]:
    from passive_haptics.records.mcaplog import LogReader

    return [m.msg for m in LogReader(os.path.join(run_dir, "log.mcap")).messages(["node_status"])
            if m.msg["node"] == "foxglove_bridge"]


def bridge_counters(run_dir: str) -> list[dict]:
    return [m["counters"] for m in bridge_statuses(run_dir)]


def test_the_bridge_takes_state_topics_only_while_watched(live, tmp_path):
    """A viewer watching every channel: the bridge subscribed to every state topic; nobody watching: none of
    them reaches it (the 1 kHz messages cost an unwatched bridge nothing)."""
    statuses = bridge_counters(live["run_dir"])
    assert max(c.get("watched_states", 0) for c in statuses) >= 3, statuses
    last = statuses[-1]
    assert last["received_states"] > 0 and last["watched_states"] == 0  # the viewer left first
    # lockstep outruns 30 frames/s: most state messages are superseded within a frame and never decoded
    assert last["superseded_states"] > 0
    assert last["decoded_states"] + last["superseded_states"] <= last["received_states"]
    # read from the publishers' sampled feed (graph/bus.py), 2 × 30 samples/s per topic, not every 1 kHz message
    manifest = live["manifest"]
    states = {p["topic"] for n in manifest["nodes"] if n["name"] != "foxglove_bridge" for p in n["publishes"].values()
              if p["type"] not in ("Event", "BrakeStatus")}  # the bridge's runtime takes every one of those
    assert last["sampled_topics"] == len(states) > 3, (last, states)
    assert all(n["sample_endpoint"] for n in manifest["nodes"] if n["module"]), manifest["nodes"]
    uptime_s = max(m["uptime_s"] for m in bridge_statuses(live["run_dir"]))
    assert last["received_states"] <= (uptime_s * 60 + 2) * len(states), (last, uptime_s)
    run_dir = str(tmp_path / "run")
    with Graph(VIRTUAL_WALL, run_dir, "clock=lockstep", "viz=foxglove", f"viz_port={free_port()}",
               "sim_duration=0.5") as g:
        code, out, err = g.wait(timeout=60)
    assert code == 0, err
    alone = bridge_counters(run_dir)
    assert all(c.get("watched_states", 0) == 0 and c.get("received_states", 0) == 0 for c in alone), alone
