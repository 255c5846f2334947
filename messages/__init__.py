"""Message definitions of the graph (installed as ``passive_haptics.messages``)."""

from .schema import (
    HEADER,
    KIND_TEXT,
    KINDS,
    REGISTRY,
    Field,
    MessageError,
    MessageType,
    decode,
    encode,
    lookup,
    value_text,
)
from .types import (
    MODE_FREE,
    MODE_NAMES,
    MODE_RELEASED,
    MODE_SLIP,
    MODE_STICK,
    BrakeCommand,
    BrakeMode,
    BrakeDrive,
    BrakeMeasurement,
    BrakeStatus,
    CvtRatio,
    DeviceTruth,
    Event,
    JointState,
    NodeStatus,
    PlannerDiagnostics,
    Scene,
    WallContact,
)

__all__ = [
    "HEADER", "KIND_TEXT", "KINDS", "REGISTRY", "Field", "MessageError", "MessageType", "decode", "encode", "lookup", "value_text",
    "MODE_FREE", "MODE_NAMES", "MODE_RELEASED", "MODE_SLIP", "MODE_STICK",
    "BrakeCommand", "BrakeDrive", "BrakeMeasurement", "BrakeMode", "BrakeStatus", "CvtRatio", "DeviceTruth", "Event", "JointState", "NodeStatus",
    "PlannerDiagnostics", "Scene", "WallContact",
]
