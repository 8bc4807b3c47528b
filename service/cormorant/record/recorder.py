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

Faults it survives (``docs/reliability.md``): a recorder killed mid-trial leaves a file without
summary, which the next recorder on the folder recovers into a complete file and lists as
``interrupted``; a full disk ends the trial's file cleanly at its last written chunk (outcome
``disk_full``), raises a ``recorder_disk_full`` fault event and leaves the recorder running for the
next trial. A small reserve file (:data:`RESERVE_BYTES`) is kept in the folder and given up at that
moment, so that the file's end and the index row can still be written.

Every ``record.status_period_s`` it publishes :class:`~cormorant.msgs.types.RecorderStatus`
(the folder's free space, the trial it writes); free space falling under ``record.disk_low_bytes``
is a ``disk_low`` fault event (``disk_ok`` when it is back), which the dashboard shows as an
alarm. The result of the pre-trial checklist (an event of kind ``selftest``) is kept with the
trial being recorded, else with the next one to begin: in the trial's row and as the file's
``cormorant.selftest`` metadata.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import re
import shutil
import threading
from collections import Counter, deque
from pathlib import Path
from typing import Any

from cormorant.bus.codec import CodecError, parse_json
from cormorant.bus.keys import EVENT, RECORDER_STATUS
from cormorant.bus.session import Bus
from cormorant.clock import Clock
from cormorant.config import RecordConfig, Settings
from cormorant.msgs.types import Event, RecorderStatus
from cormorant.record import context
from cormorant.record.channels import split_key
from cormorant.record.index import TrialIndex
from cormorant.record.mcap_writer import Attachment, LogWriteError, McapLog
from cormorant.record.reader import LogReadError, count_messages
from cormorant.record.recover import recover_in_place
from cormorant.record.retention import apply_policy
from cormorant.record.tap import BusTap, Item
from cormorant.rig import RigCalibration

log = logging.getLogger("cormorant.record")

_SAFE = re.compile(r"[^A-Za-z0-9_.-]")
_PREROLL_MAX_ITEMS = 20000
_CARRY_MAX = 200
_CARRIED_KINDS = ("alarm", "selftest", "supervisor")
#: bytes held in ``<folder>/.reserve`` and freed when the disk fills, to end the file cleanly
RESERVE_BYTES = 1024 * 1024
RESERVE_NAME = ".reserve"
INTERRUPTED = "interrupted"
DISK_FULL = "disk_full"


def _open_log(
    path: Path,
    cfg: RecordConfig,
    metadata: dict[str, str] | None = None,
    *,
    attachments: list[Attachment] | None = None,
    view: Any = None,
    created_s: float | None = None,
) -> McapLog:
    return McapLog(
        path,
        jpeg_quality=cfg.jpeg_quality,
        compression=cfg.compression,
        chunk_size_bytes=cfg.chunk_size_bytes,
        chunk_max_s=cfg.chunk_max_s,
        metadata=metadata,
        attachments=attachments,
        view=view,
        created_s=created_s,
    )


def _operator_of(payload: bytes) -> str | None:
    try:
        obj = parse_json(payload)
    except CodecError:
        return None
    name = obj.get("operator") if isinstance(obj, dict) else None
    return name if isinstance(name, str) and name else None


def _event_kind(payload: bytes) -> str | None:
    try:
        obj = parse_json(payload)
    except CodecError:
        return None
    kind = obj.get("kind") if isinstance(obj, dict) else None
    return kind if isinstance(kind, str) else None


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
        self.operators: set[str] = set()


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
        self._operator_key = bus.keys.operator_cmd
        self._lease_holder: str | None = None
        #: the camera driver's calibration, attached to each trial's file
        self.rig = RigCalibration(bus)
        #: trials whose file the disk could not take; messages of it are counted, not written
        self.lost_to_disk = 0
        self.alarms: list[Event] = []
        #: service trial ids already closed: a late state naming one never reopens it
        self._finished: deque[str] = deque(maxlen=64)
        self._alive: dict[str, bool] = {}
        self._preroll: deque[Item] = deque()
        self._preroll_bytes = 0
        #: between trials, the events an operator must find in the next trial's file whatever
        #: the preroll keeps (alarm acknowledgements, checklist results, process deaths)
        self._carry: deque[Item] = deque(maxlen=_CARRY_MAX)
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
        self._next_status = 0.0
        self._disk_low: bool | None = None
        self._writing = True
        #: the checklist's latest result, until a trial keeps it
        self._selftest: dict[str, Any] | None = None

    # -- lifetime -----------------------------------------------------------------------------
    def start(self) -> None:
        self.index.ensure()
        stale = self.recover_open_trials()
        if stale:
            log.warning("trials left open by an earlier recorder: %s", ", ".join(stale))
        self._reserve()
        self._apply_retention()
        self.rig.start()
        self.tap.start()
        self._token = self.bus.declare_alive("recorder")

    def recover_open_trials(self) -> list[str]:
        """Rows an earlier recorder left 'recording' (it was killed): recover each file into a
        complete MCAP (as ``mcap recover`` does) and list the trial as interrupted."""
        done = []
        for row in self.index.open_rows():
            f = self.directory / row.path
            counts: dict[str, int] = {}
            if f.is_file() and f.stat().st_size:
                try:
                    recover_in_place(f)
                    counts = dict(count_messages(f)[0])
                except (LogReadError, OSError) as exc:
                    log.warning("trial %s: %s cannot be recovered: %s", row.id, f, exc)
            size = f.stat().st_size if f.is_file() else 0
            self.index.set_outcome(row.id, INTERRUPTED, size, counts)
            done.append(row.id)
        return done

    def _reserve(self) -> None:
        """Keep :data:`RESERVE_BYTES` aside in the folder (best effort)."""
        p = self.directory / RESERVE_NAME
        try:
            if p.is_file() and p.stat().st_size >= RESERVE_BYTES:
                return
            with open(p, "wb") as f:
                f.truncate(0)
                os.posix_fallocate(f.fileno(), 0, RESERVE_BYTES)
        except OSError as exc:
            p.unlink(missing_ok=True)
            log.warning("no room for the recorder's reserve in %s: %s", self.directory, exc)

    def _release_reserve(self) -> None:
        (self.directory / RESERVE_NAME).unlink(missing_ok=True)

    def _apply_retention(self) -> None:
        try:
            removed = apply_policy(self.index, self.cfg, now=self.clock.now())
        except Exception:  # retention must never stop a recording
            log.exception("retention policy failed")
            return
        if removed:
            log.info("retention removed %d trial(s): %s", len(removed), ", ".join(removed))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.tap.stop()
        self.rig.close()
        with self._lock:
            if self._trial is not None:
                self._finish(self._trial, self.clock.now(), INTERRUPTED, {})
                self._trial = None
        token, self._token = self._token, None
        self.bus.undeclare([token])

    # -- status (dashboard) -------------------------------------------------------------------
    @property
    def current_trial(self) -> str | None:
        t = self._trial
        return t.id if t else None

    def trial_counts(self) -> Counter[str] | None:
        """Messages written so far into the trial being recorded, per topic (None between trials):
        what a caller waits on before it ends a trial it needs something in."""
        with self._lock:
            t = self._trial
            return Counter(dict.copy(t.log.counts)) if t else None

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
                    self._check_selftest(it.payload)
                elif it.key == self._state_key:
                    self._check_state(it)
                if self._trial is not None:
                    if it.key == self._operator_key:
                        name = _operator_of(it.payload)
                        if name:
                            self._trial.operators.add(name)
                    self._write(self._trial, it)
                else:
                    self._remember(it)

    def _write(self, trial: _Trial, it: Item) -> None:
        try:
            _write(trial.log, it, self.dock)
        except LogWriteError as exc:
            self._write_failed(trial, exc)

    def _tick(self) -> None:
        with self._lock:
            if self._trial is not None:
                try:
                    self._trial.log.maybe_flush()
                except LogWriteError as exc:
                    self._write_failed(self._trial, exc)
            now = self.clock.monotonic()
            if now >= self._next_status:
                self._next_status = now + self.cfg.status_period_s
                self._status()

    def _status(self) -> None:
        """Publish the recorder's status; a crossing of the disk-low threshold is an event."""
        try:
            usage = shutil.disk_usage(self.directory)
        except OSError as exc:
            log.warning("free space of %s unknown: %s", self.directory, exc)
            return
        low = usage.free < self.cfg.disk_low_bytes
        t = self._trial
        msg = RecorderStatus(
            stamp=self.clock.now(),
            free_bytes=usage.free,
            total_bytes=usage.total,
            low_free_bytes=self.cfg.disk_low_bytes,
            disk_low=low,
            trial_id=t.source_id if t else None,
            writing=self._writing,
        )
        try:
            self.bus.publish(RECORDER_STATUS, msg)
        except Exception:
            log.debug("recorder status not published")
        if low != self._disk_low and (low or self._disk_low is not None):
            gib = usage.free / 1024**3
            name, why = (
                ("disk_low", f"the trial disk is nearly full: {gib:.2f} GiB free")
                if low
                else ("disk_ok", f"the trial disk has room again: {gib:.2f} GiB free")
            )
            self._publish_event("fault", name, why, free_bytes=usage.free)
        self._disk_low = low

    def _publish_event(self, kind: str, name: str, reason: str, **values: Any) -> None:
        ev = Event(stamp=self.clock.now(), kind=kind, name=name, reason=reason, values=values)
        try:
            self.bus.publish(EVENT, ev)
        except Exception as exc:
            log.error("event %s not published: %s", name, exc)

    def _check_selftest(self, payload: bytes) -> None:
        """A checklist result: kept with the trial being recorded, else with the next one."""
        try:
            obj = parse_json(payload)
        except CodecError:
            return
        if not isinstance(obj, dict) or obj.get("kind") != "selftest":
            return
        values = obj.get("values")
        if not isinstance(values, dict):
            return
        self._selftest = {**values, "stamp": obj.get("stamp"), "reason": obj.get("reason", "")}
        if self._trial is not None:
            self._keep_selftest(self._trial)

    def _keep_selftest(self, trial: _Trial) -> None:
        result, self._selftest = self._selftest, None
        if result is None:
            return
        try:
            self.index.set_selftest(trial.id, result)
            trial.log.add_metadata(
                "cormorant.selftest", {"json": json.dumps(result, sort_keys=True)}
            )
        except LogWriteError as exc:
            self._write_failed(trial, exc)
        except Exception:
            log.exception("checklist result not kept with trial %s", trial.id)

    def _write_failed(self, trial: _Trial, exc: OSError) -> None:
        """The disk is full (or failing): end the file at its last chunk, finish the row, raise
        the alarm, and go on listening for the next trial."""
        self._writing = False
        self._release_reserve()
        try:
            trial.log.seal()
        except OSError as seal_exc:
            log.error("cannot end %s cleanly: %s", trial.file, seal_exc)
        if self._trial is trial:
            self._trial = None
        dropped = self.tap.dropped_total - trial.dropped_at_start
        try:
            self.index.finish(
                trial.id,
                self.clock.now(),
                DISK_FULL,
                {},
                trial.log.bytes_written,
                dict(trial.log.counts),
                dropped,
            )
        except Exception as idx_exc:  # the next recorder's start recovers a row left open
            log.error("trial %s: index not updated: %s", trial.id, idx_exc)
        self._finished.append(trial.source_id)
        self.trials_recorded.append(trial.id)
        self._alarm(trial.source_id, trial.file, exc)

    def _alarm(self, trial_id: str | None, file: Path, exc: OSError) -> None:
        try:
            free = shutil.disk_usage(self.directory).free
        except OSError:
            free = -1
        full = exc.errno == errno.ENOSPC
        ev = Event(
            stamp=self.clock.now(),
            kind="fault",
            name="recorder_disk_full" if full else "recorder_write_failed",
            reason=f"{file.name}: {exc.strerror or exc}; recording stopped, the file ends at its "
            "last written chunk",
            values={"path": str(file), "free_bytes": free, "errno": exc.errno},
            trial_id=trial_id,
        )
        self.alarms.append(ev)
        log.error("%s", ev.reason)
        try:
            self.bus.publish(EVENT, ev)
        except Exception as pub_exc:
            log.error("alarm not published: %s", pub_exc)

    @staticmethod
    def _trial_event(payload: bytes) -> dict[str, Any] | None:
        try:
            obj = parse_json(payload)
        except CodecError:
            return None
        if not isinstance(obj, dict) or obj.get("kind") != "trial":
            return None
        if obj.get("name") not in ("start", "end"):
            return None
        return obj

    def _remember(self, it: Item) -> None:
        if it.key == self._event_key and _event_kind(it.payload) in _CARRIED_KINDS:
            self._carry.append(it)
            return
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
            obj = parse_json(it.payload)
        except CodecError:
            return
        if isinstance(obj, dict) and "lease_holder" in obj:
            holder = obj.get("lease_holder")
            self._lease_holder = holder if isinstance(holder, str) and holder else None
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
                self._write(t, it)
                if self._trial is None:
                    return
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
        trial = self._trial
        self._write(trial, it)
        if self._trial is None:
            return  # the disk took no more: already ended as disk_full
        outcome = values.get("outcome")
        timings = {k: v for k, v in values.items() if k != "outcome"}
        self._finish(trial, stamp, None if outcome is None else str(outcome), timings)
        self._trial = None

    def _begin(self, trial_id: str, stamp: float, values: dict[str, Any], it: Item | None) -> None:
        # a trial id seen before (a replayed trial, a restarted service) gets "-2", "-3"... in
        # its file name and its index id, so the earlier trial's file and row stay as they were
        base = _SAFE.sub("_", trial_id)[:120] or "trial"
        file, index_id, n = self.directory / f"{base}.mcap", trial_id, 2
        while file.exists() or self.index.get(index_id) is not None:
            file, index_id = self.directory / f"{base}-{n}.mcap", f"{trial_id}-{n}"
            n += 1
        profile = _text(values.get("profile")) or self.settings.sim.profile
        scenario = _text(values.get("scenario"))
        cal, source = self.rig.current()
        meta = context.trial_metadata(
            self.settings,
            trial_id,
            self.dock,
            _text(values.get("profile")),
            scenario,
            self._lease_holder or "",
            source,
        )
        view = None
        if self.cfg.foxglove:
            from cormorant.foxglove.view import FoxgloveView

            view = FoxgloveView(self.settings, cal, profile, self.cfg.image_rate_hz, source)
        t0 = self._preroll[0].t if self._preroll else (it.t if it else self.clock.now())
        self._reserve()
        try:
            mlog = _open_log(
                file,
                self.cfg,
                meta,
                attachments=context.attachments(self.settings, profile, cal),
                view=view,
                created_s=stamp,
            )
        except OSError as exc:  # no room for even the file's head: no trial file, an alarm
            file.unlink(missing_ok=True)
            self._finished.append(trial_id)
            self._release_reserve()
            self._alarm(trial_id, file, exc)
            return
        trial = _Trial(index_id, file, mlog, stamp)
        trial.source_id = trial_id
        trial.profile = meta["profile"] or None
        trial.scenario = meta["scenario"] or None
        trial.dropped_at_start = self.tap.dropped_total
        self._trial = trial
        self._writing = True
        self.index.begin(
            index_id,
            stamp,
            file.name,
            profile=trial.profile,
            scenario=trial.scenario,
        )
        try:
            for driver, alive in sorted(self._alive.items()):
                mlog.write_alive(self.dock, driver, alive, t0)
            mlog.begin(self.dock, t0)
            for old in self._carry:
                _write(mlog, old, self.dock)
            self._carry.clear()
            for old in self._preroll:
                if old.driver is None:  # liveliness is in the snapshot above
                    _write(mlog, old, self.dock)
            if it is not None:
                _write(mlog, it, self.dock)
            mlog.flush()
        except LogWriteError as exc:
            self._write_failed(trial, exc)
        self._preroll.clear()
        self._preroll_bytes = 0
        if self._trial is trial:
            self._keep_selftest(trial)
        log.info("recording trial %s to %s", index_id, file)

    def _finish(self, trial: _Trial, end: float, outcome: str | None, timings: dict) -> None:
        try:
            trial.log.add_metadata(
                "cormorant.end",
                {
                    "outcome": _text(outcome),
                    "end": repr(end),
                    "operators": ",".join(sorted(trial.operators)),
                },
            )
            trial.log.close()
        except LogWriteError as exc:
            self._write_failed(trial, exc)
            return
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
        self._apply_retention()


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
