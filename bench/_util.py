"""Small helpers the benchmarks share (not a benchmark: ``python -m bench`` skips ``_`` modules)."""

from __future__ import annotations

import socket


def free_port() -> int:
    """A TCP port on loopback that is free now (for a benchmark's own Zenoh or HTTP server)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pct(xs: list[float], q: float) -> float:
    """The nearest-rank ``q`` quantile (0..1) of ``xs``: a value that was measured."""
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]
