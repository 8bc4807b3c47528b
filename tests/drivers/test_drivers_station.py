"""Device nodes and the simulated station on a real Zenoh bus: rates on a virtual clock, scenario
faults, commands through the bus, device failure and recovery, restart."""

from __future__ import annotations

import os
import threading
import time
from collections import Counter

import numpy as np
import pytest
from cormorant.bus.liveliness import AliveWatcher
from cormorant.bus.session import Bus
from cormorant.clock import VirtualClock, WallClock
from cormorant.config import Settings
from cormorant.drivers.clamp import Esp32Clamp
from cormorant.drivers.esp32_emulator import BallScrewModel, Esp32Emulator
from cormorant.drivers.node import ClampNode, PressureNode
from cormorant.drivers.pressure import Esp32PressureArray
from cormorant.drivers.station import DEVICES, SimStation
from cormorant.msgs.stereo import decode_stereo
from cormorant.msgs.types import ClampCmd, ClampStatus, Event, PressureSample, SimTruth

from tests.conftest import connect_config, listen_config, until_routed, wait_for


class Tap:
    """Counts and keeps every sample of a dock, by key suffix."""

    def __init__(self, bus: Bus) -> None:
        self.counts: Counter[str] = Counter()
        self.last: dict[str, bytes] = {}
        self.lock = threading.Lock()
        self.prefix = bus.keys.prefix + "/"
        bus.subscribe_raw(bus.keys.all, self._on)

    def _on(self, key: str, payload: bytes) -> None:
        suffix = key[len(self.prefix) :]
        with self.lock:
            self.counts[suffix] += 1
            self.last[suffix] = payload

    def snapshot(self) -> Counter[str]:
        with self.lock:
            return Counter(self.counts)


@pytest.fixture
def buses(zport: int):
    a = Bus(listen_config(zport), dock="st")
    b = Bus(connect_config(zport), dock="st")
    yield a, b
    b.close()
    a.close()


def _settle(tap: Tap, key: str, expect: int, timeout: float = 3.0) -> None:
    wait_for(lambda: tap.snapshot()[key] >= expect, timeout)
    time.sleep(0.2)


def test_station_on_a_virtual_clock_publishes_every_key_at_its_rate(buses) -> None:
    a, b = buses
    tap = Tap(b)
    until_routed(a, "sensor/pressure")
    watcher = AliveWatcher(b)
    s = Settings()
    s.sim.scenario = "uaav-nominal"
    clock = VirtualClock(1000.0)
    station = SimStation(a, s, clock)
    try:
        station.start()
        assert wait_for(lambda: all(watcher.is_alive(d) for d in (*DEVICES, "sim")), 3)
        seconds = 2.0
        station.run_for(seconds)
        assert clock.now() == pytest.approx(1002.0)
        _settle(tap, "sensor/pressure", 400)
        n = tap.snapshot()
        d = s.drivers
        # the first instant publishes too, hence the +1
        assert n["sensor/stereo"] == pytest.approx(d.stereo_rate_hz * seconds + 1, abs=1)
        assert n["sensor/pressure"] == pytest.approx(d.pressure_rate_hz * seconds + 1, abs=1)
        assert n["sensor/nav"] == pytest.approx(d.nav_rate_hz * seconds + 1, abs=1)
        assert n["actuator/clamp/status"] >= d.clamp_status_rate_hz * seconds
        assert n["sim/truth"] == pytest.approx(d.truth_rate_hz * seconds, abs=1)
        pair = decode_stereo(tap.last["sensor/stereo"])
        assert pair.size == station.world.calibration.size
        assert 1000.0 <= pair.stamp <= 1002.0
        sample = PressureSample.model_validate_json(tap.last["sensor/pressure"])
        assert sample.stamp == pytest.approx(1002.0, abs=0.006)
        truth = SimTruth.model_validate_json(tap.last["sim/truth"])
        assert truth.scenario == "uaav-nominal" and truth.stamp <= 1002.0
    finally:
        station.close()
    assert wait_for(lambda: not any(watcher.is_alive(d) for d in (*DEVICES, "sim")), 3)


