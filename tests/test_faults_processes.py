"""Faults off the control path end cleanly: a lost node, a killed launcher, a full disk."""

import errno
import json
import os
import shutil
import signal
import subprocess
import tempfile

import pytest

from graphutil import Graph, phd, pid_alive, wait_for, write
from passive_haptics.graph.client import GraphNotFound, load_manifest, process_start_ticks

pytestmark = pytest.mark.process

GRAPH = """
[launch]
name = "faults"
duration_s = "${duration}"

[args.duration]
default = 0.0

[[node]]
name = "source"
module = "signal_source"
params = { rate_hz = 100.0, joints = 2 }

[[node]]
name = "relay"
module = "relay"

[[node]]
name = "logger"
module = "logger"
"""


def test_a_lost_node_is_named_in_the_summary_the_manifest_and_the_report(tmp_path):
    launch = write(str(tmp_path / "g.toml"), GRAPH)
    run_dir = str(tmp_path / "run")
    with Graph(launch, run_dir) as g:
        g.wait_running()
        os.kill(g.node_pid("relay"), signal.SIGKILL)
        wait_for(lambda: (g.manifest() or {}).get("lost_nodes"), 30, what="the loss recorded in graph.json")
        assert all(pid_alive(g.node_pid(n)) for n in ("source", "logger"))  # not required: the graph goes on
        code, out, err = g.interrupt()
    assert code == 1, out + err  # a node died with a failure
    assert "lost relay: exit code -9 at " in out and "the graph went on without it" in out
    [lost] = g.manifest()["lost_nodes"]
    assert (lost["name"], lost["exit_code"], lost["respawned"]) == ("relay", -9, False) and lost["at_s"] > 0
    r = phd("report", run_dir, "--no-plots")
    assert r.returncode == 0, r.stderr
    assert f"lost node          relay: exit code -9 at {lost['at_s']:.2f} s after launch" in r.stdout


