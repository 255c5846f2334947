"""Message definitions of the graph (installed as ``passive_haptics.messages``)."""

from .schema import (
    HEADER,
    REGISTRY,
    Field,
    MessageError,
    MessageType,
    decode,
    encode,
    lookup,
)
from .types import (
    MODE_FREE,
    MODE_NAMES,
    MODE_RELEASED,
    MODE_SLIP,
    MODE_STICK,
    BrakeCommand,
    BrakeDrive,
    BrakeStatus,
    DeviceTruth,
    Event,
    JointState,
    NodeStatus,
    PlannerDiagnostics,
    WallContact,
)

__all__ = [
    "HEADER", "REGISTRY", "Field", "MessageError", "MessageType", "decode", "encode", "lookup",
    "MODE_FREE", "MODE_NAMES", "MODE_RELEASED", "MODE_SLIP", "MODE_STICK",
    "BrakeCommand", "BrakeDrive", "BrakeStatus", "DeviceTruth", "Event", "JointState", "NodeStatus",
    "PlannerDiagnostics", "WallContact",
]
