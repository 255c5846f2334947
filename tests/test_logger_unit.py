"""The logger without processes: the framing check, seq tracking and drop records, repair, one file per logger."""

import io
import json
import os

import msgpack
import pytest
from mcap.reader import make_reader

from passive_haptics.cli import main as phd_main
from passive_haptics.graph.launch import LaunchError, load_launch
from passive_haptics.graph.node import NodeConfig
from passive_haptics.messages import REGISTRY, JointState, NodeStatus, encode
from passive_haptics.nodes.logger import Logger
from passive_haptics.records.mcaplog import LogReader, frame_header, repair, type_key
from passive_haptics.records.report import format_summary

from test_mcaplog import ALL_TYPES, sample, write_log

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
JS = type_key("JointState")


# -- the framing check ------------------------------------------------------------------
@pytest.mark.parametrize("seq,stamp", [(0, 0), (5, 127), (128, 255), (300, 65_535), (70_000, 2 ** 32 - 1),
                                       (2 ** 32, 2 ** 64 - 1)])
def test_framing_check_reads_seq_and_stamp_of_every_integer_width(seq, stamp):
    msg = sample(JointState, 1)
    msg.update(seq=seq, stamp_ns=stamp)
    assert frame_header(encode(msg), JS) == (seq, stamp)


def test_framing_check_agrees_with_decoding_for_every_type():
    for _, mtype in ALL_TYPES:
        for i in range(5):
            msg = sample(mtype, i)
            assert frame_header(encode(msg), type_key(mtype.name)) == (msg["seq"], msg["stamp_ns"])
    # header fields first (a decoded message published again keeps its key order), strings that look like keys
    msg = NodeStatus.make(node="seq stamp_ns \xa3seq", state="running", pid=1, uptime_s=1.0, counters={"seq": 9},
                          rates_hz={}, info="stamp_ns")
    msg = {"seq": 41, "stamp_ns": 10 ** 12, "source_stamp_ns": 1, **msg}
    assert frame_header(encode(msg), type_key("NodeStatus")) == (41, 10 ** 12)


@pytest.mark.parametrize("seq", [0, 127, 128, 255, 256, 65_535, 65_536, 2 ** 32 - 1, 2 ** 32, 2 ** 40])
def test_framing_check_reads_our_publishers_payloads_from_their_end(seq, tmp_path):
    """Publisher.publish and publish_packed put type, version, seq and the stamps last: read at fixed offsets
    from the end (no search), with the same answer as decoding; a wrong type is still refused."""
    import zmq

    from passive_haptics.graph.bus import Publisher, ipc_endpoint, pack_body
    from passive_haptics.records.mcaplog import _tail_header

    pub = Publisher(zmq.Context.instance(), ipc_endpoint(str(tmp_path), "p"))
    sent = []
    pub.sock.send = lambda data, flags=0: None if flags else sent.append(data)
    try:
        body = sample(JointState, 1)
        pub._seq["js"] = seq
        pub.publish("js", JointState, {k: v for k, v in body.items() if k not in ("seq", "stamp_ns", "source_stamp_ns")})
        pub._seq["js"] = seq
        pub.publish_packed("js", pack_body(JointState, body))
    finally:
        pub.close()
    for payload in sent:
        msg = msgpack.unpackb(payload)
        assert _tail_header(payload, JS) == frame_header(payload, JS) == (seq, msg["stamp_ns"])
        assert frame_header(payload, type_key("NodeStatus")) is None


@pytest.mark.parametrize("payload,why", [
    (None, "a malformed multi-part frame"),
    (b"", "empty"),
    (msgpack.packb([1, 2, 3]), "not a map"),
    (b"\xc1garbage", "not msgpack"),
    (encode({**sample(NodeStatus, 1)}), "another type than the topic's"),
    (encode({k: v for k, v in sample(JointState, 1).items() if k != "seq"}), "no seq"),
    (encode({k: v for k, v in sample(JointState, 1).items() if k != "stamp_ns"}), "no stamp"),
    (encode({**sample(JointState, 1), "seq": -1}), "a negative seq"),
    (encode({**sample(JointState, 1), "stamp_ns": 1.5}), "a float stamp"),
    (encode({**{k: v for k, v in sample(JointState, 1).items() if k != "seq"}, "seq": 2 ** 40})[:-3], "cut in the seq"),
])
def test_framing_check_rejects(payload, why):
    assert frame_header(payload, JS) is None, why


