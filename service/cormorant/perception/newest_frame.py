"""A one-slot mailbox and worker thread: perception runs on the newest stereo pair only.

Why: on a small computer a pipeline can be slower than the camera. A queue would make every
result later than the one before; keeping only the newest pair bounds the lag to one frame. A pair
replaced before it was taken counts as dropped. The gear and marker nodes both use it.

Both also take the camera's calibration from its driver (:mod:`cormorant.camera.link`), unless
they were given one: a pair that comes before any calibration is dropped and counted
(``before_calibration``), nothing is made of it; a pair whose image size is not the calibration's
is rejected and counted (``size_rejected``, and on the bus's rejections of ``sensor/stereo``).
A new calibration (the driver restarted with another) is taken between two pairs.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from cormorant.bus.handles import undeclare_all
from cormorant.bus.session import Bus
from cormorant.camera.calibration import StereoCalibration
from cormorant.camera.link import CalibrationFollower
from cormorant.msgs.stereo import StereoPair

log = logging.getLogger("cormorant.perception")


class NewestFrameWorker:
    """Calls ``handle(pair)`` in a thread of its own with the newest pair offered."""

    def __init__(self, name: str, handle: Callable[[StereoPair], None]) -> None:
        self._name = name
        self._handle = handle
        self._cond = threading.Condition()
        self._pending: StereoPair | None = None
        self._stop = False
        self._thread: threading.Thread | None = None
        self._handles: list[Any] = []
        self._undeclare: Callable[[list[Any]], object] = undeclare_all
        self.received = 0
        self.dropped = 0
        self.last_received_stamp: float | None = None

    def offer(self, pair: StereoPair) -> None:
        """Called from the bus callback: never blocks on the pipeline."""
        with self._cond:
            self.received += 1
            self.last_received_stamp = pair.stamp
            if self._pending is not None:
                self.dropped += 1
            self._pending = pair
            self._cond.notify()

    @property
    def waiting(self) -> bool:
        """A pair is waiting to be taken."""
        with self._cond:
            return self._pending is not None

    def start(
        self,
        declare: Callable[[], list[Any]] = list,
        undeclare: Callable[[list[Any]], object] | None = None,
    ) -> None:
        """Start the thread, then ``declare()`` the node's subscriptions and tokens (idempotent).

        The handles ``declare`` returns are undeclared by :meth:`close` before the thread stops,
        so no pair arrives once closing has begun: with ``undeclare`` (a node passes its bus's
        :meth:`~cormorant.bus.session.Bus.undeclare`), else one by one, each failure logged.
        """
        if self._thread is not None:
            return
        self._undeclare = undeclare or (lambda hs: undeclare_all(hs, self._name))
        self._stop = False
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
        self._thread.start()
        self._handles = list(declare())

    def close(self, timeout_s: float = 5.0) -> None:
        handles, self._handles = self._handles, []
        self._undeclare(handles)
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
            self._thread = None

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._stop:
                    self._cond.wait(timeout=0.5)
                if self._stop:
                    return
                pair, self._pending = self._pending, None
            self._handle(pair)


class NewestFrameNode:
    """What a node built on a :class:`NewestFrameWorker` (``self._worker``) shows of it: the pairs
    received and dropped, and the bus callback that offers each pair; and the camera's
    calibration (see the module doc)."""

    _worker: NewestFrameWorker
    bus: Bus
    #: the calibration in use (None until the camera's driver is heard)
    calibration: StereoCalibration | None = None
    #: pairs dropped because no calibration was known yet, and pairs of another image size
    before_calibration = 0
    size_rejected = 0
    _follower: CalibrationFollower | None = None
    _pending: StereoCalibration | None = None

    def _init_calibration(self, calibration: StereoCalibration | None) -> None:
        """Use ``calibration``, or (None) follow the camera driver's from :meth:`_declare`."""
        self._cal_lock = threading.Lock()
        self.calibration = calibration
        self._pending = None
        if calibration is None:
            self._follower = CalibrationFollower(self.bus, self._on_calibration)
        else:
            self._use_calibration(calibration)

    def _follow(self) -> list[Any]:
        """The calibration follower's bus handles (none with a given calibration)."""
        return [] if self._follower is None else self._follower.start()

    def _stop_following(self) -> None:
        if self._follower is not None:
            self._follower.close()

    def _on_calibration(self, cal: StereoCalibration) -> None:
        with self._cal_lock:
            self._pending = cal  # taken by the worker before its next pair

    def _use_calibration(self, cal: StereoCalibration) -> None:
        """Build what depends on the calibration (subclasses; called on the worker thread)."""

    def _calibrated(self, pair: StereoPair) -> StereoCalibration | None:
        """The calibration to process ``pair`` with, or None (counted) when there is none yet
        or the pair is not of its image size."""
        with self._cal_lock:
            pending, self._pending = self._pending, None
        if pending is not None:
            self._use_calibration(pending)
            self.calibration = pending
        cal = self.calibration
        if cal is None:
            self.before_calibration += 1
            if self.before_calibration == 1:
                log.warning("stereo pairs dropped until the camera's calibration is heard")
            return None
        if pair.size != cal.size:
            self.size_rejected += 1
            (w, h), (cw, ch) = pair.size, cal.size
            reason = (
                f"stereo pair is {w}x{h} px but the camera's calibration ({cal.source or 'given'})"
                f" is for {cw}x{ch} px"
            )
            self.bus.rejections.reject(self.bus.keys.stereo, reason)  # logged there, 1/s
            return None
        return cal

    @property
    def unusable(self) -> int:
        """Pairs nothing was made of: before any calibration, or of another image size."""
        return self.before_calibration + self.size_rejected

    @property
    def received(self) -> int:
        return self._worker.received

    @property
    def dropped(self) -> int:
        return self._worker.dropped

    def _on_pair(self, pair: StereoPair) -> None:
        self._worker.offer(pair)
