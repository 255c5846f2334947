"""CAN layer: the device's frame set in a DBC (``device.dbc``), its codec, bus opening and frame recording.

``cycle``: the joint boards' frames of one sample counter to one state (``CycleAssembler``); ``host``: a
node's bus and codec from its CAN parameters, and which buses are emulated.

See docs/can.md for the frame table, the bus load and how a lab adapts the DBC.
"""

from passive_haptics.can.bus import RECORD_FORMATS, BusReceiver, FrameRecorder, bus_fileno, close_bus, drain, open_bus, read_frames
from passive_haptics.can.codec import (
    BOARD_BRAKE,
    BOARD_HOST,
    BOARD_JOINT,
    BOARDS,
    COUNTER_MODULO,
    DEFAULT_DBC,
    FRAME_ERROR_REASONS,
    KINDS,
    BoardState,
    BrakeFault,
    Decoded,
    DeviceCodec,
    EncoderStatus,
    FrameError,
    TorqueStatus,
    can_frame_bits,
    counter_ok,
    next_counter,
)

__all__ = [
    "BOARD_BRAKE", "BOARD_HOST", "BOARD_JOINT", "BOARDS", "COUNTER_MODULO", "DEFAULT_DBC", "FRAME_ERROR_REASONS",
    "KINDS", "RECORD_FORMATS", "BoardState", "BrakeFault", "BusReceiver", "bus_fileno", "Decoded", "DeviceCodec", "EncoderStatus", "FrameError",
    "FrameRecorder", "TorqueStatus", "can_frame_bits", "close_bus", "counter_ok", "drain", "next_counter", "open_bus",
    "read_frames",
]