# -- the logger node: frames as received, losses counted and recorded ------------------------
def logger(tmp_path, **params) -> Logger:
    run = tmp_path / "run"
    run.mkdir(exist_ok=True)
    config = NodeConfig(name="logger", module="logger", run_dir=str(run), params={"writer_thread": False, **params},
                        all_topics={"joint_state": "JointState", "wall_contact": "WallContact", "node_status": "NodeStatus"})
    node = Logger(config)
    node.setup()
    return node


def frame(topic: str, mtype, seq: int, **fields) -> tuple[bytes, bytes]:
    msg = sample(mtype, seq)
    msg.update(seq=seq, stamp_ns=1_000_000 + 1000 * seq, **fields)
    return topic.encode() + b"\0", encode(msg)


def test_bad_frames_are_counted_per_topic_and_not_written(tmp_path):
    node = logger(tmp_path)
    try:
        node.on_raw([frame("joint_state", JointState, 0), (b"joint_state\0", None), (b"joint_state\0", b"\x93\x01\x02\x03"),
                     frame("joint_state", REGISTRY["WallContact"], 1),  # a WallContact on a JointState topic
                     frame("joint_state", JointState, 1), (b"nobody\0", b"x")])
        node.teardown()
    finally:
        node.close()
    c = node.counters
    assert (c["written"], c["received"], c["bad_frames"], c["bad_frames:joint_state"], c["lost"], c["dropped"]) == (2, 2, 3, 3, 0, 1)
    s = LogReader(node.path).summary()
    assert s["topics"]["joint_state"]["count"] == 2 and s["bad_messages"] == 0
    assert json.loads(s["metadata"]["log_counts"]["bad_frames_by_topic"]) == {"joint_state": 3}


def test_seq_gaps_are_counted_and_recorded_as_drop_records(tmp_path, capsys):
    node = logger(tmp_path)
    try:
        node.on_raw([frame("joint_state", JointState, i) for i in (0, 1, 2, 5, 6)])  # 3, 4 lost
        node.on_raw([frame("wall_contact", REGISTRY["WallContact"], i) for i in (0, 1)])
        node.flush()  # one drop record for this flush period
        node.on_raw([frame("joint_state", JointState, i) for i in (7, 9, 20)])  # 8, 10..19 lost
        # node_status: one seq per publishing node; a respawned node counts from 0 again, which is no loss
        node.on_raw([frame("node_status", NodeStatus, s, node=name) for name, s in (("a", 0), ("b", 0), ("a", 1), ("b", 1), ("a", 0))])
        node.on_raw([frame("node_status", NodeStatus, 3, node="b")])  # b's 2 lost
        node.teardown()
    finally:
        node.close()
    c = node.counters
    assert (c["lost"], c["lost:joint_state"], c["lost:node_status"], c["seq_restarts"]) == (14, 13, 1, 1)
    assert "lost:wall_contact" not in c and c["written"] == 16
    reader = LogReader(node.path)
    s = reader.summary()
    drops = s["drops"]
    assert [(d["topic"], d["lost"], d["gaps"], d["first_lost_seq"], d["last_lost_seq"]) for d in drops] == [
        ("joint_state", 2, 1, 3, 4), ("joint_state", 11, 2, 8, 19), ("node_status", 1, 1, 2, 2)]
    first = drops[0]
    assert (first["from_stamp_ns"], first["to_stamp_ns"]) == (1_000_000 + 2000, 1_000_000 + 5000)  # the messages either side
    assert first["from_log_time_ns"] <= first["to_log_time_ns"]
    assert s["lost_messages"] == 14 and s["topics"]["joint_state"]["lost"] == 13 and s["topics"]["wall_contact"]["lost"] == 0
    assert s["topics"]["joint_state"]["seq_gaps"] == 13  # the reader sees the same holes
    assert json.loads(s["metadata"]["log_counts"]["lost_by_topic"]) == {"joint_state": 13, "node_status": 1}
    assert "LOST" in node.info
    assert phd_main(["log", "info", node.path]) == 0
    out = capsys.readouterr().out
    assert "LOST:        14 messages the logger knows it lost" in out and "joint_state: 2 (seq 3..4)" in out


