"""MCAP logs without processes: round trips, truncation at every offset, bad payloads, flushing, the logger node, phd log."""

import io
import json
import math
import os

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from passive_haptics.cli import main as phd_main
from passive_haptics.records.mcaplog import LogFileError, LogReader, LogWriter, json_schema, read_log
from passive_haptics.graph.node import NodeConfig
from passive_haptics.messages import REGISTRY, JointState, NodeStatus, encode
from passive_haptics.nodes.logger import Logger
from passive_haptics.cli.logs import flatten


def sample(mtype, i: int, joints: int = 2) -> dict:
    """A valid message of any type, different for every i."""
    values = {}
    for f in mtype.fields:
        n = f.length if type(f.length) is int else joints if f.length else 3
        x = 0.25 * i + 0.001
        values[f.name] = {
            "float": x, "int": i, "bool": i % 2 == 0, "str": f"s{i}",
            "float[]": [x + k for k in range(n)], "int[]": [i + k for k in range(n)],
            "bool[]": [(i + k) % 2 == 0 for k in range(n)], "str[]": [f"l{k}" for k in range(n)],
            "float[][2]": ([[x + k, -x] for k in range(n)] if f.length  # one pair per wall, say
                           else [[x, -x], [k + 0.5, 1.0]] if (k := i % 3) else []),
            "map[str,float]": {"a_s": x, "b_N": -x}, "map[str,int]": {"received": i, "dropped": 0},
        }[f.kind]
    msg = mtype.make(**values)
    msg.update(stamp_ns=1_000_000 + 10 * i, seq=i, source_stamp_ns=1_000_000 + 10 * i - 3)
    return mtype.validate(msg)


def write_log(target, topics, n, flush_every=None, encoding="msgpack", offsets=None):
    """n messages of each (topic, type), log times 1 ms apart; returns the messages in log-time order."""
    written = []
    with LogWriter(target, encoding=encoding) as w:
        w.add_metadata("run", {"name": "unit", "args": {"rate_hz": 1000.0}})
        for i in range(n):
            for k, (topic, mtype) in enumerate(topics):
                msg = sample(mtype, i)
                t = 5_000_000_000 + 1_000_000 * i + k
                w.write(topic, msg, log_time_ns=t)
                written.append((topic, t, msg))
            if flush_every and (i + 1) % flush_every == 0:
                w.flush()
                if offsets is not None:
                    offsets.append((_size(target), len(written)))
            if i == 2:
                w.attach("graph.json", b'{"name": "unit"}', "application/json")
    return written


def _size(target):
    return target.getbuffer().nbytes if isinstance(target, io.BytesIO) else os.path.getsize(target)


ALL_TYPES = [(name.lower(), mtype) for name, mtype in sorted(REGISTRY.items())]


# -- round trips ------------------------------------------------------------------
@pytest.mark.parametrize("encoding", ["msgpack", "json"])
def test_round_trip_every_message_type(tmp_path, encoding):
    path = str(tmp_path / "all.mcap")
    written = write_log(path, ALL_TYPES, 20, flush_every=7, encoding=encoding)
    reader = LogReader(path)
    got = list(reader.messages())
    assert [(t, lt, m) for t, lt, m in got] == written
    s = reader.summary()
    assert not s["truncated"] and s["bad_messages"] == 0 and s["message_count"] == 20 * len(ALL_TYPES)
    for topic, mtype in ALL_TYPES:
        t = s["topics"][topic]
        assert (t["type"], t["encoding"], t["schema_encoding"], t["count"], t["seq_gaps"]) == \
            (mtype.name, encoding, "jsonschema", 20, 0)
        assert t["rate_hz"] == pytest.approx(1000.0)
    assert s["duration_s"] == pytest.approx(0.019 + (len(ALL_TYPES) - 1) * 1e-9)
    assert [a["name"] for a in s["attachments"]] == ["graph.json"]
    assert json.loads(s["metadata"]["run"]["args"]) == {"rate_hz": 1000.0}


