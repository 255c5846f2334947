"""The device's CAN frame set: encode and decode through the DBC (``cantools``).

Every ID, DLC, bit position, width, scale, offset and range comes from the DBC,
looked up by message name (``ENCODER_<i>``, ``TORQUE_<i>``, ``BRAKE_CMD_<i>``,
``BRAKE_STATUS_<i>``, ``HEARTBEAT_<b>``) and signal name, so a lab adapts the
DBC to its boards without touching this code. What the code fixes is only the
meaning: which signals a frame carries, the rolling counter modulo 16, and the
status / fault / state bits below (also written in the DBC's comments).
"""

from __future__ import annotations

import enum
import math
import os
from typing import NamedTuple

import can
import cantools

from passive_haptics.errors import PassiveHapticsError

DEFAULT_DBC = os.path.join(os.path.dirname(os.path.abspath(__file__)), "device.dbc")

#: The rolling counter of every frame counts modulo this (the DBC's counter
#: signal must be at least 4 bits wide; a wider counter is read modulo 16).
COUNTER_MODULO = 16

#: kind -> (DBC message name pattern, its signals; 'counter' is always last)
KINDS: dict[str, tuple[str, tuple[str, ...]]] = {
    "encoder": ("ENCODER_{}", ("counts", "status", "counter")),
    "torque": ("TORQUE_{}", ("tau_h", "status", "counter")),
    "brake_command": ("BRAKE_CMD_{}", ("current", "enable", "counter")),
    "brake_status": ("BRAKE_STATUS_{}", ("current", "fault", "counter")),
    "heartbeat": ("HEARTBEAT_{}", ("state", "counter")),
}

BOARD_JOINT = 0  #: the joint/sensor board (encoders, torque sensors)
BOARD_BRAKE = 1  #: the brake driver board
BOARD_HOST = 2   #: the host (the brake node)
BOARDS = (BOARD_JOINT, BOARD_BRAKE, BOARD_HOST)

#: Default rates (Hz) of the frames not sent at the loop rate, used by
#: :meth:`DeviceCodec.bus_load` when the DBC gives no ``GenMsgCycleTime``.
DEFAULT_RATES_HZ = {"brake_status": 100.0, "heartbeat": 10.0}

#: Every reason :class:`FrameError` can carry (counter names for the nodes).
FRAME_ERROR_REASONS = ("error_frame", "remote_frame", "extended_id", "standard_id", "fd_frame", "wrong_dlc",
                       "undecodable")


class EncoderStatus(enum.IntFlag):
    """``ENCODER_i.status`` bits (0 = ok)."""
    SIGNAL_LOST = 0x01   #: encoder signal lost (cable, supply)
    COUNT_ERROR = 0x02   #: illegal quadrature transition seen: counts may be wrong
    NOT_HOMED = 0x04     #: index pulse not seen since power-up


class TorqueStatus(enum.IntFlag):
    """``TORQUE_i.status`` bits (0 = ok)."""
    SATURATED = 0x01     #: the reading is at the sensor's/ADC's limit
    SENSOR_FAULT = 0x02  #: bridge or ADC fault: the value is meaningless
    NOT_ZEROED = 0x04    #: offset not zeroed since power-up


class BrakeFault(enum.IntFlag):
    """``BRAKE_STATUS_i.fault`` bits (0 = ok). Any fault releases the brake (driver side)."""
    OVERCURRENT = 0x01
    OVERTEMPERATURE = 0x02
    COMMAND_TIMEOUT = 0x04   #: no valid BRAKE_CMD within the driver's watchdog
    UNDERVOLTAGE = 0x08      #: coil supply too low
    OPEN_COIL = 0x10         #: open load: coil or cable broken
    BAD_COUNTER = 0x20       #: BRAKE_CMD arrived with a bad rolling counter
    DRIVER_FAULT = 0x40      #: driver hardware fault


