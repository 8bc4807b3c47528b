"""Shared fixtures: real Zenoh sessions on loopback, with a port chosen per test."""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest
from cormorant.bus.session import Bus
from cormorant.config import BusConfig


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listen_config(port: int) -> BusConfig:
    return BusConfig(listen=[f"tcp/127.0.0.1:{port}"])


def connect_config(port: int) -> BusConfig:
    return BusConfig(connect=[f"tcp/127.0.0.1:{port}"])


@pytest.fixture
def zport() -> int:
    return free_port()


@pytest.fixture
def bus_pair(zport: int) -> Iterator[tuple[Bus, Bus]]:
    """Two peers on one loopback link: (listener, connector), dock ``test``."""
    a = Bus(listen_config(zport), dock="test")
    b = Bus(connect_config(zport), dock="test")
    yield a, b
    b.close()
    a.close()


def wait_for(pred: object, timeout: float = 10.0, every: float = 0.02) -> bool:
    """Poll ``pred()`` until it is true or ``timeout`` seconds pass; the last answer."""
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():  # type: ignore[operator]
            return True
        time.sleep(every)
    return bool(pred())  # type: ignore[operator]


class Demo:
    """A ``cormorant demo`` station in a subprocess (one process per node), on ports of its own."""

    def __init__(
        self, tmp: object, args: list[str] | None = None, env: dict[str, str] | None = None
    ) -> None:
        import os
        import subprocess
        import sys
        from pathlib import Path

        self.tmp = Path(str(tmp))
        self.zport, self.hport = free_port(), free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.zport}"
        self.url = f"http://127.0.0.1:{self.hport}"
        e = dict(os.environ)
        e.pop("CORMORANT_OPERATOR_TOKEN", None)
        e.update(
            CORMORANT_RECORD__DIRECTORY=str(self.tmp / "trials"),
            CORMORANT_DASHBOARD__VISER_PORT=str(free_port()),
        )
        e.update(env or {})
        self.out = self.tmp / "demo.out"
        argv = ["demo", "--port", str(self.hport), "--endpoint", self.endpoint, *(args or [])]
        with self.out.open("w") as fh:
            self.proc = subprocess.Popen(
                [sys.executable, "-c", "from cormorant.cli import main; main()", *argv],
                stdout=fh,
                stderr=subprocess.STDOUT,
                env=e,
                cwd=self.tmp,
            )

    def text(self) -> str:
        return self.out.read_text()

    def wait_up(self, timeout: float = 120.0) -> None:
        """Until the banner says every node is up (the supervisor prints it then)."""
        ok = wait_for(lambda: "Ctrl-C" in self.text() or self.proc.poll() is not None, timeout)
        assert ok and self.proc.poll() is None, self.text()[-5000:]

    def stop(self, timeout: float = 60.0) -> int:
        import signal
        import subprocess

        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            raise AssertionError("demo did not stop on SIGINT\n" + self.text()[-5000:]) from None
