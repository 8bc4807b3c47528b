"""Vectorised helpers for "condition held since when" over a stream cut into arbitrary batches.

The tactile detector decides with persistence rules ("above the threshold for 50 ms"). Evaluated
one sample at a time these are a counter; here they are computed for a whole slice at once, with
the start of the run in progress carried from the previous slice, so that any batching of the
same samples gives the same answer.
"""

from __future__ import annotations

import math

import numpy as np

NAN = float("nan")


def run_start(cond: np.ndarray, t: np.ndarray, carry: float) -> tuple[np.ndarray, float]:
    """Start time of the run of True each position belongs to (NaN where ``cond`` is False).

    ``carry`` is the start time of the run in progress just before this slice (NaN: none). Returns
    the starts and the carry for the next slice.
    """
    n = cond.size
    if n == 0:
        return np.empty(0), carry
    if not cond.any():  # the common cases, without the index arithmetic
        return np.full(n, NAN), NAN
    if cond.all():
        first = t[0] if math.isnan(carry) else carry
        return np.full(n, first), float(first)
    idx = np.arange(n)
    last_false = np.where(cond, -1, idx)
    np.maximum.accumulate(last_false, out=last_false)
    start = last_false + 1
    first = t[0] if math.isnan(carry) else carry
    rs = np.where(start == 0, first, t[np.minimum(start, n - 1)])
    rs[~cond] = NAN
    return rs, float(rs[-1])


def held_for(
    cond: np.ndarray, t: np.ndarray, carry: float, since: float = -math.inf
) -> tuple[np.ndarray, np.ndarray]:
    """How long ``cond`` has held at each position (NaN where False), counting from ``since`` at
    the earliest; also returns the run starts (for the carry at any position)."""
    rs, _ = run_start(cond, t, carry)
    if since > -math.inf:
        rs = np.where(np.isnan(rs), rs, np.maximum(rs, since))
    return t - rs, rs


def first_true(b: np.ndarray) -> int:
    """Index of the first True, or -1."""
    if b.size == 0:
        return -1
    j = int(np.argmax(b))
    return j if b[j] else -1


def latch(set_on: np.ndarray, set_off: np.ndarray, carry: bool) -> np.ndarray:
    """A flag turned on where ``set_on``, off where ``set_off`` (on wins a tie), else held."""
    n = set_on.size
    ev = set_on | set_off
    idx = np.where(ev, np.arange(n), -1)
    np.maximum.accumulate(idx, out=idx)
    out = np.where(idx >= 0, set_on[np.maximum(idx, 0)], carry)
    return out.astype(bool)