def test_scenario_fault_stops_the_camera_twin_and_drops_its_token(buses) -> None:
    a, b = buses
    tap = Tap(b)
    until_routed(a, "sensor/pressure")
    lost: list[str] = []
    watcher = AliveWatcher(b, on_change=lambda d, alive: (not alive) and lost.append(d))
    s = Settings()
    s.sim.scenario = "uaav-camera-loss"  # faults: stereo stop at t = 6 s
    s.drivers.stereo_rate_hz = 4.0  # rendering is the slow part; the rate is what we count
    clock = VirtualClock(0.0)
    station = SimStation(a, s, clock, devices=("stereo", "pressure"))
    try:
        station.start()
        assert wait_for(lambda: watcher.is_alive("stereo") and watcher.is_alive("pressure"), 3)
        station.run_for(5.9)
        _settle(tap, "sensor/pressure", 1180)
        before = tap.snapshot()
        assert before["sensor/stereo"] == pytest.approx(4 * 5.9 + 1, abs=1)
        assert not lost
        station.run_for(1.0)
        assert wait_for(lambda: "stereo" in lost, 2)
        _settle(tap, "sensor/pressure", before["sensor/pressure"] + 200)
        after = tap.snapshot()
        assert after["sensor/stereo"] <= before["sensor/stereo"] + 1  # the one at t = 6.0 at most
        assert after["sensor/pressure"] >= before["sensor/pressure"] + 199  # the others go on
        assert watcher.is_alive("pressure") and "pressure" not in lost
        assert station.faults_applied and station.faults_applied[0]["kind"] == "stop"
        assert "actuator/clamp/status" not in after  # not simulated here: a real one may run
        # a new trial: the twin is back, the fault is armed again
        station.restart("uaav-camera-loss", seed=2)
        assert wait_for(lambda: watcher.is_alive("stereo"), 2)
        n0 = tap.snapshot()["sensor/stereo"]
        station.run_for(1.0)
        assert wait_for(lambda: tap.snapshot()["sensor/stereo"] >= n0 + 3, 2)
        assert station.world.t == pytest.approx(1.0, abs=0.01)
    finally:
        station.close()


def test_freeze_and_stall_faults(buses) -> None:
    a, b = buses
    got: list[ClampStatus] = []
    events: list[Event] = []
    samples: list[PressureSample] = []
    b.subscribe("actuator/clamp/status", ClampStatus, got.append)
    b.subscribe("event", Event, events.append)
    b.subscribe("sensor/pressure", PressureSample, samples.append)
    until_routed(a, "actuator/clamp/status", "event", "sensor/pressure")
    s = Settings()
    clock = VirtualClock(0.0)
    station = SimStation(a, s, clock, devices=("pressure", "clamp"))
    try:
        station.start()
        station.run_for(0.2)
        assert wait_for(lambda: len(samples) >= 40, 3)  # 5 ms .. 200 ms
        assert len({x.forces_n for x in samples}) > 10  # live noise
        station.apply_fault("pressure", "freeze")
        n = len(samples)
        station.run_for(0.1)
        assert wait_for(lambda: len(samples) >= n + 20, 2)
        later = samples[n:]
        assert len({x.forces_n for x in later}) == 1  # stuck at one reading
        assert [x.stamp for x in later] == sorted(x.stamp for x in later)  # but fresh stamps
        station.apply_fault("clamp", "stall")
        station.run_for(0.2)
        assert wait_for(lambda: bool(got) and got[-1].fault == "stall", 2)
        assert wait_for(lambda: any(e.kind == "sim" and e.name == "fault" for e in events), 2)
    finally:
        station.close()


