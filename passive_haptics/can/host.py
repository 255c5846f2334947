"""The host's side of the bus: opening it from a node's CAN parameters, its codec, and which buses are emulated.

The parameters are ``passive_haptics.parameters.CAN_PARAMS`` (``can_interface``,
``can_channel``, ``can_bitrate``, ``dbc_file``, ``can_connect_timeout_s``);
the functions read them as attributes of the node's parameters.
"""

from __future__ import annotations

import time

from passive_haptics.can.bus import open_bus
from passive_haptics.can.codec import DeviceCodec
from passive_haptics.errors import KeyedError

SOFTWARE_BUSES = ("remote", "virtual")  # python-can-remote, python-can's in-process bus: no hardware on them


def connect_bus(p, who: str, can_filters: list[dict] | None = None):
    """Open the bus of parameters ``p``, retrying until ``can_connect_timeout_s`` (a server may still be starting).
    RuntimeError naming ``who``, the interface and the channel when it cannot be opened.

    ``can_filters`` (``DeviceCodec.filters``): only those frames reach the node. The filter runs where
    the frames are: in the kernel on SocketCAN, in the python-can-remote server for the emulated bus
    (the client passes it in its bus request), so a filtered-out frame costs the node nothing."""
    end = time.monotonic() + p.can_connect_timeout_s
    extra = {"can_filters": can_filters} if can_filters else {}
    while True:
        try:
            return open_bus(p.can_interface, p.can_channel, p.can_bitrate, **extra)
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
