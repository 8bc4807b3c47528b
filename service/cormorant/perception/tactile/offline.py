"""Whole-file analysis for the offline tool: the detector, plus a look at the entire recording.

Live, the detector learns the empty platform's offsets (tare) from the reference window before a
contact. A recording may instead start with the vehicle already on the platform (the take-off
panel of Fig. 6 does): then no empty period precedes it. Offline we can look ahead: the tare is
the quietest, lowest stretch of the file, and if the first samples sit well above it (a quarter
or more of the largest load in the file, and many noise stds) the detector starts as loaded.
"""

from __future__ import annotations

import numpy as np

from cormorant.config import TactileConfig
from cormorant.msgs.types import TactileEvent
from cormorant.perception.tactile.detector import TactileDetector

START_LOADED_FRACTION = 0.25  # of the file's largest load


def initial_load(
    t: np.ndarray, forces: np.ndarray, cfg: TactileConfig
) -> tuple[np.ndarray, float] | None:
    """(per-channel tare, aggregate noise std) if the recording starts loaded, else None."""
    if t.size < 10:
        return None
    block_s = max(cfg.w_ref_s / 4.0, 0.05)
    idx = np.floor((t - t[0]) / block_s).astype(np.int64)
    nb = int(idx[-1]) + 1
    counts = np.bincount(idx, minlength=nb)
    full = counts >= 3
    if full.sum() < 3:
        return None
    sums = np.stack([np.bincount(idx, forces[:, k], nb) for k in range(4)], axis=1)
    means = sums / np.maximum(counts, 1)[:, None]
    agg = means.sum(axis=1)
    agg_f = np.where(full, agg, np.inf)
    j = int(np.argmin(agg_f))
    tare_k = means[j]
    tare = float(agg[j])
    noise = float(forces[idx == j].sum(axis=1).std())
    first = t <= t[0] + min(cfg.warmup_s, cfg.w_ref_s)
    start = float(forces[first].sum(axis=1).mean()) - tare
    largest = float(np.max(np.where(full, agg, -np.inf))) - tare
    floor = cfg.noise_floor_n * 2.0
    if start > max(cfg.k_sigma * max(noise, floor), START_LOADED_FRACTION * largest):
        return tare_k, noise
    return None


def analyse(
    t: np.ndarray,
    forces: np.ndarray,
    cfg: TactileConfig | None = None,
    locks: list[tuple[float, bool]] | None = None,
) -> tuple[list[TactileEvent], TactileDetector]:
    """Run the detector over a whole recording; returns its events and the detector.

    ``locks`` lists (time, locked) changes of the clamp, as the chart would tell the node; with
    any, the detector starts unlocked and "settled" waits for the lock.
    """
    cfg = cfg or TactileConfig()
    det = TactileDetector(cfg)
    start = initial_load(t, forces, cfg)
    if start is not None:
        det.start_loaded(*start)
    if not locks:
        return det.feed(t, forces), det
    det.set_locked(False)
    events: list[TactileEvent] = []
    i = 0
    for when, locked in sorted(locks):
        j = int(np.searchsorted(t, when, "left"))
        events += det.feed(t[i:j], forces[i:j])
        det.set_locked(locked)
        i = j
    events += det.feed(t[i:], forces[i:])
    return events, det
