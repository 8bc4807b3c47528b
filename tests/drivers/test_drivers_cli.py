"""``cormorant driver``: a driver process killed is seen gone within 1 s, startup checks are one
line with exit 2, and a driver runs against an emulated device on a pty."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from cormorant.bus.liveliness import AliveWatcher
from cormorant.bus.session import Bus
from cormorant.camera.calibration import StereoCalibration
from cormorant.clock import WallClock
from cormorant.config import Settings
from cormorant.drivers.esp32_emulator import BallScrewModel, Esp32Emulator
from cormorant.drivers.nav import NavEmulator
from cormorant.drivers.serial_line import open_serial
from cormorant.msgs.types import ClampCmd, PressureSample

from tests.conftest import free_port, listen_config, wait_for

CLI = [str(Path(sys.executable).with_name("cormorant"))]


def cli_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CORMORANT_")}
    env.update(extra)
    return env


def run_cli(*args: str, timeout: float = 60.0, **env_extra: str) -> subprocess.CompletedProcess:
    env = cli_env(**env_extra)
    return subprocess.run(
        [*CLI, "driver", *args], capture_output=True, text=True, timeout=timeout, env=env
    )


def test_killed_driver_process_is_seen_gone_within_1s_and_the_watchdog_stops_the_jaws(
    zport: int,
) -> None:
    emu, path = Esp32Emulator.on_pty(BallScrewModel(), WallClock())
    emu.start()
    bus = Bus(listen_config(zport), dock="kill")
    lost: dict[str, float] = {}
    watcher = AliveWatcher(
        bus, on_change=lambda d, alive: lost.setdefault(d, time.monotonic()) if not alive else None
    )
    got: list[PressureSample] = []
    bus.subscribe("sensor/pressure", PressureSample, got.append)
    proc = subprocess.Popen(
        [*CLI, "driver", "esp32", "--hardware", "--port", path, "--dock", "kill"]
        + ["-e", f"tcp/127.0.0.1:{zport}"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        assert wait_for(
            lambda: watcher.is_alive("pressure") and watcher.is_alive("clamp") and len(got) > 50,
            timeout=30,
        ), proc.stderr.read().decode() if proc.poll() is not None else "driver did not come up"
        bus.publish("actuator/clamp/cmd", ClampCmd(stamp=0, action="move", target_gap_m=0.06))
        assert wait_for(lambda: emu.mech.moving, 3)
        killed = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
        assert wait_for(lambda: "pressure" in lost and "clamp" in lost, 5)
        for d in ("pressure", "clamp"):
            assert lost[d] - killed <= 1.0, f"{d} loss seen after {lost[d] - killed:.2f} s"
        assert wait_for(lambda: not emu.mech.moving, 5)  # the firmware's watchdog
        assert emu.mech.fault == "watchdog"
        seqs = [m.seq for m in got]
        assert seqs == sorted(seqs)
    finally:
        proc.kill()
        proc.wait()
        bus.close()
        emu.close()


def _one_line_error(res: subprocess.CompletedProcess, match: str) -> None:
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    lines = [x for x in res.stderr.splitlines() if x.strip()]
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("cormorant: error:") and match in lines[0], lines[0]
    assert "Traceback" not in res.stderr


def _video(path: Path, w: int, h: int) -> None:
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (2 * w, h))
    for _ in range(3):
        vw.write(np.full((h, 2 * w, 3), 90, np.uint8))
    vw.release()


def test_startup_checks_are_one_line_with_exit_2(tmp_path: Path) -> None:
    listen = ["--listen", f"tcp/127.0.0.1:{free_port()}"]
    calib = tmp_path / "calib.yaml"
    StereoCalibration.ideal(640, 480).save(calib)
    video = tmp_path / "sbs.avi"
    _video(video, 64, 48)
    emu, path = Esp32Emulator.on_pty()
    held = open_serial(path, 921600)  # the port is busy while this test holds it
    cases = [
        (
            ["pressure", "--hardware", "--port", "/dev/cormorant-none", *listen],
            "serial port /dev/cormorant-none does not exist",
        ),
        (["clamp", "--hardware", "--port", path, *listen], "is busy"),
        (["stereo", "--hardware", "--camera", "57", *listen], "no stereo calib"),
        (
            ["stereo", "--hardware", "--camera", "57", "--calib", str(calib), *listen],
            "camera 57 is absent",
        ),
        (
            ["stereo", "--hardware", "--camera", str(video), "--calib", "/nonexist.yaml"],
            "calibration file /nonexist.yaml does not exist",
        ),
        (
            ["stereo", "--hardware", "--camera", str(video), "--calib", str(calib), *listen],
            "camera gives 64x48 images but the calibration is for 640x480",
        ),
        (["station", "-e", f"tcp/127.0.0.1:{free_port()}"], "unreachable"),
        (["station", "--scenario", "nope", *listen], "unknown scenario 'nope'"),
        (["station", "--emulate", "gps", *listen], "--emulate 'gps'"),
        (["gripper", *listen], "unknown driver 'gripper'"),
    ]
    try:  # all at once: each is a process start, the machine has two cores for everyone
        procs = [
            subprocess.Popen(
                [*CLI, "driver", *args],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                env=cli_env(),
            )
            for args, _ in cases
        ]
        for proc, (_, match) in zip(procs, cases, strict=True):
            out, err = proc.communicate(timeout=90)
            _one_line_error(
                subprocess.CompletedProcess(proc.args, proc.returncode, out, err), match
            )
    finally:
        held.close()
        emu.close()


def test_stereo_driver_runs_on_a_matching_video(tmp_path: Path) -> None:
    video = tmp_path / "sbs.avi"
    _video(video, 64, 48)
    calib = tmp_path / "calib.yaml"
    StereoCalibration.ideal(64, 48).save(calib)
    res = run_cli(
        "stereo",
        "--hardware",
        "--camera",
        str(video),
        "--calib",
        str(calib),
        "--duration",
        "1",
        "--listen",
        f"tcp/127.0.0.1:{free_port()}",
    )
    assert res.returncode == 0, res.stderr
    stats = json.loads(res.stdout.strip().splitlines()[-1])
    assert stats["stereo"]["published"] == 3  # the whole file, then the end of the stream


def test_nav_driver_against_the_emulator() -> None:
    emu, path = NavEmulator.on_pty(rate_hz=20.0)
    emu.start()
    try:
        res = run_cli(
            "nav",
            "--hardware",
            "--port",
            path,
            "--duration",
            "1.5",
            "--listen",
            f"tcp/127.0.0.1:{free_port()}",
        )
    finally:
        emu.close()
    assert res.returncode == 0, res.stderr
    stats = json.loads(res.stdout.strip().splitlines()[-1])
    assert stats["nav"]["published"] >= 15 and stats["nav"]["errors"] == 0


@pytest.mark.parametrize("name", ["pressure"])
def test_sim_twin_driver_runs(name: str) -> None:
    res = run_cli(
        name,
        "--sim",
        "--scenario",
        "uaav-nominal",
        "--duration",
        "1.5",
        "--listen",
        f"tcp/127.0.0.1:{free_port()}",
    )
    assert res.returncode == 0, res.stderr
    stats = json.loads(res.stdout.strip().splitlines()[-1])
    assert set(stats) == {name, "sim"} and stats[name]["published"] >= 150
    assert stats["sim"]["truth"] >= 30 and stats["sim"]["scenario"] == "uaav-nominal"


def test_settings_defaults_are_documented() -> None:
    d = Settings().drivers
    assert d.pressure_rate_hz >= 100 and d.nav_rate_hz >= 10 and d.clamp_status_rate_hz >= 20
    assert d.truth_rate_hz >= 30 and d.station_dt_s <= 0.005 and d.serial_baud == 921600


def test_station_serves_an_emulated_esp32_to_the_real_driver() -> None:
    """`driver station --emulate esp32`: the world behind a pty; `driver esp32 --hardware`
    reads its pressure and drives its clamp like the real board."""
    port = free_port()
    station = subprocess.Popen(
        [*CLI, "driver", "station", "--emulate", "esp32", "--listen", f"tcp/127.0.0.1:{port}"]
        + ["--duration", "20"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=cli_env(CORMORANT_DRIVERS__STEREO_RATE_HZ="5"),  # rendering is not under test
    )
    try:
        path = None
        end = time.monotonic() + 20
        while path is None and time.monotonic() < end:
            line = station.stdout.readline()  # type: ignore[union-attr]
            if not line:
                break
            if line.startswith("esp32 emulated on "):
                path = line.split(" on ", 1)[1].strip()
        assert path, station.stderr.read() if station.poll() is not None else "no pty printed"
        res = run_cli(
            "esp32",
            "--hardware",
            "--port",
            path,
            "--duration",
            "2",
            "-e",
            f"tcp/127.0.0.1:{port}",
            # two processes sharing a loaded machine: the one-ESP32 timing is not under test
            CORMORANT_DRIVERS__COMM_TIMEOUT_S="2.0",
        )
        assert res.returncode == 0, res.stderr
        stats = json.loads(res.stdout.strip().splitlines()[-1])
        assert stats["pressure"]["published"] >= 100, stats  # 2 s; rates: station tests
        assert stats["pressure"]["errors"] == 0, stats
        assert stats["clamp"]["published"] >= 40 and stats["clamp"]["errors"] == 0
    finally:
        station.send_signal(signal.SIGTERM)
        out, _ = station.communicate(timeout=10)
    assert station.returncode == 0
    sim = json.loads(out.strip().splitlines()[-1])
    assert "pressure" not in sim and "clamp" not in sim and "stereo" in sim
