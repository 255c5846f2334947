"""CAN buses for real: two ``virtual`` buses in-process, two ``remote`` clients of a python-can-remote
server this test starts on a free loopback port, and .blf/.asc recordings read back."""

from __future__ import annotations

import os
import select
import signal
import socket
import subprocess
import sys
import math
import time

import can
import pytest

from passive_haptics.can import DeviceCodec, FrameRecorder, close_bus, drain, open_bus, read_frames

CODEC = DeviceCodec()


def frame_set(n: int, t0: float = 0.0) -> list[can.Message]:
    """n frames of the set, cycling through the kinds."""
    out = []
    for k in range(n):
        j = k % 2
        m = (CODEC.encoder_frame(j, 1000 * k - 5, counter=k), CODEC.torque_frame(j, 0.01 * k - 1.0, counter=k),
             CODEC.brake_command_frame(j, 0.002 * k, True, counter=k), CODEC.brake_status_frame(j, 0.001 * k, 0, k),
             CODEC.heartbeat_frame(k % 3, 1, counter=k))[k % 5]
        m.timestamp = t0 + k * 0.000123457 if t0 else 0.0
        out.append(m)
    return out


def same_frames(got, sent):
    assert [(m.arbitration_id, m.is_extended_id, m.dlc, bytes(m.data)) for m in got] == \
           [(m.arbitration_id, m.is_extended_id, m.dlc, bytes(m.data)) for m in sent]


def collect(bus, n: int, timeout: float = 5.0) -> list[can.Message]:
    """Frames from a bus with a fileno: poll, then drain fully, until n arrived."""
    out: list[can.Message] = []
    end = time.monotonic() + timeout
    fd = bus.fileno()
    while len(out) < n and time.monotonic() < end:
        if select.select([fd], [], [], 0.05)[0]:
            out.extend(drain(bus))
    return out


# -- virtual ---------------------------------------------------------------
def test_two_virtual_buses_exchange_frames_through_drain():
    a = open_bus("virtual", "phd-test-virtual-1")
    b = open_bus("virtual", "phd-test-virtual-1")
    try:
        sent = frame_set(50)
        for m in sent:
            a.send(m)
        got = drain(b)  # what is queued, at once (a blocking drain would hit the test's timeout)
        same_frames(got, sent)
        assert all(m.timestamp > 1e9 for m in got)  # the bus stamps Unix time
        assert drain(a) == [] and drain(b) == []   # not its own frames; nothing left; never blocks
        for m in sent[:20]:
            b.send(m)
        assert len(drain(a, limit=5)) == 5 and len(drain(a)) == 15
    finally:
        close_bus(a)
        close_bus(b)


def test_open_bus_errors_name_interface_and_channel():
    with pytest.raises(ValueError, match=r"'no_such_interface'.*'x0'"):
        open_bus("no_such_interface", "x0")
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    channel = f"ws://127.0.0.1:{port}/"
    with pytest.raises(OSError, match=rf"'remote'.*{channel}"):
        open_bus("remote", channel)


# -- python-can-remote -----------------------------------------------------
class RemoteServer:
    """``python -m can_remote -i virtual -c 0`` on a free loopback port, stopped by pid."""

    def __init__(self, log_dir):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        self.url = f"ws://127.0.0.1:{self.port}/"
        self.log_path = os.path.join(log_dir, f"can_remote-{self.port}.log")
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "can_remote", "-i", "virtual", "-c", "0", "-H", "127.0.0.1", "-p", str(self.port)],
            stdout=self._log, stderr=subprocess.STDOUT)
        end = time.monotonic() + 10.0
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"can_remote exited with {self.proc.returncode}: {self.log()}")
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
                return
            except OSError:
                if time.monotonic() > end:
                    self.stop()
                    raise RuntimeError(f"can_remote did not accept on port {self.port} within 10 s: {self.log()}") from None
                time.sleep(0.05)

    def log(self) -> str:
        with open(self.log_path, "rb") as fh:
            return fh.read()[-2000:].decode(errors="replace")

    def stop(self):
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.kill(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=5)
        self._log.close()


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = RemoteServer(str(tmp_path_factory.mktemp("can_remote")))
    yield srv
    srv.stop()


