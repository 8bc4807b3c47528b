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
