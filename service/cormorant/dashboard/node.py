"""The dashboard as a bus node: uvicorn serving the door in its own thread, viser on loopback.

``DashboardNode(bus, settings, clock).start()`` returns once the door listens (or raises with a
one-line reason, e.g. the port is taken); ``close()`` stops both servers. No signal handlers, no
logging configuration: the process that hosts the node owns those.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import uvicorn

from cormorant.bus.session import Bus
from cormorant.clock import Clock, WallClock
from cormorant.config import Settings
from cormorant.dashboard.app import create_app
from cormorant.dashboard.hub import Hub
from cormorant.dashboard.trials import TrialSource

log = logging.getLogger("cormorant.dashboard")


class DashboardNode:
    def __init__(
        self,
        bus: Bus,
        settings: Settings,
        clock: Clock,
        trial_index: TrialSource | None = None,
        door_clock: Clock | None = None,
    ) -> None:
        self.bus = bus
        self.settings = settings
        self.clock = clock
        self.door_clock = door_clock or WallClock()
        self.trial_index = trial_index
        self.hub: Hub | None = None
        self.scene: Any = None
        self.app: Any = None
        self._server: uvicorn.Server | None = None
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._token: Any = None
        self.port: int | None = None

    @property
    def url(self) -> str:
        cfg = self.settings.dashboard
        scheme = "https" if cfg.tls_certificate is not None else "http"
        return f"{scheme}://{cfg.host}:{self.port}"

    def start(self, timeout_s: float = 10.0) -> None:
        cfg = self.settings.dashboard
        self.hub = Hub(
            self.bus, self.door_clock, cfg.image_width_px, getattr(self.settings, "control", None)
        )
        self.hub.start()
        viser_port = None
        if cfg.viser_enabled:
            from cormorant.dashboard.scene import Scene

            try:
                self.scene = Scene(self.hub, self.settings, cfg.viser_port)
                viser_port = self.scene.start()
            except Exception as exc:  # the 2D page works without the 3D scene
                log.warning("3D scene not available: %s", exc)
                self.scene = None
        self.app = create_app(
            self.bus,
            self.settings,
            self.clock,
            trial_index=self.trial_index,
            hub=self.hub,
            door_clock=self.door_clock,
            viser_port=viser_port,
        )
        config = uvicorn.Config(
            self.app,
            host=cfg.host,
            port=cfg.port,
            log_config=None,
            access_log=False,
            lifespan="on",
            ws_max_size=1 << 20,
            # per-message deflate of every frame (JPEGs included) costs the process far more CPU
            # than the bytes it saves on a LAN; the frames are compact JSON already
            ws_per_message_deflate=False,
            timeout_graceful_shutdown=2,
            # uvicorn's own TLS (Python's ssl module); None = plain HTTP
            ssl_certfile=None if cfg.tls_certificate is None else str(cfg.tls_certificate),
            ssl_keyfile=None if cfg.tls_private_key is None else str(cfg.tls_private_key),
        )
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._serve, name="dashboard-http", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                why = self._error or "did not start in time"
                self.close()
                raise RuntimeError(f"cannot serve the dashboard on {cfg.host}:{cfg.port}: {why}")
            time.sleep(0.02)
        sock = self._server.servers[0].sockets[0]
        self.port = int(sock.getsockname()[1])
        self._token = self.bus.declare_alive("dashboard")
        log.info("dashboard at %s", self.url)

    def _serve(self) -> None:
        assert self._server is not None
        try:
            self._server.run()
        except SystemExit as exc:  # uvicorn exits when it cannot bind
            self._error = RuntimeError(f"uvicorn exited ({exc.code}); is the port in use?")
        except BaseException as exc:
            self._error = exc

    def close(self) -> None:
        if self._server is not None:
            self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._server = None
        if self.scene is not None:
            self.scene.close()
            self.scene = None
        if self.hub is not None:
            self.hub.close()
            self.hub = None
        token, self._token = self._token, None
        self.bus.undeclare([token])