class BoardState(enum.IntEnum):
    """``HEARTBEAT_b.state``."""
    BOOT = 0
    OPERATIONAL = 1
    FAULT = 2
    STOPPED = 3


def next_counter(c: int) -> int:
    """The rolling counter after ``c``: ``(c + 1) % 16``."""
    return (c + 1) % COUNTER_MODULO


def counter_ok(prev: int | None, new: int) -> bool:
    """True when ``new`` follows ``prev`` (always True for the first frame, ``prev`` None)."""
    return prev is None or new == next_counter(prev)


class FrameError(PassiveHapticsError, ValueError):
    """A frame of the frame set that cannot be used. ``reason`` is a short machine string
    (one of :data:`FRAME_ERROR_REASONS`, used as a counter name); the message is readable; ``key``
    the frame's arbitration ID (``0x101``; '' when unknown)."""

    def __init__(self, reason: str, text: str, arbitration_id: int | None = None):
        super().__init__(text)
        self.reason = reason
        self.arbitration_id = arbitration_id
        self.key = "" if arbitration_id is None else f"0x{arbitration_id:X}"


class Decoded(NamedTuple):
    kind: str          #: 'encoder' | 'torque' | 'brake_command' | 'brake_status' | 'heartbeat'
    index: int         #: joint, brake or board
    values: dict       #: signal -> physical value (every signal of the message but the counter)
    counter: int       #: rolling counter, 0..15
    timestamp: float   #: the can.Message timestamp, s


def can_frame_bits(dlc: int, extended: bool = False, remote: bool = False) -> int:
    """Bits on the wire of one classic CAN data (or remote) frame with worst-case bit stuffing,
    interframe space included: ``g + 8n + 13 + floor((g + 8n - 1) / 4)`` with g = 34 (11-bit ID)
    or 54 (29-bit ID), n data bytes (0 for a remote frame). Davis, Burns, Bril, Lukkien (2007),
    *Controller Area Network (CAN) schedulability analysis: refuted, revisited and revised*."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN DLC must be 0..8, not {dlc}")
    g = 54 if extended else 34
    n = 0 if remote else dlc
    return g + 8 * n + 13 + (g + 8 * n - 1) // 4


class _Signal:
    """One signal's raw range and conversion, from the DBC."""

    __slots__ = ("name", "sig", "scale", "offset", "raw_lo", "raw_hi", "lo", "hi", "bits", "is_float", "int_valued")

    def __init__(self, sig):
        self.name = sig.name
        self.sig = sig
        self.scale = sig.scale
        self.offset = sig.offset
        self.bits = sig.length
        self.is_float = sig.is_float
        if sig.is_float:
            raw_lo, raw_hi = -math.inf, math.inf
        elif sig.is_signed:
            raw_lo, raw_hi = -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
        else:
            raw_lo, raw_hi = 0, (1 << sig.length) - 1
        # the DBC's [min|max] (physical) narrows the raw range
        if self.scale == 0:
            raise ValueError(f"signal {sig.name}: scale 0")
        for phys, is_min in ((sig.minimum, True), (sig.maximum, False)):
            if phys is None:
                continue
            r = (phys - self.offset) / self.scale
            if (self.scale > 0) == is_min:
                raw_lo = max(raw_lo, r if sig.is_float else math.ceil(r - 1e-9))
            else:
                raw_hi = min(raw_hi, r if sig.is_float else math.floor(r + 1e-9))
        self.raw_lo, self.raw_hi = raw_lo, raw_hi
        self.int_valued = (not sig.is_float and float(self.scale).is_integer() and float(self.offset).is_integer())
        a, b = self.to_phys(raw_lo), self.to_phys(raw_hi)
        self.lo, self.hi = min(a, b), max(a, b)

    def to_phys(self, raw):
        if self.int_valued:
            return int(raw * self.scale + self.offset)
        return raw * self.scale + self.offset

    def to_raw_clipped(self, value: float):
        if self.is_float:
            return min(max((value - self.offset) / self.scale, self.raw_lo), self.raw_hi)
        raw = round((value - self.offset) / self.scale)
        return min(max(raw, self.raw_lo), self.raw_hi)

    def to_raw_exact(self, value: int, what: str) -> int:
        raw = (value - self.offset) / self.scale
        if not float(raw).is_integer() or not self.raw_lo <= raw <= self.raw_hi:
            raise ValueError(f"{what}: {value!r} does not fit signal {self.name} ({self.lo}..{self.hi}, step {self.scale})")
        return int(raw)

    def to_raw_wrapped(self, value: int) -> int:
        """Integer counts wrap at the signal width (as a hardware counter does)."""
        raw = round((value - self.offset) / self.scale)
        if self.is_float:
            return raw
        mask = (1 << self.bits) - 1
        raw &= mask
        if self.sig.is_signed and raw >= 1 << (self.bits - 1):
            raw -= 1 << self.bits
        return raw


