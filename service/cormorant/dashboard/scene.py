"""The 3D scene (viser): gear cloud, fitted skids, clamp jaws, marker and vehicle frames, camera.

The world of the scene is the platform frame (x along the clamp axis, y along the skids' nominal
direction, z up). The camera node ``/camera`` carries the left camera's optical frame at
``platform_T_camera`` (from the camera driver's calibration, :class:`cormorant.rig.RigCalibration`,
else a default looking up from the platform centre for ``uaav`` or forward for ``auv``), and is
moved when the driver tells another; everything measured in the camera frame hangs under it, so
the scene shows exactly what the pipelines report in their own frames.

viser is bound to 127.0.0.1 and reached only through the door's proxy (:mod:`.proxy`). A thread
redraws at ``scene_hz`` what changed in the hub; it never touches the bus.
"""

from __future__ import annotations

import logging
import math
import threading
from typing import Any

import numpy as np

from cormorant.charts.profiles import profile_of
from cormorant.config import Settings
from cormorant.dashboard.hub import Hub
from cormorant.frames import (
    default_camera_pose,
    jaw_boxes,
    skid_direction_on_platform,
    skid_segments,
)
from cormorant.msgs.types import GearResult, MarkerResult, PointCloud

log = logging.getLogger("cormorant.dashboard")


