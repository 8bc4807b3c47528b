"""The tactile pipeline on the bus: ``sensor/pressure`` in, ``perception/tactile`` out.

Samples are queued by the Zenoh callback and fed by the node's own thread as soon as they come: each
wake-up takes whatever has arrived, so on an idle computer a contact is decided on the sample that
shows it (the clamp's latency), and on a busy one the batches grow and the cost per sample falls
(the detector is vectorised). A burst never blocks Zenoh. Results are decimated in *sample time* to
``tactile.publish_rate_hz`` (>= 50 Hz), and every sample that completed an event is published with
it: an event is never dropped. The chart's ``state`` messages tell the detector whether the clamp is
locked (``locked`` among the active states), so "settled" waits for the lock and a release intent is
only recognised while locked; until a state message arrives the detector infers "settled" itself.
A node that starts (or is restarted by its supervisor) while the chart holds a vehicle learns so
from the first state message and starts as loaded, instead of taking the held load for the empty
platform's tare.

The detector runs on the samples' stamps, which are wall time. A wall clock stepped by an hour
(NTP, an operator) is not an hour of the platform: when the board's sample counter (``seq``) runs
on unbroken but the stamps go back, or jump ahead by more than ``STEP_S`` beyond the time that
passed between the samples' arrivals (monotonic), the detector's time is carried on across the
step instead, and it keeps its state (the held vehicle's baseline among it). Stamps that go back
with the counter broken (a restarted source, a replay) reset the detector.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from typing import Any

import numpy as np

from cormorant.bus.keys import PRESSURE, STATE, TACTILE
from cormorant.bus.session import Bus
from cormorant.clock import Clock
from cormorant.config import Settings
from cormorant.msgs.types import PressureSample, StateMsg, TactileEvent, TactileResult
from cormorant.perception.tactile import PHASE_NAMES, STATE_NAMES, TactileDetector

log = logging.getLogger("cormorant.perception.tactile")

ALIVE_NAME = "perception-tactile"
#: stamps that jump ahead by more than this beyond the samples' arrivals are a clock step, s
STEP_S = 1.0
#: how long a starting node waits for the chart's state before its first sample, s (the state
#: comes at least once a second)
STATE_WAIT_S = 1.5
#: a vehicle held on the deck presses at least this much on it, newtons (a small UAAV weighs
#: kilograms: tens of newtons)
HELD_MIN_N = 1.0
_SEQ_MOD = 2**32


class TactileNode:
    """Runs a :class:`TactileDetector` on this dock's pressure samples."""

    def __init__(
        self,
        bus: Bus,
        settings: Settings,
        clock: Clock,
        detector: TactileDetector | None = None,
        max_batch: int = 20000,
    ) -> None:
        self.bus = bus
        self.settings = settings
        self.clock = clock
        self.cfg = settings.tactile
        self.detector = detector or TactileDetector(self.cfg)
        self._period = 1.0 / self.cfg.publish_rate_hz
        self._max_batch = max_batch
        # (stamp, forces, board counter, arrival on the monotonic clock)
        self._queue: deque[tuple[float, tuple[float, float, float, float], int, float]] = deque()
        self._cv = threading.Condition()
        self._thread: threading.Thread | None = None
        self._handles: list[Any] = []
        self._closed = False
        self._started = False
        self._last_stamp = -math.inf  # of the detector's time (stamps carried across clock steps)
        self._last_slot = -math.inf
        self._offset = 0.0  # detector time minus stamp, grown at each clock step
        self._prev: tuple[float, int, float] | None = None  # last sample: stamp, seq, arrival
        self.clock_steps = 0
        self.published = 0
        self.samples = 0  # samples fed to the detector
        self.last_stamp = -math.inf  # stamp of the last sample fed
        self.events: list[TactileEvent] = []
        self.resets = 0
        self.states_seen = 0  # chart state messages taken (for the locked flag)
        self.last: TactileResult | None = None
        self._first_state = threading.Event()
        self._locked_at_first_state = False
        self._locked_since = math.inf  # stamp the first state says the lock began, s
        self.started_under_hold = False

    # -- lifetime -----------------------------------------------------------------------------
    def start(self) -> None:
        if self._started:
            return
        self._started = True
        self._handles.append(self.bus.subscribe(PRESSURE, PressureSample, self._on_sample))
        if self.cfg.use_chart_lock:
            self._handles.append(self.bus.subscribe(STATE, StateMsg, self._on_state))
        self._handles.append(self.bus.declare_alive(ALIVE_NAME))
        self._thread = threading.Thread(target=self._run, name="tactile-node", daemon=True)
        self._thread.start()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with self._cv:
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        handles, self._handles = self._handles, []
        self.bus.undeclare(handles)

    # -- inputs -------------------------------------------------------------------------------
    def _on_sample(self, msg: PressureSample) -> None:
        with self._cv:
            self._queue.append((msg.stamp, msg.forces_n, msg.seq, self.clock.monotonic()))
            self._cv.notify()

    def _on_state(self, msg: StateMsg) -> None:
        if msg.profile != "uaav":
            return
        locked = "locked" in msg.active or msg.leaf == "locked"
        self.detector.set_locked(locked)
        self.states_seen += 1
        if not self._first_state.is_set():
            self._locked_at_first_state = locked
            self._locked_since = msg.since if locked else math.inf
            self._first_state.set()

    # -- work ---------------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._closed and not self._queue:
                    self._cv.wait(timeout=0.5)
                if self._closed and not self._queue:
                    return
                n = min(len(self._queue), self._max_batch)
                batch = [self._queue.popleft() for _ in range(n)]
            try:
                if self.samples == 0 and not self.started_under_hold:
                    load = float(np.mean([sum(b[1]) for b in batch]))
                    self._start_under_a_hold(load, batch[0][0])
                self._process(batch)
            except Exception:  # a bad batch must not kill the node
                log.exception("tactile batch failed; detector reset")
                self.detector.reset()
                self.resets += 1
                self._last_stamp = -math.inf
                self._last_slot = -math.inf
                self._offset, self._prev = 0.0, None

    def _start_under_a_hold(self, load_n: float, first_stamp: float) -> None:
        """Before the first sample: a node (re)started while the chart holds a vehicle must not
        take the held load for the empty platform's tare, or it would never see the release
        intent. It waits for the chart's state (published at least once a second) and, when the
        clamp is locked, starts as loaded on a zero tare (the board's calibrated newtons), so the
        baseline is taken from the held load and the release intent and detachment come as for
        any landing. The lock must have begun before the first sample (``first_stamp``; a lock
        that came later was decided on samples this node saw), and ``load_n``, the aggregate
        load of the first samples, be at least ``HELD_MIN_N``."""
        if not self.cfg.use_chart_lock:
            return
        self._first_state.wait(timeout=STATE_WAIT_S)
        held = (
            self._locked_at_first_state
            and self._locked_since <= first_stamp
            and load_n >= HELD_MIN_N
        )
        if held and self.detector.phase == "empty":
            self.detector.start_loaded(np.zeros(4))
            self.detector.set_locked(True)
            self.started_under_hold = True
            log.warning(
                "tactile node started while the clamp is locked: the load on the deck is the "
                "held vehicle, not the empty platform's tare (tare taken as zero)"
            )

    def _detector_time(self, stamp: np.ndarray, seq: np.ndarray, arrival: np.ndarray) -> np.ndarray:
        """The stamps on the detector's time: carried across clock steps (see the module doc)."""
        prev = self._prev if self._prev is not None else (-math.inf, -2, -math.inf)
        d_t = np.diff(np.concatenate([[prev[0]], stamp]))
        d_q = np.diff(np.concatenate([[prev[1]], seq])) % _SEQ_MOD
        d_a = np.diff(np.concatenate([[prev[2]], arrival]))
        with np.errstate(invalid="ignore"):
            step = (d_q == 1) & np.isfinite(d_t) & ((d_t < 0) | (d_t - d_a > STEP_S))
            corr = np.where(step, np.maximum(d_a, 1e-3) - d_t, 0.0)
        n = int(step.sum())
        if n:
            self.clock_steps += n
            log.warning(
                "pressure stamps stepped by %.3f s with the sample counter unbroken: a clock "
                "step, the tactile detector's time carried across it",
                float(-corr[step][0]),
            )
        offsets = self._offset + np.cumsum(corr)
        self._offset = float(offsets[-1])
        self._prev = (float(stamp[-1]), int(seq[-1]), float(arrival[-1]))
        return stamp + offsets

    def _process(
        self, batch: list[tuple[float, tuple[float, float, float, float], int, float]]
    ) -> None:
        raw = np.fromiter((b[0] for b in batch), float, len(batch))
        f = np.array([b[1] for b in batch], float).reshape(-1, 4)
        seq = np.fromiter((b[2] for b in batch), np.int64, len(batch))
        arrival = np.fromiter((b[3] for b in batch), float, len(batch))
        t = self._detector_time(raw, seq, arrival)
        # stamps going backwards: feed what is in order, reset, continue with the rest
        back = np.flatnonzero(np.diff(np.concatenate([[self._last_stamp], t])) < 0)
        start = 0
        for cut in [*back.tolist(), t.size]:
            if cut > start:
                self._feed(t[start:cut], f[start:cut], raw[start:cut])
            if cut < t.size:
                log.warning(
                    "pressure stamps went backwards at %.3f s; tactile detector reset", raw[cut]
                )
                self.detector.reset()
                self.resets += 1
                self._last_slot = -math.inf
                self._offset = 0.0
                t[cut:] = raw[cut:]  # a new source: its own time from here
            start = cut
        self._last_stamp = float(t[-1])
        self.samples += int(t.size)
        self.last_stamp = self._last_stamp

    def _feed(self, t: np.ndarray, f: np.ndarray, stamp: np.ndarray) -> None:
        """Feed the detector on its time ``t``; results are stamped with the samples' ``stamp``."""
        events = self.detector.feed(t, f, trace=True)
        tr = self.detector.trace
        assert tr is not None
        slots = np.floor(t / self._period)
        new_slot = np.diff(np.concatenate([[self._last_slot], slots])) > 0
        pick = set(np.flatnonzero(new_slot).tolist())
        ev_idx = np.searchsorted(t, [e.t for e in events], "left")
        pick.update(int(min(i, t.size - 1)) for i in ev_idx)
        pending = list(events)
        ok = self.detector.channels_ok
        theta = self.cfg.theta
        for i in sorted(pick):
            attach = [e for e in pending if e.t <= t[i]]
            pending = [e for e in pending if e.t > t[i]]
            base = float(tr.baseline_n[i])
            mu_r = float(tr.mu_ref_n[i])
            res = TactileResult(
                stamp=float(stamp[i]),
                state=STATE_NAMES[int(tr.state[i])],
                total_n=_finite(tr.load_n[i]),
                eta=_finite(tr.eta[i]),
                baseline_n=base if math.isfinite(base) else None,
                threshold=theta,
                mu_ref_n=mu_r if math.isfinite(mu_r) else 0.0,
                mu_det_n=_finite(tr.mu_det_n[i]),
                channels_ok=ok,
                events=attach,
                phase=PHASE_NAMES[int(tr.phase[i])],
                tare_n=_finite(tr.tare_n[i]),
                valid=PHASE_NAMES[int(tr.phase[i])] != "occupied"
                and sum(ok) >= self.cfg.min_channels,
            )
            self.bus.publish(TACTILE, res)
            self.published += 1
            self.last = res
            self.events.extend(attach)
        self._last_slot = float(slots[-1])


def _finite(x: float) -> float:
    v = float(x)
    return v if math.isfinite(v) else 0.0
