"""Opening a python-can bus, draining it without blocking, and recording raw frames.

Any python-can interface works (``socketcan`` ``can0`` on the lab machine).
Without hardware, a python-can-remote server (``python -m can_remote -i virtual
-c 0 -H 127.0.0.1 -p PORT``) shares one ``virtual`` bus between processes and
the nodes open it with ``interface="remote"``, ``channel="ws://127.0.0.1:PORT/"``.
"""

from __future__ import annotations

import math
import os
import select
from collections.abc import Iterator

import can

from passive_haptics.can.remote_server import run_channel

#: Extensions :class:`FrameRecorder` and :func:`read_frames` handle (python-can's own formats).
RECORD_FORMATS = (".blf", ".asc")


def open_bus(interface: str, channel: str, bitrate: int = 1_000_000, receive_own_messages: bool = False,
             **kwargs) -> can.BusABC:
    """``can.Bus(interface=..., channel=..., bitrate=..., receive_own_messages=..., **kwargs)`` with clear errors:
    ValueError for an unknown interface or a bad argument, OSError when the bus cannot be opened (no such
    device, server not running, driver missing); both messages name the interface and the channel."""
    where = f"CAN bus interface={interface!r} channel={channel!r}"
    if interface == "remote":  # the emulated bus of a run serves only the run's processes (remote_server.py)
        channel = run_channel(channel)
    if interface not in can.VALID_INTERFACES:
        raise ValueError(f"cannot open {where}: unknown python-can interface "
                         f"(known: {', '.join(sorted(can.VALID_INTERFACES))})")
    try:
        return can.Bus(interface=interface, channel=channel, bitrate=bitrate,
                       receive_own_messages=receive_own_messages, **kwargs)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"cannot open {where}: {exc}") from exc
    except Exception as exc:  # OSError, can.CanError (init, interface not implemented), remote handshake failures
        hint = ""
        if interface == "remote":
            hint = " (is the python-can-remote server running on that address?)"
        raise OSError(f"cannot open {where}: {type(exc).__name__}: {exc}{hint}") from exc


def _readable(fd: int) -> bool:
    try:
        return bool(select.select([fd], [], [], 0)[0])
    except (OSError, ValueError):
        return False


def drain(bus: can.BusABC, limit: int = 10000) -> list[can.Message]:
    """Every frame available now, without blocking: ``bus.recv(timeout=0)`` until it gives None
    (at most ``limit`` frames).

    ``recv(timeout=0)`` can give None while frames are still waiting (a python-can-remote bus returns
    None for a protocol event, any bus for a frame its software filters drop), so on a bus with a
    ``fileno()`` the drain goes on while the descriptor polls readable. A python-can-remote server that
    closes the connection raises ConnectionError (the frames read before it are in ``exc.frames``)."""
    out: list[can.Message] = []
    fd = bus_fileno(bus)
    idle = 0
    try:
        while len(out) < limit:
            msg = bus.recv(timeout=0)
            if msg is not None:
                out.append(msg)
                idle = 0
                continue
            # None: empty, unless the descriptor still has data (bounded, in case it polls readable forever)
            idle += 1
            if fd is None or idle > 64 or not _readable(fd):
                break
    except Exception as exc:
        if type(exc).__name__ == "WebsocketClosed":  # can_remote.websocket.WebsocketClosed
            err = ConnectionError(f"CAN bus {getattr(bus, 'channel_info', bus)}: remote server closed the connection "
                                  f"({exc})")
            err.frames = out
            raise err from exc
        raise
    return out


def bus_fileno(bus: can.BusABC) -> int | None:
    """The bus's file descriptor for a poll loop, or None when its interface has none (pcan, kvaser, vector,
    ixxat, virtual, ...)."""
    try:
        fd = bus.fileno()
    except (NotImplementedError, AttributeError, OSError, ValueError):
        return None
    return fd if fd is not None and fd >= 0 else None