def test_sim_clamp_over_the_bus_in_real_time(buses) -> None:
    """Threaded mode on the wall clock: a close command on the bus moves the simulated jaws;
    an out-of-range one is refused with an Event that says why."""
    a, b = buses
    got: list[ClampStatus] = []
    events: list[Event] = []
    b.subscribe("actuator/clamp/status", ClampStatus, got.append)
    b.subscribe("event", Event, events.append)
    tap = Tap(b)
    s = Settings()
    station = SimStation(a, s, WallClock(), devices=("pressure", "clamp", "nav"))
    station.start()
    try:
        assert wait_for(lambda: len(got) > 5, 3)
        n0 = tap.snapshot()
        keys = ("sensor/pressure", "actuator/clamp/status", "sensor/nav", "sim/truth")
        # every key flows (the rates are counted on a virtual clock, not on this loaded machine)
        assert wait_for(lambda: all(tap.snapshot()[k] > n0[k] for k in keys), 5)
        assert station.steps > 0 and station.world.t > 0
        gap0 = got[-1].gap_m
        until_routed(b, "actuator/clamp/cmd")
        b.publish("actuator/clamp/cmd", ClampCmd(stamp=0, action="move", target_gap_m=0.2))
        assert wait_for(lambda: got[-1].gap_m < gap0 - 0.01, 3)
        b.publish("actuator/clamp/cmd", ClampCmd(stamp=0, action="move", target_gap_m=0.9))
        assert wait_for(lambda: any(e.kind == "refusal" for e in events), 2)
        ev = next(e for e in events if e.kind == "refusal")
        assert "outside" in ev.reason and ev.source == "driver/clamp"
    finally:
        station.close()


# -- hardware nodes over the emulator --------------------------------------------------------------
@pytest.fixture
def esp32():
    emu, path = Esp32Emulator.on_pty(BallScrewModel(gear_width_m=0.12), WallClock())
    emu.start()
    yield emu, path
    emu.close()


def test_esp32_nodes_on_the_bus_and_recovery_after_silence(buses, esp32) -> None:
    emu, path = esp32
    a, b = buses
    s = Settings()
    s.drivers.retry_backoff_s = 0.2
    s.clamp.close_speed_mps = s.clamp.speed_max_mps = emu.mech.speed_max_mps = 0.3
    clock = WallClock()
    got: list[ClampStatus] = []
    b.subscribe("actuator/clamp/status", ClampStatus, got.append)
    tap = Tap(b)
    changes: list[tuple[str, bool]] = []
    watcher = AliveWatcher(b, on_change=lambda d, alive: changes.append((d, alive)))
    events: list[Event] = []
    b.subscribe("event", Event, events.append)
    pnode = PressureNode(a, s, clock, lambda: Esp32PressureArray(path, s.drivers, clock))
    cnode = ClampNode(a, s, clock, lambda: Esp32Clamp(path, s.drivers, s.clamp, clock))
    pnode.start()
    cnode.start()
    try:
        assert wait_for(lambda: watcher.is_alive("pressure") and watcher.is_alive("clamp"), 3)
        assert wait_for(lambda: tap.snapshot()["sensor/pressure"] > 100, 3)
        until_routed(b, "actuator/clamp/cmd")
        b.publish("actuator/clamp/cmd", ClampCmd(stamp=0, action="close", target_gap_m=0.06))
        assert wait_for(lambda: emu.mech.moving, 2)
        assert wait_for(lambda: bool(got) and got[-1].moving, 2)
        assert wait_for(lambda: not got[-1].moving, 8)
        assert wait_for(lambda: abs(got[-1].load_n - s.clamp.hold_load_n) < 1.0)
        # the ESP32 goes silent: pressure token down, clamp reports comm
        emu.mute = True
        assert wait_for(lambda: not watcher.is_alive("pressure"), 5)
        assert wait_for(lambda: got[-1].fault == "comm", 2)
        emu.mute = False  # back: reopened after the backoff, token again
        assert wait_for(lambda: watcher.is_alive("pressure"), 5)
        assert wait_for(lambda: got[-1].fault is None, 3)
        assert pnode.stats["errors"] >= 1 and pnode.stats["opens"] >= 2
        assert ("pressure", False) in changes
        mine = [e for e in events if e.source == "driver/pressure"]
        assert mine[0].name == "device_error" and "silent" in mine[0].reason
        assert wait_for(lambda: any(e.name == "device_back" for e in events))
    finally:
        cnode.close()
        pnode.close()


