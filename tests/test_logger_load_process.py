"""The logger under load: a stalled logger loses nothing its buffer holds, and what it cannot hold is counted.

Realtime virtual wall beside two CPU-burning processes, the logger stopped
(SIGSTOP) for 10 s and resumed: every message of the control topics is in the
log. A logger with a buffer far smaller than its stall: the loss is counted in
its node_status counters (the launcher prints them), in the log's drop records
and in ``phd log info``.
"""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from graphutil import REPO, Graph, node_status, phd, pid_alive, wait_for, write
from passive_haptics.records.mcaplog import LogReader

pytestmark = pytest.mark.process

CONTROL = ("joint_state", "brake_command", "brake_drive", "wall_contact", "device_truth")


def burners(n: int = 2) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def stop_burners(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            os.kill(p.pid, signal.SIGKILL)
        p.wait()


def live_count(path: str, topic: str) -> int:
    try:
        return sum(1 for _ in LogReader(path).messages([topic]))
    except Exception:  # not there yet
        return 0


def published_by_node(stdout: str) -> dict[str, int]:
    """The launcher's exit summary: node -> messages published (from its last node_status)."""
    out = {}
    for line in stdout.splitlines():
        parts = line.split()
        if len(parts) == 7 and parts[4].isdigit():
            out[parts[0]] = int(parts[4])
    return out


def stall(pid: int, seconds: float) -> None:
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(seconds)
    finally:
        os.kill(pid, signal.SIGCONT)


def test_a_logger_stopped_for_10_s_under_load_loses_nothing(tmp_path):
    run_dir = str(tmp_path / "run")
    log = os.path.join(run_dir, "log.mcap")
    hogs = burners()
    try:
        # no end of its own: a starved test must find the logger still running when it stops it (a 16 s run
        # once ended before the test saw 200 states in the file)
        with Graph(os.path.join(REPO, "launch", "virtual_wall.toml"), run_dir, "sim_duration=3600") as g:
            logger = next(n for n in g.wait_running(timeout=60)["nodes"] if n["name"] == "logger")
            # from the logger's own status, not by reading the file: on a loaded machine a reader of the growing
            # file never reached its end while the run went on
            node_status(logger["endpoint"], "logger", timeout=60, predicate=lambda st: st["counters"].get("written", 0) >= 200)
            stall(g.node_pid("logger"), 10.0)
            # the load lasts while the logger catches up and the graph stops (Ctrl-C, as a user ends a run)
            code, out, err = g.interrupt(timeout=180)
            stop_burners(hogs)
    finally:
        stop_burners(hogs)
    assert code == 0, out + err
    assert "LOST" not in out
    reader = LogReader(log)
    s = reader.summary()
    assert not s["truncated"] and s["bad_messages"] == 0 and s["lost_messages"] == 0 and s["drops"] == []
    assert json.loads(s["metadata"]["log_counts"]["lost"]) == 0
    by = reader.by_topic(CONTROL)
    for topic in CONTROL:
        seqs = [m.msg["seq"] for m in by[topic]]
        assert seqs == list(range(len(seqs))), topic  # every one, from the first, no gap
    # and none missing at the end: each publisher's messages in the log add up to what it says it published
    manifest = json.load(open(os.path.join(run_dir, "graph.json")))
    published = published_by_node(out)
    everything = reader.by_topic()
    for node in manifest["nodes"]:
        if node["name"] in ("sim_device", "wall", "planner", "brake"):
            topics = [p["topic"] for p in node["publishes"].values()]
            assert sum(len(everything.get(t, [])) for t in topics) == published[node["name"]], node["name"]


LOSSY = """
[launch]
name = "lossy"

[[node]]
name = "source"
module = "signal_source"
required = true
params = { rate_hz = 1000.0, joints = 2, exit_after_s = 9.0 }

[[node]]
name = "relay"
module = "relay"
remap = { output = "joint_state_relayed" }

[[node]]
name = "logger"
module = "logger"
params = { buffer_s = 0.05, buffer_rate_hz = 1000.0 }   # 50 messages per queue: far less than a 4 s stall
"""


def test_a_loss_beyond_the_buffer_is_counted_in_status_log_and_info(tmp_path):
    launch = write(str(tmp_path / "lossy.toml"), LOSSY)
    run_dir = str(tmp_path / "run")
    log = os.path.join(run_dir, "log.mcap")
    with Graph(launch, run_dir) as g:
        g.wait_running(timeout=60)
        wait_for(lambda: live_count(log, "joint_state") >= 100, timeout=60, interval=0.2, what="the logger recording")
        pid = g.node_pid("logger")
        stall(pid, 4.0)
        code, out, err = g.wait(timeout=120)
    assert code == 0, out + err
    reader = LogReader(log)
    s = reader.summary()
    gaps = {t: info["seq_gaps"] for t, info in s["topics"].items()}  # node_status: per publishing node
    assert gaps["joint_state"] > 0  # the stall overflowed the queues
    # the log's own drop records say which topic, how many, from when to when: as many as the gaps in it
    drops = s["drops"]
    assert {d["topic"] for d in drops} >= {"joint_state"}
    for topic in gaps:
        assert sum(d["lost"] for d in drops if d["topic"] == topic) == gaps[topic] == s["topics"][topic]["lost"]
    for d in drops:
        assert 1 <= d["gaps"] <= d["lost"] <= d["last_lost_seq"] - d["first_lost_seq"] + 1
        assert d["from_stamp_ns"] < d["to_stamp_ns"] and d["from_log_time_ns"] <= d["to_log_time_ns"]
    assert s["lost_messages"] == sum(gaps.values())
    final = json.loads(s["metadata"]["log_counts"]["lost_by_topic"])
    assert final == {t: n for t, n in gaps.items() if n}
    # node_status: the launcher's exit summary is printed from the logger's last heartbeat counters
    lost_line = next(line for line in out.splitlines() if "LOST" in line)
    assert lost_line.split()[0] == "logger" and int(lost_line.split()[2]) == sum(gaps.values())
    assert f"joint_state {gaps['joint_state']}" in lost_line
    r = phd("log", "info", log)
    assert r.returncode == 0, r.stderr
    assert f"LOST:        {sum(gaps.values())} messages" in r.stdout
    row = next(line for line in r.stdout.splitlines() if line.split()[:1] == ["joint_state"])
    assert row.split()[5:7] == [str(gaps["joint_state"])] * 2  # seq gaps and lost columns
    assert not pid_alive(pid)
