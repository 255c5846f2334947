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

#: Extensions :class:`FrameRecorder` and :func:`read_frames` handle (python-can's own formats).
RECORD_FORMATS = (".blf", ".asc")


def open_bus(interface: str, channel: str, bitrate: int = 1_000_000, receive_own_messages: bool = False,
             **kwargs) -> can.BusABC:
    """``can.Bus(interface=..., channel=..., bitrate=..., receive_own_messages=..., **kwargs)`` with clear errors:
    ValueError for an unknown interface or a bad argument, OSError when the bus cannot be opened (no such
    device, server not running, driver missing); both messages name the interface and the channel."""
    where = f"CAN bus interface={interface!r} channel={channel!r}"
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
    try:
        fd = bus.fileno()
    except (NotImplementedError, AttributeError, OSError, ValueError):
        fd = None
    if fd is not None and fd < 0:
        fd = None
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
            # milliseconds: start the block on a whole millisecond so absolute times read back exactly.
            t0 = math.floor(msg.timestamp * 1000.0) / 1000.0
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
