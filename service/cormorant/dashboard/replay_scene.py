"""The replay's 3D views: each replay session its own viser scene, apart from the live one.

A page that replays a trial names its session (a random id it makes) on every request for a
moment of the trial (``GET /api/trials/{id}/at?session=...``) and shows the 3D view at
``/viser-replay/{session}/``. Each session gets a viser server of its own on loopback (proxied
like the live scene, behind the viewer check), drawn by the same :class:`SceneDrawer` as the live
scene but from the recorded messages at the playhead. So dragging one operator's playhead moves
that operator's view only: never the live scene, never another replay. A server costs about a
twentieth of a second to start and a megabyte or two; at most ``dashboard.replay_sessions`` are
kept, the least recently used closed first.
"""

from __future__ import annotations

import logging
import re
import threading
import time
from collections import OrderedDict
from typing import Any

from cormorant.config import Settings
from cormorant.dashboard.scene import INITIAL_CAMERA, SceneDrawer, start_viser, stop_viser
from cormorant.msgs.types import ClampStatus, GearResult, MarkerResult, PointCloud

log = logging.getLogger("cormorant.dashboard")
SESSION_PATTERN = r"^[A-Za-z0-9-]{8,64}$"
_SESSION_RE = re.compile(SESSION_PATTERN)


class ReplayScene:
    """One replay session's viser server and what it shows."""

    def __init__(self, settings: Settings, camera: dict[str, Any]) -> None:
        self.server = start_viser(0)
        self.port = int(self.server.get_port())
        self.server.initial_camera.position = INITIAL_CAMERA[0]
        self.server.initial_camera.look_at = INITIAL_CAMERA[1]
        self.drawer = SceneDrawer(self.server.scene, settings, camera)
        self.drawer.static()
        self.used = time.monotonic()
        self.shown_t: float | None = None
        self._lock = threading.Lock()

    def show(self, t: float, moment: dict[str, Any]) -> None:
        """Draw the recorded messages of one moment (a stream absent: nothing of it)."""
        with self._lock:
            d = self.drawer
            self.used = time.monotonic()
            self.shown_t = t
            cloud = moment.get("cloud")
            d.cloud(PointCloud.model_validate(cloud) if cloud else None)
            gear = moment.get("gear")
            d.gear(GearResult.model_validate(gear) if gear else None)
            clamp = moment.get("clamp")
            if clamp:
                st = ClampStatus.model_validate(clamp)
                d.jaws(st.gap_m, st.load_n)
            else:
                d.jaws(d.settings.clamp.gap_open_m)
            marker = moment.get("marker")
            d.marker(MarkerResult.model_validate(marker) if marker else None)

    def close(self) -> None:
        stop_viser(self.server)


class ReplayScenes:
    """The open replay sessions, by id (thread-safe)."""

    def __init__(self, settings: Settings, camera: dict[str, Any], size: int) -> None:
        self.settings = settings
        self.camera = camera
        self.size = size
        self._open: OrderedDict[str, ReplayScene] = OrderedDict()
        self._lock = threading.Lock()

    @staticmethod
    def valid(session: str) -> bool:
        return bool(_SESSION_RE.match(session))

    def get(self, session: str) -> ReplayScene:
        """The session's scene, made when it is new (closing the least recently used)."""
        if not self.valid(session):
            raise ValueError(f"not a replay session id: {session!r}")
        with self._lock:
            sc = self._open.get(session)
            if sc is not None:
                self._open.move_to_end(session)
                return sc
            sc = self._open[session] = ReplayScene(self.settings, self.camera)
            closing = []
            while len(self._open) > self.size:
                closing.append(self._open.popitem(last=False)[1])
        for c in closing:
            c.close()
        return sc

    def port_of(self, session: str) -> int:
        return self.get(session).port

    def __len__(self) -> int:
        with self._lock:
            return len(self._open)

    def close(self) -> None:
        with self._lock:
            items, self._open = list(self._open.values()), OrderedDict()
        for sc in items:
            sc.close()
