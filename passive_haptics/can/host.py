"""The host's side of the bus: opening it from a node's CAN parameters, its codec, and which buses are emulated.

The parameters are ``passive_haptics.parameters.CAN_PARAMS`` (``can_interface``,
``can_channel``, ``can_bitrate``, ``dbc_file``, ``can_connect_timeout_s``);
the functions read them as attributes of the node's parameters.
"""

from __future__ import annotations

import time

from passive_haptics.can.bus import close_bus, open_bus
from passive_haptics.can.codec import DeviceCodec
from passive_haptics.errors import KeyedError

SOFTWARE_BUSES = ("remote", "virtual")  # python-can-remote, python-can's in-process bus: no hardware on them


def _connection_gone(exc: BaseException) -> bool:
    """A bus whose connection is gone for good (a python-can-remote server that died): not a full buffer."""
    return isinstance(exc, ConnectionError) or type(exc).__name__ == "WebsocketClosed"


class LossWatchedBus:
    """A python-can bus that, when its connection is gone (BrokenPipe, ConnectionReset, a closed websocket),
    calls ``on_lost(reason)`` once and from then on sends nothing (counted in ``unsent``) and receives
    nothing, without raising: a node whose bus server died says so once instead of failing in every
    callback that touches the bus. Everything else is the wrapped bus's."""

    def __init__(self, bus, on_lost):
        self.bus = bus
        self.on_lost = on_lost
        self.lost = ""  # why, once lost
        self.unsent = 0

    def __getattr__(self, name):
        return getattr(self.bus, name)

    def _lose(self, exc: BaseException) -> None:
        if not self.lost:
            self.lost = f"{type(exc).__name__}: {exc}"
            self.on_lost(self.lost)

    def send(self, msg, timeout=None) -> None:
        if self.lost:
            self.unsent += 1
            return
        try:
            self.bus.send(msg, timeout)
        except Exception as exc:
            if not _connection_gone(exc):
                raise
            self.unsent += 1
            self._lose(exc)

    def recv(self, timeout=None):
        if not self.lost:
            try:
                return self.bus.recv(timeout)
            except Exception as exc:
                if not _connection_gone(exc):
                    raise
                self._lose(exc)
        if timeout:
            time.sleep(min(timeout, 0.1))  # a reader thread's recv must not spin on a dead bus
        return None

    def shutdown(self) -> None:
        close_bus(self.bus)


def stop_on_bus_loss(node, consequence: str = ""):
    """``on_lost`` of a node's :class:`LossWatchedBus`: one line (stderr and node_status), the counter
    ``can_bus_lost``, and the node stops with exit code 1 (a required node stops the run)."""
    def lost(reason: str) -> None:
        node.count("can_bus_lost")
        channel = getattr(node.params, "can_channel", "")
        node.warn(f"CAN bus lost ({channel}: {reason}): stopping" + (f"; {consequence}" if consequence else ""),
                  key="can_bus_lost")
        node.exit_code = 1
        node.request_stop()
    return lost


def connect_bus(p, who: str, can_filters: list[dict] | None = None, on_lost=None):
    """Open the bus of parameters ``p``, retrying until ``can_connect_timeout_s`` (a server may still be starting).
    RuntimeError naming ``who``, the interface and the channel when it cannot be opened. With ``on_lost``
    (e.g. :func:`stop_on_bus_loss`) the bus is a :class:`LossWatchedBus` calling it when the bus goes away.

    ``can_filters`` (``DeviceCodec.filters``): only those frames reach the node. The filter runs where
    the frames are: in the kernel on SocketCAN, in the python-can-remote server for the emulated bus
    (the client passes it in its bus request), so a filtered-out frame costs the node nothing."""
    end = time.monotonic() + p.can_connect_timeout_s
    extra = {"can_filters": can_filters} if can_filters else {}
    while True:
        try:
            bus = open_bus(p.can_interface, p.can_channel, p.can_bitrate, **extra)
            return bus if on_lost is None else LossWatchedBus(bus, on_lost)
        except Exception as exc:  # python-can raises several types; the last one is reported
            if time.monotonic() >= end:
                raise RuntimeError(f"{who}: cannot open CAN bus interface={p.can_interface} channel={p.can_channel}: {exc}") from None
            time.sleep(0.05)


def make_codec(p, joints: int) -> DeviceCodec:
    """The codec of parameters ``p`` (``dbc_file``, '' for the packaged DBC) for ``joints`` joints."""
    return DeviceCodec(p.dbc_file or None, joints=joints)


def require_software_bus(clock, can_interface: str) -> None:
    """A clock only an emulated device keeps (lockstep) runs only on a software bus: on a hardware bus it
    would switch off the wall-clock timeouts that guard the real device. KeyedError ``clock``."""
    if clock.emulated_only and can_interface not in SOFTWARE_BUSES:
        raise KeyedError("clock", f"{clock.name} runs only with an emulated device on a software bus "
                         f"({', '.join(SOFTWARE_BUSES)}), not on {can_interface!r}: a real device runs on "
                         f"clock=realtime")