def test_thruster_node_zeroes_after_the_command_timeout(buses) -> None:
    from cormorant.drivers.node import ThrusterNode
    from cormorant.drivers.thrusters import ThrusterEmulator
    from cormorant.msgs.types import ThrusterCmd

    a, b = buses
    s = Settings()
    s.drivers.thrusters_timeout_s = 0.2
    emu, path = ThrusterEmulator.on_pty(WallClock(), timeout_s=5.0)  # only the node's timeout
    emu.start()
    clock = WallClock()
    s.drivers.thrusters_port = path
    node = ThrusterNode(a, s, clock)  # the configuration's real device
    node.start()
    try:
        watcher = AliveWatcher(b)
        assert wait_for(lambda: watcher.is_alive("thrusters"), 3)
        until_routed(b, "actuator/thrusters/cmd")
        b.publish("actuator/thrusters/cmd", ThrusterCmd(stamp=0, surge_mps=0.3, yaw_radps=0.1))
        assert wait_for(lambda: emu.current.surge_mps == pytest.approx(0.3), 2)
        assert wait_for(lambda: emu.current.surge_mps == 0.0 and emu.current.mode == 0, 2)
        assert node.timeouts == 1 and not emu.timed_out  # the node zeroed it, not the controller
    finally:
        node.close()
        emu.close()


def test_twin_noise_fault_changes_readings() -> None:
    from cormorant.drivers.station import FaultyDevice
    from cormorant.msgs.types import NavPose

    class Source:
        def read(self) -> NavPose:
            return NavPose(stamp=1.0, position_m=(0.0, 0.0, 0.0), yaw_rad=0.0)

    dev = FaultyDevice(Source(), VirtualClock(5.0))
    assert dev.read().position_m == (0.0, 0.0, 0.0)
    dev.set_mode("noise")
    assert np.linalg.norm(dev.read().position_m) > 0
    dev.set_mode("freeze")
    assert dev.read().stamp == 5.0


def test_real_serial_drivers_against_the_simulated_world(buses) -> None:
    """An emulated ESP32 backed by the station's world: the serial clamp driver moves the
    simulated jaws and the serial pressure driver reads the simulated platform."""
    from cormorant.drivers.esp32_emulator import open_pty

    a, _ = buses
    s = Settings()
    clock = WallClock()
    station = SimStation(a, s, clock, devices=("nav",), loop_trials=False)
    station.start()
    master, slave, path = open_pty()
    emu = Esp32Emulator.for_world(
        master, station.world, clock, s.clamp.gap_open_m, s.clamp.gap_min_m
    ).start()
    clamp = Esp32Clamp(path, s.drivers, s.clamp, clock)
    arr = Esp32PressureArray(path, s.drivers, clock)
    try:
        assert wait_for(lambda: clamp.link.clamp is not None, 2)
        gap0 = clamp.status().gap_m
        assert gap0 == pytest.approx(station.world.clamp_status().gap_m, abs=1e-3)
        clamp.command(ClampCmd(stamp=0, action="move", target_gap_m=0.25))
        assert wait_for(lambda: station.world.clamp_status().gap_m < gap0 - 0.01, 3)
        assert wait_for(lambda: clamp.status().gap_m < gap0 - 0.01)
        time.sleep(0.3)
        samples = arr.read()
        assert len(samples) >= 30
        world_forces = np.asarray(station.world.pressure_forces_n())
        assert np.abs(np.asarray(samples[-1].forces_n) - world_forces).max() < 1.0
    finally:
        arr.close()
        clamp.close()
        emu.close()
        station.close()
        os.close(master)
        os.close(slave)