def test_official_mcap_reader_reads_our_file(tmp_path):
    from mcap.reader import make_reader

    path = str(tmp_path / "x.mcap")
    written = write_log(path, ALL_TYPES, 5, flush_every=2)
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(written)
        msgs = [(c.topic, m.log_time, msgpack.unpackb(m.data), s.name) for s, c, m in reader.iter_messages(log_time_order=True)]
    assert [(t, lt, m) for t, lt, m, _ in msgs] == written
    assert all(name == REGISTRY[m["type"]].name for _, _, m, name in msgs)
    assert {c.message_encoding for c in summary.channels.values()} == {"msgpack"}
    assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
    # the chunk indexes (kept serialised while the log is written) point at the chunks the reader finds
    assert summary.statistics.chunk_count == len(summary.chunk_indexes) > 1
    with open(path, "rb") as fh:
        data = fh.read()
    for ci in summary.chunk_indexes:
        assert data[ci.chunk_start_offset] == 0x06  # a Chunk record's opcode
        assert ci.message_start_time <= ci.message_end_time and ci.compressed_size > 0


def test_json_schema_has_every_field_with_units():
    for mtype in REGISTRY.values():
        schema = json_schema(mtype)
        json.dumps(schema)
        props = schema["properties"]
        assert set(props) == {"type", "version", "stamp_ns", "seq", "source_stamp_ns"} | {f.name for f in mtype.fields}
        assert props["type"]["const"] == mtype.name
        for f in mtype.fields:
            if f.unit:
                assert f"[{f.unit}]" in props[f.name]["description"]
            assert (f.name in schema["required"]) == f.required
    js = json_schema(JointState)["properties"]
    assert js["q_rad"] == {"type": "array", "items": {"type": "number"},
                           "description": "brake-coordinate angles [rad] (length 'joints', shared by the message's per-joint arrays)"}
    assert json_schema(REGISTRY["WallContact"])["properties"]["normal"]["maxItems"] == 2
    assert json_schema(NodeStatus)["properties"]["counters"]["additionalProperties"] == {"type": "integer"}


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 6).flatmap(lambda n: st.lists(
    st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=3 * n, max_size=3 * n)))
def test_round_trip_any_finite_values(values):
    n = len(values) // 3
    msg = JointState.make(q_rad=values[:n], qdot_rad_s=values[n:2 * n], tau_h_N_m=values[2 * n:], valid=[True] * n)
    msg.update(stamp_ns=2**62, seq=2**40, source_stamp_ns=0)
    buf = io.BytesIO()
    with LogWriter(buf) as w:
        w.write("js", msg, log_time_ns=2**63)
        buf.close = lambda: None
    (topic, t, got), = LogReader(buf.getvalue()).messages()
    assert (topic, t, got) == ("js", 2**63, msg)
    assert [math.copysign(1, x) for x in got["q_rad"]] == [math.copysign(1, x) for x in values[:n]]


# -- order and filters ----------------------------------------------------------
def test_log_time_order_topic_filter_and_window():
    buf = io.BytesIO()
    times = [50, 10, 30, 20, 40, 45, 60, 55, 70]  # out of order within chunks and across a chunk boundary
    with LogWriter(buf) as w:
        for i, t in enumerate(times):
            w.write("a" if i % 2 else "b", sample(JointState, i), log_time_ns=t)
            if i == 4:
                w.flush()
        w.flush()
        data = buf.getvalue()  # before the summary: the order must not depend on it
    for source in (data, buf.getvalue()):
        reader = LogReader(source)
        assert [t for _, t, _ in reader.messages()] == sorted(times)
        assert [t for _, t, _ in reader.messages(topics=["a"])] == sorted(t for i, t in enumerate(times) if i % 2)
        assert [t for _, t, _ in reader.messages(start_ns=30, end_ns=55)] == [30, 40, 45, 50]
        assert list(reader.messages(topics=["zz"])) == []


