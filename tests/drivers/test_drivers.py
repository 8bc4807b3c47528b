"""Drivers: the line protocols, the serial drivers against their emulators on a real pty,
clamp interlocks and faults, the watchdog, and the video-file stereo camera."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from cormorant.camera.calibration import StereoCalibration
from cormorant.clock import VirtualClock, WallClock
from cormorant.config import Settings
from cormorant.drivers.base import (
    ClampActuator,
    DeviceError,
    NavSensor,
    PressureArray,
    StereoCamera,
    ThrusterSet,
)
from cormorant.drivers.camera import VideoStereoCamera
from cormorant.drivers.clamp import ClampInterlock, ClampRefused, Esp32Clamp
from cormorant.drivers.esp32 import (
    ClampLine,
    PressureLine,
    TimeMap,
    decode_device,
    encode_clamp,
    encode_pressure,
)
from cormorant.drivers.esp32_emulator import BallScrewModel, Esp32Emulator
from cormorant.drivers.lineproto import (
    MAX_LINE,
    LineParser,
    ProtocolError,
    Sentence,
    encode_sentence,
    parse_line,
)
from cormorant.drivers.nav import DriftingNavModel, NavEmulator, SerialNav
from cormorant.drivers.node import Rate
from cormorant.drivers.pressure import Esp32PressureArray
from cormorant.drivers.serial_line import open_serial
from cormorant.drivers.thrusters import SerialThrusters, ThrusterEmulator
from cormorant.msgs.types import ClampCmd, NavReset, ThrusterCmd
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import wait_for

# -- framing ---------------------------------------------------------------------------------------
field_text = st.text(
    alphabet=st.characters(min_codepoint=0x20, max_codepoint=0x7E, blacklist_characters=",*$"),
    max_size=12,
)


@given(st.from_regex(r"[A-Z]{1,5}", fullmatch=True), st.lists(field_text, max_size=8))
def test_sentence_round_trip(type_: str, fields: list[str]) -> None:
    line = encode_sentence(type_, *fields)
    assert line.endswith(b"\n") and len(line) <= MAX_LINE
    assert parse_line(line) == Sentence(type_, tuple(fields))
    assert parse_line(line.replace(b"\n", b"\r\n")) == Sentence(type_, tuple(fields))


@given(st.binary(max_size=400))
def test_parser_never_raises_and_counts(data: bytes) -> None:
    p = LineParser()
    out = p.feed(data)
    assert all(isinstance(s, Sentence) for s in out)
    lines = data.count(b"\n")
    assert p.accepted + p.rejected_total <= lines + 1


@given(st.lists(st.integers(1, 7), min_size=1, max_size=30))
def test_parser_reassembles_any_chunking(cuts: list[int]) -> None:
    stream = b"".join(encode_sentence("P", i, 7, "1.5", "2", "3", "4") for i in range(20))
    p, out, pos = LineParser(), [], 0
    for c in cuts * 40:
        out += p.feed(stream[pos : pos + c])
        pos += c
    out += p.feed(stream[pos:])
    assert [s.fields[0] for s in out] == [str(i) for i in range(20)]
    assert p.rejected_total == 0


def test_rejections_have_reasons() -> None:
    good = encode_sentence("P", 1, 2, "0.1", "0.2", "0.3", "0.4")
    bad_cs = good[:-3] + (b"00" if good[-3:-1] != b"00" else b"01") + b"\n"
    p = LineParser()
    p.feed(bad_cs + b"P,1,2*33\n" + b"$P,1,2\n" + b"$" + b"A" * 300 + b"\n" + b"$P,\x01*01\n")
    assert p.rejected == {
        "bad_checksum": 1,
        "no_start": 1,
        "no_checksum": 1,
        "too_long": 1,
        "not_ascii": 1,
    }
    assert p.feed(good) and p.accepted == 1
    with pytest.raises(ProtocolError):
        encode_sentence("M", "a,b")


def test_esp32_sentences_round_trip_and_bad_fields() -> None:
    pl = PressureLine(2**32 - 1, 123456, (1.25, -0.5, 3.0, 0.001))
    assert decode_device(parse_line(encode_pressure(pl))) == pl  # type: ignore[arg-type]
    cl = ClampLine(5, 10, 123.45, None, -40.0, 19.5, 0b1001, "stall")
    assert decode_device(parse_line(encode_clamp(cl))) == cl  # type: ignore[arg-type]
    assert decode_device(Sentence("P", ("1", "2", "x", "0", "0", "0"))) == "bad_fields"
    assert decode_device(Sentence("P", ("1", "2", "nan", "0", "0", "0"))) == "bad_fields"
    assert decode_device(Sentence("P", ("-1", "2", "0", "0", "0", "0"))) == "bad_fields"
    assert decode_device(Sentence("Q", ())) == "unknown_type"


def test_time_map_follows_the_least_delayed_sample() -> None:
    tm = TimeMap()
    assert tm.stamp(1000, 100.010) == pytest.approx(100.010)
    assert tm.stamp(1005, 100.013) == pytest.approx(100.013)  # less delay: new offset
    assert tm.stamp(1010, 100.030) == pytest.approx(100.018, abs=1e-5)  # late: device time
    assert tm.stamp(1015, 101.0) == pytest.approx(100.023, abs=1e-5)  # 1 s late: still
    assert tm.stamp(0, 200.0) == pytest.approx(200.0)  # device restarted
    assert tm.stamp(5, 300.0) == pytest.approx(300.0)  # host clock stepped


def test_rate_is_exact_and_skips_when_behind() -> None:
    r = Rate(50.0)
    ticks = sum(r.due(k * 0.001) for k in range(10000))  # 10 s at 1 kHz
    assert ticks == 500
    r2 = Rate(10.0)
    assert r2.due(0.0) and not r2.due(0.05) and r2.due(0.1)
    assert r2.due(5.0) and not r2.due(5.01)  # 5 s late: one tick, not 49
    r3 = Rate(10.0)
    assert r3.due(0.0) and r3.due(0.25)  # 0.15 s late (jitter): catch up, one a poll
    assert r3.due(0.26) and not r3.due(0.27) and r3.due(0.3)  # back on 0.1 s instants


# -- ESP32 against its emulator on a pty -----------------------------------------------------------
@pytest.fixture
def esp32():
    """An emulated ESP32 on a fresh pty, a gear of 100 mm between the jaws."""
    mech = BallScrewModel(gear_width_m=0.10, stiffness_n_per_m=4000.0)
    emu, path = Esp32Emulator.on_pty(mech, WallClock())
    emu.start()
    yield emu, path
    emu.close()


def test_pressure_array_streams_at_200hz_and_counts_drops(esp32) -> None:
    emu, path = esp32
    s = Settings()
    emu.load_n = (2.0, 2.5, 3.0, 3.5)
    arr = Esp32PressureArray(path, s.drivers, WallClock())
    try:
        assert isinstance(arr, PressureArray)
        got: list = []
        assert wait_for(lambda: not got.extend(arr.read()) and len(got) >= 100, 10)
        seqs = [x.seq for x in got]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))) and arr.dropped == 0
        spacing = np.median(np.diff([x.stamp for x in got]))
        assert spacing == pytest.approx(0.005, abs=0.001)  # the device's 200 Hz, mapped
        assert np.mean([x.forces_n[3] for x in got]) == pytest.approx(3.5, abs=0.05)
        stamps = [x.stamp for x in got]
        assert all(b >= a for a, b in zip(stamps, stamps[1:], strict=False))
        emu.skip_samples = 7
        emu.inject(b"$P,1,2,3*00\nnoise\n$P,1,2,x,1,1,1*")  # bad checksum, no start, bad fields
        emu.inject(b"%02X\n" % 0)
        assert wait_for(lambda: arr.dropped == 7)
        emu.inject(encode_sentence("P", 1, 1, "x", 1, 1, 1))
        assert wait_for(lambda: arr.link.line.parser.rejected_total >= 3)
        assert len(arr.read()) > 0  # still streaming after the noise
    finally:
        arr.close()


def test_pressure_array_raises_when_the_device_goes_silent(esp32) -> None:
    emu, path = esp32
    s = Settings()
    arr = Esp32PressureArray(path, s.drivers, WallClock())
    try:
        assert wait_for(lambda: len(arr.read()) > 0, 5)
        emu.mute = True
        errors: list[str] = []

        def silent() -> bool:
            try:
                arr.read()  # what was still on the way is returned first
            except DeviceError as exc:
                errors.append(str(exc))
                return True
            return False

        assert wait_for(silent, 5)
        assert "silent" in errors[0]
    finally:
        arr.close()


def test_a_second_open_of_the_port_is_busy(esp32) -> None:
    _, path = esp32
    first = open_serial(path, 921600)
    try:
        with pytest.raises(DeviceError, match="busy"):
            open_serial(path, 921600)
    finally:
        first.close()
    with pytest.raises(DeviceError, match="does not exist"):
        open_serial("/dev/cormorant-no-such-port", 921600)


def test_clamp_closes_onto_the_gear_and_holds_at_the_load_limit(esp32) -> None:
    emu, path = esp32
    s = Settings()
    s.clamp.speed_max_mps = 0.2
    emu.mech.speed_max_mps = 0.2
    clamp = Esp32Clamp(path, s.drivers, s.clamp, WallClock())
    try:
        assert isinstance(clamp, ClampActuator)
        assert wait_for(lambda: clamp.link.clamp is not None, 2)
        assert clamp.status().limit_open and clamp.status().fault is None
        clamp.command(ClampCmd(stamp=0, action="close", target_gap_m=0.06, speed_mps=0.2))
        assert wait_for(lambda: clamp.status().moving)
        assert wait_for(lambda: not clamp.status().moving, 5)
        st = clamp.status()
        assert st.fault is None
        assert st.load_n == pytest.approx(s.clamp.hold_load_n, abs=1.0)  # stopped by load
        assert st.gap_m == pytest.approx(0.10 - s.clamp.hold_load_n / 4000.0, abs=1e-3)
        clamp.command(ClampCmd(stamp=0, action="open"))
        assert wait_for(lambda: clamp.status().limit_open, 5)
    finally:
        clamp.close()


def test_clamp_interlocks_refuse_and_cap(esp32) -> None:
    emu, path = esp32
    s = Settings()
    clamp = Esp32Clamp(path, s.drivers, s.clamp, WallClock())
    try:
        for bad in (0.5, 0.01):
            with pytest.raises(ClampRefused, match="outside"):
                clamp.command(ClampCmd(stamp=0, action="move", target_gap_m=bad))
        with pytest.raises(ClampRefused, match="target"):
            clamp.command(ClampCmd(stamp=0, action="move"))
        clamp.command(ClampCmd(stamp=0, action="move", target_gap_m=0.3, speed_mps=5.0))
        assert wait_for(lambda: emu.mech.moving)
        assert emu.mech.rate_mps == pytest.approx(s.clamp.speed_max_mps)  # capped by the driver
        last = [c for c in emu.commands if c.type == "M"][-1]
        assert float(last.fields[2]) == pytest.approx(s.clamp.speed_max_mps * 1000)
        assert float(last.fields[3]) == pytest.approx(s.clamp.max_load_n)
        # the firmware's own interlock answers ERR to an out-of-range target sent around the driver
        ack = clamp.link.request("M", "900.00", "10.00", "5.00")
        assert not ack.ok and "range" in ack.reason
    finally:
        clamp.close()


def test_interlock_defaults() -> None:
    cfg = Settings().clamp
    il = ClampInterlock(cfg)
    c = il.check(ClampCmd(stamp=0, action="close"))
    assert c.target_gap_m == cfg.gap_min_m and c.max_load_n == cfg.hold_load_n
    assert c.speed_mps == cfg.close_speed_mps
    o = il.check(ClampCmd(stamp=0, action="open", speed_mps=1.0))
    assert o.target_gap_m == cfg.gap_open_m and o.speed_mps == cfg.speed_max_mps
    m = il.check(ClampCmd(stamp=0, action="move", target_gap_m=0.2, max_load_n=500))
    assert m.max_load_n == cfg.max_load_n


def test_stall_latches_a_fault_until_open(esp32) -> None:
    emu, path = esp32
    emu.mech.stall_load_n = 12.0  # a jammed screw: stalls below the hold load
    emu.mech.speed_max_mps = 0.3  # a fast screw keeps the test short
    s = Settings()
    s.clamp.speed_max_mps = 0.3
    clamp = Esp32Clamp(path, s.drivers, s.clamp, WallClock())
    try:
        clamp.command(ClampCmd(stamp=0, action="close", target_gap_m=0.06, speed_mps=0.3))
        assert wait_for(lambda: clamp.status().fault == "stall", 6)
        st = clamp.status()
        assert not st.moving and st.load_n == pytest.approx(12.0, abs=0.5)
        assert wait_for(lambda: any(f.kind == "stall" for f in clamp.link.faults))
        with pytest.raises(ClampRefused, match="stall"):
            clamp.command(ClampCmd(stamp=0, action="close", target_gap_m=0.06))
        clamp.command(ClampCmd(stamp=0, action="open", speed_mps=0.3))
        assert wait_for(lambda: clamp.status().limit_open and clamp.status().fault is None, 6)
    finally:
        clamp.close()


def test_driver_guard_stops_on_stall_load_even_if_firmware_does_not() -> None:
    from cormorant.drivers.clamp import FaultGuard
    from cormorant.msgs.types import ClampStatus

    cfg = Settings().clamp
    g = FaultGuard(cfg)
    st, stop = g.observe(ClampStatus(stamp=0, gap_m=0.1, load_n=cfg.stall_load_n, moving=True))
    assert stop and st.fault == "stall"
    st, stop = g.observe(ClampStatus(stamp=0, gap_m=0.1, load_n=1.0))
    assert not stop and st.fault == "stall"  # latched
    st, stop = g.observe(ClampStatus(stamp=0, gap_m=0.2, limit_closed=True))
    assert st.fault == "stall"
    g.acknowledge()
    st, stop = g.observe(ClampStatus(stamp=0, gap_m=0.2, limit_closed=True))
    assert stop and st.fault == "limit"  # the closed switch at 0.2 m: a lost position


def test_watchdog_stops_the_stepper_when_the_host_dies() -> None:
    """The emulated firmware runs on a virtual clock, so the watchdog period is exact."""
    clock = VirtualClock(0.0)
    emu, path = Esp32Emulator.on_pty(BallScrewModel(), clock)
    emu.start()
    s = Settings()
    clamp = Esp32Clamp(path, s.drivers, s.clamp, WallClock())
    try:
        clamp.command(ClampCmd(stamp=0, action="move", target_gap_m=0.12, speed_mps=0.01))
        assert wait_for(lambda: emu.mech.moving, 2)
        for _ in range(10):  # 1 s of firmware time with the host's keep-alives coming in
            clock.advance(0.1)
            assert wait_for(lambda: emu.last_host_rx == clock.now(), 2)
        assert emu.mech.moving and emu.watchdog_trips == 0
        clamp.link.line.close()  # the cable is cut: no more keep-alives, no stop either
        time.sleep(0.3)  # let the last bytes through
        cut = clock.now()
        clock.advance(s.drivers.esp32_watchdog_ms / 1000 - 0.05)
        time.sleep(0.1)
        assert emu.mech.moving, "stopped before the watchdog period"
        clock.advance(0.1)
        assert wait_for(lambda: not emu.mech.moving, 2)
        assert emu.mech.fault == "watchdog" and emu.watchdog_trips == 1
        assert emu.last_host_rx is not None and emu.last_host_rx <= cut
    finally:
        clamp.close()
        emu.close()


def test_closing_the_driver_stops_moving_jaws(esp32) -> None:
    emu, path = esp32
    s = Settings()
    clamp = Esp32Clamp(path, s.drivers, s.clamp, WallClock())
    clamp.command(ClampCmd(stamp=0, action="move", target_gap_m=0.12, speed_mps=0.01))
    assert wait_for(lambda: clamp.status().moving)
    clamp.close()
    assert wait_for(lambda: not emu.mech.moving)
    assert emu.mech.fault is None and emu.watchdog_trips == 0  # a stop, not the watchdog


class _FirstStatusDelayed(Esp32Emulator):
    """An ESP32 that answers commands but whose first status line has not reached the host."""

    status_held = True

    def _send_status(self, now: float) -> None:
        if not self.status_held:
            super()._send_status(now)


def test_a_move_commanded_before_the_first_status_is_not_stopped() -> None:
    """The driver drops what the device sent before it opened the port, so right after opening
    it has no status yet. That is not a lost line: polling the status must not stop the move."""
    emu, path = _FirstStatusDelayed.on_pty(BallScrewModel(), WallClock())
    emu.start()
    s = Settings()
    clamp = Esp32Clamp(path, s.drivers, s.clamp, WallClock())
    try:
        clamp.command(ClampCmd(stamp=0, action="move", target_gap_m=0.12, speed_mps=0.01))
        st = clamp.status()
        assert st.fault == "comm" and not st.moving  # nothing heard yet: unknown, not moving
        assert clamp.link.request("V").ok  # a fence: the emulator has read all that came before
        assert emu.mech.moving and not [c for c in emu.commands if c.type == "S"]
        emu.status_held = False
        assert wait_for(lambda: clamp.status().moving)
    finally:
        clamp.close()
        emu.close()
    assert [c.type for c in emu.commands if c.type == "S"] == ["S"]  # close stopped it


def test_clamp_reports_comm_fault_when_the_line_goes_quiet(esp32) -> None:
    emu, path = esp32
    s = Settings()
    clamp = Esp32Clamp(path, s.drivers, s.clamp, WallClock())
    try:
        assert wait_for(lambda: clamp.link.clamp is not None, 2)
        emu.mute = True
        assert wait_for(lambda: clamp.status().fault == "comm", 2)
        emu.mute = False
        assert wait_for(lambda: clamp.status().fault is None, 2)
    finally:
        clamp.close()


# -- nav and thrusters -----------------------------------------------------------------------------
def test_serial_nav_drifts_and_resets() -> None:
    model = DriftingNavModel(velocity_mps=(0.2, 0.0, 0.0), drift_mps=0.05, seed=3)
    emu, path = NavEmulator.on_pty(model, WallClock(), rate_hz=20.0)
    emu.start()
    nav = SerialNav(path, 115200, WallClock())
    try:
        assert isinstance(nav, NavSensor)
        first = nav.read()
        time.sleep(0.5)
        assert nav.poses >= 5
        p = nav.read()
        assert p.stamp > first.stamp and p.position_m[0] > first.position_m[0]
        assert np.linalg.norm(model.error) > 0
        nav.reset(NavReset(stamp=0, position_m=(1.0, 2.0, -3.0), yaw_rad=0.5, reason="docked"))
        assert wait_for(lambda: nav.read().resets == 1)
        after = nav.read()
        assert after.position_m == pytest.approx((1.0, 2.0, -3.0), abs=0.1)
        assert after.yaw_rad == pytest.approx(0.5)
        emu.mute = True
        time.sleep(0.7)
        with pytest.raises(DeviceError, match="silent"):
            nav.read()
    finally:
        nav.close()
        emu.close()


def test_thrusters_forward_commands_and_time_out_to_zero() -> None:
    """The controller's command timeout, on a virtual clock."""
    clock = VirtualClock(0.0)
    emu, path = ThrusterEmulator.on_pty(clock, timeout_s=0.3)
    emu.start()
    thr = SerialThrusters(path, 115200, WallClock())
    try:
        assert isinstance(thr, ThrusterSet)
        cmd = ThrusterCmd(stamp=0, surge_mps=0.2, sway_mps=-0.1, heave_mps=0.05, yaw_radps=0.1)
        thr.command(cmd)
        assert wait_for(lambda: emu.current.surge_mps == pytest.approx(0.2), 2)
        assert emu.current.sway_mps == pytest.approx(-0.1) and not emu.timed_out
        clock.advance(0.25)
        time.sleep(0.05)
        assert not emu.timed_out  # within the timeout: still thrusting
        clock.advance(0.1)
        assert wait_for(lambda: emu.timed_out, 2)
        assert emu.current.surge_mps == 0.0 and emu.current.mode == 0 and emu.timeouts == 1
        clock.advance(0.1)  # the next status sentence says so
        assert wait_for(lambda: thr.timed_out, 2)
        thr.command(cmd)  # a new command thrusts again
        assert wait_for(lambda: not emu.timed_out and emu.current.surge_mps > 0, 2)
        thr.check()
    finally:
        thr.close()
        emu.close()