def test_a_node_without_a_factory_opens_the_configured_device(buses, tmp_path) -> None:
    from cormorant.drivers.base import DeviceError
    from cormorant.drivers.node import StereoNode

    a, _ = buses
    s = Settings()
    with pytest.raises(DeviceError, match="no stereo calibration"):
        StereoNode(a, s, WallClock())
    s.drivers.calibration = tmp_path / "missing.yaml"
    with pytest.raises(DeviceError, match="does not exist"):
        StereoNode(a, s, WallClock())


def test_nav_and_thruster_emulators_backed_by_the_auv_world() -> None:
    """The serial nav and thruster drivers against emulators serving a simulated AUV."""
    from cormorant.drivers.nav import NavEmulator, SerialNav
    from cormorant.drivers.station import LockedWorld
    from cormorant.drivers.thrusters import SerialThrusters, ThrusterEmulator
    from cormorant.msgs.types import NavReset, ThrusterCmd
    from cormorant.sim import make_world

    world = LockedWorld(make_world("auv-iterative", 3))
    clock = WallClock()
    nav_emu, nav_path = NavEmulator.on_pty(clock=clock, world=world, rate_hz=20.0)
    thr_emu, thr_path = ThrusterEmulator.on_pty(clock, world=world, timeout_s=5.0)
    nav_emu.start()
    thr_emu.start()
    nav = SerialNav(nav_path, 115200, clock)
    thr = SerialThrusters(thr_path, 115200, clock)
    try:
        truth = world.nav_pose()
        pose = nav.read()
        assert pose.position_m == pytest.approx(truth.position_m, abs=1e-3)
        nav.reset(NavReset(stamp=0, position_m=(0.5, -0.2, 1.0), yaw_rad=0.1, reason="docked"))
        assert world.nav_pose().resets == 1
        assert world.nav_pose().position_m == pytest.approx((0.5, -0.2, 1.0), abs=1e-6)
        assert wait_for(lambda: nav.read().resets == 1, 3)
        thr.command(ThrusterCmd(stamp=0, surge_mps=0.1, mode=32))
        assert wait_for(lambda: world.world.cmd.surge_mps == pytest.approx(0.1), 3)
        assert world.world.cmd.mode == 32
    finally:
        nav.close()
        thr.close()
        nav_emu.close()
        thr_emu.close()


def test_twins_implement_the_device_interfaces() -> None:
    from cormorant.drivers.base import (
        ClampActuator,
        NavSensor,
        PressureArray,
        StereoCamera,
        ThrusterSet,
    )
    from cormorant.drivers.camera import SimStereoCamera
    from cormorant.drivers.clamp import ClampRefused, SimClamp
    from cormorant.drivers.nav import SimNav
    from cormorant.drivers.pressure import SimPressureArray
    from cormorant.drivers.thrusters import SimThrusters
    from cormorant.sim import make_world

    world = make_world("uaav-nominal", 1)
    clock = VirtualClock(50.0)
    cam, clamp, nav = SimStereoCamera(world, clock), SimClamp(world), SimNav(world, clock)
    arr, thr = SimPressureArray(world, 200.0, clock), SimThrusters(world)
    for dev, proto in (
        (cam, StereoCamera),
        (arr, PressureArray),
        (clamp, ClampActuator),
        (nav, NavSensor),
        (thr, ThrusterSet),
    ):
        assert isinstance(dev, proto)
    pair = cam.read()
    assert pair is not None and pair.stamp == 50.0 and pair.size == world.calibration.size
    assert len(arr.read()) == 1
    clock.advance(0.1)
    assert len(arr.read()) == 20  # 200 Hz of the clock's time, standalone
    with pytest.raises(ClampRefused):
        clamp.command(ClampCmd(stamp=0, action="move", target_gap_m=1.0))
    clamp.command(ClampCmd(stamp=0, action="move", target_gap_m=0.2))
    for _ in range(100):
        world.step(0.005)
    assert clamp.status().gap_m < 0.36 and nav.read().stamp == pytest.approx(50.1)