def test_two_remote_clients_exchange_frames(server):
    a = open_bus("remote", server.url)
    b = open_bus("remote", server.url)
    try:
        assert a.fileno() >= 0
        sent = frame_set(500)
        for m in sent:
            a.send(m)
        got = collect(b, len(sent))
        same_frames(got, sent)
        assert all(m.timestamp > 1e9 for m in got)  # stamped by the server's virtual bus
        assert [m.timestamp for m in got] == sorted(m.timestamp for m in got)
        # the other way round; a never sees its own frames
        back = frame_set(30)
        for m in back:
            b.send(m)
        same_frames(collect(a, len(back)), back)
        # nothing else in flight: a marker each way arrives alone (the server keeps the order), instead of a sleep
        marker = frame_set(1)
        b.send(marker[0])
        same_frames(collect(a, 1), marker)
        a.send(marker[0])
        same_frames(collect(b, 1), marker)
        assert drain(a) == [] and drain(b) == []  # empty: drain returns at once (a blocking one would time out)
    finally:
        close_bus(a)
        close_bus(b)


def test_remote_receive_own_messages(server):
    a = open_bus("remote", server.url, receive_own_messages=True)
    try:
        m = CODEC.heartbeat_frame(2, 1, counter=3)
        a.send(m)
        got = collect(a, 1)
        same_frames(got, [m])
        assert CODEC.decode(got[0]).values == {"state": 1}
    finally:
        close_bus(a)


def test_drain_raises_connection_error_when_the_server_goes(tmp_path):
    srv = RemoteServer(str(tmp_path))
    a = None
    try:
        a = open_bus("remote", srv.url)
        srv.stop()
        select.select([a.fileno()], [], [], 2.0)
        with pytest.raises(ConnectionError, match="closed"):
            for _ in range(3):
                drain(a)
    finally:
        srv.stop()
        close_bus(a)  # shutdown of a bus whose server went away must not raise
    assert a._is_shutdown


def test_frames_recorded_from_the_remote_bus_decode_the_same(server, tmp_path):
    a = open_bus("remote", server.url)
    b = open_bus("remote", server.url)
    try:
        sent = frame_set(100)
        for m in sent:
            a.send(m)
        got = collect(b, len(sent))
    finally:
        close_bus(a)
        close_bus(b)
    path = str(tmp_path / "can.blf")
    with FrameRecorder(path) as rec:
        for m in got:
            rec.write(m)
    assert [CODEC.decode(m)[:4] for m in read_frames(path)] == [CODEC.decode(m)[:4] for m in sent]


# -- recording -------------------------------------------------------------
def recorded_frames(t0: float) -> list[can.Message]:
    frames = frame_set(300, t0)
    frames.append(can.Message(timestamp=t0 + 1.0, arbitration_id=0x18DAF110, is_extended_id=True, data=b"\x01\x02"))
    frames.append(can.Message(timestamp=t0 + 1.5, arbitration_id=0x123, is_extended_id=False, data=b""))
    return frames


@pytest.mark.parametrize("ext, tol", [(".blf", 1e-6), (".asc", 1.5e-6)])
@pytest.mark.parametrize("start", ["now", "9 ms past a second"])  # python-can's ASC header drops leading zeros
def test_recorder_files_read_back_identically(tmp_path, ext, tol, start):
    now = time.time()
    sent = recorded_frames(now if start == "now" else math.floor(now) + 0.009)
    path = str(tmp_path / f"can{ext}")
    with FrameRecorder(path) as rec:
        for m in sent:
            rec.write(m)
        assert rec.count == len(sent)
    got = list(read_frames(path))
    same_frames(got, sent)
    for g, s in zip(got, sent):
        assert g.timestamp == pytest.approx(s.timestamp, abs=tol)
    assert [CODEC.decode(m) for m in got[:5]] == [CODEC.decode(m)._replace(timestamp=pytest.approx(m.timestamp, abs=tol))
                                                 for m in sent[:5]]


def test_blf_is_readable_after_flush_before_close(tmp_path):
    sent = recorded_frames(time.time())
    path = str(tmp_path / "live.blf")
    rec = FrameRecorder(path)
    try:
        for m in sent[:100]:
            rec.write(m)
        rec.flush()
        same_frames(list(read_frames(path)), sent[:100])
        assert next(iter(read_frames(path))).timestamp == pytest.approx(sent[0].timestamp, abs=1e-6)
        for m in sent[100:]:
            rec.write(m)
    finally:
        rec.close()
    same_frames(list(read_frames(path)), sent)


def test_recorder_rejects_other_extensions(tmp_path):
    with pytest.raises(ValueError, match=r"\.blf, \.asc"):
        FrameRecorder(str(tmp_path / "can.log"))
    with pytest.raises(ValueError, match=r"\.blf, \.asc"):
        list(read_frames(str(tmp_path / "can.csv")))