def test_topic_as_arrays():
    import numpy as np

    buf = io.BytesIO()
    buf.close = lambda: None
    written = write_log(buf, [("js", JointState), ("st", NodeStatus), ("pd", REGISTRY["PlannerDiagnostics"])], 6)
    reader = LogReader(buf.getvalue())
    js = reader.arrays("js")
    msgs = [m for topic, _, m in written if topic == "js"]
    assert js["q_rad"].shape == (6, 2) and js["q_rad"].dtype == np.float64 and js["valid"].dtype == np.bool_
    assert js["seq"].tolist() == list(range(6)) and js["log_time_ns"].tolist() == [t for topic, t, _ in written if topic == "js"]
    assert js["q_rad"].tolist() == [m["q_rad"] for m in msgs] and js["source_stamp_ns"].dtype == np.int64
    st = reader.arrays("st", start_ns=5_002_000_000)
    assert st["uptime_s"].shape == (4,) and isinstance(st["counters"], list) and st["node"] == ["s2", "s3", "s4", "s5"]
    pd = reader.arrays("pd")
    assert isinstance(pd["reference_forces_N"], list) and pd["force_desired_N"].shape == (6, 2)  # ragged stays a list
    assert reader.arrays("nothing")["log_time_ns"].shape == (0,)


# -- truncation ------------------------------------------------------------------
def test_truncated_at_every_offset_reads_up_to_the_last_complete_record():
    buf = io.BytesIO()
    buf.close = lambda: None
    flushes = [(8, 0)]
    topics = [("joint_state", JointState), ("node_status", NodeStatus)]
    written = write_log(buf, topics, 12, flush_every=3, offsets=flushes)
    data = buf.getvalue()
    flushes.append((len(data), len(written)))
    previous = 0
    for cut in range(len(data) + 1):
        piece = data[:cut]
        if cut < 8 and not bytes(data[:8]).startswith(piece):
            continue
        reader = LogReader(piece)
        got = list(reader.messages())
        n = len(got)
        assert got == [tuple(w) for w in written[:n]], f"cut at {cut}: not a prefix of what was written"
        assert n >= max((k for size, k in flushes if size <= cut), default=0), f"cut at {cut}: lost flushed messages"
        assert n >= previous
        previous = n
        assert reader.truncated == (cut < len(data))
        assert reader.bytes_read <= cut
        assert not reader.bad, f"cut at {cut}: {reader.bad_examples}"
        if cut % 5 == 0:
            s = LogReader(piece).summary()
            assert s["message_count"] == n and s["truncated"] == (cut < len(data))
            assert s["topics"].get("joint_state", {}).get("seq_gaps", 0) == 0
    assert previous == len(written) and len(data) > 3000


def test_cut_file_on_disk_and_not_an_mcap_file(tmp_path):
    path = str(tmp_path / "a.mcap")
    offsets = []
    written = write_log(path, ALL_TYPES, 10, flush_every=4, offsets=offsets)
    data = open(path, "rb").read()
    cut = str(tmp_path / "cut.mcap")
    with open(cut, "wb") as fh:
        fh.write(data[: offsets[0][0] + 100])  # in the second chunk
    s = LogReader(cut).summary()
    assert s["truncated"] and s["message_count"] == offsets[0][1] < len(written)
    assert s["attachments"][0]["name"] == "graph.json"
    with open(cut, "wb") as fh:
        fh.write(data[:5])
    assert LogReader(cut).summary()["message_count"] == 0
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(LogFileError, match="not an MCAP file"):
        LogReader(str(junk))
    with pytest.raises(LogFileError, match="no such file"):
        LogReader(str(tmp_path / "missing.mcap"))


@pytest.mark.parametrize("which", [0, 1])
def test_a_damaged_chunk_is_skipped_and_counted(which):
    buf = io.BytesIO()
    buf.close = lambda: None
    offsets = []
    write_log(buf, [("js", JointState)], 6, flush_every=2, offsets=offsets)
    data = bytearray(buf.getvalue())
    # the chunk's compressed data ends well before its message index (one entry per message: 15 + 16 n bytes)
    data[offsets[which][0] - 15 - 16 * 2 - 9 - 3] ^= 0xFF
    reader = LogReader(bytes(data))
    got = [m["seq"] for _, _, m in reader.messages()]
    lost = {2 * which, 2 * which + 1}
    assert got == [i for i in range(6) if i not in lost]
    assert reader.corrupt_chunks == 1 and not reader.truncated  # the summary repeats the channels of chunk 0