class _Frame:
    __slots__ = ("kind", "index", "name", "message", "frame_id", "length", "extended", "signals", "extra", "defaults",
                 "cycle_time_ms", "counter")

    def __init__(self, kind: str, index: int, message, dbc: str):
        self.kind, self.index, self.name, self.message = kind, index, message.name, message
        self.frame_id = message.frame_id
        self.length = message.length
        self.extended = bool(message.is_extended_frame)
        if message.is_fd or self.length > 8:
            raise ValueError(f"{dbc}: message {self.name} is CAN FD or longer than 8 bytes; the frame set is classic CAN")
        by_name = {s.name: s for s in message.signals}
        wanted = KINDS[kind][1]
        missing = [s for s in wanted if s not in by_name]
        if missing:
            raise ValueError(f"{dbc}: message {self.name} lacks signal(s) {', '.join(missing)} "
                             f"(a {kind} frame needs {', '.join(wanted)})")
        self.signals = {name: _Signal(by_name[name]) for name in wanted}
        self.counter = self.signals["counter"]
        if self.counter.is_float or self.counter.bits < 4 or self.counter.scale != 1 or self.counter.offset != 0:
            raise ValueError(f"{dbc}: {self.name}.counter must be an unscaled integer of at least 4 bits")
        # signals a lab added beyond the frame set's: sent at their initial value, decoded into values
        self.extra = {s.name: _Signal(s) for s in message.signals if s.name not in self.signals}
        self.defaults = {n: (s.sig.raw_initial if s.sig.raw_initial is not None else min(max(0, s.raw_lo), s.raw_hi))
                         for n, s in self.extra.items()}
        self.cycle_time_ms = message.cycle_time or None


