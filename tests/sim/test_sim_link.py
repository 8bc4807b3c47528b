"""The simulated world across processes: scene frames, world samples, commands and faults.

The world's side and the twins' side run here on two real Zenoh sessions on loopback, as the
``sim`` node and a driver node do in their own processes."""

from __future__ import annotations

import time

import numpy as np
import pytest
from cormorant.bus import keys as K
from cormorant.bus.session import Bus
from cormorant.camera.link import calibration_of
from cormorant.clock import WallClock
from cormorant.config import Settings
from cormorant.drivers.station import SimStation
from cormorant.drivers.twins import TwinDrivers
from cormorant.msgs.stereo import StereoPair
from cormorant.msgs.types import ClampCmd, ClampStatus, PressureSample, SimTruth, StereoCameraInfo
from cormorant.sim import make_world
from cormorant.sim.scene_codec import (
    AssetTable,
    SceneDecodeError,
    SceneDecoder,
    SceneFrame,
    encode_asset,
    encode_frame,
)

from tests.conftest import wait_for


def _roundtrip(world, seconds: float = 1.0) -> tuple[SceneFrame, SceneFrame]:
    for _ in range(int(seconds / 0.005)):
        world.step(0.005)
    frame = SceneFrame(1.5, world.scene_T_camera(), world.scene(), world.render_setup, seq=3)
    assets = AssetTable()
    payload = encode_frame(frame, assets)
    fetched: list[str] = []

    def fetch(aid: str) -> bytes | None:
        fetched.append(aid)
        arr = assets.get(aid)
        return None if arr is None else encode_asset(arr)

    dec = SceneDecoder(fetch)
    back = dec.decode(payload)
    again = dec.decode(payload)  # textures are fetched once and kept
    assert len(fetched) == len(set(fetched)) and fetched
    assert again.scene.planes[0] is back.scene.planes[0]
    return frame, back


@pytest.mark.parametrize("scenario", ["uaav-nominal", "uaav-net", "uaav-bubbles", "auv-iterative"])
def test_a_decoded_frame_renders_the_same_pair(scenario: str) -> None:
    """The camera twin of another process draws exactly what the world's own renderer draws."""
    world = make_world(scenario, 4)
    frame, back = _roundtrip(world, 2.0 if scenario != "uaav-bubbles" else 3.0)
    assert back.stamp == 1.5 and back.seq == 3
    assert np.array_equal(back.scene_T_camera, frame.scene_T_camera)
    a = frame.setup.make().render(frame.scene_T_camera, frame.scene)
    b = back.setup.make().render(back.scene_T_camera, back.scene)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert len(back.scene.solids) == len(frame.scene.solids)
    assert len(back.scene.lines) == len(frame.scene.lines)
    assert len(back.scene.particles) == len(frame.scene.particles)


def test_malformed_frames_are_refused_with_a_reason() -> None:
    world = make_world("uaav-nominal", 1)
    frame = SceneFrame(0.0, world.scene_T_camera(), world.scene(), world.render_setup)
    payload = encode_frame(frame, AssetTable())
    dec = SceneDecoder(lambda aid: None)
    for bad, why in (
        (b"nope", "magic"),
        (payload[:4] + b"\xff\xff\xff\x7f" + payload[8:], "length"),
        (payload[:-10], "out of the payload"),
        (payload, "not available"),  # a texture the world cannot give
    ):
        with pytest.raises(SceneDecodeError, match=why):
            dec.decode(bad)