def test_log_time_is_the_epoch_and_the_clock_metadata_maps_it(tmp_path):
    node = logger(tmp_path)
    try:
        node.on_raw([frame("joint_state", JointState, 0)])
        node.teardown()
    finally:
        node.close()
    reader = LogReader(node.path)
    (log_ns, _, _, pub_ns, _), = [m for m in reader.raw_messages() if reader.channels[m[1]].topic == "joint_state"]
    clock = reader.metadata["clock"]
    assert clock["log_time_clock"] == "epoch" and reader.epoch_offset_ns() == int(clock["epoch_offset_ns"])
    assert abs(log_ns - int(clock["wall_time_ns"])) < 3600e9  # a date of today, not seconds since boot
    assert log_ns - reader.epoch_offset_ns() >= int(clock["monotonic_ns"])  # on the logger's monotonic clock: after set-up
    assert pub_ns == 1_000_000 + reader.epoch_offset_ns()  # the stamp, on the log time's clock (as rosbag2 has it)
    assert clock["publish_time_clock"] == "epoch"


# -- repair -------------------------------------------------------------------------------
def official(data: bytes) -> list[tuple[str, int, int, int, bytes]]:
    reader = make_reader(io.BytesIO(data))
    assert reader.get_summary() is not None  # a seeking reader: summary, indexes and footer
    return [(ch.topic, m.log_time, m.publish_time, m.sequence, m.data) for _, ch, m in reader.iter_messages()]


def test_repair_makes_a_cut_log_whole_for_the_official_reader(tmp_path):
    path = str(tmp_path / "full.mcap")
    offsets = []
    write_log(path, ALL_TYPES[:4], 30, flush_every=4, offsets=offsets)
    data = open(path, "rb").read()
    for cut, _ in offsets[2:5] + [(len(data) - 30, None)]:
        cut_path = str(tmp_path / f"cut{cut}.mcap")
        with open(cut_path, "wb") as fh:
            fh.write(data[:cut + 7])  # into the next record
        with pytest.raises(Exception):
            official(open(cut_path, "rb").read())  # what the official reader does with a killed logger's file
        src = LogReader(cut_path)
        expect = [(src.channels[cid].topic, t, pub, seq, p) for t, cid, seq, pub, p in src.raw_messages()]
        assert src.truncated and expect
        out = str(tmp_path / f"fixed{cut}.mcap")
        result = repair(cut_path, out)
        assert result["source_truncated"] and result["messages"] == len(expect)
        assert official(open(out, "rb").read()) == expect
        fixed = LogReader(out)
        s = fixed.summary()
        assert not s["truncated"] and s["bad_messages"] == 0
        assert {a["name"] for a in s["attachments"]} == {"graph.json"} and s["metadata"]["run"]["name"] == "unit"
        assert json.loads(s["metadata"]["repair"]["source_truncated"]) is True
    with pytest.raises(ValueError):
        repair(path, path)


