"""The logger in a real graph: every message recorded with its seq, a SIGKILLed logger's file still reads, phd log on the result."""

import csv
import json
import os
import signal
import time

import pytest

from graphutil import Graph, phd_here, pid_alive, wait_for, write
from passive_haptics.records.mcaplog import LogReader
from passive_haptics.cli.logs import flatten

pytestmark = pytest.mark.process

LAUNCH = """
# source -> relay, recorded by two loggers; the test SIGKILLs the second one mid-run
[launch]
name = "logtest"

[[node]]
name = "source"
module = "signal_source"
params = { rate_hz = 500.0, joints = 2, exit_after_s = 2.0 }

[[node]]
name = "relay"
module = "relay"
remap = { output = "joint_state_relayed" }

[[node]]
name = "logger"
module = "logger"

[[node]]
name = "logger_killed"
module = "logger"
params = { file = "killed.mcap", flush_period_s = 0.1 }
"""


def live_topic(path, topic):
    try:
        return [m for m in LogReader(path).messages([topic])]
    except Exception:  # the file may not exist yet
        return []


def handled(status):
    """Input samples a node has taken: relayed, or superseded by a newer one of the same burst (a 'latest' port)."""
    return status["counters"]["received"] + status["counters"]["dropped"]


def statuses(messages, node):
    return [m.msg for m in messages if m.topic == "node_status" and m.msg["node"] == node]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("logger")
    launch = write(str(tmp / "logtest.toml"), LAUNCH)
    run_dir = str(tmp / "run")
    log, killed = os.path.join(run_dir, "log.mcap"), os.path.join(run_dir, "killed.mcap")
    with Graph(launch, run_dir) as g:
        g.wait_running()
        # the killed logger's file is readable while it runs: wait for some flushed samples, then kill it
        before = wait_for(lambda: len(live_topic(killed, "joint_state")) >= 150 and live_topic(killed, "joint_state"),
                          timeout=30, what="flushed samples in killed.mcap")
        pid = g.node_pid("logger_killed")
        os.kill(pid, signal.SIGKILL)
        kill_ns = time.monotonic_ns()
        wait_for(lambda: not pid_alive(pid), timeout=10, what="logger_killed gone")

        # the source stops on its own; wait until the live log shows the relay has relayed all of it
        def relay_done():
            msgs = LogReader(log).by_topic(["node_status"]).get("node_status", [])
            src = [s for s in statuses(msgs, "source") if s["state"] == "stopping"]
            return src and any(handled(s) == src[-1]["counters"]["published"] for s in statuses(msgs, "relay"))

        wait_for(relay_done, timeout=30, interval=0.2, what="the relay's status after the source stopped")
        code, out, err = g.interrupt()
    assert code == 1, err  # the graph went on without the killed logger, and says so
    assert "lost logger_killed: exit code -9" in out
    return {"dir": run_dir, "log": log, "killed": killed, "before": before, "kill_ns": kill_ns, "launch": launch, "out": out}


def test_every_published_message_is_in_the_log_with_no_seq_gaps(run):
    reader = LogReader(run["log"])
    s = reader.summary()
    assert not s["truncated"] and s["bad_messages"] == 0
    by = reader.by_topic()
    source_final = [x for x in statuses(by["node_status"], "source") if x["state"] == "stopping"][-1]
    relay_final = statuses(by["node_status"], "relay")[-1]
    n = source_final["counters"]["published"]
    m = relay_final["counters"]["published"]
    assert n > 500 and handled(relay_final) == n and m == relay_final["counters"]["received"]
    assert [x.msg["seq"] for x in by["joint_state"]] == list(range(n))  # every one the source published, from 0
    assert [x.msg["seq"] for x in by["joint_state_relayed"]] == list(range(m))
    stamps = {x.msg["stamp_ns"]: x.msg for x in by["joint_state"]}
    for x in by["joint_state_relayed"]:  # each relayed sample traces to its input, which is in the log too
        assert stamps[x.msg["source_stamp_ns"]]["q_rad"] == x.msg["q_rad"]
    for topic in ("joint_state", "joint_state_relayed"):
        t = s["topics"][topic]
        assert t["seq_gaps"] == 0 and t["type"] == "JointState" and t["encoding"] == "msgpack"
        # the summary's rate is the log's own (count over the span of log times), not a timing promise
        log_ns = [x.log_time_ns for x in by[topic]]
        assert t["count"] == len(log_ns)
        assert t["rate_hz"] == pytest.approx((len(log_ns) - 1) / ((log_ns[-1] - log_ns[0]) / 1e9), rel=1e-6)
    times = [x.log_time_ns for x in reader.messages()]
    assert times == sorted(times)
    # publish_time and sequence of the MCAP records are the header's stamp_ns (on the epoch) and seq; log_time is on the epoch
    offset = reader.epoch_offset_ns()
    assert abs(offset - (time.time_ns() - time.monotonic_ns())) < 60e9  # the same offset as this host's, give or take a clock step
    for log_ns, cid, seq, pub_ns, _ in reader.raw_messages():
        if reader.channels[cid].topic == "joint_state":
            assert (seq, pub_ns) == (by["joint_state"][seq].msg["seq"], by["joint_state"][seq].msg["stamp_ns"] + offset)
            assert log_ns >= pub_ns  # received after it was published (one clock)


