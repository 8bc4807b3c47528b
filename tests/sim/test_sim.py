"""The simulated world: scenarios, determinism, the UAAV landing, the clamp and the pressure."""

from __future__ import annotations

import math

import numpy as np
import pytest
from cormorant.config import Settings
from cormorant.msgs.types import ClampCmd, SimTruth
from cormorant.sim import make_world
from cormorant.sim.scenarios import ScenarioError, list_scenarios, load_scenario

DT = 0.005
CFG = Settings().clamp


def run(world, seconds: float, every: float = DT) -> list[tuple[float, tuple, SimTruth]]:
    """Step ``world`` for ``seconds``; sample (t, forces, truth) every ``every`` seconds."""
    out = []
    n = int(round(seconds / DT))
    k_every = max(1, int(round(every / DT)))
    for k in range(n):
        world.step(DT)
        if k % k_every == 0:
            out.append((world.t, world.pressure_forces_n(), world.truth()))
    return out


def totals(samples) -> tuple[np.ndarray, np.ndarray]:
    t = np.array([s[0] for s in samples])
    f = np.array([sum(s[1]) for s in samples])
    return t, f


def close_on_gear(world, target: float | None = None, **kw) -> None:
    gr = world.u.gear
    tgt = gr.spacing_m + 2 * gr.radius_m - CFG.squeeze_m if target is None else target
    world.clamp_command(ClampCmd(stamp=world.t, action="close", target_gap_m=tgt, **kw))


# -- scenarios ------------------------------------------------------------------------------------
REQUIRED = {
    "uaav-nominal",
    "uaav-offset",
    "uaav-turbid",
    "uaav-net",
    "uaav-debris",
    "uaav-camera-loss",
    "auv-iterative",
    "auv-push",
    "auv-ins-reset",
}


def test_every_required_scenario_is_listed_and_loads() -> None:
    names = list_scenarios()
    assert REQUIRED <= set(names)
    for n in names:
        sc = load_scenario(n)
        assert sc.name == n
        assert sc.profile == n.split("-")[0]


def test_unknown_scenario_names_the_known_ones() -> None:
    with pytest.raises(ScenarioError) as exc:
        load_scenario("uaav-nope")
    msg = str(exc.value)
    assert "uaav-nope" in msg and "uaav-nominal" in msg and "\n" not in msg


def test_overrides_apply_and_bad_ones_are_refused() -> None:
    sc = load_scenario("uaav-offset", offset_x_m=0.1, angle_deg=12.0, water__noise_dn=0.0)
    assert (sc.uaav.offset_x_m, sc.uaav.angle_deg, sc.water.noise_dn) == (0.1, 12.0, 0.0)
    with pytest.raises(ScenarioError, match="unknown scenario parameter"):
        load_scenario("uaav-offset", offset_q_m=1.0)
    assert load_scenario("auv-push", push__torque_nm=3.0).auv.push.torque_nm == 3.0
    from cormorant.sim.scenarios import _resolve

    with pytest.raises(ScenarioError, match="ambiguous: use one of a__x, b__x"):
        _resolve({"a": {"x": 1}, "b": {"x": 2}}, "x")
    assert _resolve({"a": {"x": 1}, "b": {"x": 2}}, "b__x") == ["b", "x"]
    with pytest.raises(ScenarioError, match="bad override"):
        load_scenario("uaav-offset", descent_speed_mps=-1.0)


def test_camera_loss_scenario_exposes_its_fault() -> None:
    sc = load_scenario("uaav-camera-loss")
    assert [(f.device, f.kind) for f in sc.faults] == [("stereo", "stop")]
    assert sc.faults[0].t_s > 0


def test_extra_folder_adds_and_overrides(tmp_path) -> None:
    (tmp_path / "uaav-mine.yaml").write_text("profile: uaav\nuaav: {offset_x_m: 0.07}\n")
    (tmp_path / "bad.yaml").write_text("profile: boat\n")
    assert "uaav-mine" in list_scenarios([tmp_path])
    assert load_scenario("uaav-mine", [tmp_path]).uaav.offset_x_m == 0.07
    with pytest.raises(ScenarioError, match="bad.yaml: profile"):
        load_scenario("bad", [tmp_path])
    settings = Settings(sim={"scenarios_dir": tmp_path})
    w = make_world("uaav-mine", 3, settings=settings)
    assert w.scenario == "uaav-mine" and w.profile == "uaav"


# -- determinism ----------------------------------------------------------------------------------
def test_same_seed_same_truth_pressure_and_images() -> None:
    a, b = make_world("uaav-bubbles", 7), make_world("uaav-bubbles", 7)
    ra, rb = run(a, 3.0, 0.05), run(b, 3.0, 0.05)
    assert [s[1] for s in ra] == [s[1] for s in rb]
    assert [s[2].model_dump() for s in ra] == [s[2].model_dump() for s in rb]
    la, ra_ = a.render_stereo()
    lb, rb_ = b.render_stereo()
    assert np.array_equal(la, lb) and np.array_equal(ra_, rb_)
    c = make_world("uaav-bubbles", 8)
    run(c, 3.0, 0.05)
    assert not np.array_equal(c.render_stereo()[0], la)


