"""Trial recording: MCAP files per trial, the trial index, replay onto the bus."""

from cormorant.record.index import TrialIndex, TrialInfo
from cormorant.record.reader import LogReadError, count_messages, iter_messages

__all__ = ["LogReadError", "TrialIndex", "TrialInfo", "count_messages", "iter_messages"]
