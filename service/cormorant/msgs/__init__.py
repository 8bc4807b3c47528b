"""Message types of the bus: one source of truth for fields, units and JSON Schema."""

from cormorant.msgs.types import (
    MESSAGE_TYPES,
    ClampCmd,
    ClampStatus,
    Event,
    GearResult,
    MarkerResult,
    Message,
    NavPose,
    NavReset,
    OperatorCommand,
    PointCloud,
    PressureSample,
    SimTruth,
    StateMsg,
    TactileResult,
    ThrusterCmd,
)

__all__ = [
    "MESSAGE_TYPES",
    "ClampCmd",
    "ClampStatus",
    "Event",
    "GearResult",
    "MarkerResult",
    "Message",
    "NavPose",
    "NavReset",
    "OperatorCommand",
    "PointCloud",
    "PressureSample",
    "SimTruth",
    "StateMsg",
    "TactileResult",
    "ThrusterCmd",
]