def wxyz_of(r: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    import viser.transforms as vtf

    q = vtf.SO3.from_matrix(np.asarray(r, dtype=float)).wxyz
    return float(q[0]), float(q[1]), float(q[2]), float(q[3])


class SceneDrawer:
    """Draws the station on one viser scene: the server's (every live viewer) or one client's
    (a replay). Keeps the handles it made, by scene name."""

    def __init__(self, scene: Any, settings: Settings, camera: dict[str, Any]) -> None:
        self.scene = scene
        self.settings = settings
        self.camera = camera
        self.camera_pose = self._camera_pose()
        self._marker: Any = None
        #: what is drawn, by scene name (viser handles)
        self.handles: dict[str, Any] = {}

    def _camera_pose(self) -> np.ndarray:
        ptc = self.camera["platform_T_camera"]
        if ptc is not None:
            return np.asarray(ptc, dtype=float)
        return default_camera_pose(profile_of(self.settings.sim.profile).camera_mount)

    def static(self) -> None:
        sc = self.scene
        sc.set_up_direction("+z")
        self.handles["/platform/grid"] = sc.add_grid(
            "/platform/grid", width=1.0, height=1.0, cell_size=0.05, section_size=0.25
        )
        self.handles["/platform"] = sc.add_frame("/platform", axes_length=0.1, axes_radius=0.004)
        pose = self.camera_pose
        self.handles["/camera"] = sc.add_frame(
            "/camera",
            wxyz=wxyz_of(pose[:3, :3]),
            position=tuple(pose[:3, 3]),
            axes_length=0.06,
            axes_radius=0.003,
        )
        cam = self.camera
        fov = 2.0 * math.atan(cam["height"] / (2.0 * cam["fy"]))
        aspect = cam["width"] / cam["height"]
        self.handles["/camera/frustum"] = sc.add_camera_frustum(
            "/camera/frustum", fov=fov, aspect=aspect, scale=0.05, color=(40, 90, 200)
        )
        self.jaws(self.settings.clamp.gap_open_m)

    def jaws(self, gap_m: float, load_n: float = 0.0) -> None:
        sc = self.scene
        c = self.settings.clamp
        color = (220, 60, 40) if load_n > 0.5 else (120, 120, 130)
        boxes = jaw_boxes(gap_m, c.jaw_thickness_m, 2 * c.l_m, c.jaw_height_m)
        for (centre, size), name in zip(boxes, ("left", "right"), strict=True):
            key = f"/platform/jaw_{name}"
            pos = tuple(float(v) for v in centre)
            h = self.handles.get(key)
            if h is not None:  # move the jaw rather than re-creating it at 50 Hz
                h.position = pos
                h.color = color
                continue
            self.handles[key] = sc.add_box(
                key, color=color, dimensions=tuple(float(v) for v in size), position=pos
            )

    def cloud(self, cloud: PointCloud | None) -> None:
        pts = cloud.points_m if cloud is not None else []
        key = "/camera/gear_cloud"
        if not pts:
            if key in self.handles:
                self.handles[key].visible = False
            return
        self.handles[key] = self.scene.add_point_cloud(
            key,
            points=np.asarray(pts, dtype=np.float32),
            colors=(30, 200, 120),
            point_size=0.004,
        )

    def marker(self, marker: MarkerResult | None) -> None:
        ok = marker is not None and marker.detected and marker.position_m
        if ok and marker is not None and marker.quaternion_xyzw and marker.position_m:
            x, y, z, w = marker.quaternion_xyzw
            self._marker = self.handles["/camera/marker"] = self.scene.add_frame(
                "/camera/marker",
                wxyz=(w, x, y, z),
                position=marker.position_m,
                axes_length=0.08,
                axes_radius=0.004,
            )
        elif self._marker is not None:
            self._marker.visible = False  # not recognised: no frame, rather than a stale one

    def gear(self, gear: GearResult | None) -> None:
        sc = self.scene
        if gear is None or not gear.detected or gear.center_m is None or gear.direction is None:
            for key in ("/platform/skids", "/platform/vehicle", "/camera/skids"):
                if gear is None and key in self.handles:  # a replay before the gear was seen
                    self.handles[key].visible = False
            return
        spacing = gear.spacing_m or 0.0
        if gear.center_platform_m is not None and gear.yaw_platform_rad is not None:
            th = gear.yaw_platform_rad
            c = np.asarray(gear.center_platform_m, dtype=float)
            d = skid_direction_on_platform(th)
            segs = skid_segments(c, d, spacing, np.array([0.0, 0.0, 1.0]))
            self.handles["/platform/skids"] = sc.add_line_segments(
                "/platform/skids", points=segs, colors=(250, 180, 0), thickness=0.006
            )
            self.handles["/platform/vehicle"] = sc.add_frame(
                "/platform/vehicle",
                wxyz=wxyz_of(
                    np.array(
                        [
                            [math.cos(th), -math.sin(th), 0],
                            [math.sin(th), math.cos(th), 0],
                            [0, 0, 1],
                        ]
                    )
                ),
                position=tuple(c),
                axes_length=0.08,
                axes_radius=0.004,
            )
        else:
            c = np.asarray(gear.center_m, dtype=float)
            d = np.asarray(gear.direction, dtype=float)
            segs = skid_segments(c, d, spacing, np.array([0.0, 0.0, 1.0]))
            self.handles["/camera/skids"] = sc.add_line_segments(
                "/camera/skids", points=segs, colors=(250, 180, 0), thickness=0.006
            )


class Scene:
    """Owns the live viser server and keeps it in step with the hub."""

    def __init__(self, hub: Hub, settings: Settings, port: int) -> None:
        self.hub = hub
        self.settings = settings
        self.port = port
        self.server: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._seen: dict[str, int] = {}
        self.camera = hub.rig.camera
        self._camera_version = hub.rig.version
        self.updates = 0
        self.drawer: SceneDrawer | None = None

    @property
    def handles(self) -> dict[str, Any]:
        return {} if self.drawer is None else self.drawer.handles

    @property
    def camera_pose(self) -> np.ndarray:
        assert self.drawer is not None
        return self.drawer.camera_pose

    def start(self) -> int:
        """Start viser on loopback; returns the port it got."""
        self.server = start_viser(self.port)
        self.port = int(self.server.get_port())
        # the platform is ~0.4 m across: start close, looking at the clamping region
        self.server.initial_camera.position = INITIAL_CAMERA[0]
        self.server.initial_camera.look_at = INITIAL_CAMERA[1]
        self.drawer = SceneDrawer(self.server.scene, self.settings, self.camera)
        self.drawer.static()
        self._thread = threading.Thread(target=self._run, name="dashboard-scene", daemon=True)
        self._thread.start()
        return self.port

    def _new(self, name: str) -> Any:
        item = self.hub.latest(name)
        if item is None or self._seen.get(name) == item.seq:
            return None
        self._seen[name] = item.seq
        return item.msg

    def update(self) -> None:
        """Redraw what changed since the last call."""
        d = self.drawer
        assert d is not None
        version = self.hub.rig.version
        if version != self._camera_version:  # the camera's driver told another calibration
            self._camera_version = version
            d.camera_pose = d._camera_pose()
            d.static()
        cloud = self._new("cloud")
        if cloud is not None and cloud.points_m:
            d.cloud(cloud)
        gear = self._new("gear")
        if gear is not None:
            d.gear(gear)
        clamp = self._new("clamp")
        if clamp is not None:
            d.jaws(clamp.gap_m, clamp.load_n)
        marker = self._new("marker")
        if marker is not None:
            d.marker(marker)
        self.updates += 1

    def _run(self) -> None:
        period = 1.0 / self.settings.dashboard.scene_hz
        while not self._stop.wait(period):
            try:
                self.update()
            except Exception:  # a bad value in one message must not end the scene
                log.exception("3D scene update failed")

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        stop_viser(self.server)
        self.server = None


INITIAL_CAMERA = ((0.55, -0.75, 0.55), (0.0, 0.0, 0.03))


def start_viser(port: int) -> Any:
    """A viser server on loopback that cannot be shared around the dashboard."""
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=port, label="Cormorant", verbose=False)
    # viser can open a public share tunnel on a client's request: the scene must stay behind
    # the door, so the button is hidden and the request does nothing
    server.gui.configure_theme(show_share_button=False)
    server.request_share_url = lambda *a, **k: None
    return server


def stop_viser(server: Any) -> None:
    if server is not None:
        try:
            server.stop()
        except Exception:
            pass
