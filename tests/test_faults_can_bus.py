"""The emulated CAN bus: only the run's own processes reach it (the run's secret), and its server's death
ends the run cleanly (one line per CAN node, the brake released, the loss in the summary, graph.json and
the report). Real processes on 127.0.0.1, bounded waits, killed by pid."""

import os
import re
import signal
import socket
import subprocess
import sys
import time

import can
import pytest

from graphutil import REPO, BusListener, Graph, TopicListener, first_message, member_bus, phd, pid_alive, wait_for
from passive_haptics.can import DeviceCodec, open_bus
from passive_haptics.can.remote_server import RUN_SECRET_ENV, run_channel
from passive_haptics.messages import BrakeDrive
from passive_haptics.records.report import load_run

pytestmark = pytest.mark.process

VIRTUAL_WALL = os.path.join(REPO, "launch", "virtual_wall.toml")
CAN_NODES = ("brake", "can_sensing", "device_emulator")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def secret_server(tmp_path):
    """The run's bus server with a secret of its own, on a free loopback port; stopped by pid."""
    port, secret = free_port(), "s3cret-of-this-run-" + os.urandom(6).hex()
    log = open(tmp_path / "server.log", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "passive_haptics.can.remote_server", "--interface", "virtual",
                             "--channel", "t", "--host", "127.0.0.1", "--port", str(port)],
                            env={**os.environ, RUN_SECRET_ENV: secret}, stdout=log, stderr=log)
    try:
        def accepting():
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                return True
            except OSError:
                assert proc.poll() is None, open(tmp_path / "server.log").read()
                return False
        wait_for(accepting, 20, what="the bus server to accept")
        yield f"ws://127.0.0.1:{port}/", secret, str(tmp_path / "server.log")
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()


def last_drive(run_dir: str, heard: list[dict]) -> dict:
    """The brake's last brake_drive (highest seq), from what the test heard and what the logger wrote: each can
    miss the brake's teardown release on a loaded machine (the logger is stopped with the brake and ends its
    drain after 20 ms without a message; a test starved of CPU falls behind, and the brake's socket lingers
    only 200 ms for it), both at once far less often."""
    by_seq = {m["seq"]: m for m in heard}
    logged = load_run(run_dir)["data"].get("brake_drive", {"seq": []})
    for i, seq in enumerate(logged["seq"]):
        by_seq.setdefault(int(seq), {"seq": int(seq), "current_A": [float(c) for c in logged["current_A"][i]],
                                     "stamp_ns": int(logged["stamp_ns"][i])})
    return by_seq[max(by_seq)]


def test_run_channel_puts_the_secret_in_the_path():
    env = {RUN_SECRET_ENV: "abc"}
    assert run_channel("ws://127.0.0.1:5/", env) == "ws://127.0.0.1:5/abc"
    assert run_channel("127.0.0.1:5", env) == "ws://127.0.0.1:5/abc"
    assert run_channel("ws://127.0.0.1:5/own", env) == "ws://127.0.0.1:5/own"  # a path of its own: kept
    assert run_channel("ws://127.0.0.1:5/", {}) == "ws://127.0.0.1:5/"


def test_the_bus_server_refuses_a_client_without_the_run_secret(secret_server, monkeypatch):
    channel, secret, log = secret_server
    monkeypatch.delenv(RUN_SECRET_ENV, raising=False)
    for stranger in (channel, channel + "guess", channel + secret[:-1]):
        with pytest.raises(OSError):  # HTTP 403 before any bus is opened for it
            open_bus("remote", stranger)
    monkeypatch.setenv(RUN_SECRET_ENV, secret)
    reader, writer = open_bus("remote", channel), open_bus("remote", channel)
    try:
        got = []
        for k in range(200):  # bounded: the admitted pair's frames cross at once
            writer.send(can.Message(arbitration_id=0x123, data=[k % 256], is_extended_id=False))
            msg = reader.recv(timeout=0.05)
            if msg is not None:
                got.append(msg.arbitration_id)
            if len(got) >= 5:
                break
        assert len(got) >= 5 and set(got) == {0x123}  # only the admitted writer's frames
    finally:
        for b in (reader, writer):
            b.shutdown()
    text = open(log).read()
    assert "3 refused" in text and secret not in text  # counted; the secret never logged


def test_the_run_secret_is_in_no_environment_of_the_run_and_admits_its_members(tmp_path):
    """The launcher gives each child the secret through a pipe (graph/runsecret.py): no /proc/PID/environ of the
    run holds it (a process of the same user reads those), the run's CAN nodes reach their bus with it, and a
    member given the same secret by the launcher's parent (the test) reads the run's frames."""
    with Graph(VIRTUAL_WALL, str(tmp_path / "run"), "device=can", "sim_duration=0") as g:  # no end of its own
        manifest = g.wait_running()
        pids = {n["name"]: n["pid"] for n in manifest["nodes"] if n["pid"]}
        assert set(CAN_NODES) | {"can_server"} <= set(pids), pids
        for name, pid in pids.items():
            with open(f"/proc/{pid}/environ", "rb") as fh:
                environ = fh.read()
            assert g.secret.encode() not in environ and b"PHD_RUN_SECRET=" not in environ, name
            assert b"PHD_RUN_SECRET_FD=" in environ, name
        bus = member_bus(manifest, g.secret)
        try:
            seen = wait_for(lambda: bus.recv(timeout=0.5), 30, what="a frame of the run's bus")
        finally:
            bus.shutdown()
    assert DeviceCodec(joints=2).decode(seen) is not None  # a frame of the device's set