# -- bad payloads ----------------------------------------------------------------
def test_payloads_failing_the_schema_check_are_counted_and_skipped():
    buf = io.BytesIO()
    good = [sample(JointState, i) for i in range(3)]
    with LogWriter(buf) as w:
        cid = w.add_channel("js", JointState)
        other = w.add_channel("status", NodeStatus)
        w.write("js", good[0], log_time_ns=1)
        nan = dict(good[1], q_rad=[float("nan"), 0.0])
        bads = [
            b"\xc1garbage",  # not msgpack
            encode([1, 2, 3]),  # not a map
            encode(dict(good[1], type="WallContact")),  # another type on this channel
            encode({k: v for k, v in good[1].items() if k != "qdot_rad_s"}),  # a missing field
            msgpack.packb(nan),  # a non-finite number
            encode(dict(good[1], valid=[True])),  # a wrong length
            encode(dict(good[1], version=99)),  # a schema version this build does not read
        ]
        for k, payload in enumerate(bads):
            w.write_raw(cid, payload, 0, 0, log_time_ns=2 + k)
        w.write_raw(other, b"\x00", 0, 0, log_time_ns=20)
        w.write("js", good[2], log_time_ns=30)
        buf.close = lambda: None
    reader = LogReader(buf.getvalue())
    assert [m for _, _, m in reader.messages()] == [good[0], good[2]]
    assert reader.bad == {"js": len(bads), "status": 1}
    s = LogReader(buf.getvalue()).summary()
    assert s["bad_messages"] == len(bads) + 1 and s["topics"]["js"]["bad"] == len(bads) and s["topics"]["js"]["count"] == 2
    assert len(s["bad_examples"]) == 5 and all(e.startswith("js: ") for e in s["bad_examples"])
    assert s["topics"]["js"]["seq_gaps"] == 1  # seq 0 then 2: the bad one in between is a gap
    raw = LogReader(buf.getvalue(), validate=False)
    assert len(list(raw.messages(topics=["js"]))) == 2 + len(bads) - 1  # garbage still fails to parse


# -- flushing ----------------------------------------------------------------------
def test_flushed_records_are_readable_while_the_writer_is_open(tmp_path):
    path = str(tmp_path / "live.mcap")
    w = LogWriter(path)
    try:
        for i in range(10):
            w.write("js", sample(JointState, i))
        assert list(LogReader(path).messages()) == []  # the chunk in progress is in memory only
        w.flush()
        live = LogReader(path)
        assert [m["seq"] for _, _, m in live.messages()] == list(range(10))
        assert live.truncated
        w.attach("note.txt", b"hello", "text/plain")
        for i in range(10, 15):
            w.write("js", sample(JointState, i))
        w.flush()
        s = LogReader(path).summary()
        assert s["message_count"] == 15 and s["truncated"] and [a["name"] for a in s["attachments"]] == ["note.txt"]
    finally:
        w.close()
    s = LogReader(path).summary()
    assert s["message_count"] == 15 and not s["truncated"] and s["bytes_read"] == s["file_size"]


def test_one_topic_carries_one_type():
    w = LogWriter(io.BytesIO())
    w.write("js", sample(JointState, 0))
    with pytest.raises(Exception, match="carries JointState"):
        w.write("js", sample(NodeStatus, 0))


