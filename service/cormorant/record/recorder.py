"""The recorder: one MCAP file per trial, and on-demand recording of any key expression.

:class:`RecorderNode` subscribes ``cormorant/{dock}/**`` and the liveliness tokens. The statechart
service announces trials on ``event`` (``Event(kind="trial", name="start"|"end")``): a start opens
``<record.directory>/<trial_id>.mcap`` and a row in the trial index, an end writes the end event,
closes the file and completes the row with the outcome and timings.

Between trials nothing is written to disk: the last ``record.preroll_s`` seconds of traffic are
kept in memory and written at the head of the next trial's file (so its file also shows what led
up to the start), together with the liveliness state of every driver at that moment. This keeps
the log dir to exactly one file per trial; use ``cormorant record --out FILE`` (:class:`Capture`)
to record everything, trial or not.
"""

from __future__ import annotations

import json
import logging
import re
import threading
from collections import Counter, deque
from pathlib import Path
from typing import Any

from cormorant.bus.session import Bus
from cormorant.clock import Clock
from cormorant.config import RecordConfig, Settings
from cormorant.record.index import TrialIndex
from cormorant.record.mcap_writer import McapLog, split_key
from cormorant.record.tap import BusTap, Item

log = logging.getLogger("cormorant.record")

_SAFE = re.compile(r"[^A-Za-z0-9_.-]")
_PREROLL_MAX_ITEMS = 20000


def _open_log(path: Path, cfg: RecordConfig, metadata: dict[str, str] | None = None) -> McapLog:
    return McapLog(
        path,
        jpeg_quality=cfg.jpeg_quality,
        compression=cfg.compression,
        chunk_size_bytes=cfg.chunk_size_bytes,
        chunk_max_s=cfg.chunk_max_s,
        metadata=metadata,
    )


def _text(value: Any) -> str:
    """A metadata value as text; None (the service had none) is empty, never "None"."""
    return "" if value is None else str(value)


def _write(mlog: McapLog, it: Item, dock: str) -> None:
    if it.driver is not None:
        mlog.write_alive(dock, it.driver, it.alive, it.t)
    else:
        mlog.write(it.key, it.payload, it.t)


class _Trial:
    def __init__(self, trial_id: str, file: Path, mlog: McapLog, start: float) -> None:
        self.id = trial_id
        self.file = file
        self.log = mlog
        self.start = start
        self.dropped_at_start = 0
        self.source_id = trial_id  # the service's id (``id`` may have a "-2" suffix)
        self.profile: str | None = None
        self.scenario: str | None = None