def test_attachments_and_metadata(run):
    reader = LogReader(run["log"])
    s = reader.summary()
    assert {a["name"] for a in s["attachments"]} == {"graph.json", "config/logtest.toml"}
    manifest = json.loads(reader.attachment("graph.json"))
    assert manifest["state"] == "running" and {n["name"] for n in manifest["nodes"]} == {"source", "relay", "logger", "logger_killed"}
    with open(run["launch"], "rb") as fh:
        assert reader.attachment("config/logtest.toml") == fh.read()
    assert s["metadata"]["run"]["name"] == "logtest" and s["metadata"]["run"]["logger"] == "logger"
    assert set(s["topics"]) == {"joint_state", "joint_state_relayed", "node_status"}


def test_a_killed_logger_leaves_a_file_that_reads_up_to_near_the_kill(run):
    reader = LogReader(run["killed"])
    s = reader.summary()
    assert s["truncated"] and s["bad_messages"] == 0 and s["corrupt_chunks"] == 0
    js = [x for x in reader.messages(["joint_state"])]
    assert len(js) >= len(run["before"])  # all it had flushed before the kill is still there
    seqs = [x.msg["seq"] for x in js]
    assert seqs == list(range(len(seqs)))
    clean = {(x.topic, x.msg["seq"], x.msg["stamp_ns"]) for x in LogReader(run["log"]).messages(["joint_state", "joint_state_relayed"])}
    for x in reader.messages(["joint_state", "joint_state_relayed"]):
        assert (x.topic, x.msg["seq"], x.msg["stamp_ns"]) in clean
    # how much the kill lost: the samples after its last flush (reported, not asserted: no timing in tests)
    received_ns = js[-1].log_time_ns - reader.epoch_offset_ns()  # the logger's monotonic clock
    lost_s = (run["kill_ns"] - received_ns) / 1e9
    print(f"killed logger: {len(js)} joint_state samples kept, last {lost_s * 1e3:.0f} ms before the kill")
    assert received_ns < run["kill_ns"]


def test_phd_log_on_the_run(run, tmp_path):
    # the log tools read files: by phd's main() in this process (graphutil.phd_here)
    r = phd_here("log", "info", run["killed"])
    assert r.returncode == 0 and "TRUNCATED" in r.stdout
    r = phd_here("log", "info", run["log"], "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert not info["truncated"] and info["topics"]["joint_state"]["seq_gaps"] == 0
    r = phd_here("log", "cat", run["log"], "-n", "5", "--json", "--topics", "joint_state_relayed")
    assert [json.loads(line)["msg"]["seq"] for line in r.stdout.splitlines()] == [0, 1, 2, 3, 4]
    out_dir = str(tmp_path / "csv")
    r = phd_here("log", "export", run["log"], "--format", "csv", "--out", out_dir, "--topics", "joint_state", "joint_state_relayed")
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(out_dir)) == ["joint_state.csv", "joint_state_relayed.csv", "meta.json"]
    msgs = LogReader(run["log"]).by_topic(["joint_state"])["joint_state"]
    with open(os.path.join(out_dir, "joint_state.csv"), newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0])[:6] == ["t_s", "wall_time", "log_time_ns", "stamp_ns", "seq", "source_stamp_ns"] and "q_rad.1" in rows[0]
    assert len(rows) == len(msgs)
    for row, m in zip(rows, msgs):
        flat = {**flatten(m.msg), "log_time_ns": m.log_time_ns}
        assert {k: v for k, v in row.items() if k not in ("t_s", "wall_time")} == {k: str(v) for k, v in flat.items()}
        assert float(row["q_rad.0"]) == m.msg["q_rad"][0]
    fox = str(tmp_path / "fox.mcap")
    r = phd_here("log", "export", run["killed"], "--format", "json-mcap", "--out", fox)
    assert r.returncode == 0, r.stderr
    assert [tuple(x) for x in LogReader(fox).messages()] == [tuple(x) for x in LogReader(run["killed"]).messages()]
    r = phd_here("log", "cat", run["log"], "--topics", "brake_drive")
    assert r.returncode == 2 and "--topics brake_drive: not a topic" in r.stderr


def test_phd_log_repair_makes_the_killed_loggers_file_whole(run, tmp_path):
    import mcap.reader

    with open(run["killed"], "rb") as fh:
        with pytest.raises(Exception):  # the official seeking reader cannot open a killed logger's file
            list(mcap.reader.make_reader(fh).iter_messages())
    src = LogReader(run["killed"])
    expect = [(src.channels[cid].topic, t, pub, seq, p) for t, cid, seq, pub, p in src.raw_messages()]
    out = str(tmp_path / "repaired.mcap")
    r = phd_here("log", "repair", run["killed"], "-o", out)
    assert r.returncode == 0, r.stderr
    with open(out, "rb") as fh:
        reader = mcap.reader.make_reader(fh)
        got = [(ch.topic, m.log_time, m.publish_time, m.sequence, m.data) for _, ch, m in reader.iter_messages()]
        assert reader.get_summary().statistics.message_count == len(got)
    assert got == expect  # every message up to the last flush, as it was
    assert len([g for g in got if g[0] == "joint_state"]) >= len(run["before"])