def test_twins_in_another_session_sense_and_act_on_the_world(
    bus_pair: tuple[Bus, Bus],
) -> None:
    world_bus, twin_bus = bus_pair
    settings = Settings()
    settings.sim.scenario = "uaav-nominal"
    clock = WallClock()
    station = SimStation(world_bus, settings, clock, devices=(), serve_link=True, loop_trials=False)
    twins = TwinDrivers(twin_bus, settings, clock, ["stereo", "pressure", "clamp"])
    pressure: list[PressureSample] = []
    pairs: list[StereoPair] = []
    status: list[ClampStatus] = []
    truths: list[SimTruth] = []
    alive: dict[str, bool] = {}
    world_bus.subscribe(K.PRESSURE, PressureSample, pressure.append)
    world_bus.subscribe_stereo(pairs.append)
    world_bus.subscribe(K.CLAMP_STATUS, ClampStatus, status.append)
    world_bus.subscribe(K.SIM_TRUTH, SimTruth, truths.append)
    infos: list[StereoCameraInfo] = []
    world_bus.subscribe(K.STEREO_CALIBRATION, StereoCameraInfo, infos.append)
    world_bus.watch_alive(lambda d, a: alive.__setitem__(d, a))
    station.start()
    twins.start()
    try:
        assert wait_for(lambda: len(pressure) >= 100 and len(pairs) >= 5 and status, 30)
        # the pressure twin's samples: consecutive, stamped at the world's steps
        seqs = [s.seq for s in pressure[-50:]]
        assert seqs == list(range(seqs[0], seqs[0] + 50))
        assert np.diff([s.stamp for s in pressure[-50:]]) == pytest.approx(0.005, abs=1e-6)
        # the camera twin renders the world's scene, at the calibration's size
        cal = station.world.world.calibration
        assert pairs[-1].size == cal.size and pairs[-1].left.std() > 5
        # and publishes the camera it draws with, the mounting on the platform included
        assert wait_for(lambda: infos)
        told = calibration_of(infos[-1])
        assert told.size == cal.size and np.array_equal(told.K_r, cal.K_r)
        assert np.array_equal(told.platform_T_camera, cal.platform_T_camera)
        assert told.source == cal.source
        assert wait_for(
            lambda: alive.get("stereo") and alive.get("pressure") and alive.get("clamp")
        )

        # a clamp command through the twin's interlocks moves the world's jaws
        gap0 = truths[-1].clamp_gap_m
        world_bus.publish(
            K.CLAMP_CMD,
            ClampCmd(stamp=clock.now(), action="close", target_gap_m=0.30, speed_mps=0.08),
        )
        assert wait_for(lambda: truths[-1].clamp_gap_m < gap0 - 0.02, 10)
        assert wait_for(lambda: status[-1].gap_m < gap0 - 0.02, 5)

        # a scenario fault on a device of the other process reaches its twin
        station.apply_fault("pressure", "stop")
        assert wait_for(lambda: alive.get("pressure") is False, 5)
        n = len(pressure)
        assert wait_for(lambda: len(pressure) == n, 2) and len(status) > 0
        station.restart()  # the next trial: every twin back
        assert wait_for(lambda: alive.get("pressure") is True and len(pressure) > n + 20, 10)
    finally:
        twins.close()
        station.close()


def test_a_twin_without_a_world_keeps_its_token_down(bus_pair: tuple[Bus, Bus]) -> None:
    _, twin_bus = bus_pair
    twins = TwinDrivers(twin_bus, Settings(), WallClock(), ["pressure"])
    twins.start()
    try:
        assert not wait_for(lambda: twins.nodes["pressure"].alive, 1.0)
        assert "not been heard" in (twins.nodes["pressure"].stats["last_error"] or "")
    finally:
        twins.close()


def test_the_decoder_keeps_the_textures_of_the_latest_worlds_only() -> None:
    """Each trial's world brings textures of its own (a new seed): the camera twin's decoder
    keeps the most recently used ones and lets the older worlds' go, so its memory stays flat
    over trials back to back, and a world in use is never fetched again."""
    assets = AssetTable()
    payloads = []
    for seed in range(1, 7):  # six trials
        world = make_world("uaav-nominal", seed=seed)
        world.step(0.005)
        frame = SceneFrame(1.0, world.scene_T_camera(), world.scene(), world.render_setup)
        payloads.append(encode_frame(frame, assets))
    fetched: list[str] = []

    def fetch(aid: str) -> bytes | None:
        fetched.append(aid)
        arr = assets.get(aid)
        return None if arr is None else encode_asset(arr)

    dec = SceneDecoder(fetch, keep=12)
    for p in payloads:
        dec.decode(p)
    n = len(fetched)
    assert len(dec._assets) <= 12 and len(dec._planes) <= 12 and len(dec._setups) <= 12
    dec.decode(payloads[-1])  # the world in use: everything still kept
    assert len(fetched) == n
    dec.decode(payloads[0])  # the oldest world's textures were let go: fetched again
    assert len(fetched) > n


