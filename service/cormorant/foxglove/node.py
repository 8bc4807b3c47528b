"""The live Foxglove node: a trial's channels over the Foxglove WebSocket protocol, as they happen.

``FoxgloveNode(bus, settings, clock)`` listens on the bus like the recorder (the same
:class:`cormorant.record.tap.BusTap`, so a Zenoh callback never waits for it), turns each sample
into the very channels a trial file holds (:class:`cormorant.record.channels.Translator`: the
``cormorant.*`` JSON, the images, the ``foxglove.*`` channels) and logs them to a foxglove-sdk
WebSocket server bound to 127.0.0.1:``foxglove.port``. Foxglove (or Lichtblick) connects to it
with "Open connection -> Foxglove WebSocket". Viewers elsewhere go through the dashboard, which
proxies ``/foxglove`` under the viewer's session (:mod:`cormorant.dashboard.proxy`), since a
browser cannot set headers on a WebSocket. Off by default (``foxglove.enabled``); run it alone
with ``cormorant foxglove``.

Calibration and the rig's frames are repeated every ``foxglove.calibration_period_s`` so a viewer
that connects in the middle of a trial gets them. Non-blocking ``start()``, idempotent ``close()``.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

import foxglove

from cormorant.bus.session import Bus
from cormorant.clock import Clock
from cormorant.config import Settings
from cormorant.foxglove.view import FoxgloveView
from cormorant.record.channels import Record, Translator, split_key, to_ns
from cormorant.record.tap import BusTap, Item
from cormorant.rig import RigCalibration

log = logging.getLogger("cormorant.foxglove")
QUEUE_BYTES = 64 * 1024 * 1024


class FoxgloveNode:
    def __init__(self, bus: Bus, settings: Settings, clock: Clock) -> None:
        self.bus = bus
        self.settings = settings
        self.cfg = settings.foxglove
        self.clock = clock
        self.dock = bus.keys.dock
        profile = settings.sim.profile
        # the camera driver's calibration, repeated with the rig's frames every period
        self.rig = RigCalibration(bus)
        cal, source = self.rig.current()
        view = FoxgloveView(settings, cal, profile, self.cfg.image_rate_hz, source)
        self.translator = Translator(settings.record.jpeg_quality, view)
        self.context = foxglove.Context()
        self.server: Any = None
        self.port: int | None = None
        self._channels: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._next_rig = 0.0
        self.sent = 0
        self.tap = BusTap(
            bus,
            bus.keys.all,
            clock,
            self._handle,
            self._tick,
            image_rate_hz=self.cfg.image_rate_hz,
            queue_bytes=QUEUE_BYTES,
            name="foxglove",
        )
        self._closed = False

    def start(self) -> None:
        self.server = foxglove.start_server(
            name=f"Cormorant {self.dock}",
            host="127.0.0.1",
            port=self.cfg.port,
            context=self.context,
        )
        self.port = int(self.server.port)
        with self._lock:
            self._log(self.translator.begin(self.dock, self.clock.now()))
        self.tap.start()
        self.rig.start()
        log.info("foxglove WebSocket on 127.0.0.1:%d", self.port)

    # -- writer thread ----------------------------------------------------------------------
    def _channel(self, rec: Record) -> Any:
        ch = self._channels.get(rec.topic)
        if ch is None:
            schema = None
            if rec.schema is not None:
                schema = foxglove.Schema(
                    name=rec.schema.name, encoding=rec.schema.encoding, data=rec.schema.data
                )
            ch = self._channels[rec.topic] = foxglove.Channel(
                rec.topic, schema=schema, message_encoding=rec.encoding, context=self.context
            )
        return ch

    def _log(self, records: list[Record]) -> None:
        for rec in records:
            try:
                self._channel(rec).log(rec.data, log_time=rec.log_ns)
                self.sent += 1
            except Exception as exc:  # a channel the SDK refuses: skip it, keep the rest
                log.debug("foxglove: %s not sent: %s", rec.topic, exc)

    def _handle(self, batch: list[Item]) -> None:
        with self._lock:
            for it in batch:
                if it.driver is not None:
                    parsed = split_key(it.key)
                    dock = parsed[0] if parsed else self.dock
                    self._log([self.translator.alive(dock, it.driver, it.alive, it.t)])
                else:
                    self._log(self.translator.sample(it.key, it.payload, it.t))

    def _tick(self) -> None:
        now = self.clock.now()
        if now < self._next_rig:
            return
        self._next_rig = now + self.cfg.calibration_period_s
        view = self.translator.view
        if view is None:
            return
        with self._lock:
            cal, source = self.rig.current()
            out = view.set_calibration(cal, now, source)
            self._log(self.translator.derived(self.dock, out, to_ns(now)))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.rig.close()
        self.tap.stop()
        if self.server is not None:
            try:
                self.server.stop()
            except Exception:
                pass
            self.server = None