class DeviceCodec:
    """Encode and decode the device's frames with the DBC at ``dbc_path`` (None: :data:`DEFAULT_DBC`).

    ``joints`` joints and as many brakes (``ENCODER_i``, ``TORQUE_i``, ``BRAKE_CMD_i``, ``BRAKE_STATUS_i``
    for i < joints) and the boards 0, 1, 2 (``HEARTBEAT_b``) make the frame set; a DBC lacking one of
    their messages or signals is a ValueError naming it. Frames of the DBC outside the set (a joint
    beyond ``joints``) decode as unknown (None).
    """

    def __init__(self, dbc_path: str | None = None, joints: int = 2):
        path = DEFAULT_DBC if dbc_path in (None, "") else os.fspath(dbc_path)
        if not isinstance(joints, int) or joints < 1:
            raise ValueError(f"joints must be a positive integer, not {joints!r}")
        try:
            db = cantools.database.load_file(path, database_format="dbc")
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"cannot read DBC {path}: {exc}") from exc
        except Exception as exc:  # cantools' parse errors
            raise ValueError(f"cannot parse DBC {path}: {exc}") from exc
        self.dbc_path = path
        self.db = db
        self.joints = joints
        self.boards = BOARDS
        self._frames: dict[tuple[str, int], _Frame] = {}
        for kind, (pattern, _sigs) in KINDS.items():
            indices = BOARDS if kind == "heartbeat" else range(joints)
            for i in indices:
                name = pattern.format(i)
                try:
                    message = db.get_message_by_name(name)
                except KeyError:
                    what = f"board {i}" if kind == "heartbeat" else (f"joint {i}" if kind in ("encoder", "torque")
                                                                     else f"brake {i}")
                    raise ValueError(f"{path}: no message {name} ({kind} frame of {what}; joints={joints})") from None
                self._frames[(kind, i)] = _Frame(kind, i, message, path)
        self._by_id: dict[tuple[int, bool], _Frame] = {}
        for f in self._frames.values():
            key = (f.frame_id, f.extended)
            if key in self._by_id:
                raise ValueError(f"{path}: {f.name} and {self._by_id[key].name} share the ID 0x{f.frame_id:X}")
            if not f.extended and f.frame_id > 0x7FF:
                raise ValueError(f"{path}: {f.name} ID 0x{f.frame_id:X} does not fit 11 bits")
            self._by_id[key] = f
        self._ids_any = {f.frame_id: f for f in self._frames.values()}

    # -- lookup ------------------------------------------------------------
    def _frame(self, kind: str, index: int) -> _Frame:
        try:
            return self._frames[(kind, index)]
        except KeyError:
            if kind not in KINDS:
                raise ValueError(f"unknown frame kind {kind!r} (kinds: {', '.join(KINDS)})") from None
            valid = self.boards if kind == "heartbeat" else tuple(range(self.joints))
            raise ValueError(f"{kind} index {index!r} not in the frame set ({', '.join(map(str, valid))})") from None

    def message(self, kind: str, index: int):
        """The cantools Message of one frame (``message('encoder', 0).frame_id`` ...)."""
        return self._frame(kind, index).message

    def signal_range(self, kind: str, index: int, signal: str) -> tuple[float, float]:
        """The physical range (low, high) a signal can carry: its bits narrowed by the DBC's [min|max]."""
        f = self._frame(kind, index)
        s = f.signals.get(signal) or f.extra.get(signal)
        if s is None:
            raise ValueError(f"{f.name} has no signal {signal!r}")
        return s.lo, s.hi

    def ids(self, kind: str) -> list[int]:
        """The arbitration IDs of one kind, by index (for filters)."""
        if kind not in KINDS:
            raise ValueError(f"unknown frame kind {kind!r} (kinds: {', '.join(KINDS)})")
        return [f.frame_id for (k, _i), f in sorted(self._frames.items()) if k == kind]

    def filters(self, *kinds: str) -> list[dict]:
        """python-can ``can_filters`` passing exactly the frames of ``kinds`` (all kinds when none given).
        Note that a filtered bus never shows unknown IDs, so a node counting them should not filter."""
        kinds = kinds or tuple(KINDS)
        out = []
        for kind in kinds:
            for i in (self.boards if kind == "heartbeat" else range(self.joints)):
                f = self._frame(kind, i)
                out.append({"can_id": f.frame_id, "can_mask": 0x1FFFFFFF if f.extended else 0x7FF,
                            "extended": f.extended})
        return out

    # -- encode ------------------------------------------------------------
    def _message(self, f: _Frame, raw: dict) -> can.Message:
        if f.extra:
            raw = {**f.defaults, **raw}
        data = f.message.encode(raw, scaling=False, padding=False, strict=False)
        return can.Message(arbitration_id=f.frame_id, is_extended_id=f.extended, dlc=f.length, data=data)

    @staticmethod
    def _counter(counter: int) -> int:
        return int(counter) % COUNTER_MODULO

    def encoder_frame(self, joint: int, counts: int, counter: int, status: int = 0) -> can.Message:
        """ENCODER_<joint>. ``counts`` wrap at the signal width (two's complement), as a hardware counter."""
        f = self._frame("encoder", joint)
        s = f.signals
        return self._message(f, {"counts": s["counts"].to_raw_wrapped(int(counts)),
                                 "status": s["status"].to_raw_exact(status, f"{f.name}.status"),
                                 "counter": self._counter(counter)})

    def torque_frame(self, joint: int, tau_h_N_m: float, counter: int, status: int = 0) -> can.Message:
        """TORQUE_<joint>; tau_h clipped to the signal's range."""
        f = self._frame("torque", joint)
        s = f.signals
        return self._message(f, {"tau_h": s["tau_h"].to_raw_clipped(float(tau_h_N_m)),
                                 "status": s["status"].to_raw_exact(status, f"{f.name}.status"),
                                 "counter": self._counter(counter)})

    def brake_command_frame(self, brake: int, current_A: float, enable: bool, counter: int) -> can.Message:
        """BRAKE_CMD_<brake>; current clipped to [0, max] (the signal's range)."""
        f = self._frame("brake_command", brake)
        s = f.signals
        return self._message(f, {"current": s["current"].to_raw_clipped(max(0.0, float(current_A))),
                                 "enable": s["enable"].to_raw_exact(1 if enable else 0, f"{f.name}.enable"),
                                 "counter": self._counter(counter)})

    def brake_status_frame(self, brake: int, current_A: float, fault: int, counter: int) -> can.Message:
        """BRAKE_STATUS_<brake>; current clipped to [0, max], ``fault`` = :class:`BrakeFault` bits."""
        f = self._frame("brake_status", brake)
        s = f.signals
        return self._message(f, {"current": s["current"].to_raw_clipped(max(0.0, float(current_A))),
                                 "fault": s["fault"].to_raw_exact(int(fault), f"{f.name}.fault"),
                                 "counter": self._counter(counter)})

    def heartbeat_frame(self, board: int, state: int, counter: int) -> can.Message:
        """HEARTBEAT_<board>; ``state`` a :class:`BoardState`."""
        f = self._frame("heartbeat", board)
        s = f.signals
        return self._message(f, {"state": s["state"].to_raw_exact(int(state), f"{f.name}.state"),
                                 "counter": self._counter(counter)})

    # -- decode ------------------------------------------------------------
    def decode(self, msg: can.Message) -> Decoded | None:
        """The frame's kind, index, physical values and counter; None for an ID outside the frame set.

        Raises :class:`FrameError` for an error frame, a remote frame, a frame set ID with the other
        ID format (extended where the DBC says standard, or the reverse), a CAN FD frame, a wrong DLC,
        or data cantools cannot decode."""
        aid = msg.arbitration_id
        if msg.is_error_frame:
            raise FrameError("error_frame", f"error frame (0x{aid:X})", aid)
        if msg.is_remote_frame:
            raise FrameError("remote_frame", f"remote frame 0x{aid:X}", aid)
        f = self._by_id.get((aid, bool(msg.is_extended_id)))
        if f is None:
            other = self._ids_any.get(aid)
            if other is not None and other.extended != bool(msg.is_extended_id):
                if msg.is_extended_id:
                    raise FrameError("extended_id", f"0x{aid:X} ({other.name}) arrived with an extended (29-bit) ID, "
                                     "the DBC says standard", aid)
                raise FrameError("standard_id", f"0x{aid:X} ({other.name}) arrived with a standard ID, "
                                 "the DBC says extended", aid)
            return None
        if msg.is_fd:
            raise FrameError("fd_frame", f"{f.name} (0x{aid:X}) arrived as a CAN FD frame", aid)
        data = msg.data
        if msg.dlc != f.length or len(data) != f.length:
            raise FrameError("wrong_dlc", f"{f.name} (0x{aid:X}): DLC {msg.dlc} ({len(data)} data bytes), "
                             f"the DBC says {f.length}", aid)
        try:
            raw = f.message.decode(bytes(data), decode_choices=False, scaling=False)
        except Exception as exc:  # cantools DecodeError and friends
            raise FrameError("undecodable", f"{f.name} (0x{aid:X}): cannot decode {bytes(data).hex()}: {exc}",
                             aid) from exc
        values = {}
        for name, s in f.signals.items():
            if name != "counter":
                values[name] = s.to_phys(raw[name])
        if "enable" in values:
            values["enable"] = bool(values["enable"])
        for name, s in f.extra.items():
            values[name] = s.to_phys(raw[name])
        return Decoded(f.kind, f.index, values, int(raw["counter"]) % COUNTER_MODULO, msg.timestamp)

    # -- bus load ----------------------------------------------------------
    def frame_bits(self, msg: can.Message) -> int:
        """Bits on the wire of one frame, worst-case bit stuffing and interframe space included
        (:func:`can_frame_bits`); classic CAN data and remote frames."""
        if msg.is_error_frame:
            raise ValueError("an error frame has no fixed length on the wire")
        if msg.is_fd:
            raise ValueError("CAN FD frames are not counted (the frame set is classic CAN)")
        return can_frame_bits(msg.dlc, bool(msg.is_extended_id), bool(msg.is_remote_frame))

    def frame_rates(self, rate_hz: float, frames: dict[str, float] | None = None) -> dict[str, float]:
        """Message name -> rate (Hz) of the frame set: encoder, torque and brake command at ``rate_hz``;
        brake status and heartbeats at the DBC's ``GenMsgCycleTime`` (else 100 Hz and 10 Hz).
        ``frames`` overrides rates by kind (``{'heartbeat': 1.0}``) or by message name
        (``{'BRAKE_STATUS_0': 1000.0}``, taking precedence); rate 0 leaves a frame out."""
        frames = dict(frames or {})
        names = {f.name for f in self._frames.values()}
        unknown = [k for k in frames if k not in KINDS and k not in names]
        if unknown:
            raise ValueError(f"bus_load frames: unknown kind or message {', '.join(map(repr, unknown))} "
                             f"(kinds: {', '.join(KINDS)}; or a message name of the frame set)")
        rates = {}
        for (kind, _i), f in sorted(self._frames.items()):
            if kind in DEFAULT_RATES_HZ:
                rate = 1000.0 / f.cycle_time_ms if f.cycle_time_ms else DEFAULT_RATES_HZ[kind]
            else:
                rate = float(rate_hz)
            rate = frames.get(f.name, frames.get(kind, rate))
            if rate < 0:
                raise ValueError(f"bus_load: negative rate {rate} for {f.name}")
            rates[f.name] = float(rate)
        return rates

    def bus_load(self, rate_hz: float, frames: dict[str, float] | None = None, bitrate: int = 1_000_000) -> float:
        """Fraction of ``bitrate`` the frame set uses at loop rate ``rate_hz`` (worst-case stuffing);
        the rates as :meth:`frame_rates`."""
        if bitrate <= 0:
            raise ValueError(f"bitrate must be positive, not {bitrate}")
        by_name = {f.name: f for f in self._frames.values()}
        bits = sum(can_frame_bits(by_name[n].length, by_name[n].extended) * r
                   for n, r in self.frame_rates(rate_hz, frames).items())
        return bits / bitrate

    def frame_table(self) -> list[dict]:
        """One row per frame of the set (for documentation and reports)."""
        rows = []
        for (kind, i), f in sorted(self._frames.items(), key=lambda kv: kv[1].frame_id):
            rows.append({
                "name": f.name, "kind": kind, "index": i, "id": f.frame_id, "extended": f.extended,
                "dlc": f.length, "senders": list(f.message.senders), "cycle_time_ms": f.cycle_time_ms,
                "comment": f.message.comment,
                "signals": [{"name": s.name, "start": s.sig.start, "bits": s.bits, "signed": s.sig.is_signed,
                             "scale": s.scale, "offset": s.offset, "min": s.lo, "max": s.hi, "unit": s.sig.unit or "",
                             "comment": s.sig.comment}
                            for s in (*f.signals.values(), *f.extra.values())],
            })
        return rows
