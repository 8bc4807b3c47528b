"""The landing-gear pipeline as a bus node: ``sensor/stereo`` in, ``perception/gear`` out.

Only the newest stereo pair is processed: a pair that arrives while the worker is busy replaces
the waiting one (counted in ``dropped``), so the output never lags behind the camera by more
than one frame, whatever the load. Every processed pair gives one ``GearResult`` (with the pair's
stamp in ``frame_stamp`` and the processing time in ``ms``); the fitted points go out decimated
on ``perception/gear/cloud`` at most ``GearConfig.cloud_rate_hz`` times a second. The node
also follows ``actuator/clamp/status``: the measured jaw gap lets the pipeline leave the jaws'
own points out of the fit (otherwise a held gear merges with the jaws holding it).

Calibration: the one given (tests, tools), else the camera driver's, from the bus
(``sensor/stereo/calibration``): the node waits for it, and takes a new one when the driver comes
back with another (see :class:`~cormorant.perception.newest_frame.NewestFrameNode`).
"""

from __future__ import annotations

import logging

import numpy as np

from cormorant.bus.keys import CLAMP_STATUS, GEAR, GEAR_CLOUD
from cormorant.bus.session import Bus
from cormorant.camera.calibration import CalibrationError, StereoCalibration
from cormorant.clock import Clock
from cormorant.config import Settings
from cormorant.msgs.stereo import StereoPair
from cormorant.msgs.types import ClampStatus, GearResult, PointCloud
from cormorant.perception.gear.pipeline import GearPipeline
from cormorant.perception.newest_frame import NewestFrameNode, NewestFrameWorker

log = logging.getLogger("cormorant.perception.gear.fit")
LIVELINESS = "perception-gear"


def decimate(points: np.ndarray, n: int) -> np.ndarray:
    """At most n points, evenly spread over the array (deterministic)."""
    if points.shape[0] <= n:
        return points
    idx = np.linspace(0, points.shape[0] - 1, n).round().astype(np.int64)
    return points[idx]


class GearNode(NewestFrameNode):
    """Non-blocking ``start()``, idempotent ``close()``; one worker thread of its own."""

    def __init__(
        self,
        bus: Bus,
        settings: Settings,
        clock: Clock,
        calibration: StereoCalibration | None = None,
    ) -> None:
        self.bus = bus
        self.settings = settings
        self.clock = clock
        self.pipeline: GearPipeline | None = None
        self._jaw_gap_m: float | None = None
        self._worker = NewestFrameWorker("gear-node", self._on_frame)
        self._last_cloud: float | None = None
        self.frames = 0
        self.errors = 0
        self.last: GearResult | None = None
        self._init_calibration(calibration)

    def _use_calibration(self, cal: StereoCalibration) -> None:
        old, self.pipeline = (
            self.pipeline,
            GearPipeline(cal, self.settings.gear, self.settings.clamp),
        )
        if self._jaw_gap_m is not None:
            self.pipeline.set_jaw_gap(self._jaw_gap_m)
        if old is not None:
            old.close()

    def start(self) -> None:
        self._worker.start(
            lambda: [
                self.bus.subscribe(CLAMP_STATUS, ClampStatus, self._on_clamp),
                *self._follow(),
                self.bus.subscribe_stereo(self._on_pair),
                self.bus.declare_alive(LIVELINESS),
            ],
            undeclare=self.bus.undeclare,
        )

    def _on_clamp(self, st: ClampStatus) -> None:
        self._jaw_gap_m = st.gap_m
        pipeline = self.pipeline
        if pipeline is not None:
            pipeline.set_jaw_gap(st.gap_m)

    def close(self) -> None:
        self._worker.close(timeout_s=5.0)
        self._stop_following()
        if self.pipeline is not None:
            self.pipeline.close()

    def _on_frame(self, pair: StereoPair) -> None:
        try:
            self.process(pair)
        except Exception:
            self.errors += 1
            log.exception("gear pipeline failed on the frame of %.3f s", pair.stamp)

    def process(self, pair: StereoPair) -> GearResult | None:
        """Run one pair and publish its result (also usable without the worker); None when no
        calibration is known yet or the pair is not of its size (counted, see the module doc)."""
        if self._calibrated(pair) is None or self.pipeline is None:
            return None
        try:
            frame = self.pipeline.process(pair.left, pair.right, pair.stamp)
        except CalibrationError as exc:
            self.errors += 1
            if self.errors == 1 or self.errors % 100 == 0:
                log.warning("stereo frame does not match the calibration: %s", exc)
            return None
        res = frame.result
        res.stamp = self.clock.now()
        res.frame_stamp = pair.stamp
        self.bus.publish(GEAR, res)
        self.frames += 1
        self.last = res
        period = 1.0 / self.settings.gear.cloud_rate_hz
        now = res.stamp
        if frame.cloud_m.shape[0] and (
            self._last_cloud is None or now - self._last_cloud >= period or now < self._last_cloud
        ):
            pts = decimate(frame.cloud_m, self.settings.gear.cloud_max_points)
            cloud = PointCloud(stamp=now, points_m=[tuple(map(float, p)) for p in pts])
            self.bus.publish(GEAR_CLOUD, cloud)
            self._last_cloud = now
        return res
