"""Replaying logs into graphs: `phd replay` and the replay node in a launch file (real processes, real MCAP)."""

import json
import os
import shutil

import pytest

from graphutil import Graph, phd, phd_here, write
from passive_haptics.records.mcaplog import LogReader

pytestmark = pytest.mark.process

RECORD = """
[launch]
name = "rec"
duration_s = 1.5

[[node]]
name = "source"
module = "signal_source"
params = { rate_hz = 400.0 }

[[node]]
name = "relay"
module = "relay"
remap = { output = "relayed" }

[[node]]
name = "logger"
module = "logger"
"""


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    base = tmp_path_factory.mktemp("rec")
    launch = write(str(base / "rec.toml"), RECORD)
    with Graph(launch, str(base / "run")) as g:
        code, out, err = g.wait(timeout=60)
    assert code == 0, err
    return os.path.join(str(base / "run"), "log.mcap")


def messages(path, topic):
    return [m for _, _, m in LogReader(path).messages([topic])]


def body(m):
    return {k: v for k, v in m.items() if k not in ("stamp_ns", "seq", "source_stamp_ns")}


def test_replay_publishes_the_log_again_in_order_with_fresh_headers(recorded, tmp_path):
    out_dir = str(tmp_path / "replay")
    r = phd("replay", recorded, "--rate", "2", "--record", "--run-dir", out_dir, timeout=60)
    assert r.returncode == 0, r.stderr
    replayed = os.path.join(out_dir, "log.mcap")
    for topic in ("joint_state", "relayed"):
        a, b = messages(recorded, topic), messages(replayed, topic)
        assert len(b) == len(a) > 100
        assert [body(m) for m in b] == [body(m) for m in a]  # same data, same order
        assert [m["seq"] for m in b] == list(range(len(b)))  # a fresh publisher's sequence
        assert min(m["stamp_ns"] for m in b) > max(m["stamp_ns"] for m in a)  # fresh stamps
    # the chain of source stamps is carried over: every relayed sample names a replayed state
    states = {m["stamp_ns"] for m in messages(replayed, "joint_state")}
    assert all(m["source_stamp_ns"] in states for m in messages(replayed, "relayed"))
    # the graph is built in code (api.LaunchDescription.build): no launch file written, none named
    manifest = json.load(open(os.path.join(out_dir, "graph.json")))
    assert manifest["launch_file"] == "<replay>" and not [f for f in os.listdir(os.path.join(out_dir, "config")) if f.endswith(".toml")]
    assert [n["name"] for n in manifest["nodes"]] == ["replay", "logger"] and manifest["nodes"][0]["required"]