def test_phd_log_repair(tmp_path, capsys):
    path = str(tmp_path / "full.mcap")
    write_log(path, ALL_TYPES[:2], 20, flush_every=5)
    data = open(path, "rb").read()
    cut = str(tmp_path / "cut.mcap")
    open(cut, "wb").write(data[:len(data) // 2])
    out = str(tmp_path / "fixed.mcap")
    assert phd_main(["log", "repair", cut, "-o", out]) == 0
    assert "from a truncated log" in capsys.readouterr().out
    assert len(official(open(out, "rb").read())) == sum(1 for _ in LogReader(cut).raw_messages())
    assert phd_main(["log", "repair", cut, "-o", cut]) == 2
    assert "must be a new file" in capsys.readouterr().err


def test_report_says_a_log_is_truncated():
    s = {"name": "x", "run_dir": "/r", "lost_control_messages": 0, "log_truncated": True, "log_bytes_read": 10, "log_file_size": 20}
    assert "TRUNCATED" in format_summary(s) and "byte 10 of 20" in format_summary(s)
    assert "TRUNCATED" not in format_summary({**s, "log_truncated": False})


def test_a_watchdog_release_after_the_devices_last_state_is_the_runs_end_not_a_release():
    """The brake's watchdog counts the release that follows the device's end (no more states): the report
    leaves it out of watchdog_releases when the counters include it; a release while states came stays."""
    import numpy as np

    from passive_haptics.records.report import run_summary

    def summary(release_at_ns: int) -> dict:
        js = {"stamp_ns": np.array([1, 2, 3]), "log_time_ns": np.array([100, 200, 300])}
        bs = {"watchdog": ["ok", "ok", "command_timeout"], "log_time_ns": np.array([150, 250, release_at_ns])}
        run = {"data": {"joint_state": js, "brake_status": bs}, "manifest": None, "log": {}, "path": "log.mcap",
               "node_counters": {"brake": {"watchdog_command_timeout": 1}, "planner": {"published": 3}},
               "node_counters_at_ns": {"brake": 400, "planner": 400}}
        return run_summary("run", run)

    assert summary(release_at_ns=350)["watchdog_releases"] == {}  # after the last state (300): the end
    assert summary(release_at_ns=300)["watchdog_releases"] == {}  # at its time: a lockstep log's place for it
    assert summary(release_at_ns=280)["watchdog_releases"] == {"command_timeout": 1}  # while states came
    assert summary(release_at_ns=450)["watchdog_releases"] == {"command_timeout": 1}  # after the counters' heartbeat


# -- one file per logger ------------------------------------------------------------------------
TWICE = """
[launch]
name = "twice"

[[include]]
file = "{repo}/launch/virtual_wall.toml"
namespace = "left"

[[include]]
file = "{repo}/launch/virtual_wall.toml"
namespace = "right"
"""


def test_two_loggers_writing_one_file_are_rejected_before_start(tmp_path):
    path = tmp_path / "twice.toml"
    path.write_text(TWICE.format(repo=REPO))
    with pytest.raises(LaunchError) as info:
        load_launch(str(path))
    err = info.value
    assert err.file == os.path.join(REPO, "launch", "virtual_wall.toml") and err.key.endswith(".params.file")
    assert "'log.mcap' is also written by node 'left/logger'" in err.expected
    # one file each: fine; one file under two spellings: not
    two = """
[[node]]
name = "source"
module = "signal_source"

[[node]]
name = "a"
module = "logger"
params = { file = "%s" }

[[node]]
name = "b"
module = "logger"
params = { file = "%s" }
"""
    path.write_text(two % ("a.mcap", "logs/b.mcap"))
    assert len(load_launch(str(path)).nodes) == 3
    path.write_text(two % ("logs/x.mcap", "./logs//x.mcap"))
    with pytest.raises(LaunchError) as info:
        load_launch(str(path))
    assert (info.value.file, info.value.key) == (str(path), "node[2] (b).params.file")


def lockstep_log(tmp_path, all_topics: dict, params: dict | None = None) -> LogReader:
    """A lockstep logger fed 10 device samples 5 ms apart on the wall clock (a slow machine), each followed by
    a wall contact, the first contact read before its sample: its log, read back."""
    run = tmp_path / "run"
    run.mkdir()
    config = NodeConfig(name="logger", module="logger", run_dir=str(run), params={"writer_thread": False, **(params or {})},
                        all_topics=all_topics, clock="lockstep", rate_hz=1000.0)
    node = Logger(config)
    node.setup()
    try:
        def at(topic, seq, stamp):
            mtype = REGISTRY[all_topics[topic]]
            msg = sample(mtype, seq)
            msg.update(seq=seq, stamp_ns=stamp)
            return topic.encode() + b"\0", encode(msg)

        samples = "joint_state" in all_topics
        node.on_raw([at("wall_contact", 0, 1_000_100)] + ([at("joint_state", 0, 1_000_000)] if samples else []))
        for k in range(1, 10):
            node.on_raw(([at("joint_state", k, 1_000_000 + 5_000_000 * k)] if samples else [])
                        + [at("wall_contact", k, 1_000_100 + 5_000_000 * k)])
        node.teardown()
    finally:
        node.close()
    reader = LogReader(node.path)
    reader.topics()  # a scan: the metadata read
    return reader


def times_of(reader: LogReader, topic: str) -> list[tuple[int, int]]:
    return [(log, pub) for log, cid, _, pub, _ in reader.raw_messages() if reader.channels[cid].topic == topic]


def test_a_lockstep_log_runs_on_the_experiments_time(tmp_path):
    """Lockstep: log and publish times = run start + samples × period, however far apart the stamps (a slow
    machine) and though a command is read before the sample it was computed from."""
    reader = lockstep_log(tmp_path, {"joint_state": "JointState", "wall_contact": "WallContact"})
    s = reader.summary()
    clock = reader.metadata["clock"]
    assert clock["log_time_clock"] == "simulated" and int(clock["period_ns"]) == 1_000_000
    start = int(clock["run_start_ns"])
    for topic in ("joint_state", "wall_contact"):
        assert times_of(reader, topic) == [(start + k * 1_000_000,) * 2 for k in range(10)]
        assert s["topics"][topic]["rate_hz"] == pytest.approx(1000.0)
    assert s["duration_s"] == pytest.approx(0.009)
    assert [m["stamp_ns"] for _, _, m in reader.messages(["joint_state"])][1] == 6_000_000  # stamps as published


def test_the_samples_are_the_lockstep_logs_clock_when_not_recorded(tmp_path):
    """A logger that records wall_contact only still counts the device's samples (before: every message at the
    run's start, 0 Hz)."""
    reader = lockstep_log(tmp_path, {"joint_state": "JointState", "wall_contact": "WallContact"},
                          {"topics": ["wall_contact"]})
    start = int(reader.metadata["clock"]["run_start_ns"])
    assert times_of(reader, "wall_contact") == [(start + k * 1_000_000,) * 2 for k in range(10)]
    assert times_of(reader, "joint_state") == []


def test_a_lockstep_graph_without_device_samples_is_logged_on_receipt_and_says_so(tmp_path):
    """No sample_topic in the graph: no experiment's time to count; receipt times, and clock metadata epoch
    (before: 'simulated' over receipt times)."""
    reader = lockstep_log(tmp_path, {"wall_contact": "WallContact"})
    clock = reader.metadata["clock"]
    assert clock["log_time_clock"] == clock["publish_time_clock"] == "epoch" and "run_start_ns" not in clock
    offset = reader.epoch_offset_ns()
    assert [pub - offset for _, pub in times_of(reader, "wall_contact")] == [1_000_100 + 5_000_000 * k for k in range(10)]


def test_report_names_the_ticks_a_realtime_node_skipped():
    # a device too slow for its rate skips deadlines (graph/timer.py): the report says so on the realtime clock
    s = {"name": "x", "run_dir": "/r", "lost_control_messages": 0, "clock": "realtime",
         "timer_overruns": {"sim_device": 102, "brake": 3}}
    text = format_summary(s)
    assert "timer overruns     brake ×3, sim_device ×102 (ticks skipped" in text
    assert "timer overruns" not in format_summary({**s, "clock": "lockstep"})  # its pacer waits: no deadline
    assert "timer overruns" not in format_summary({**s, "timer_overruns": {}})
