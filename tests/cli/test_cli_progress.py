"""Progress bars of ``sim --until-done``, ``replay``, ``export`` and ``python -m bench``
(:mod:`cormorant.cli.progress`): each command runs as a subprocess, once with its output piped
(no bar: the output is what a program reads, parsed here) and once on a pseudo-terminal
(``os.openpty``: the bar is drawn). No timing is asserted: a bar is drawn when the command
starts and when it ends, however fast it runs."""

from __future__ import annotations

import fcntl
import json
import os
import re
import select
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import pytest
from cormorant.bus.session import Bus

from tests.conftest import free_port, listen_config, write_trial

ROOT = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-c", "from cormorant.cli import main; main()"]
BAR = "━"  # rich's bar, on a UTF-8 terminal
HIDE_CURSOR = "\x1b[?25l"  # what rich's live display sends first
#: a short trial: nothing lands, the world runs three seconds
SHORT = """\
name: progress-short
profile: uaav
description: three seconds of an empty platform
duration_s: 3
uaav:
  object: none
"""


def _env(extra: dict[str, str] | None = None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CORMORANT_")}
    for k in ("FORCE_COLOR", "NO_COLOR", "TTY_COMPATIBLE", "TTY_INTERACTIVE", "COLUMNS", "LINES"):
        env.pop(k, None)
    env.update(TERM="xterm-256color", PYTHONIOENCODING="utf-8", **(extra or {}))
    return env


def piped(
    argv: list[str], cwd: Path | None = None, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        argv, capture_output=True, text=True, env=_env(env), cwd=cwd, timeout=600, check=False
    )


def on_a_terminal(
    argv: list[str], cwd: Path | None = None, env: dict[str, str] | None = None
) -> tuple[int, str]:
    """Run ``argv`` with stdout and stderr on a pseudo-terminal of 120x40: (exit code, all it
    wrote there)."""
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
    proc = subprocess.Popen(
        argv, stdin=subprocess.DEVNULL, stdout=slave, stderr=slave, env=_env(env), cwd=cwd
    )
    os.close(slave)
    chunks: list[bytes] = []
    end = time.monotonic() + 600
    try:
        while time.monotonic() < end:
            ready, _, _ = select.select([master], [], [], 1.0)
            if not ready:
                if proc.poll() is not None:
                    break
                continue
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: every writer has closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        code = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    return code, b"".join(chunks).decode("utf-8", "replace")


def last_json(text: str) -> dict:  # type: ignore[type-arg]
    """The last line's JSON, terminal control sequences (the bar's erasure) taken out."""
    line = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", text).strip().splitlines()[-1]
    return json.loads(line)


def assert_plain(text: str) -> None:
    """No bar, no escape sequence."""
    assert BAR not in text and "\x1b" not in text, text[:500]


def assert_drawn(text: str, label: str) -> None:
    assert HIDE_CURSOR in text and BAR in text, text[:2000]
    assert label in text, text[:2000]


def test_sim_until_done(tmp_path: Path) -> None:
    (tmp_path / "progress-short.yaml").write_text(SHORT)
    env = {"CORMORANT_SIM__SCENARIOS_DIR": str(tmp_path)}
    argv = [*CLI, "sim", "--until-done", "--vision", "truth", "--scenario", "progress-short"]
    js = piped([*argv, "--json"], env=env)
    assert js.returncode == 0, js.stderr
    assert_plain(js.stdout + js.stderr)
    d = json.loads(js.stdout)
    assert d["scenario"] == "progress-short" and d["sim_time_s"] == pytest.approx(3.0, abs=0.05)
    plain = piped(argv, env=env)
    assert plain.returncode == 0, plain.stderr
    assert_plain(plain.stdout)
    assert plain.stdout.startswith("uaav progress-short (seed 1, vision truth)"), plain.stdout
    code, tty = on_a_terminal(argv, env=env)
    assert code == 0, tty
    assert_drawn(tty, "uaav progress-short")
    assert "uaav progress-short (seed 1, vision truth)" in tty  # the summary after the bar
    # on a terminal, --json draws nothing either: the JSON is all there is
    code, tty_json = on_a_terminal([*argv, "--json"], env=env)
    assert code == 0 and "\x1b" not in tty_json and BAR not in tty_json, tty_json[:500]
    assert json.loads(tty_json)["scenario"] == "progress-short"


@pytest.fixture
def trial_file(tmp_path: Path) -> Path:
    return write_trial(tmp_path / "t-1.mcap")


def test_export(trial_file: Path, tmp_path: Path) -> None:
    argv = [*CLI, "export", str(trial_file), "--format", "csv"]
    res = piped([*argv, "--out", str(tmp_path / "piped")])
    assert res.returncode == 0, res.stderr
    assert_plain(res.stdout + res.stderr)
    summary = json.loads(res.stdout)
    assert summary["messages"] > 0 and summary["format"] == "csv"
    code, tty = on_a_terminal([*argv, "--out", str(tmp_path / "tty")])
    assert code == 0, tty
    assert_drawn(tty, "t-1.mcap -> csv")
    assert last_json(tty)["messages"] == summary["messages"]
    code, tty_json = on_a_terminal([*argv, "--out", str(tmp_path / "tty-json"), "--json"])
    assert code == 0 and "\x1b" not in tty_json, tty_json[:500]
    assert json.loads(tty_json)["messages"] == summary["messages"]


def test_replay(trial_file: Path) -> None:
    port = free_port()
    bus = Bus(listen_config(port), dock="test")  # a peer for the replay to reach
    try:
        argv = [*CLI, "replay", str(trial_file), "--speed", "0", "-e", f"tcp/127.0.0.1:{port}"]
        res = piped(argv)
        assert res.returncode == 0, res.stderr
        assert_plain(res.stdout)
        summary = json.loads(res.stdout)
        assert summary["published"] > 0
        code, tty = on_a_terminal(argv)
        assert code == 0, tty
        assert_drawn(tty, "t-1.mcap")
        assert last_json(tty)["published"] == summary["published"]
        code, tty_json = on_a_terminal([*argv, "--json"])
        assert code == 0 and BAR not in tty_json, tty_json[:500]
        assert last_json(tty_json)["published"] == summary["published"]
    finally:
        bus.close()


def test_bench() -> None:
    argv = [sys.executable, "-m", "bench", "record_size", "--quick"]
    res = piped(argv, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    assert_plain(res.stdout)
    lines = res.stdout.splitlines()
    assert lines[0] == "== bench record_size" and lines[-1].startswith("== bench record_size: ")
    js = piped([*argv, "--json"], cwd=ROOT)
    assert js.returncode == 0, js.stderr
    assert_plain(js.stdout)
    summary = last_json(js.stdout)
    assert summary["failed"] == 0 and summary["benchmarks"]["record_size"]["ok"] is True
    code, tty = on_a_terminal(argv, cwd=ROOT)
    assert code == 0, tty
    assert_drawn(tty, "bench record_size")
    assert "== bench record_size: " in tty  # the benchmark's own lines, above the bar