# -- the logger node, in process ------------------------------------------------
@pytest.mark.parametrize("writer_thread", [True, False])
def test_logger_node_filters_attaches_and_closes(tmp_path, writer_thread):
    run = tmp_path / "run"
    (run / "config").mkdir(parents=True)
    (run / "config" / "exp.toml").write_text("[launch]\nname = 'exp'\n")
    (run / "config" / "source.json").write_text("{}")  # node configs are not launch files
    (run / "graph.json").write_text(json.dumps({"name": "exp", "launch_file": "exp.toml", "args": {"duration": 2.0}}))
    config = NodeConfig(name="logger", module="logger", run_dir=str(run),
                        params={"file": "logs/out.mcap", "exclude": ["noisy"], "flush_period_s": 0.05,
                                "writer_thread": writer_thread},
                        all_topics={"joint_state": "JointState", "noisy": "JointState", "unused": "JointState",
                                    "node_status": "NodeStatus"})
    node = Logger(config)
    try:
        assert [node.wants_topic(t) for t in ("joint_state", "noisy", "node_status")] == [True, False, True]
        node.setup()
        node.on_start()
        frames = [(b"joint_state\0", encode(sample(JointState, i))) for i in range(5)]
        node.on_raw(frames + [(b"noisy\0", encode(sample(JointState, 0))), (b"node_status\0", encode(sample(NodeStatus, 0)))])
        node.flush()
        node.writer.sync()
        assert LogReader(str(run / "logs" / "out.mcap")).summary()["message_count"] == 6
        node.teardown()
    finally:
        node.close()
    assert node.counters["written"] == 6
    s = LogReader(str(run / "logs" / "out.mcap")).summary()
    assert not s["truncated"]
    assert set(s["topics"]) == {"joint_state", "unused", "node_status"}  # channels for every recorded topic
    assert s["topics"]["unused"]["count"] == 0
    assert [a["name"] for a in s["attachments"]] == ["graph.json", "config/exp.toml"]
    assert s["metadata"]["run"]["name"] == "exp" and json.loads(s["metadata"]["run"]["args"]) == {"duration": 2.0}
    assert {"monotonic_ns", "wall_time_ns", "epoch_offset_ns"} <= set(s["metadata"]["clock"])
    # frames are written as received: the very payloads, with their header's seq as sequence and their stamp on
    # the epoch clock (the log time's) as publish time
    reader = LogReader(str(run / "logs" / "out.mcap"))
    recorded = [(reader.channels[cid].topic, payload, seq, pub) for _, cid, seq, pub, payload in reader.raw_messages()]
    offset = reader.epoch_offset_ns()
    assert recorded[:5] == [("joint_state", p, i, sample(JointState, i)["stamp_ns"] + offset) for i, (_, p) in enumerate(frames)]
    assert Logger.validate_params({})["include_status"] is True
    assert not Logger(NodeConfig(name="l", module="logger", params={"include_status": False, "topics": ["a"]})).wants_topic("node_status")


# -- phd log, in process ----------------------------------------------------------
@pytest.fixture
def small_log(tmp_path):
    path = str(tmp_path / "small.mcap")
    return path, write_log(path, [("joint_state", JointState), ("left/wall_contact", REGISTRY["WallContact"])], 30, flush_every=10)


