"""The marker pipeline on the bus: stereo pairs in, ``perception/marker`` out, every frame.

``MarkerNode(bus, settings, clock)`` subscribes to ``sensor/stereo``, keeps only the newest pair
(a pair that arrives while one is being processed replaces the waiting one: stale frames are
dropped and counted, never queued), and on its own thread prepares the frame (the hue masks only
around the marker while the tracker holds it, :meth:`RMGA.prepare`), evolves the RM-GA
within the frame period on the wall clock (33 ms minus the image preparation and a reserve for
the finish, unless ``marker.generations_per_frame`` fixes the budget) and publishes a
:class:`~cormorant.msgs.types.MarkerResult` with the pose, the fitness and the projected model
(u, v, radius per ball in both rectified images) for the dashboard's overlay. It holds the
liveliness token ``perception-marker``. The population is re-seeded when a trial starts.

Calibration: the one given (tests, tools), else ``marker.calibration`` when set, else the camera
driver's from the bus (``sensor/stereo/calibration``), waited for at start and taken anew when the
driver comes back with another (:class:`~cormorant.perception.newest_frame.NewestFrameNode`).
"""

from __future__ import annotations

import logging
import threading
import time

from cormorant.bus.keys import EVENT, MARKER
from cormorant.bus.session import Bus
from cormorant.camera.calibration import StereoCalibration
from cormorant.camera.marker_model import MarkerModel, load_marker_model
from cormorant.clock import Clock
from cormorant.config import Settings
from cormorant.msgs.stereo import StereoPair
from cormorant.msgs.types import Event, MarkerResult
from cormorant.perception.marker.fitness import HueGates, StereoGeometry
from cormorant.perception.marker.rmga import RMGA, MarkerEstimate
from cormorant.perception.newest_frame import NewestFrameNode, NewestFrameWorker

log = logging.getLogger("cormorant.perception.marker")
FRAME_PERIOD_S = 1.0 / 30.0
LIVELINESS = "perception-marker"
#: time kept free in each frame for the sub-pixel finish and publishing, seconds
FINISH_RESERVE_S = 0.009


def estimate_to_result(est: MarkerEstimate, stamp: float, frame_stamp: float) -> MarkerResult:
    return MarkerResult(
        stamp=stamp,
        detected=est.detected,
        fitness=float(est.fitness),
        position_m=tuple(float(v) for v in est.position_m) if est.detected else None,
        quaternion_xyzw=tuple(float(v) for v in est.quaternion_xyzw) if est.detected else None,
        generations=est.generations,
        projected_left_px=est.projected_px.get("left", []),
        projected_right_px=est.projected_px.get("right", []),
        frame_stamp=frame_stamp,
        ms=est.ms,
    )


class MarkerNode(NewestFrameNode):
    """RM-GA marker tracking as a bus node (non-blocking start, idempotent close)."""

    def __init__(
        self,
        bus: Bus,
        settings: Settings,
        clock: Clock,
        calibration: StereoCalibration | None = None,
        model: MarkerModel | None = None,
    ) -> None:
        self.bus = bus
        self.settings = settings
        self.clock = clock
        cfg = settings.marker
        self.model = model or load_marker_model(cfg.model)
        self.gates = HueGates.of(cfg)
        self.geom: StereoGeometry | None = None
        self.tracker: RMGA | None = None
        self._worker = NewestFrameWorker("marker-node", self._on_frame)
        self.frames = 0
        self.errors = 0
        self._reset = threading.Event()  # a new trial: forget the last pose before the next frame
        self.last: MarkerResult | None = None
        if calibration is None and cfg.calibration is not None:
            calibration = StereoCalibration.load(cfg.calibration)
        self._init_calibration(calibration)

    def _use_calibration(self, cal: StereoCalibration) -> None:
        self.geom = StereoGeometry(cal)
        # time box on the wall clock; a new camera starts the search afresh
        self.tracker = RMGA(self.model, self.geom, self.settings.marker)

    # -- bus side ----------------------------------------------------------------------------
    @property
    def last_received_stamp(self) -> float | None:
        return self._worker.last_received_stamp

    def _on_event(self, ev: Event) -> None:
        if ev.kind == "trial" and ev.name == "start":
            self._reset.set()

    def start(self) -> None:
        self._worker.start(
            lambda: [
                *self._follow(),
                self.bus.subscribe_stereo(self._on_pair),
                self.bus.subscribe(EVENT, Event, self._on_event),
                self.bus.declare_alive(LIVELINESS),
            ],
            undeclare=self.bus.undeclare,
        )

    def close(self) -> None:
        self._worker.close(timeout_s=2.0)
        self._stop_following()

    # -- worker ------------------------------------------------------------------------------
    def _on_frame(self, pair: StereoPair) -> None:
        if self._reset.is_set() and self.tracker is not None:
            self._reset.clear()
            self.tracker.reset()
        try:
            self.process(pair)
        except Exception as exc:  # a bad frame must not stop tracking
            self.errors += 1
            log.warning("marker frame %s rejected: %s", pair.seq, exc)

    @property
    def idle(self) -> bool:
        """No frame waiting and none being processed (tests, tools)."""
        done = self.frames + self.dropped + self.errors + self.unusable
        return not self._worker.waiting and done == self.received

    def process(self, pair: StereoPair) -> MarkerResult | None:
        """Track one pair and publish the result (also used directly by tests and tools); None
        when no calibration is known yet or the pair is not of its size (counted)."""
        if self._calibrated(pair) is None or self.tracker is None:
            return None
        t0 = time.perf_counter()
        # the masks only around the marker while it is held (the whole image otherwise)
        frame = self.tracker.prepare(pair.left, pair.right, self.gates, pair.stamp)
        budget = max(0.002, FRAME_PERIOD_S - (time.perf_counter() - t0) - FINISH_RESERVE_S)
        est = self.tracker.track(frame, budget_s=min(budget, self.settings.marker.time_box_s))
        msg = estimate_to_result(est, self.clock.now(), pair.stamp)
        self.bus.publish(MARKER, msg)
        self.frames += 1
        self.last = msg
        return msg
