"""graph.outlive: a module run as the graph's infrastructure stays up, once its launcher is gone, until the node
modules of graph.json have exited; under a live launcher a SIGTERM ends it at once. Real processes, killed by pid."""

import json
import os
import signal
import subprocess
import sys

import pytest

from graphutil import REPO, pid_alive, wait_for

pytestmark = pytest.mark.process

SERVER = [sys.executable, "-m", "passive_haptics.graph.outlive", "http.server", "--bind", "127.0.0.1", "0"]

# a stand-in launcher: starts the wrapped server as the launcher does (its death signal set before exec), says
# the server's pid, and waits to be killed
LAUNCHER = f"""
import subprocess, sys, time
from passive_haptics.graph.runner import die_with_parent
p = subprocess.Popen({SERVER!r}, preexec_fn=die_with_parent, stderr=open(sys.argv[1], "wb"), start_new_session=True)
print(p.pid, flush=True)
time.sleep(120)
"""


def catches_sigterm(pid: int) -> bool:
    """``pid`` has a handler of its own for SIGTERM (/proc/PID/status SigCgt): outlive's is installed."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            caught = next(int(line.split()[1], 16) for line in fh if line.startswith("SigCgt:"))
    except (OSError, StopIteration):
        return False
    return bool(caught & (1 << (signal.SIGTERM - 1)))


def test_outlive_stays_up_until_the_node_modules_exit_when_its_launcher_is_killed(tmp_path):
    node = subprocess.Popen(["sleep", "120"])  # a node module of the graph
    started = [node.pid]
    (tmp_path / "graph.json").write_text(json.dumps({"nodes": [
        {"name": "brake", "module": "brake", "pid": node.pid},
        {"name": "can_server", "module": "", "exec": SERVER, "pid": 1}]}))  # an executable: not waited for
    err = str(tmp_path / "server.stderr")
    launcher = subprocess.Popen([sys.executable, "-c", LAUNCHER, err], cwd=REPO, stdout=subprocess.PIPE, text=True,
                                env={**os.environ, "PHD_RUN_DIR": str(tmp_path)})
    try:
        server = int(launcher.stdout.readline())
        started.append(server)
        wait_for(lambda: catches_sigterm(server), 30, what="the server's SIGTERM handler")
        launcher.kill()  # SIGKILL: the kernel sends the server its death signal
        launcher.wait(timeout=30)
        wait_for(lambda: "the launcher is gone" in open(err).read(), 30, what="the server to take its death signal")
        assert "staying up until 1 node processes have exited" in open(err).read()
        assert pid_alive(server)  # the node still runs: so does the server
        node.kill()
        node.wait(timeout=10)
        wait_for(lambda: not pid_alive(server), 30, what="the server to follow the last node")
        assert "still run" not in open(err).read()
    finally:
        for pid in started:
            if pid_alive(pid):
                os.kill(pid, signal.SIGKILL)
        node.wait(timeout=10)


def test_outlive_ends_at_once_on_a_sigterm_from_its_live_launcher(tmp_path):
    node = subprocess.Popen(["sleep", "120"])
    (tmp_path / "graph.json").write_text(json.dumps({"nodes": [{"name": "n", "module": "relay", "pid": node.pid}]}))
    server = subprocess.Popen(SERVER, cwd=REPO, env={**os.environ, "PHD_RUN_DIR": str(tmp_path)},
                              stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: catches_sigterm(server.pid), 30, what="the server's SIGTERM handler")
        server.send_signal(signal.SIGTERM)  # the launcher's own stop: it orders the graph itself
        assert server.wait(timeout=30) == -signal.SIGTERM
        assert pid_alive(node.pid)  # not waited for
    finally:
        for p in (server, node):
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)