# -- the landing and the pressure -----------------------------------------------------------------
def test_nominal_landing_pressure_has_the_papers_shape() -> None:
    w = make_world("uaav-nominal", 2)
    s = run(w, 11.0)
    t, f = totals(s)
    td = next(tr.extras["touchdown_t"] for _, _, tr in s if tr.extras["touchdown_t"])
    before = f[t < td - 0.05]
    assert np.all(np.abs(before) < 0.4)  # nothing on the platform but sensor noise
    # sharp rise: from nothing to most of the weight within 0.1 s of touchdown
    rise = f[(t > td) & (t < td + 0.1)]
    assert rise.max() > 0.9 * 9.0
    settled = f[(t > td + 2.0) & (t < td + 8.0)]
    assert abs(settled.mean() - 9.0) < 0.4
    rel = settled.std() / settled.mean()
    assert 0.01 < rel < 0.08  # a live vehicle fluctuates by a few percent
    # the fluctuation is band-limited to 1-5 Hz
    x = settled - settled.mean()
    spec = np.abs(np.fft.rfft(x)) ** 2
    freqs = np.fft.rfftfreq(len(x), DT)
    in_band = spec[(freqs >= 0.8) & (freqs <= 5.5)].sum()
    assert in_band / spec[freqs > 0.2].sum() > 0.7
    # four channels share the load, all loaded
    last = np.array(s[-1][1])
    assert np.all(last > 0.5)


def test_take_off_presses_then_lifts_only_when_jaws_are_open() -> None:
    w = make_world("uaav-nominal", 2, hold_s=3.0)
    s = run(w, 12.0)
    t, f = totals(s)
    phases = [tr.phase for _, _, tr in s]
    assert "pressing" in phases and phases[-1] == "gone"
    tp = t[phases.index("pressing")]
    base = f[(t > tp - 1.5) & (t < tp)].mean()
    pressed = f[(t > tp + 0.5) & (t < tp + 1.4)]
    assert 1.3 * base < pressed.mean() < 1.6 * base and pressed.min() > 1.15 * base
    assert f[-20:].mean() < 0.3  # lifted off: the platform is empty again

    held = make_world("uaav-nominal", 2, hold_s=8.0, press_timeout_s=3.0)
    run(held, 3.0)
    close_on_gear(held)
    s2 = run(held, 12.0)
    phases2 = [tr.phase for _, _, tr in s2]
    assert "pressing" in phases2 and "lifting" not in phases2
    assert s2[-1][2].held and s2[-1][2].phase == "landed"  # gave up and rests
    # once the jaws open, the next attempt lifts off
    held.clamp_command(ClampCmd(stamp=held.t, action="open"))
    s3 = run(held, 16.0)
    assert s3[-1][2].phase == "gone"


def test_debris_is_a_static_load_without_fluctuation() -> None:
    w = make_world("uaav-debris", 4)
    s = run(w, 12.0)
    t, f = totals(s)
    td = s[-1][2].extras["touchdown_t"]
    assert td is not None
    settled = f[t > td + 1.0]
    assert abs(settled.mean() - 6.0) < 0.2
    assert settled.std() < 0.08  # sensor noise only (4 channels at 0.02 N)
    assert s[-1][2].phase == "landed" and s[-1][2].gear_center_m is None


def test_net_scenario_has_no_vehicle_and_no_load() -> None:
    w = make_world("uaav-net", 1)
    s = run(w, 3.0, 0.05)
    _, f = totals(s)
    assert np.all(np.abs(f) < 0.4)
    assert s[-1][2].phase == "empty" and "net_center_platform_m" in s[-1][2].extras


# -- the clamp ------------------------------------------------------------------------------------
def test_clamp_limits_speed_and_stall() -> None:
    w = make_world("uaav-net", 1)
    st = w.clamp_status()
    assert st.limit_open and not st.limit_closed and st.gap_m == pytest.approx(CFG.gap_open_m)
    w.clamp_command(ClampCmd(stamp=0, action="close", speed_mps=5.0))
    w.step(0.1)
    assert w.clamp_status().speed_mps == pytest.approx(-CFG.speed_max_mps, rel=1e-6)
    run(w, 6.0, 0.5)
    st = w.clamp_status()
    assert st.limit_closed and st.gap_m == pytest.approx(CFG.gap_min_m) and st.load_n == 0.0

    g = make_world("uaav-nominal", 1)
    run(g, 3.0, 0.5)
    assert g.truth().phase == "landed"
    g.clamp_command(ClampCmd(stamp=g.t, action="close", target_gap_m=0.05, max_load_n=500.0))
    s = run(g, 8.0, 0.05)
    st = g.clamp_status()
    assert st.fault == "stall"
    assert st.load_n >= CFG.stall_load_n and st.load_n < CFG.stall_load_n + 5
    assert not st.moving
    g.clamp_command(ClampCmd(stamp=g.t, action="close", target_gap_m=0.05))
    g.step(DT)
    assert g.clamp_status().fault == "stall"  # a stalled screw only opens
    g.clamp_command(ClampCmd(stamp=g.t, action="open"))
    run(g, 1.0)
    assert g.clamp_status().fault is None and g.clamp_status().speed_mps > 0
    assert s[-1][2].extras["clamp_fault"] == "stall"