class BusReceiver:
    """A bus's received frames for a node's poll loop, on every python-can interface.

    A bus with a file descriptor (socketcan, python-can-remote, serial, slcan, udp_multicast) is polled
    directly and :meth:`drain` is :func:`drain`. A bus without one is read by a thread blocked in
    ``bus.recv`` (as python-can's ``Notifier`` does) that queues the frames and wakes the loop through a
    pipe, so the loop polls a descriptor either way and never busy-waits. An error in the thread (a bus
    that went away) is raised by the next :meth:`drain`.
    """

    def __init__(self, bus: can.BusABC, recv_timeout_s: float = 0.1):
        self.bus = bus
        self._fd = bus_fileno(bus)
        self._thread = None
        if self._fd is not None:
            return
        import collections
        import threading

        self._queue: collections.deque = collections.deque()
        self._error: BaseException | None = None
        self._running = True
        self._rfd, self._wfd = os.pipe()
        os.set_blocking(self._rfd, False)
        os.set_blocking(self._wfd, False)
        self._timeout = recv_timeout_s
        thread = threading.Thread(target=self._run, name="can-rx", daemon=True)
        try:
            thread.start()
        except BaseException:  # no thread (the process's limit): nothing to read the pipe, so no pipe either
            os.close(self._rfd)
            os.close(self._wfd)
            raise
        self._thread = thread

    @property
    def threaded(self) -> bool:
        return self._thread is not None

    def _wake(self) -> None:
        try:
            os.write(self._wfd, b"\0")
        except (BlockingIOError, OSError):
            pass  # the pipe is full: the loop is awake already

    def _run(self) -> None:
        while self._running:
            try:
                msg = self.bus.recv(timeout=self._timeout)
            except Exception as exc:  # handed to the loop thread, which owns the error handling
                if self._running:
                    self._error = exc
                    self._wake()
                return
            if msg is not None:
                self._queue.append(msg)
                self._wake()

    def fileno(self) -> int:
        return self._fd if self._fd is not None else self._rfd

    def drain(self, limit: int = 10000) -> list[can.Message]:
        if self._thread is None:
            return drain(self.bus, limit)
        try:
            while os.read(self._rfd, 4096):
                pass
        except (BlockingIOError, OSError):
            pass
        out = []
        while self._queue and len(out) < limit:
            out.append(self._queue.popleft())
        if self._queue or (self._error is not None and out):
            self._wake()  # more than limit, or an error behind these frames: come back
        if self._error is not None and not out:
            err, self._error = self._error, None
            raise err
        return out

    def close(self) -> None:
        """Stop the reader thread (the bus itself is closed by :func:`close_bus`)."""
        if self._thread is None:
            return
        self._running = False
        self._thread.join(timeout=2 * self._timeout + 1.0)
        if self._thread.is_alive():
            return  # stuck in the driver's recv: its pipe stays open rather than be reused under it
        for fd in (self._rfd, self._wfd):
            try:
                os.close(fd)
            except OSError:
                pass
        self._thread = None


def close_bus(bus: can.BusABC | None) -> None:
    """``bus.shutdown()`` that never raises: a python-can-remote bus whose server went away fails in its
    own shutdown (and again when garbage-collected); this marks it shut down either way."""
    if bus is None:
        return
    try:
        bus.shutdown()
    except Exception:
        pass
    finally:
        bus._is_shutdown = True  # python-can's flag: no second shutdown from BusABC.__del__


class FrameRecorder:
    """Raw CAN frames to a file with python-can's own writers, chosen by extension:
    ``.blf`` (``can.BLFWriter``, Vector binary logging format) or ``.asc`` (``can.ASCWriter``, Vector ASCII).

    ``write(msg)`` records one frame, ``flush()`` puts what is written on disk (a BLF file is then complete
    and readable as it is, header included), ``close()`` ends the file. A context manager.
    Timestamps are kept as the messages carry them (python-can buses give Unix time): to the nanosecond
    in BLF, to the microsecond in ASC.
    """

    def __init__(self, path: str):
        self.path = os.fspath(path)
        ext = os.path.splitext(self.path)[1].lower()
        if ext not in RECORD_FORMATS:
            raise ValueError(f"CAN record file {self.path!r}: extension must be one of {', '.join(RECORD_FORMATS)}")
        self.format = ext[1:]
        self._writer = can.BLFWriter(self.path) if ext == ".blf" else can.ASCWriter(self.path)
        self.count = 0
        self.closed = False

    def write(self, msg: can.Message) -> None:
        if self.closed:
            raise ValueError(f"CAN record file {self.path!r} is closed")
        if self.format == "asc" and self.count == 0:
            # ASC times are relative to the first event and its "Begin Triggerblock" date keeps only
            # milliseconds, which python-can writes without leading zeros (9 ms as "…:20.9") and reads back
            # as a fraction (0.9 s): start the block on a whole tenth of a second, where both agree.
            t0 = math.floor(msg.timestamp * 10.0) / 10.0
            self._writer.log_event("passive-haptics CAN record", timestamp=t0)
        self._writer.on_message_received(msg)
        self.count += 1

    def flush(self) -> None:
        if self.closed:
            return
        w = self._writer
        if self.format == "blf" and hasattr(w, "_flush") and hasattr(w, "_write_header"):
            while getattr(w, "_buffer_size", 0) > 0:
                w._flush()
            if w.file.seekable():
                end = w.file.tell()
                w.file.seek(0)
                w._write_header(end)
                w.file.seek(end)
        w.file.flush()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._writer.stop()

    def __enter__(self) -> FrameRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_frames(path: str) -> Iterator[can.Message]:
    """The frames of a .blf or .asc file, in order, through python-can's reader (``can.LogReader``),
    with absolute timestamps."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in RECORD_FORMATS:
        raise ValueError(f"CAN record file {path!r}: extension must be one of {', '.join(RECORD_FORMATS)}")
    kwargs = {"relative_timestamp": False} if ext == ".asc" else {}
    with can.LogReader(path, **kwargs) as reader:
        yield from reader
