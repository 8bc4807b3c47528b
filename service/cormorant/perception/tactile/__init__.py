"""Tactile perception (seed 000 Sec. II.D-E): interaction state and events from four channels."""

from cormorant.perception.tactile.detector import (
    PHASE_NAMES,
    STATE_NAMES,
    TactileDetector,
    TactileSnapshot,
    TactileTrace,
)

__all__ = ["PHASE_NAMES", "STATE_NAMES", "TactileDetector", "TactileSnapshot", "TactileTrace"]