def test_default_load_limit_stops_before_stall() -> None:
    g = make_world("uaav-nominal", 1)
    run(g, 3.0, 0.5)
    g.clamp_command(ClampCmd(stamp=g.t, action="close", target_gap_m=0.05))
    run(g, 8.0, 0.5)
    st = g.clamp_status()
    assert st.fault is None and st.load_n == pytest.approx(CFG.max_load_n, abs=0.5)


def test_feasible_landing_is_guided_to_the_axis_and_held() -> None:
    w = make_world("uaav-offset", 5)  # 0.12 m along the clamp axis, 30 degrees
    run(w, 3.0, 0.5)
    tr = w.truth()
    assert tr.phase == "landed" and tr.extras["feasible"]
    # the landing angle, give or take the live vehicle's rocking
    assert abs(tr.gear_yaw_platform_rad) == pytest.approx(math.radians(30), abs=0.01)
    close_on_gear(w)
    s = run(w, 8.0, 0.05)
    tr = s[-1][2]
    assert tr.held and tr.extras["guided"]
    assert abs(tr.gear_yaw_platform_rad) < math.radians(0.5)
    assert abs(tr.gear_center_platform_m[0]) < 0.002
    assert tr.extras["clamp_load_n"] == pytest.approx(CFG.hold_load_n, rel=0.05)
    # the closing took about as long as the paper's 6 s
    t_held = next(t for t, _, x in s if x.held)
    assert 3.0 < t_held - 3.0 < 7.0


def test_infeasible_landing_jams_and_is_not_held() -> None:
    w = make_world("uaav-infeasible", 5)
    run(w, 3.0, 0.5)
    assert not w.truth().extras["feasible"]
    close_on_gear(w)
    run(w, 8.0, 0.5)
    tr = w.truth()
    assert tr.extras["jammed"] and not tr.held
    assert abs(tr.gear_yaw_platform_rad) == pytest.approx(math.radians(30), abs=1e-6)
    assert w.clamp_status().load_n > CFG.hold_load_n


def test_truth_gear_frames_agree() -> None:
    w = make_world("uaav-offset", 1)
    run(w, 3.0, 0.5)
    tr = w.truth()
    T = w.calibration.platform_T_camera
    c_cam = np.array(tr.gear_center_m)
    c_plat = T[:3, :3] @ c_cam + T[:3, 3]
    assert np.allclose(c_plat, tr.gear_center_platform_m, atol=1e-9)
    d_plat = T[:3, :3] @ np.array(tr.gear_direction)
    assert math.atan2(-d_plat[0], d_plat[1]) == pytest.approx(tr.gear_yaw_platform_rad)
    assert tr.gear_center_platform_m[2] == pytest.approx(w.u.gear.radius_m)
    assert tr.gear_spacing_m == w.u.gear.spacing_m


def test_a_long_step_is_split_into_physics_steps_of_5_ms() -> None:
    a, b = make_world("uaav-nominal", 3), make_world("uaav-nominal", 3)
    a.step(0.05)
    for _ in range(10):
        b.step(0.005)
    assert a.t == pytest.approx(b.t)
    ta, tb = a.truth(), b.truth()
    assert ta.phase == tb.phase
    assert ta.gear_center_platform_m == pytest.approx(tb.gear_center_platform_m)
    assert a.pressure_forces_n() == pytest.approx(b.pressure_forces_n())


@pytest.mark.parametrize("scenario", ["uaav-nominal", "auv-iterative"])
def test_worlds_implement_the_sim_world_protocol(scenario: str) -> None:
    from cormorant.sim.interface import SimWorld

    w = make_world(scenario, 1)
    names = [n for n in dir(SimWorld) if not n.startswith("_")] + ["profile", "scenario"]
    for n in names + ["calibration"]:
        assert hasattr(w, n), n
    assert w.profile == scenario.split("-")[0] and w.scenario == scenario
    assert w.calibration.size == (640, 480)
    w.step(DT)
    st = w.clamp_status()
    assert st.stamp == pytest.approx(w.t) and st.gap_m > 0
    assert len(w.pressure_forces_n()) == 4
    assert w.nav_pose().stamp == pytest.approx(w.t)
    assert w.truth().profile == w.profile and not w.finished()


def test_finished_when_the_vehicle_is_gone_or_time_is_up() -> None:
    w = make_world("uaav-nominal", 1, hold_s=1.0)
    run(w, 10.0, 0.5)
    assert w.truth().phase == "gone" and w.finished()
    short = make_world("uaav-net", 1, duration_s=0.5)
    run(short, 0.45, 0.1)
    assert not short.finished()
    run(short, 0.1, 0.1)
    assert short.finished()
