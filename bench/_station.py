"""A ``cormorant demo`` station in a subprocess on ports of its own, for the benchmarks that run
the whole station (``bus_garbage``, ``soak``)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from bench._util import free_port


@dataclass
class DemoStation:
    proc: subprocess.Popen[bytes]
    folder: Path  # its trials/ and its output (demo.out)
    zport: int
    hport: int

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.zport}"

    @property
    def log(self) -> Path:
        return self.folder / "demo.out"

    def text(self) -> str:
        return self.log.read_text()


@contextmanager
def demo_station(folder: Path, args: list[str] | None = None) -> Iterator[DemoStation]:
    """Start ``cormorant demo ARGS``, wait until every node is up (its banner), stop it after."""
    zport, hport = free_port(), free_port()
    env = dict(os.environ)
    env.pop("CORMORANT_OPERATOR_TOKEN", None)
    env.update(
        CORMORANT_RECORD__DIRECTORY=str(folder / "trials"),
        CORMORANT_DASHBOARD__VISER_PORT=str(free_port()),
    )
    argv = [sys.executable, "-c", "from cormorant.cli import main; main()", "demo"]
    argv += ["--port", str(hport), "--endpoint", f"tcp/127.0.0.1:{zport}", *(args or [])]
    with (folder / "demo.out").open("w") as fh:
        proc = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=folder)
    st = DemoStation(proc, folder, zport, hport)
    try:
        end = time.monotonic() + 300
        while "Ctrl-C" not in st.text() and time.monotonic() < end:
            if proc.poll() is not None:
                raise SystemExit("the demo ended before it was up:\n" + st.text()[-3000:])
            time.sleep(1.0)
        yield st
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=90)
            except subprocess.TimeoutExpired:
                proc.kill()
