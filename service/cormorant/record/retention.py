"""Which trial files the retention policy removes, and removing them.

``record.max_age_days`` and ``record.max_total_bytes`` (both off by default) bound the trial
folder. Only finished trials are candidates (never the one being recorded, whose row says
``recording``), and never one an operator marked to keep (``cormorant trials keep ID``). The
oldest go first: every candidate older than the age limit, then, oldest first, as many as it
takes to bring the folder's trials under the size limit (kept and recording trials count toward
the total but are never removed, so the limit may stay exceeded). The recorder applies the policy
when it starts and after every trial; ``cormorant trials prune --dry-run`` shows what it would
remove now.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from cormorant.config import RecordConfig
from cormorant.record.index import TrialIndex, TrialInfo

log = logging.getLogger("cormorant.record")
DAY_S = 86400.0


@dataclass
class Plan:
    remove: list[TrialInfo] = field(default_factory=list)
    #: why each trial goes, by id: "age" or "size"
    why: dict[str, str] = field(default_factory=dict)
    total_bytes: int = 0
    bytes_after: int = 0


def _size(index: TrialIndex, t: TrialInfo) -> int:
    p = index.directory / t.path
    try:
        return p.stat().st_size
    except OSError:
        return t.bytes


def plan(index: TrialIndex, cfg: RecordConfig, now: float) -> Plan:
    """What the policy removes at ``now`` (seconds, the clock trial starts are stamped with)."""
    trials = sorted(index.list(), key=lambda t: (t.start, t.id))
    sizes = {t.id: _size(index, t) for t in trials}
    out = Plan(total_bytes=sum(sizes.values()))
    candidates = [
        t for t in trials if t.outcome != "recording" and t.end is not None and not t.keep
    ]
    total = out.total_bytes
    if cfg.max_age_days is not None:
        horizon = now - cfg.max_age_days * DAY_S
        for t in candidates:
            if (t.end or t.start) < horizon:
                out.remove.append(t)
                out.why[t.id] = "age"
                total -= sizes[t.id]
    if cfg.max_total_bytes is not None:
        for t in candidates:
            if total <= cfg.max_total_bytes:
                break
            if t.id in out.why:
                continue
            out.remove.append(t)
            out.why[t.id] = "size"
            total -= sizes[t.id]
    out.remove.sort(key=lambda t: (t.start, t.id))
    out.bytes_after = total
    return out


def apply_policy(index: TrialIndex, cfg: RecordConfig, now: float) -> list[str]:
    """Remove what :func:`plan` says (file, then row); returns the removed ids."""
    if cfg.max_age_days is None and cfg.max_total_bytes is None:
        return []
    removed = []
    for t in plan(index, cfg, now).remove:
        p = index.directory / t.path
        if index.directory.resolve() not in p.resolve().parents:
            continue  # a row naming a file outside the folder is never deleted
        try:
            p.unlink(missing_ok=True)
        except OSError as exc:
            log.warning("retention: cannot remove %s: %s", p, exc)
            continue
        index.remove(t.id)
        removed.append(t.id)
    return removed