def test_phd_log_info_cat_export(small_log, tmp_path, capsys):
    path, written = small_log
    assert phd_main(["log", "info", path]) == 0
    out = capsys.readouterr().out
    assert "complete" in out and "joint_state" in out and "1000.0 Hz" in out and "graph.json" in out
    assert phd_main(["log", "info", path, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["message_count"] == 60
    assert phd_main(["log", "cat", path, "-n", "3", "--json", "--topics", "joint_state"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [x["msg"]["seq"] for x in lines] == [0, 1, 2] and {x["topic"] for x in lines} == {"joint_state"}
    assert phd_main(["log", "cat", path, "--start", "0.005", "--end", "0.007"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 4
    out_dir = str(tmp_path / "csv")
    assert phd_main(["log", "export", path, "--format", "csv", "--out", out_dir, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["topics"]["left/wall_contact"]["file"].endswith("left.wall_contact.csv")
    with open(os.path.join(out_dir, "joint_state.csv")) as fh:
        header = fh.readline().strip().split(",")
        rows = [line.strip().split(",") for line in fh]
    assert header == ["t_s", "wall_time", "log_time_ns", "stamp_ns", "seq", "source_stamp_ns", "q_rad.0", "q_rad.1", "qdot_rad_s.0", "qdot_rad_s.1",
                      "tau_h_N_m.0", "tau_h_N_m.1", "valid.0", "valid.1", "cvt_ratio"]
    js = [(t, m) for topic, t, m in written if topic == "joint_state"]
    assert len(rows) == len(js)
    for row, (t, m) in zip(rows, js):
        flat = {**flatten(m), "log_time_ns": t}
        assert [str(flat[c]) for c in header[2:]] == row[2:]
    out_mcap = str(tmp_path / "foxglove.mcap")
    assert phd_main(["log", "export", path, "--format", "json-mcap", "--out", out_mcap]) == 0
    capsys.readouterr()
    again = LogReader(out_mcap)
    assert [tuple(m) for m in again.messages()] == [tuple(w) for w in written]
    assert {c.encoding for c in again.channels.values()} == {"json"} and again.attachments[0].name == "graph.json"
    assert read_log(out_mcap, ["joint_state"])["joint_state"][0].msg == js[0][1]


WALL_NS = 1_797_300_000_000_000_000  # 2026-12-13: the wall clock when an old logger started
# clock metadata of the logs of before: monotonic log times (no log_time_clock); epoch log times with the raw
# monotonic stamps as publish times (no publish_time_clock)
OLD_CLOCKS = {"monotonic": {"monotonic_ns": "5000000000", "wall_time_ns": str(WALL_NS)},
              "epoch": {"log_time_clock": "epoch", "epoch_offset_ns": str(WALL_NS - 5_000_000_000),
                        "monotonic_ns": "5000000000", "wall_time_ns": str(WALL_NS)}}


@pytest.mark.parametrize("clock", list(OLD_CLOCKS))
def test_logs_of_before_the_publish_time_clock_read_as_they_did(tmp_path, capsys, clock):
    """No publish_time_clock: log times are what they were (rates, dates), publish times the stamps as written."""
    meta = OLD_CLOCKS[clock]
    start = 5_000_000_000 + (int(meta["epoch_offset_ns"]) if clock == "epoch" else 0)
    path = str(tmp_path / "old.mcap")
    with LogWriter(path) as w:
        w.add_metadata("clock", meta)
        for k in range(100):
            msg = sample(JointState, k) | {"stamp_ns": 5_000_000_000 + 400_000 * k, "source_stamp_ns": 5_000_000_000 + 400_000 * k}
            w.write("joint_state", msg, log_time_ns=start + 10**6 * k)  # publish time: the stamp as it is
    assert phd_main(["log", "info", path, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["topics"]["joint_state"]["rate_hz"] == pytest.approx(1000.0)
    assert phd_main(["log", "info", path]) == 0
    out = capsys.readouterr().out
    assert f"({clock})  2026-12-1" in out and "experiment" not in out
    reader = LogReader(path)
    assert [pub for _, _, pub, _ in reader.timed_messages()][:2] == [5_000_000_000, 5_000_400_000]
    assert reader.epoch_offset_ns() == (WALL_NS - 5_000_000_000 if clock == "epoch" else 0)


@pytest.mark.parametrize("argv,fragment", [
    (["log", "info", "{missing}"], "LOG {missing}: no such file"),
    (["log", "info", "{junk}"], "not an MCAP file"),
    (["log", "cat", "{log}", "--topics", "joint_state,nope"], "--topics nope: not a topic"),
    (["log", "export", "{log}", "--format", "csv", "--out", "{log}"], "--out"),
    (["log", "export", "{log}", "--format", "json-mcap", "--out", "{tmp}"], "--out {tmp}: is a directory"),
    (["log", "cat", "{log}", "-n", "0"], "-n 0"),
    (["log", "cat", "{log}", "--start", "2", "--end", "1"], "--end 1.0"),
])
def test_phd_log_errors_name_the_argument(small_log, tmp_path, capsys, argv, fragment):
    path, _ = small_log
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"\x00" * 100)
    names = {"missing": str(tmp_path / "none.mcap"), "junk": str(junk), "log": path, "tmp": str(tmp_path)}
    assert phd_main([a.format(**names) for a in argv]) == 2
    assert fragment.format(**names) in capsys.readouterr().err


def test_phd_log_help(capsys):
    for cmd in ("info", "export", "cat"):
        with pytest.raises(SystemExit) as exc:
            phd_main(["log", cmd, "--help"])
        assert exc.value.code == 0
    assert "--format {csv,json-mcap,foxglove,rosbag2}" in capsys.readouterr().out