def test_the_camera_twin_opens_on_the_first_scene_not_on_the_first_sample(
    bus_pair: tuple[Bus, Bus],
) -> None:
    """The world's samples come before its first scene frame. A camera twin that opened on a
    sample failed its first read and dropped its token at once, which the chart took for a lost
    driver (an emergency at a trial's start): it waits for a scene, and its token never flaps."""
    from cormorant.msgs.types import NavPose, WorldSample

    world_bus, twin_bus = bus_pair
    settings = Settings()
    settings.sim.scenario = "uaav-nominal"
    clock = WallClock()
    twins = TwinDrivers(twin_bus, settings, clock, ["stereo"])
    alive: list[bool] = []
    world_bus.watch_alive(lambda d, a: alive.append(a) if d == "stereo" else None)
    twins.start()
    station = None
    try:
        status = ClampStatus(stamp=clock.now(), gap_m=0.36, limit_open=True)
        nav = NavPose(stamp=clock.now(), position_m=(0.0, 0.0, 0.0), yaw_rad=0.0)
        for i in range(200):  # a second of samples, no scene
            sample = WorldSample(
                stamp=clock.now(),
                world=0,
                t_s=i * 0.005,
                forces_n=(0.0,) * 4,
                clamp=status,
                nav=nav,
            )
            world_bus.publish(K.WORLD_SAMPLE, sample)
            time.sleep(0.005)
        assert twins.nodes["stereo"].device is None and True not in alive
        station = SimStation(
            world_bus, settings, clock, devices=(), serve_link=True, loop_trials=False
        )
        station.start()
        assert wait_for(lambda: True in alive, 30)
        time.sleep(1.0)
        assert alive[alive.index(True) :] == [True], alive  # up, and it stayed up
    finally:
        if station is not None:
            station.close()
        twins.close()


def test_a_camera_only_twin_takes_no_world_samples(bus_pair: tuple[Bus, Bus]) -> None:
    """The ``stereo`` node's only twin is the camera: it subscribes to the scene frames and the
    faults, never to the world's 200 samples a second (decoding them would cost its process CPU
    beside the renders), and it opens on the first fresh scene frame alone."""
    world_bus, twin_bus = bus_pair
    settings = Settings()
    settings.sim.scenario = "uaav-nominal"
    clock = WallClock()
    station = SimStation(world_bus, settings, clock, devices=(), serve_link=True, loop_trials=False)
    twins = TwinDrivers(twin_bus, settings, clock, ["stereo"])
    pairs: list[StereoPair] = []
    alive: dict[str, bool] = {}
    world_bus.subscribe_stereo(pairs.append)
    world_bus.watch_alive(lambda d, a: alive.__setitem__(d, a))
    twins.start()
    station.start()
    try:
        assert wait_for(lambda: len(pairs) >= 5 and alive.get("stereo"), 30)
        subs = twin_bus.subscriptions()
        assert twin_bus.keys.key(K.WORLD_SCENE) in subs
        assert twin_bus.keys.key(K.WORLD_FAULT) in subs
        assert twin_bus.keys.key(K.WORLD_SAMPLE) not in subs
        link = station.link
        assert link is not None
        assert wait_for(lambda: link.samples > 100, 30)  # the world sent them
        assert twins.world.samples == 0 and twins.world.frames >= 5
    finally:
        twins.close()
        station.close()
    both = TwinDrivers(twin_bus, settings, clock, ["stereo", "pressure"])
    both.start()  # a process with a twin that senses the samples takes them
    try:
        assert twin_bus.keys.key(K.WORLD_SAMPLE) in twin_bus.subscriptions()
    finally:
        both.close()


def test_the_next_world_textures_are_hashed_where_it_is_built(
    bus_pair: tuple[Bus, Bus], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A new trial's world is built in a thread of its own; its textures (megabytes) are hashed
    there too, never on the world's stepping thread at its first frame, where the hashing
    stalled the pressure and truth streams. The old world's textures still answer for its frames
    on their way."""
    import threading

    from cormorant.sim import scene_codec

    world_bus, twin_bus = bus_pair
    settings = Settings()
    settings.sim.scenario = "uaav-nominal"
    hashed_in: list[str] = []
    real = scene_codec.asset_id

    def spy(arr: np.ndarray) -> str:
        hashed_in.append(threading.current_thread().name)
        return real(arr)

    monkeypatch.setattr(scene_codec, "asset_id", spy)
    station = SimStation(
        world_bus, settings, WallClock(), devices=(), serve_link=True, loop_trials=False
    )
    station.start()
    try:
        link = station.link
        assert link is not None
        assert wait_for(lambda: link.frames >= 3, 30)
        old = scene_codec.scene_textures(station.world.scene_frame()[0])
        old_ids = [real(a) for a in old]
        built = threading.Thread(target=station.restart, kwargs={"seed": 9}, name="builder")
        built.start()
        built.join(60)
        assert not built.is_alive()
        n = link.frames
        assert wait_for(lambda: link.frames >= n + 5, 30)  # the new world's frames went out
        new = scene_codec.scene_textures(station.world.scene_frame()[0])
        assert {real(a) for a in new}.isdisjoint(old_ids)  # another seed: other textures
        assert "sim-station" not in hashed_in and "builder" in hashed_in, hashed_in
        for aid in old_ids[:2]:  # an old world's frame on its way still gets its textures
            got = twin_bus.query(twin_bus.keys.world_asset(aid), timeout_s=5.0)
            assert got and scene_codec.asset_id(scene_codec.decode_asset(got[0])) == aid
    finally:
        station.close()