def test_a_dead_can_server_ends_the_run_with_one_line_per_node_and_released_brakes(tmp_path):
    run_dir = str(tmp_path / "run")
    with Graph(VIRTUAL_WALL, run_dir, "device=can", "sim_duration=0") as g:
        m = g.wait_running(timeout=60)
        # the bus carries the run: wait for the brake's commands (can.blf has a header before any frame), then
        # kill the server. The brake's last word: from the log and from the brake directly (last_drive)
        brake = next(n["endpoint"] for n in m["nodes"] if n["name"] == "brake")
        drives = TopicListener(brake, "brake_drive", BrakeDrive)
        first_message(brake, "brake_drive", BrakeDrive, timeout=60, predicate=lambda d: d["seq"] >= 20)
        server = g.node_pid("can_server")
        os.kill(server, signal.SIGKILL)
        code, out, err = g.wait(timeout=60)
        heard = drives.stop()
    assert code == 1, out + err
    # every required node the launcher finds gone in one pass of its watch is named, in file order: under load
    # the device emulator, which sees the loss first, can be gone by the time the launcher looks
    stopped = next(line for line in out.splitlines() if "stopped: required node" in line)
    assert "can_server exited with code -9" in stopped, out
    for other in re.findall(r"node (\w+) exited|and (\w+) exited", stopped):
        name = other[0] or other[1]
        assert name == "can_server" or f"{name} exited with code 1" in stopped, stopped
    assert "lost can_server: exit code -9 at " in out and "(required: the graph stopped)" in out, out
    m = g.manifest()
    assert m["state"] == "stopped" and not any(pid_alive(n["pid"]) for n in m["nodes"] if n["pid"])
    lost = {n["name"]: n for n in m["lost_nodes"]}
    assert lost["can_server"]["exit_code"] == -9 and lost["can_server"]["required"] and lost["can_server"]["at_s"] > 0
    for name in CAN_NODES:
        text = open(os.path.join(run_dir, "logs", f"{name}.stderr")).read()
        assert text.count("CAN bus lost") <= 1 and "Traceback" not in text, f"{name}:\n{text}"
    brake = open(os.path.join(run_dir, "logs", "brake.stderr")).read()
    assert "CAN bus lost" in brake and "brakes released (no bus" in brake, brake
    assert last_drive(run_dir, heard)["current_A"] == [0.0, 0.0], heard[-3:]  # the brake's last word is a release
    assert len(load_run(run_dir)["data"]["brake_drive"]["current_A"]) >= 20  # the log holds the run
    r = phd("report", run_dir, "--no-plots")
    assert r.returncode == 0, r.stderr
    at = lost["can_server"]["at_s"]
    assert f"lost node          can_server: exit code -9 at {at:.2f} s after launch (required: the run stopped)" in r.stdout


def test_a_killed_launcher_leaves_no_process_and_the_brakes_release_through_a_live_bus(tmp_path):
    """SIGKILL of the launcher: every node takes its death signal at once; the bus server (through
    graph.outlive) stays up until the nodes have exited, so the brake's zero-current frames find the bus.
    The evidence is the bus itself, read by a member of the run: the logger and the CAN recorder stop with the
    brake, and on a loaded machine either can miss its last frames."""
    run_dir = str(tmp_path / "run")
    codec = DeviceCodec(joints=2)
    with Graph(VIRTUAL_WALL, run_dir, "device=can", "sim_duration=0") as g:
        m = g.wait_running(timeout=60)
        pids = {n["name"]: n["pid"] for n in m["nodes"]}
        brake = next(n["endpoint"] for n in m["nodes"] if n["name"] == "brake")
        bus = BusListener(m, g.secret)
        first_message(brake, "brake_drive", BrakeDrive, timeout=60, predicate=lambda d: d["seq"] >= 20)
        kill_ns, kill_s = time.monotonic_ns(), time.time()
        g.proc.kill()  # SIGKILL: no stop of its own
        g.proc.communicate(timeout=30)
        wait_for(lambda: not any(pid_alive(p) for p in pids.values()), 60, what="every node to follow its launcher")
        frames = bus.stop(until_closed_s=30)  # the server relays its clients' last frames, then ends
        assert not pid_alive(pids["can_server"]), "the bus server outlived its drain"
    brake = open(os.path.join(run_dir, "logs", "brake.stderr")).read()
    assert "CAN bus lost" not in brake and "Traceback" not in brake, brake  # its teardown's frames were sent
    server = open(os.path.join(run_dir, "logs", "can_server.stderr")).read()
    assert "outlive: the launcher is gone; staying up until" in server, server
    late = re.search(r"node pids \[([\d, ]*)\] still run", server)  # a loaded logger's drain can take longer
    assert not late or str(pids["brake"]) not in late.group(1).split(", "), server
    commands = [(at_ns, d) for at_ns, f in frames if (d := codec.decode(f)) is not None and d.kind == "brake_command"]
    assert any(at_ns > kill_ns for at_ns, _ in commands), "no BRAKE_CMD on the bus after the kill"
    last = {d.index: d for _, d in commands}  # each brake's last command frame on the bus
    assert sorted(last) == [0, 1], sorted(last)
    for i, d in last.items():
        assert d.values["current"] == 0.0 and d.values["enable"] is False, (i, d)  # its teardown's release
    # the figure on the server's clock (python-can stamps a frame with time.time() as the bus takes it)
    engaged = [d.timestamp for _, d in commands if d.values["current"] > 0.0]
    after = [d.timestamp for _, d in commands if engaged and d.timestamp > engaged[-1]]
    if engaged and after and engaged[-1] > kill_s:
        print(f"the brakes held until {(engaged[-1] - kill_s) * 1e3:.1f} ms after the kill, zero from "
              f"{(after[0] - kill_s) * 1e3:.1f} ms")
    else:
        print("no brake held at the kill; every BRAKE_CMD after it zero")
