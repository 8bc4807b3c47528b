"""A serial line that speaks sentences (:mod:`cormorant.drivers.lineproto`), host side.

Opens the port with pyserial — exclusively, so a second process gets "busy" instead of
interleaved bytes — and reads it in a thread that hands every valid sentence to a callback. A read
error (cable pulled, device reset) is kept in :attr:`SerialLine.error` and ends the thread; the
owner turns it into a :class:`~cormorant.drivers.base.DeviceError` and reopens.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable

import serial

from cormorant.drivers.base import DeviceError
from cormorant.drivers.lineproto import LineParser, Sentence

log = logging.getLogger("cormorant.drivers")


def open_serial(port: str, baud: int, timeout_s: float = 0.05) -> serial.SerialBase:
    """Open ``port`` (a device path or a pyserial URL) or raise DeviceError with one line."""
    is_url = "://" in port
    if not is_url and not os.path.exists(port):
        raise DeviceError(f"serial port {port} does not exist")
    try:
        if is_url:
            return serial.serial_for_url(port, baudrate=baud, timeout=timeout_s)
        return serial.Serial(port, baudrate=baud, timeout=timeout_s, exclusive=True)
    except serial.SerialException as exc:
        text = str(exc)
        if "exclusively lock" in text or "Resource temporarily unavailable" in text:
            raise DeviceError(f"serial port {port} is busy (opened by another process)") from exc
        if "Permission denied" in text:
            raise DeviceError(f"serial port {port}: permission denied (dialout group?)") from exc
        first = text.splitlines()[0] if text else type(exc).__name__
        raise DeviceError(f"serial port {port} cannot be opened: {first}") from exc
    except (OSError, ValueError) as exc:
        raise DeviceError(f"serial port {port} cannot be opened: {exc}") from exc


class SerialLine:
    """One open port, a reader thread, and a locked writer."""

    def __init__(
        self,
        port: str,
        baud: int,
        on_sentence: Callable[[Sentence], None],
        name: str = "serial",
    ) -> None:
        self.port = port
        self.name = name
        self.parser = LineParser()
        self._ser = open_serial(port, baud)
        try:  # what the device sent before we listened is stale: its stamps would be wrong
            self._ser.reset_input_buffer()
        except (serial.SerialException, OSError, AttributeError):
            pass
        self._on_sentence = on_sentence
        self._wlock = threading.Lock()
        self._stop = threading.Event()
        self.error: str | None = None
        self.last_rx = time.monotonic()
        self.opened_at = self.last_rx
        self.received_any = False
        self._thread = threading.Thread(target=self._run, name=f"{name}-rx", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._ser.read(max(1, self._ser.in_waiting or 1))
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                if not self._stop.is_set():
                    self.error = f"serial port {self.port} read failed: {exc}"
                    log.warning("%s: %s", self.name, self.error)
                return
            if not data:
                continue
            for s in self.parser.feed(data):
                self.last_rx = time.monotonic()
                self.received_any = True
                try:
                    self._on_sentence(s)
                except Exception:  # a handler bug must not kill the reader
                    log.exception("%s: sentence handler failed on %s", self.name, s.type)

    def write(self, line: bytes) -> None:
        """Write one framed line; a write error becomes :attr:`error` and a DeviceError."""
        if self.error:
            raise DeviceError(self.error)
        try:
            with self._wlock:
                self._ser.write(line)
        except (serial.SerialException, OSError) as exc:
            self.error = f"serial port {self.port} write failed: {exc}"
            raise DeviceError(self.error) from exc

    def silent_for(self) -> float:
        """Seconds since the last valid sentence (since opening if none yet)."""
        return time.monotonic() - self.last_rx

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=1.0)
        try:
            self._ser.close()
        except Exception:
            pass