class RecorderNode:
    """Records every trial of one dock into its own MCAP file and the trial index."""

    def __init__(
        self,
        bus: Bus,
        settings: Settings,
        clock: Clock,
        *,
        directory: Path | None = None,
    ) -> None:
        self.bus = bus
        self.settings = settings
        self.cfg = settings.record
        self.clock = clock
        self.dock = bus.keys.dock
        self.directory = Path(directory or self.cfg.directory)
        self.index = TrialIndex(self.directory)
        self._event_key = bus.keys.event
        self._state_key = bus.keys.state
        #: service trial ids already closed: a late state naming one never reopens it
        self._finished: deque[str] = deque(maxlen=64)
        self._alive: dict[str, bool] = {}
        self._preroll: deque[Item] = deque()
        self._preroll_bytes = 0
        self._trial: _Trial | None = None
        self._lock = threading.Lock()
        self.trials_recorded: list[str] = []
        self.tap = BusTap(
            bus,
            bus.keys.all,
            clock,
            self._handle,
            self._tick,
            image_rate_hz=self.cfg.image_rate_hz,
            queue_bytes=self.cfg.queue_bytes,
            is_control=lambda key: key == self._event_key,
            name="recorder",
        )
        self._token: Any = None
        self._closed = False

    # -- lifetime -----------------------------------------------------------------------------
    def start(self) -> None:
        self.index.ensure()
        stale = self.index.mark_interrupted()
        if stale:
            log.warning("trials left open by an earlier recorder: %s", ", ".join(stale))
        self.tap.start()
        self._token = self.bus.declare_alive("recorder")

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.tap.stop()
        with self._lock:
            if self._trial is not None:
                self._finish(self._trial, self.clock.now(), "interrupted", {})
                self._trial = None
        if self._token is not None:
            try:
                self._token.undeclare()
            except Exception:
                pass

    # -- status (dashboard) -------------------------------------------------------------------
    @property
    def current_trial(self) -> str | None:
        t = self._trial
        return t.id if t else None

    def stats(self) -> dict[str, Any]:
        t = self._trial
        return {
            "received": self.tap.received,
            "decimated": self.tap.decimated,
            "dropped": dict(self.tap.dropped),
            "queued_bytes": self.tap.queue.nbytes,
            "trial": t.id if t else None,
            "trial_messages": sum(t.log.counts.values()) if t else 0,
            "trials_recorded": len(self.trials_recorded),
        }

    # -- writer thread ------------------------------------------------------------------------
    def _handle(self, batch: list[Item]) -> None:
        with self._lock:
            for it in batch:
                if it.driver is not None:
                    self._alive[it.driver] = it.alive
                if it.key == self._event_key:
                    ev = self._trial_event(it.payload)
                    if ev is not None:
                        self._on_trial_event(ev, it)
                        continue
                elif it.key == self._state_key:
                    self._check_state(it)
                if self._trial is not None:
                    _write(self._trial.log, it, self.dock)
                else:
                    self._remember(it)

    def _tick(self) -> None:
        with self._lock:
            if self._trial is not None:
                self._trial.log.maybe_flush()

    @staticmethod
    def _trial_event(payload: bytes) -> dict[str, Any] | None:
        try:
            obj = json.loads(payload)
        except (UnicodeDecodeError, json.JSONDecodeError):
            return None
        if not isinstance(obj, dict) or obj.get("kind") != "trial":
            return None
        if obj.get("name") not in ("start", "end"):
            return None
        return obj

    def _remember(self, it: Item) -> None:
        if self.cfg.preroll_s <= 0:
            return
        self._preroll.append(it)
        self._preroll_bytes += len(it.payload)
        horizon = it.t - self.cfg.preroll_s
        while self._preroll and (
            self._preroll[0].t < horizon
            or len(self._preroll) > _PREROLL_MAX_ITEMS
            or self._preroll_bytes > self.cfg.queue_bytes // 4
        ):
            self._preroll_bytes -= len(self._preroll.popleft().payload)

    def _check_state(self, it: Item) -> None:
        """Open a trial the state names when its start event never arrived (lost on a congested
        link, or the recorder started mid-trial), so no trial goes unrecorded."""
        try:
            obj = json.loads(it.payload)
        except (UnicodeDecodeError, json.JSONDecodeError):
            return
        tid = obj.get("trial_id") if isinstance(obj, dict) else None
        if not isinstance(tid, str) or not tid or tid in self._finished:
            return
        if self._trial is not None and self._trial.source_id == tid:
            return
        stamp = obj.get("stamp")
        stamp = float(stamp) if isinstance(stamp, int | float) else it.t
        if self._trial is not None:
            log.warning("state names trial %s while %s is open", tid, self._trial.id)
            self._finish(self._trial, stamp, "unterminated", {})
            self._trial = None
        log.warning("trial %s seen in the state without its start event; recording it", tid)
        profile = obj.get("profile")
        self._begin(tid, stamp, {"profile": profile} if profile else {}, None)

    def _on_trial_event(self, ev: dict[str, Any], it: Item) -> None:
        stamp = float(ev.get("stamp", it.t))
        tid = str(ev.get("trial_id") or "")
        values = ev.get("values") or {}
        if not isinstance(values, dict):
            values = {}
        if ev["name"] == "start":
            if self._trial is not None and tid and self._trial.source_id == tid:
                # already opened from the state: keep the file, complete the row's details
                t = self._trial
                _write(t.log, it, self.dock)
                t.profile = _text(values.get("profile")) or t.profile
                t.scenario = _text(values.get("scenario")) or t.scenario
                self.index.begin(t.id, t.start, t.file.name, profile=t.profile, scenario=t.scenario)
                return
            if self._trial is not None:
                log.warning("trial %s started while %s was open", tid, self._trial.id)
                self._finish(self._trial, stamp, "unterminated", {})
            self._begin(tid or f"trial-{int(stamp)}", stamp, values, it)
            return
        # end
        if self._trial is None:
            log.warning("end of trial %s seen, but it was not being recorded", tid)
            self._remember(it)
            return
        if tid and tid != self._trial.source_id:
            log.warning("end of trial %s while recording %s; closing it", tid, self._trial.id)
        _write(self._trial.log, it, self.dock)
        outcome = values.get("outcome")
        timings = {k: v for k, v in values.items() if k != "outcome"}
        self._finish(self._trial, stamp, None if outcome is None else str(outcome), timings)
        self._trial = None

    def _begin(self, trial_id: str, stamp: float, values: dict[str, Any], it: Item | None) -> None:
        # a trial id seen before (a replayed trial, a restarted service) gets "-2", "-3"... in
        # its file name and its index id, so the earlier trial's file and row stay as they were
        base = _SAFE.sub("_", trial_id)[:120] or "trial"
        file, index_id, n = self.directory / f"{base}.mcap", trial_id, 2
        while file.exists() or self.index.get(index_id) is not None:
            file, index_id = self.directory / f"{base}-{n}.mcap", f"{trial_id}-{n}"
            n += 1
        meta = {
            "trial_id": trial_id,
            "dock": self.dock,
            "profile": _text(values.get("profile")),
            "scenario": _text(values.get("scenario")),
        }
        mlog = _open_log(file, self.cfg, meta)
        trial = _Trial(index_id, file, mlog, stamp)
        trial.source_id = trial_id
        trial.profile = meta["profile"] or None
        trial.scenario = meta["scenario"] or None
        trial.dropped_at_start = self.tap.dropped_total
        t0 = self._preroll[0].t if self._preroll else (it.t if it else self.clock.now())
        for driver, alive in sorted(self._alive.items()):
            mlog.write_alive(self.dock, driver, alive, t0)
        for old in self._preroll:
            if old.driver is None:  # liveliness is in the snapshot above
                _write(mlog, old, self.dock)
        self._preroll.clear()
        self._preroll_bytes = 0
        if it is not None:
            _write(mlog, it, self.dock)
        mlog.flush()
        self._trial = trial
        self.index.begin(
            index_id,
            stamp,
            file.name,
            profile=trial.profile,
            scenario=trial.scenario,
        )
        log.info("recording trial %s to %s", index_id, file)

    def _finish(self, trial: _Trial, end: float, outcome: str | None, timings: dict) -> None:
        try:
            trial.log.close()
        except Exception:
            log.exception("closing %s failed", trial.file)
        dropped = self.tap.dropped_total - trial.dropped_at_start
        self.index.finish(
            trial.id,
            end,
            outcome,
            timings,
            trial.log.bytes_written,
            dict(trial.log.counts),
            dropped,
        )
        self.trials_recorded.append(trial.id)
        self._finished.append(trial.source_id)
        total = sum(trial.log.counts.values())
        log.info("trial %s recorded: %s, %d messages", trial.id, outcome, total)


class Capture:
    """On-demand recording: everything under ``key_expr`` into one MCAP file until closed."""

    def __init__(
        self,
        bus: Bus,
        path: Path | str,
        cfg: RecordConfig,
        clock: Clock,
        key_expr: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.cfg = cfg
        self.dock = bus.keys.dock
        self.log = _open_log(self.path, cfg, {"dock": self.dock, "key_expr": key_expr or ""})
        self._lock = threading.Lock()
        self.tap = BusTap(
            bus,
            key_expr or bus.keys.all,
            clock,
            self._handle,
            self._tick,
            image_rate_hz=cfg.image_rate_hz,
            queue_bytes=cfg.queue_bytes,
            name="capture",
        )
        self._closed = False

    def _handle(self, batch: list[Item]) -> None:
        with self._lock:
            for it in batch:
                dock = self.dock
                if it.driver is None:
                    parsed = split_key(it.key)
                    dock = parsed[0] if parsed else dock
                _write(self.log, it, dock)

    def _tick(self) -> None:
        with self._lock:
            self.log.maybe_flush()

    def start(self) -> None:
        self.tap.start()

    @property
    def counts(self) -> Counter[str]:
        return self.log.counts

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.tap.stop()
        with self._lock:
            self.log.close()
