"""What the Foxglove channels of one log (or one live session) show, and when.

:class:`FoxgloveView` is fed the bus's JSON messages in arrival order and answers with the
``foxglove.*`` messages due at that moment, each with its topic (under ``cormorant/{dock}/``):

- ``foxglove/camera_left/calibration``, ``foxglove/camera_right/calibration``:
  ``CameraCalibration``, at :meth:`begin` and when the calibration changes;
- ``foxglove/tf``: ``FrameTransforms``: the rig (platform <- camera_left <- camera_right,
  camera_left_rect) at :meth:`begin` and when the calibration changes (Foxglove keeps a frame
  until it is sent again), odom <- vehicle with every nav pose (the nav rate);
- ``foxglove/gear/cloud``: ``PointCloud``, each gear cloud, at most ``rate_hz``;
- ``foxglove/scene``: ``SceneUpdate`` (skids, jaws, marker, envelope), at most ``rate_hz``, when
  what it shows changed;
- ``foxglove/camera_left/annotations``: ``ImageAnnotations`` (RM-GA model, gear fit), likewise;
- ``foxglove/log``: ``Log``, every event as it comes.

``rate_hz`` is the log's image rate (``record.image_rate_hz``, 5 Hz), so the scene and the
overlay move with the images they belong to. "When changed" compares what would be drawn
(millimetres, the jaws' grip, the fit's verdict), so a clamp status at 50 Hz that says the same
thing does not rewrite the scene.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from pydantic import ValidationError

from cormorant import rig
from cormorant.bus.keys import CLAMP_STATUS, EVENT, GEAR, GEAR_CLOUD, MARKER, NAV
from cormorant.camera.calibration import StereoCalibration
from cormorant.charts.profiles import profile_or
from cormorant.config import Settings
from cormorant.foxglove import convert
from cormorant.msgs.types import ClampStatus, Event, GearResult, MarkerResult, NavPose, PointCloud

log = logging.getLogger("cormorant.foxglove")

CALIBRATION_LEFT = "foxglove/camera_left/calibration"
CALIBRATION_RIGHT = "foxglove/camera_right/calibration"
TF = "foxglove/tf"
CLOUD = "foxglove/gear/cloud"
SCENE = "foxglove/scene"
ANNOTATIONS = "foxglove/camera_left/annotations"
LOG = "foxglove/log"
#: every topic suffix a view writes, for readers that skip derived channels (replay)
PREFIX = "foxglove/"

_TYPES: dict[str, type[Any]] = {
    NAV: NavPose,
    GEAR: GearResult,
    GEAR_CLOUD: PointCloud,
    MARKER: MarkerResult,
    CLAMP_STATUS: ClampStatus,
    EVENT: Event,
}
Out = list[tuple[str, Any]]


class FoxgloveView:
    """One log's Foxglove channels (not thread-safe: one writer feeds it)."""

    def __init__(
        self,
        settings: Settings,
        calibration: StereoCalibration,
        profile: str,
        rate_hz: float,
        camera_source: str = "",
    ) -> None:
        self.settings = settings
        self.profile = profile
        declared = profile_or(profile, settings.sim.profile)
        #: the stream of the result its envelope comes from (a profile's ``vision``)
        self.vision = declared.vision
        self.camera_mount = declared.camera_mount
        self.period = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self._set_rig(calibration, camera_source)
        self._marker_model: Any = None
        if self.vision == "marker":
            try:
                from cormorant.camera.marker_model import load_marker_model

                self._marker_model = load_marker_model(settings.marker.model)
            except Exception as exc:  # the scene then shows the marker frame without spheres
                log.warning("marker model %s unavailable: %s", settings.marker.model, exc)
        self.gear: GearResult | None = None
        self.marker: MarkerResult | None = None
        self.clamp: ClampStatus | None = None
        self._cloud: PointCloud | None = None
        self._last: dict[str, float] = {}
        self._drawn: dict[str, Any] = {}
        self.rejected = 0

    # -- what is due ------------------------------------------------------------------------
    def begin(self, t: float) -> Out:
        """What every log starts with: both calibrations, the rig's frames, the scene so far."""
        self._drawn.clear()
        self._last.clear()
        return self._rig_messages(t) + self._due(t, force=True)

    def set_calibration(self, calibration: StereoCalibration, t: float, source: str = "") -> Out:
        """A changed calibration: its messages and the rig's frames, now."""
        self._set_rig(calibration, source)
        return self._rig_messages(t)

    def _set_rig(self, calibration: StereoCalibration, source: str) -> None:
        self._calibration = calibration
        self._camera = rig.camera_model(calibration, source)
        self._rig = convert.camera_transforms(
            calibration, rig.platform_T_camera(calibration, self.camera_mount)
        )

    def _rig_messages(self, t: float) -> Out:
        cals = convert.camera_calibrations(self._calibration, t)
        out: Out = [(CALIBRATION_LEFT, cals["left"]), (CALIBRATION_RIGHT, cals["right"])]
        out.append((TF, convert.frame_transforms(t, self._rig)))
        return out

    def feed(self, suffix: str, obj: Any, t: float) -> Out:
        """The messages due after the bus message ``obj`` (a parsed JSON object) on ``suffix``,
        received at ``t`` seconds."""
        mtype = _TYPES.get(suffix)
        if mtype is None:
            return []
        try:
            msg = mtype.model_validate(obj)
        except ValidationError:
            self.rejected += 1  # already counted and logged by the bus; the raw log keeps it
            return []
        out: Out = []
        if isinstance(msg, NavPose):
            out.append((TF, convert.frame_transforms(msg.stamp, [], msg)))
        elif isinstance(msg, Event):
            out.append((LOG, convert.event_log(msg)))
        elif isinstance(msg, PointCloud):
            self._cloud = msg
        elif isinstance(msg, GearResult):
            self.gear = msg
        elif isinstance(msg, MarkerResult):
            self.marker = msg
        elif isinstance(msg, ClampStatus):
            self.clamp = msg
        out += self._due(t)
        return out

    def _ready(self, name: str, t: float, force: bool) -> bool:
        last = self._last.get(name)
        # 5 % slack, as the image decimator has, so 10 Hz results give a steady 5 Hz
        return force or last is None or t - last >= 0.95 * self.period or t < last

    def _due(self, t: float, force: bool = False) -> Out:
        out: Out = []
        if self._cloud is not None and self._ready(CLOUD, t, force):
            out.append((CLOUD, convert.point_cloud(self._cloud.stamp, self._cloud.points_m)))
            self._cloud = None
            self._last[CLOUD] = t
        for name, sig, make in (
            (SCENE, self._scene_signature, self._scene),
            (ANNOTATIONS, self._overlay_signature, self._annotations),
        ):
            if not self._ready(name, t, force):
                continue
            s = sig()
            if s is None or (s == self._drawn.get(name) and not force):
                continue
            out.append((name, make(t)))
            self._drawn[name] = s
            self._last[name] = t
        return out

    # -- the scene --------------------------------------------------------------------------
    def _scene_signature(self) -> Any:
        g, c, m = self.gear, self.clamp, self.marker
        if g is None and c is None and m is None:
            return None  # nothing to draw yet
        return (
            _gear_sig(g),
            None if c is None else (round(c.gap_m, 3), c.load_n > convert.GRIP_LOAD_N),
            _marker_sig(m),
        )

    def _envelope(self) -> dict[str, Any] | None:
        from cormorant.control.envelope import auv_envelope, uaav_envelope

        if self.vision == "marker":
            return None if self.marker is None else auv_envelope(self.marker, self.settings.control)
        return None if self.gear is None else uaav_envelope(self.gear)

    def _scene(self, t: float) -> Any:
        entities = []
        deleted = []
        for entity_id, make in self._scene_parts():
            e = make(t)
            if e is None:
                deleted.append(entity_id)
            else:
                entities.append(e)
        return convert.scene_update(entities, deleted)

    def _scene_parts(self) -> list[tuple[str, Callable[[float], Any]]]:
        cfg = self.settings
        parts: list[tuple[str, Callable[[float], Any]]] = []
        if self.clamp is not None:
            clamp = self.clamp
            parts.append(("clamp/jaws", lambda t: convert.jaws_entity(t, clamp, cfg.clamp)))
        if self.gear is not None:
            gear = self.gear
            d = cfg.charts.skid_diameter_m
            parts.append(("gear/skids", lambda t: convert.skids_entity(t, gear, d)))
        if self.marker is not None:
            marker, model = self.marker, self._marker_model
            parts.append(("marker", lambda t: convert.marker_entity(t, marker, model)))
        env = self._envelope()
        if env is not None:
            parts.append(
                ("envelope", lambda t: convert.envelope_entity(t, env, cfg.gear, cfg.control))
            )
        return parts

    # -- the overlay ------------------------------------------------------------------------
    def _overlay_signature(self) -> Any:
        if self.gear is None and self.marker is None:
            return None
        m = self.marker
        circles = (
            None if m is None else tuple(tuple(round(v, 1) for v in c) for c in m.projected_left_px)
        )
        return _gear_sig(self.gear), circles, None if m is None else m.detected

    def _annotations(self, t: float) -> Any:
        return convert.image_annotations(t, self._camera, self.marker, self.gear)


def _gear_sig(g: GearResult | None) -> Any:
    if g is None or not g.detected or g.center_m is None:
        return None if g is None else "unseen"
    return (
        tuple(round(v, 3) for v in g.center_m),
        tuple(round(v, 2) for v in (g.direction or ())),
        None if g.spacing_m is None else round(g.spacing_m, 3),
        g.feasible,
        g.points,
    )


def _marker_sig(m: MarkerResult | None) -> Any:
    if m is None or not m.detected or m.position_m is None:
        return None if m is None else "unseen"
    return (
        tuple(round(v, 3) for v in m.position_m),
        tuple(round(v, 2) for v in (m.quaternion_xyzw or ())),
    )