def test_a_killed_launchers_graph_is_recognised_and_its_sockets_removed(tmp_path, monkeypatch, request):
    # the launchers' phd-ipc-* dirs: this test's own, and short (a pytest-xdist worker's tmp_path is too
    # long for a socket path under it)
    tmpdir = tempfile.mkdtemp(prefix="phdt-", dir="/tmp")
    request.addfinalizer(lambda: shutil.rmtree(tmpdir, ignore_errors=True))
    monkeypatch.setenv("TMPDIR", tmpdir)
    launch = write(str(tmp_path / "g.toml"), GRAPH)
    runs = tmp_path / "runs"
    run_dir = str(runs / ("r" * 90))  # too long for ipc paths: the sockets go to /tmp/phd-ipc-*
    with Graph(launch, run_dir) as g:
        manifest = g.wait_running()
        ipc_dir = manifest["ipc_dir"]
        assert os.path.dirname(ipc_dir) == tmpdir and os.path.basename(ipc_dir).startswith("phd-ipc-")
        g.proc.kill()  # SIGKILL: no clean-up of its own
        g.proc.communicate(timeout=30)
        nodes = [n["pid"] for n in manifest["nodes"]]
        wait_for(lambda: not any(pid_alive(p) for p in nodes), 30, what="the nodes to follow their launcher")
    assert g.manifest()["state"] == "running" and os.path.isdir(ipc_dir)  # what the kill left
    r = phd("node", "list", "--run-dir", run_dir)
    assert r.returncode == 2 and "its launcher is gone" in r.stderr, r.stderr
    r = phd("topic", "list", "--runs", str(runs))
    assert r.returncode == 2 and run_dir in r.stderr and "launcher is gone" in r.stderr, r.stderr
    # the next launch removes the dead graph's sockets
    r = phd("launch", launch, "duration=0.5", "--run-dir", str(runs / "next"), "--no-console", timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert not os.path.exists(ipc_dir) and f"removed the sockets of a graph whose launcher is gone: {ipc_dir}" in r.stdout


def test_a_reused_launcher_pid_is_not_taken_for_the_launcher(tmp_path):
    other = subprocess.Popen(["sleep", "60"])  # alive, but not the process that wrote the manifest
    try:
        run_dir = tmp_path / "run"
        run_dir.mkdir()
        ticks = process_start_ticks(other.pid)
        for start, alive in ((ticks, True), (ticks - 1, False)):
            (run_dir / "graph.json").write_text(json.dumps({"state": "running", "launcher_pid": other.pid,
                                                            "launcher_start_ticks": start, "nodes": [], "topics": {}}))
            if alive:
                assert load_manifest(str(run_dir))["launcher_pid"] == other.pid
                continue
            with pytest.raises(GraphNotFound) as e:
                load_manifest(str(run_dir))
            assert e.value.reason == "launcher_died"
    finally:
        other.kill()
        other.wait()


def test_a_logger_that_cannot_write_is_a_failed_run(tmp_path):
    """ENOSPC injected: the log file is /dev/full. The logger's error reaches the summary by its heartbeat."""
    launch = write(str(tmp_path / "g.toml"), GRAPH)
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    os.symlink("/dev/full", run_dir / "log.mcap")
    with Graph(launch, str(run_dir), "duration=2") as g:
        code, out, err = g.wait(timeout=120)
    assert code == 1, out + err
    assert "No space left on device" in out and "Traceback" not in out + err
    m = g.manifest()
    assert m["state"] == "stopped"
    assert next(n for n in m["nodes"] if n["name"] == "logger")["exit_codes"][-1] != 0


@pytest.fixture
def small_disk(tmp_path):
    """A 1 MB tmpfs (needs root and a kernel that allows the mount; skipped otherwise)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def fill(directory) -> None:
    """Write a file into ``directory`` until its disk is full."""
    with open(os.path.join(directory, "filler"), "wb", buffering=0) as fh:
        try:
            while True:
                fh.write(b"\0" * 65536)
        except OSError as exc:
            assert exc.errno == errno.ENOSPC
    with open(os.path.join(directory, "filler"), "ab", buffering=0) as fh:
        try:
            while True:
                fh.write(b"\0")
        except OSError as exc:
            assert exc.errno == errno.ENOSPC


def test_a_full_disk_ends_with_a_summary_and_a_stopped_manifest(small_disk):
    launch = write(str(small_disk.parent / "g.toml"), GRAPH)
    run_dir = str(small_disk / "run")
    with Graph(launch, run_dir) as g:
        g.wait_running()
        fill(small_disk)
        code, out, err = g.interrupt(timeout=60)
    assert code == 1, out + err
    assert "Traceback" not in out + err
    assert "[launch] stopped: interrupted" in out and "launcher error: graph.json not written: No space left on device" in out
    with open(os.path.join(run_dir, "graph.json")) as fh:
        m = json.load(fh)
    assert m["state"] == "stopped" and m["errors"] == ["graph.json not written: No space left on device"]
    assert next(n for n in m["nodes"] if n["name"] == "logger")["exit_codes"][-1] != 0  # it could not close its log


def _connect_as(uid: int, path: str) -> str:
    """Connect to the unix socket ``path`` from a forked process of user ``uid``: 'ok' or the errno's name
    (forked, not exec'd: the interpreter may live where that user cannot read)."""
    import socket

    pid = os.fork()
    if pid == 0:  # the child: only system calls, then _exit
        code = 0
        try:
            os.setgroups([])
            os.setgid(uid)
            os.setuid(uid)
            socket.socket(socket.AF_UNIX).connect(path)
        except OSError as exc:
            code = exc.errno or 255
        os._exit(code)
    _, status = os.waitpid(pid, 0)
    code = os.waitstatus_to_exitcode(status)
    return "ok" if code == 0 else errno.errorcode.get(code, str(code))


@pytest.mark.skipif(os.geteuid() != 0, reason="playing another local user needs root (setuid)")
@pytest.mark.parametrize("where", ["run_dir", "tmp"])
def test_another_local_user_cannot_reach_the_ipc_sockets(tmp_path, monkeypatch, request, where):
    """The run directory and /tmp/phd-ipc-* are 0700: another uid gets EACCES on the node's socket, the owner
    connects."""
    tmpdir = tempfile.mkdtemp(prefix="phdt-", dir="/tmp")  # short: room for socket paths
    request.addfinalizer(lambda: shutil.rmtree(tmpdir, ignore_errors=True))
    monkeypatch.setenv("TMPDIR", tmpdir)
    os.chmod(tmpdir, 0o755)  # the parents are open to everyone, as /tmp is
    base = tmpdir if where == "run_dir" else str(tmp_path)
    os.chmod(base, 0o755)
    run_dir = os.path.join(base, "r" if where == "run_dir" else "r" * 90)  # long: the sockets go to /tmp/phd-ipc-*
    with Graph(write(str(tmp_path / "g.toml"), GRAPH), run_dir) as g:
        manifest = g.wait_running()
        ipc_dir = manifest["ipc_dir"]
        assert (ipc_dir == os.path.join(run_dir, "ipc")) == (where == "run_dir"), ipc_dir
        sock = manifest["nodes"][0]["endpoint"][len("ipc://"):]
        assert os.stat(run_dir).st_mode & 0o777 == 0o700 and os.stat(ipc_dir).st_mode & 0o777 == 0o700
        assert _connect_as(65534, sock) == "EACCES"  # nobody
        assert _connect_as(os.geteuid(), sock) == "ok"
        code, out, err = g.interrupt()
    assert code == 0, out + err
