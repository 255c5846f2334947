"""The logger against a raw recorder, same traffic, in one run; and replay at full speed.

    python benchmarks/bench_log.py [--n 200000] [--topics 5] [--paced-s 5] [--rate-hz 1000] [--repeat 3] [--json]

Traffic: JointState messages (the 1 kHz loop's commonest, 167 bytes) on
``--topics`` topics from one publisher process (our ``Publisher``, schema check
off: the sender must outrun the recorders). Recorders, each a process of its own:

- ``raw``: a pyzmq SUB draining frames with ``recv_multipart`` and appending
  (topic index, receipt time, length, payload) to a buffer written to a file
  every 100 ms: what one would write by hand, the floor;
- ``logger``: the logger node (``nodes/logger.py``: the node loop, the framing
  check, seq tracking, MCAP chunks with zstd, flushed every 100 ms), with its
  writer thread, and ``logger-inline`` without it (compression and writes in
  the receive loop).

Burst: ``--n`` messages back to back into the publisher's queue toward the
recorder while the recorder is stopped (SIGSTOP), which then drains them flat
out (SIGCONT; nothing may be lost: every seq is checked): throughput =
messages / (last receipt − SIGCONT), CPU per message = the process's user + system CPU over the run
(``/proc/PID/stat``) / messages. Paced: ``--rate-hz`` ticks a second, one
message per topic per tick (the virtual-wall loop's 5 topics at 1 kHz), for
``--paced-s``: the recorder's CPU as % of a core. Replay: ``phd replay LOG
--rate 0 --record`` of the burst log; throughput = messages / the span of the
replayed messages' stamps (their moments of publication); beside it the raw
floor, the same log's frames sent as they are from a pyzmq XPUB to the raw
recorder (``--replay-repeat`` runs of each).

Data frames (``--frames LOG``, nothing else runs): ``records.frames.to_dataframes`` of every topic of LOG
against the path it replaced (rows of flattened dicts, ``DataFrame.from_records`` per topic, one scan of
the log per topic), in one run, ``--repeat`` times each, interleaved; the median of the wall and of the
process's CPU time (the fair measure on a shared machine).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import struct
import subprocess
import sys
import tempfile
import time

import zmq

from passive_haptics.graph.bus import Publisher, topic_frame
from passive_haptics.graph.node import NodeConfig
from passive_haptics.messages import JointState
from passive_haptics.records.mcaplog import LogReader

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RECORD = struct.Struct("<HQI")  # the raw recorder's: topic index, receipt time, payload length
HWM = 2_000_000  # every message of a burst fits in the queues


def topics_for(n: int) -> list[str]:
    return [f"joint_state_{i}" for i in range(n)]


def cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


# -- processes -------------------------------------------------------------------------
def publish(endpoint: str, topics: list[str], n: int, rate_hz: float) -> None:
    """Send n messages round-robin over topics (rate_hz ticks a second of one message per topic; 0: back to back)."""
    pub = Publisher(zmq.Context.instance(), endpoint, validate=False, hwm=HWM)
    while any(pub.subscriptions.get(t, 0) < 1 for t in topics):
        if pub.sock.poll(50):
            pub.drain_subscriptions()
    time.sleep(0.2)  # let the recorder settle before its CPU is read
    print("ready", flush=True)
    sys.stdin.readline()  # go
    body = JointState.make(q_rad=[0.7853981, 1.5707963], qdot_rad_s=[-0.0123, 0.0456], tau_h_N_m=[0.1, 0.2], valid=[True, True])
    period_ns = int(1e9 / rate_hz) if rate_hz else 0
    next_ns = time.monotonic_ns()
    k = len(topics)
    for i in range(n):
        if period_ns and i % k == 0:
            next_ns += period_ns
            delay = next_ns - time.monotonic_ns()
            if delay > 0:
                time.sleep(delay / 1e9)
        body["q_rad"][0] = 0.7853981 + i * 1e-6  # measured values vary: no free compression
        pub.publish(topics[i % k], JointState, dict(body))
    print("sent", flush=True)
    sys.stdin.readline()  # stay until the recorder is done (LINGER would cut a slow one off)
    pub.close()


def raw_recorder(endpoint: str, topics: list[str], n: int, path: str) -> None:
    ctx = zmq.Context()
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.RCVHWM, HWM)
    sub.setsockopt(zmq.LINGER, 0)
    sub.connect(endpoint)
    for t in topics:
        sub.setsockopt(zmq.SUBSCRIBE, topic_frame(t))
    index = {topic_frame(t): i for i, t in enumerate(topics)}
    buf = bytearray()
    got = 0
    first = last = 0
    next_flush = time.monotonic_ns() + 100_000_000
    with open(path, "wb") as fh:
        while got < n:
            if sub.poll(50):
                now = time.monotonic_ns()
                first = first or now
                while True:
                    try:
                        head, payload = sub.recv_multipart(zmq.NOBLOCK)
                    except zmq.Again:
                        break
                    buf += RECORD.pack(index[head], now, len(payload))
                    buf += payload
                    got += 1
                last = time.monotonic_ns()
            if time.monotonic_ns() >= next_flush:
                fh.write(buf)
                fh.flush()
                buf.clear()
                next_flush += 100_000_000
        fh.write(buf)
    print(json.dumps({"received": got, "first_ns": first, "last_ns": last}), flush=True)
    sys.stdin.readline()


def _child(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, os.path.abspath(__file__), *args], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, cwd=REPO)


def logger_process(tmp: str, endpoint: str, topics: list[str], writer_thread: bool) -> tuple[subprocess.Popen, str, str]:
    status_ep = f"ipc://{tmp}/logger.sock"
    config = NodeConfig(name="logger", module="logger", run_dir=tmp, pub_endpoint=status_ep,
                        params={"file": "bench.mcap", "include_status": False, "writer_thread": writer_thread},
                        connect={t: [endpoint] for t in topics}, all_topics={t: "JointState" for t in topics},
                        queue_hwm=HWM)
    path = os.path.join(tmp, "logger.json")
    with open(path, "w") as fh:
        json.dump(config.__dict__, fh)
    proc = subprocess.Popen([sys.executable, "-m", "passive_haptics.graph.runner", path], stdin=subprocess.PIPE, cwd=REPO)
    return proc, status_ep, os.path.join(tmp, "bench.mcap")


def wait_written(status_ep: str, n: int, proc: subprocess.Popen, timeout_s: float = 600.0) -> dict:
    from passive_haptics.messages import NodeStatus, decode

    ctx = zmq.Context.instance()
    sub = ctx.socket(zmq.SUB)
    sub.connect(status_ep)
    sub.setsockopt(zmq.SUBSCRIBE, b"node_status\0")
    end = time.monotonic() + timeout_s
    try:
        while time.monotonic() < end and proc.poll() is None:
            if sub.poll(200):
                msg = decode(sub.recv_multipart()[1], NodeStatus)
                if msg["counters"].get("written", 0) + msg["counters"].get("lost", 0) >= n:
                    return msg["counters"]
        raise RuntimeError(f"the logger did not record {n} messages in {timeout_s} s")
    finally:
        sub.close()


# -- one measurement -----------------------------------------------------------------
def run_one(kind: str, topics: list[str], n: int, rate_hz: float, tmp: str) -> dict:
    endpoint = f"ipc://{tmp}/pub.sock"
    pub = _child("publish", endpoint, ",".join(topics), str(n), str(rate_hz))
    rec_path = os.path.join(tmp, "raw.bin")
    if kind == "raw":
        rec = _child("raw", endpoint, ",".join(topics), str(n), rec_path)
        status_ep = log_path = ""
    else:
        rec, status_ep, log_path = logger_process(tmp, endpoint, topics, writer_thread=kind == "logger")
    try:
        assert pub.stdout.readline().strip() == "ready"
        if not rate_hz:  # a burst waits in the publisher's queue while the recorder is stopped: then it drains flat out
            os.kill(rec.pid, signal.SIGSTOP)
        cpu0 = cpu_s(rec.pid)
        t0 = time.monotonic_ns()
        pub.stdin.write("go\n")
        pub.stdin.flush()
        assert pub.stdout.readline().strip() == "sent"
        send_s = (time.monotonic_ns() - t0) / 1e9
        t_cont = time.monotonic_ns()
        if not rate_hz:
            os.kill(rec.pid, signal.SIGCONT)
        if kind == "raw":
            result = json.loads(rec.stdout.readline())
            cpu = cpu_s(rec.pid) - cpu0
            span_ns = result["last_ns"] - t_cont
            received, lost = result["received"], n - result["received"]
        else:
            counters = wait_written(status_ep, n, rec)
            cpu = cpu_s(rec.pid) - cpu0
            rec.send_signal(signal.SIGINT)
            rec.wait(timeout=60)
            reader = LogReader(log_path)
            times, seqs = [], {}
            for log_ns, cid, seq, _, _ in reader.raw_messages():
                times.append(log_ns)
                seqs.setdefault(cid, []).append(seq)
            received = len(times)
            gaps = sum(s != list(range(len(s))) for s in seqs.values())
            lost = n - received + counters.get("lost", 0) + gaps
            span_ns = times[-1] - reader.epoch_offset_ns() - t_cont if times else 0  # the logger's receipt: monotonic
    finally:
        for p in (pub, rec):
            if p.poll() is None:
                try:
                    p.stdin.write("\n")
                    p.stdin.flush()
                except (BrokenPipeError, OSError):
                    pass
        for p in (pub, rec):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    out = {"kind": kind, "messages": n, "received": received, "lost": lost, "send_s": send_s,
           "cpu_s": cpu, "cpu_us_per_msg": cpu / max(1, received) * 1e6}
    if rate_hz:
        out["cpu_percent"] = 100 * cpu / send_s
    else:
        out["throughput_msg_s"] = received / (span_ns / 1e9) if span_ns > 0 else float("nan")
        out["send_msg_s"] = n / send_s
    if log_path:
        out["log"] = log_path
    return out


def replay_throughput(log_path: str, tmp: str) -> dict:
    run_dir = os.path.join(tmp, "replay")
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "passive_haptics.cli", "replay", log_path, "--rate", "0", "--record",
                        "--quiet", "--run-dir", run_dir], capture_output=True, text=True, cwd=REPO, timeout=900)
    wall_s = time.monotonic() - t0
    if r.returncode != 0:
        raise RuntimeError(f"phd replay failed:\n{r.stderr}")
    reader = LogReader(os.path.join(run_dir, "log.mcap"))
    pubs, first_seq = [], {}
    for _, cid, seq, pub, _ in reader.raw_messages():
        if reader.channels[cid].topic != "node_status":
            pubs.append(pub)
            first_seq.setdefault(cid, seq)
    span_s = (max(pubs) - min(pubs)) / 1e9 if len(pubs) > 1 else float("nan")
    source = LogReader(log_path)
    expected = sum(source.channels[cid].topic != "node_status" for _, cid, _, _, _ in source.raw_messages())
    return {"messages": len(pubs), "lost": expected - len(pubs), "lost_at_start": sum(first_seq.values()), "publish_span_s": span_s,
            "throughput_msg_s": len(pubs) / span_s, "command_wall_s": wall_s}


def raw_replay_throughput(log_path: str, tmp: str) -> dict:
    """The floor beside ``phd replay --rate 0``: the log's frames, read into memory, sent as they are (no fresh
    header) by hand from a pyzmq XPUB to the raw recorder, back to back; throughput = messages / the send span."""
    reader = LogReader(log_path)
    frames = [(topic_frame(reader.channels[cid].topic), payload) for _, cid, _, _, payload in reader.raw_messages()
              if reader.channels[cid].topic != "node_status"]
    topics = sorted({f[:-1].decode() for f, _ in frames})
    endpoint = f"ipc://{tmp}/raw-replay.sock"
    ctx = zmq.Context.instance()
    pub = ctx.socket(zmq.XPUB)
    pub.setsockopt(zmq.SNDHWM, HWM)
    pub.bind(endpoint)
    rec = _child("raw", endpoint, ",".join(topics), str(len(frames)), os.path.join(tmp, "raw-replay.bin"))
    try:
        subscribed = set()
        while len(subscribed) < len(topics):
            if pub.poll(5000):
                subscribed.add(pub.recv()[1:-1].decode())
        time.sleep(0.2)
        send = pub.send
        t0 = time.monotonic_ns()
        for frame, payload in frames:
            send(frame, zmq.SNDMORE)
            send(payload)
        span_s = (time.monotonic_ns() - t0) / 1e9
        result = json.loads(rec.stdout.readline())
        rec.stdin.write("\n")
        rec.stdin.flush()
    finally:
        rec.wait(timeout=60)
        pub.close(linger=0)
    return {"messages": len(frames), "received": result["received"], "publish_span_s": span_s,
            "throughput_msg_s": len(frames) / span_s}


def median_run(runs: list[dict], key: str) -> dict:
    """The run with the median ``key``, with every run's figures beside it."""
    ordered = sorted(runs, key=lambda r: r[key])
    out = dict(ordered[len(ordered) // 2])
    out["all_" + key] = [r[key] for r in runs]
    out["all_cpu_us_per_msg"] = [r["cpu_us_per_msg"] for r in runs]
    out["lost"] = max(r["lost"] for r in runs)
    return out


def frames_old_path(path: str) -> dict:
    """to_dataframes as it was before the column path: a scan and a list of row dicts per topic."""
    import pandas as pd

    from passive_haptics.records.frames import clock_of, rows

    reader = LogReader(path)
    clock = clock_of(reader)
    out = {}
    for topic in sorted(reader.topics()):
        order, table = rows(reader, topic, clock)
        frame = pd.DataFrame.from_records(table, columns=order)
        frame["wall_time"] = pd.to_datetime(frame["wall_time"].astype("int64"), unit="ns", utc=True)
        out[topic] = frame
    return out


def frames_speed(path: str, repeat: int) -> dict:
    import pandas  # noqa: F401 (imported before timing either path)

    from passive_haptics.records.frames import to_dataframes

    # wall and CPU time of this process: on a shared machine the wall time waits for the CPU, the CPU time not
    times: dict[str, list] = {"old": [], "new": []}
    cpu: dict[str, list] = {"old": [], "new": []}
    for _ in range(repeat):
        for kind, fn in (("old", frames_old_path), ("new", to_dataframes)):
            t, c = time.perf_counter(), time.process_time()
            frames = fn(path)
            times[kind].append(time.perf_counter() - t)
            cpu[kind].append(time.process_time() - c)
    n = sum(len(f) for f in frames.values())
    med = {k: sorted(v)[len(v) // 2] for k, v in times.items()}
    med_cpu = {k: sorted(v)[len(v) // 2] for k, v in cpu.items()}
    return {"log": path, "messages": n, "topics": len(frames), "old_s": med["old"], "new_s": med["new"],
            "speedup": med["old"] / med["new"], "old_cpu_s": med_cpu["old"], "new_cpu_s": med_cpu["new"],
            "cpu_speedup": med_cpu["old"] / med_cpu["new"], "all_s": times, "all_cpu_s": cpu}


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] in ("publish", "raw"):
        role, endpoint, topics, n = sys.argv[1], sys.argv[2], sys.argv[3].split(","), int(sys.argv[4])
        if role == "publish":
            publish(endpoint, topics, n, float(sys.argv[5]))
        else:
            raw_recorder(endpoint, topics, n, sys.argv[5])
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=200_000, help="messages of the burst")
    ap.add_argument("--topics", type=int, default=5)
    ap.add_argument("--paced-s", type=float, default=5.0, help="seconds of the paced run (0: none)")
    ap.add_argument("--rate-hz", type=float, default=1000.0, help="ticks a second of the paced run")
    ap.add_argument("--kinds", default="raw,logger,logger-inline")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each recorder, interleaved; the median is shown")
    ap.add_argument("--no-replay", action="store_true")
    ap.add_argument("--replay-repeat", type=int, default=1, help="runs of the replay and its raw baseline")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--frames", metavar="LOG", help="only the data frames of LOG: the column path against the old one")
    args = ap.parse_args()
    if args.frames:
        r = frames_speed(args.frames, args.repeat)
        if args.json:
            print(json.dumps(r, indent=1))
        else:
            print(f"to_dataframes of {r['log']}: {r['messages']} messages on {r['topics']} topics "
                  f"(median of {args.repeat}; wall s, CPU s)\n"
                  f"  old path (rows per topic)    {r['old_s']:.3f}  {r['old_cpu_s']:.3f}\n"
                  f"  columns (LogReader.columns)  {r['new_s']:.3f}  {r['new_cpu_s']:.3f}\n"
                  f"  speed-up {r['speedup']:.1f}x wall, {r['cpu_speedup']:.1f}x CPU")
        return
    topics = topics_for(args.topics)
    kinds = args.kinds.split(",")
    results = {"burst": [], "paced": [], "replay": None}
    with tempfile.TemporaryDirectory(prefix="phd-bl-", dir="/tmp") as tmp:
        runs: dict = {}
        for r in range(args.repeat):
            for kind in kinds:
                d = os.path.join(tmp, f"b{r}-{kind}")
                os.makedirs(d)
                runs.setdefault(("burst", kind), []).append(run_one(kind, topics, args.n, 0.0, d))
            if args.paced_s > 0:
                n = int(args.paced_s * args.rate_hz) * len(topics)
                for kind in kinds:
                    d = os.path.join(tmp, f"p{r}-{kind}")
                    os.makedirs(d)
                    runs.setdefault(("paced", kind), []).append(run_one(kind, topics, n, args.rate_hz, d))
        for (mode, _kind), rs in runs.items():
            results[mode].append(median_run(rs, "cpu_percent" if mode == "paced" else "throughput_msg_s"))
        log = next((r.get("log") for r in results["burst"] if r["kind"].startswith("logger")), None)
        if log and not args.no_replay:
            results["replay"] = [replay_throughput(log, tmp) for _ in range(args.replay_repeat)]
            results["replay_raw"] = [raw_replay_throughput(log, tmp) for _ in range(args.replay_repeat)]
    for r in results["burst"] + results["paced"]:
        r.pop("log", None)
    if args.json:
        print(json.dumps(results, indent=1))
        return
    print(f"burst: {args.n} JointState messages on {len(topics)} topics, back to back (sender {results['burst'][0]['send_msg_s']:,.0f} msg/s)")
    print(f"  {'recorder':<14} {'msg/s':>10} {'CPU µs/msg':>11} {'lost':>6}   (median of {args.repeat}; all runs' msg/s)")
    for r in results["burst"]:
        print(f"  {r['kind']:<14} {r['throughput_msg_s']:>10,.0f} {r['cpu_us_per_msg']:>11.2f} {r['lost']:>6}   "
              + " ".join(f"{x:,.0f}" for x in r["all_throughput_msg_s"]))
    if results["paced"]:
        print(f"paced: {len(topics)} topics × {args.rate_hz:.0f} Hz for {args.paced_s:.0f} s")
        raw = next((r for r in results["paced"] if r["kind"] == "raw"), None)
        print(f"  {'recorder':<14} {'% core':>7} {'CPU µs/msg':>11} {'lost':>6} {'× raw':>6}")
        for r in results["paced"]:
            ratio = r["cpu_percent"] / raw["cpu_percent"] if raw and raw["cpu_percent"] else float("nan")
            print(f"  {r['kind']:<14} {r['cpu_percent']:>7.1f} {r['cpu_us_per_msg']:>11.2f} {r['lost']:>6} {ratio:>6.2f}   "
                  + " ".join(f"{x:.1f}" for x in r["all_cpu_percent"]))
    for rp in results["replay"] or ():
        print(f"replay --rate 0: {rp['messages']} messages published in {rp['publish_span_s']:.2f} s: "
              f"{rp['throughput_msg_s']:,.0f} msg/s, {rp['lost']} lost ({rp['lost_at_start']} before the first received) (whole command {rp['command_wall_s']:.1f} s)")
    for rp in results.get("replay_raw") or ():
        print(f"raw pyzmq replay (the log's frames as they are): {rp['messages']} messages sent in "
              f"{rp['publish_span_s']:.2f} s: {rp['throughput_msg_s']:,.0f} msg/s, {rp['received']} received")


if __name__ == "__main__":
    main()