# -- stereo camera on a video file -----------------------------------------------------------------
def _write_video(path: Path, w: int, h: int, n: int, sbs: bool) -> None:
    width = 2 * w if sbs else w
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (width, h))
    assert vw.isOpened()
    for i in range(n):
        img = np.zeros((h, width, 3), np.uint8)
        img[:, :w] = (200, 40, 40)
        if sbs:
            img[:, w:] = (40, 40, 200)
        cv2.putText(img, str(i), (4, h - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)
        vw.write(img)
    vw.release()


def test_video_file_side_by_side_camera(tmp_path: Path) -> None:
    video = tmp_path / "sbs.avi"
    _write_video(video, 64, 48, 6, sbs=True)
    clock = VirtualClock(10.0)
    cam = VideoStereoCamera(str(video), None, clock)
    assert isinstance(cam, StereoCamera) and cam.side_by_side
    pairs = []
    while (p := cam.read()) is not None:
        pairs.append(p)
        clock.advance(1 / 30)
    cam.close()
    assert len(pairs) == 6
    assert pairs[0].size == (64, 48) and pairs[0].stamp == 10.0
    assert [p.seq for p in pairs] == list(range(6))
    left, right = pairs[0].left, pairs[0].right
    assert left[10:30, 10:50, 0].mean() > 150 and right[10:30, 10:50, 2].mean() > 150


def test_video_files_as_two_cameras_and_calibration_check(tmp_path: Path) -> None:
    a, b = tmp_path / "l.avi", tmp_path / "r.avi"
    _write_video(a, 64, 48, 3, sbs=False)
    _write_video(b, 64, 48, 3, sbs=False)
    cam = VideoStereoCamera(str(a), str(b), WallClock())
    cam.check_calibration(StereoCalibration.ideal(64, 48))
    assert sum(1 for _ in iter(cam.read, None)) == 3  # the checked pair is not lost
    cam.close()
    cam = VideoStereoCamera(str(a), str(b), WallClock())
    with pytest.raises(DeviceError, match="64x48 images but the calibration is for 640x480"):
        cam.check_calibration(StereoCalibration.ideal(640, 480))
    cam.close()
    with pytest.raises(DeviceError, match="does not exist"):
        VideoStereoCamera(str(tmp_path / "none.avi"), None, WallClock())
    with pytest.raises(DeviceError, match="absent"):
        VideoStereoCamera("57", None, WallClock())


def test_looping_file_camera(tmp_path: Path) -> None:
    video = tmp_path / "sbs.avi"
    _write_video(video, 32, 24, 2, sbs=True)
    cam = VideoStereoCamera(str(video), None, WallClock(), loop=True)
    assert all(cam.read() is not None for _ in range(5))
    cam.close()


@settings(max_examples=25, deadline=None)
@given(st.floats(0.0, 0.5), st.floats(0.001, 1.0), st.sampled_from(["move", "close"]))
def test_interlock_never_lets_out_of_range_targets_through(
    target: float, speed: float, action: str
) -> None:
    cfg = Settings().clamp
    il = ClampInterlock(cfg)
    cmd = ClampCmd(stamp=0, action=action, target_gap_m=target, speed_mps=speed)  # type: ignore[arg-type]
    try:
        out = il.check(cmd)
    except ClampRefused:
        assert not cfg.gap_min_m <= target <= cfg.gap_open_m
        return
    assert cfg.gap_min_m <= out.target_gap_m <= cfg.gap_open_m  # type: ignore[operator]
    assert out.speed_mps <= cfg.speed_max_mps and out.max_load_n <= cfg.max_load_n  # type: ignore[operator]


def test_the_example_session_in_the_hardware_doc_is_valid() -> None:
    doc = (Path(__file__).resolve().parents[2] / "docs" / "hardware.md").read_text()
    lines = [ln[3:] for ln in doc.splitlines() if ln.startswith(("<- $", "-> $"))]
    assert len(lines) >= 5
    for ln in lines:
        s = parse_line(ln.encode() + b"\n")
        assert isinstance(s, Sentence), (ln, s)
        if ln.startswith(("$P", "$C", "$A", "$H")):
            assert not isinstance(decode_device(s), str), ln


@given(
    st.sampled_from(["P", "C", "A", "F", "H", "X"]),
    st.lists(
        st.sampled_from(
            [
                "",
                "-",
                "0",
                "1",
                "-1",
                "nan",
                "inf",
                "1e400",
                "ff",
                "x",
                "4294967296",
                "OK",
                "ERR",
                "2.5",
            ]
        ),
        max_size=9,
    ),
)
def test_device_decoder_never_raises(type_: str, fields: list[str]) -> None:
    out = decode_device(Sentence(type_, tuple(fields)))
    assert isinstance(out, str) or type(out).__name__.endswith("Line")


def test_emulator_survives_garbage_and_keeps_answering(esp32) -> None:
    emu, path = esp32
    from cormorant.drivers.esp32 import Esp32Link

    link = Esp32Link(path, 921600, WallClock())
    try:
        rng = np.random.default_rng(7)
        link.line.write(bytes(rng.integers(0, 256, 3000, dtype=np.uint8)) + b"\n")
        link.line.write(encode_sentence("M", 1, "x", "1", "1"))  # well framed, bad fields
        link.line.write(encode_sentence("Z", 2))  # unknown command
        assert link.request("S").ok
        assert link.request("Q").reason == "unknown command"
        bad = link.request("M", "abc", "1", "1")
        assert not bad.ok and bad.reason == "bad fields"
        assert emu.parser.rejected_total >= 1
        assert wait_for(lambda: link.hello is not None)
    finally:
        link.close()


def test_the_simulated_board_counts_the_periods_it_skipped_after_a_stall() -> None:
    """A pressure twin whose caller stalled does not backfill, and its counter shows the
    samples it never took, as a board's would: the stamps' jump comes with a gap in ``seq``,
    which the tactile node reads as lost samples, never as a wall-clock step (an unbroken
    counter with stamps 3 s apart would be one)."""
    from cormorant.drivers.pressure import SimPressureArray

    class Deck:
        def pressure_forces_n(self) -> tuple[float, float, float, float]:
            return (1.0, 2.0, 3.0, 4.0)

    arr = SimPressureArray(Deck(), 200.0, VirtualClock(), external_pump=True)  # type: ignore[arg-type]
    arr.pump(10.0)
    arr.pump(10.1)
    before = arr.read()
    assert [s.seq for s in before] == list(range(21))
    arr.pump(13.1)  # three seconds later: the caller stalled
    after = arr.read()
    assert after[0].stamp == pytest.approx(13.1)
    gap = after[0].seq - before[-1].seq
    assert gap == pytest.approx((13.1 - 10.1) * 200, abs=1), gap
    arr.pump(13.2)
    steady = arr.read()
    assert [s.seq for s in steady] == list(range(after[-1].seq + 1, after[-1].seq + 1 + 20))