def test_truncated_log_replays_up_to_its_last_complete_record(recorded, tmp_path):
    cut = str(tmp_path / "cut.mcap")
    shutil.copy(recorded, cut)
    with open(cut, "r+b") as fh:
        fh.truncate(os.path.getsize(cut) * 2 // 3)
    readable = len(messages(cut, "joint_state"))
    assert 0 < readable < len(messages(recorded, "joint_state"))
    out_dir = str(tmp_path / "replay")
    r = phd("replay", cut, "--topics", "joint_state", "--rate", "0", "--record", "--run-dir", out_dir, timeout=60)
    assert r.returncode == 0, r.stderr
    assert len(messages(os.path.join(out_dir, "log.mcap"), "joint_state")) == readable


def test_bad_replay_input_is_rejected_before_anything_starts(recorded, tmp_path):
    # refusals by phd's main() in this process (graphutil.phd_here): nothing starts, so no process is needed
    r = phd_here("replay", str(tmp_path / "nothing.mcap"))
    assert r.returncode == 2 and "LOG" in r.stderr and "no such file" in r.stderr
    r = phd_here("replay", recorded, "--topics", "wall_contact", "--run-dir", str(tmp_path / "x"))
    assert r.returncode == 2 and "'topics'" in r.stderr and "wall_contact" in r.stderr
    assert not os.path.exists(str(tmp_path / "x"))


def test_remap_publishes_recorded_topics_under_new_names(recorded, tmp_path):
    out_dir = str(tmp_path / "replay")
    r = phd("replay", recorded, "--topics", "joint_state", "relayed", "--remap", "joint_state:=left/joint_state",
            "--remap", "relayed:=relayed_again", "--rate", "0", "--record", "--run-dir", out_dir, timeout=60)
    assert r.returncode == 0, r.stderr
    replayed = os.path.join(out_dir, "log.mcap")
    topics = LogReader(replayed).topics()
    assert {"left/joint_state", "relayed_again"} <= set(topics) and not {"joint_state", "relayed"} & set(topics)
    assert topics["left/joint_state"] == "JointState"
    for old, new in (("joint_state", "left/joint_state"), ("relayed", "relayed_again")):
        a, b = messages(recorded, old), messages(replayed, new)
        assert [body(m) for m in b] == [body(m) for m in a]
    for bad in ("joint_state", "joint_state:=", ":=x"):
        r = phd_here("replay", recorded, "--remap", bad, "--run-dir", str(tmp_path / "x"))
        assert r.returncode == 2 and "--remap" in r.stderr and "OLD:=NEW" in r.stderr
    r = phd_here("replay", recorded, "--remap", "wall_contact:=x", "--run-dir", str(tmp_path / "x"))
    assert r.returncode == 2 and "remap.wall_contact" in r.stderr and "no such port" in r.stderr
    assert not os.path.exists(str(tmp_path / "x"))


def test_log_plot_draws_fields_and_rejects_unknown_ones(recorded, tmp_path):
    png = str(tmp_path / "p.png")
    r = phd_here("log", "plot", recorded, "joint_state.q_rad", "relayed.qdot_rad_s", "--out", png)
    assert r.returncode == 0, r.stderr
    with open(png, "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    r = phd_here("log", "plot", recorded, "joint_state.nope", "--out", png)
    assert r.returncode == 2 and "joint_state.nope" in r.stderr and "q_rad" in r.stderr
    r = phd_here("log", "plot", recorded, "wall_contact.penetration_m", "--out", png)
    assert r.returncode == 2 and "wall_contact" in r.stderr


def test_record_attaches_to_a_running_graph(tmp_path):
    launch = write(str(tmp_path / "g.toml"), RECORD.replace("duration_s = 1.5", "duration_s = 0.0"))
    run_dir = str(tmp_path / "run")
    out = str(tmp_path / "rec.mcap")
    with Graph(launch, run_dir) as g:
        g.wait_running()
        r = phd("record", "--run-dir", run_dir, "--topics", "joint_state", "relayed", "-o", out, "--duration", "1.5",
                "--json", timeout=60)
        assert r.returncode == 0, r.stderr
        r2 = phd("record", "--run-dir", run_dir, "--topics", "nope", "-o", str(tmp_path / "x.mcap"))
        g.interrupt()
    counts = json.loads(r.stdout)["messages"]
    # 1.5 s of 400 Hz topics (600 each on an idle machine; fewer on a loaded one: no timed assert), none lost
    assert counts["joint_state"] > 20 and counts["relayed"] > 20
    got = messages(out, "joint_state")
    assert len(got) == counts["joint_state"]
    seqs = [m["seq"] for m in got]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # nothing lost while recording
    assert r2.returncode == 2 and "no such topic" in r2.stderr


def test_record_of_a_lockstep_graph_is_on_its_samples_time(tmp_path):
    """A lockstep graph: `phd record` of a topic computed from the device's samples (the relay's) puts each
    message where the graph's own logger does, on the samples' count, though it does not record the samples
    (on receipt times the two recorders disagree by the machine's jitter)."""
    text = RECORD.replace("duration_s = 1.5", 'duration_s = 0.0\nclock = "lockstep"')
    launch = write(str(tmp_path / "g.toml"), text)
    run_dir, out = str(tmp_path / "run"), str(tmp_path / "rec.mcap")
    with Graph(launch, run_dir) as g:
        g.wait_running()
        r = phd("record", "--run-dir", run_dir, "--topics", "relayed", "-o", out, "--duration", "1.5", timeout=60)
        g.interrupt()
        g.wait(timeout=60)
    assert r.returncode == 0, r.stderr

    def relayed(path):
        reader = LogReader(path)
        return reader, {seq: log for log, cid, seq, pub, _ in reader.raw_messages()
                        if reader.channels[cid].topic == "relayed" and log == pub}

    reader, recorded = relayed(out)
    _, logged = relayed(os.path.join(run_dir, "log.mcap"))
    clock = reader.metadata["clock"]
    assert clock["log_time_clock"] == "simulated" and clock["sample_topic"] == "joint_state"
    assert reader.topics() == {"relayed": "JointState"}
    common = sorted(set(recorded) & set(logged))[2:-2]  # not the first (before record's first sample) nor the last
    assert len(common) > 20
    assert len({recorded[s] - logged[s] for s in common}) == 1  # the same experiment's time, from another start


# the clock metadata of a lockstep log, and of every log written before publish times were on the log's clock
# (log times the receipt on the epoch, publish times the raw monotonic stamps, no publish_time_clock)
LOCKSTEP_CLOCK = {"log_time_clock": "simulated", "publish_time_clock": "simulated", "period_ns": "1000000"}
OLD_CLOCK = {"log_time_clock": "epoch", "epoch_offset_ns": "0"}


@pytest.mark.parametrize("clock", [LOCKSTEP_CLOCK, OLD_CLOCK], ids=["lockstep", "written_before_publish_time_clock"])
def test_replay_window_and_pace_follow_the_logs_time_not_the_stamps(tmp_path, clock):
    """A lockstep log: publish times 1 ms apart (the experiment's), stamps 0.4 ms apart (the machine ran
    faster). --start/--duration and the pace are in the log's time: 1 s of it is 1,000 samples. A log written
    before publish_time_clock (publish times = the stamps) replays 1 s of stamps, 2,500 samples, as it did."""
    from passive_haptics.messages import JointState
    from passive_haptics.records.mcaplog import LogWriter

    old = "publish_time_clock" not in clock
    path = str(tmp_path / "lockstep.mcap")
    start = 1_800_000_000 * 10**9
    with LogWriter(path) as w:
        w.add_metadata("clock", {**clock, "run_start_ns": str(start)})
        for k in range(5000):
            stamp = 10**9 + 400_000 * k
            msg = JointState.make(q_rad=[0.001 * k, 0.2], qdot_rad_s=[0.0, 1.0], tau_h_N_m=[0.5, -0.5],
                                  valid=[True, True]) | {"stamp_ns": stamp, "seq": k, "source_stamp_ns": stamp}
            w.write("joint_state", msg, log_time_ns=start + 10**6 * k, publish_time_ns=stamp if old else start + 10**6 * k)
    out_dir = str(tmp_path / "replay")
    r = phd("replay", path, "--start", "1", "--duration", "1", "--rate", "4", "--record", "--run-dir", out_dir, timeout=60)
    assert r.returncode == 0, r.stderr
    q = [m["q_rad"][0] for m in messages(os.path.join(out_dir, "log.mcap"), "joint_state")]
    first, n = (2500, 2500) if old else (1000, 1000)
    assert len(q) == n and q[0] == pytest.approx(0.001 * first) and q[-1] == pytest.approx(0.001 * (first + n - 1))
