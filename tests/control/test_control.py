"""Control laws of seed 001 (eqs 2-6, hold, advance) and the clamp decisions of seed 000."""

from __future__ import annotations

import math

import pytest
from cormorant.config import ClampConfig, ControlConfig
from cormorant.control.clamp import closure_target_m, feasibility
from cormorant.control.docking import (
    HoldTimer,
    check_conditions,
    condition_range,
    make_setpoint,
)
from cormorant.control.servo import RelPose, marker_rel_pose, nav_control, p_control


def test_eq6_range_is_linear_from_r_s_at_d_s_to_r_f_at_d_f() -> None:
    assert condition_range(0.6, 0.6, 0.22, 0.04, 0.02) == pytest.approx(0.04)
    assert condition_range(0.22, 0.6, 0.22, 0.04, 0.02) == pytest.approx(0.02)
    assert condition_range(0.41, 0.6, 0.22, 0.04, 0.02) == pytest.approx(0.03)
    # outside [d_f, d_s] the range stays at its end value
    assert condition_range(0.95, 0.6, 0.22, 0.04, 0.02) == pytest.approx(0.04)
    assert condition_range(0.1, 0.6, 0.22, 0.04, 0.02) == pytest.approx(0.02)


def test_docking_conditions_need_all_three_axes() -> None:
    cfg = ControlConfig(y_d_m=0.0)
    assert check_conditions(RelPose(0.6, 0.039, 0.0, 0.0), cfg).ok
    assert not check_conditions(RelPose(0.6, 0.041, 0.0, 0.0), cfg).ok
    assert not check_conditions(RelPose(0.22, 0.025, 0.0, 0.0), cfg).ok  # r shrank to 20 mm
    assert not check_conditions(RelPose(0.6, 0.0, -0.05, 0.0), cfg).ok
    bad_yaw = check_conditions(RelPose(0.6, 0.0, 0.0, math.radians(5.5)), cfg)
    assert not bad_yaw.ok and "dyaw" in bad_yaw.why()
    assert check_conditions(RelPose(0.6, 0.0, 0.0, math.radians(4.5)), cfg).ok


def test_hold_timer_needs_165_ms_without_a_break() -> None:
    h = HoldTimer(0.165)
    assert not h.update(True, 10.0)
    assert not h.update(True, 10.16)
    assert h.update(True, 10.166)
    assert not h.update(False, 10.2)
    assert not h.update(True, 10.3)
    assert h.update(True, 10.466)


def test_advance_setpoint_x_d_is_d_s_minus_30_mm_per_s_and_freezes() -> None:
    sp = make_setpoint(ControlConfig())
    assert sp.x_d_m == pytest.approx(0.6)
    sp.advance(100.0)
    assert sp.update(110.0) == pytest.approx(0.6 - 0.3)
    sp.freeze(110.0)
    assert sp.update(130.0) == pytest.approx(0.3)  # frozen on a broken condition
    sp.advance(130.0)
    assert sp.update(132.0) == pytest.approx(0.24)  # resumes from the frozen value
    assert sp.update(200.0) == pytest.approx(0.22) and sp.at_d_f  # never past d_f
    sp.launch(200.0)
    assert sp.update(210.0) == pytest.approx(0.52)
    assert sp.update(300.0) == pytest.approx(0.6) and sp.at_d_s


def test_p_control_uses_the_paper_gains_and_drives_the_error_down() -> None:
    cfg = ControlConfig(max_speed_mps=10.0, max_yaw_rate_radps=10.0, y_d_m=0.0)
    v = p_control(RelPose(0.8, 0.1, -0.05, math.radians(10)), 0.6, cfg)
    assert v.surge_mps == pytest.approx(0.5 * 0.2)  # k_p2 = 0.5: marker too far -> forward
    assert v.sway_mps == pytest.approx(0.4 * 0.1)  # k_p3 = 0.4: marker to the left -> left
    assert v.heave_mps == pytest.approx(1.0 * -0.05)  # k_p4 = 1.0: marker below -> down
    assert v.yaw_radps == pytest.approx(0.4 * -math.radians(10))  # k_p1 = 0.4
    sat = p_control(RelPose(3.0, 0.0, 0.0, 0.0), 0.6, ControlConfig())
    assert sat.surge_mps == pytest.approx(ControlConfig().max_speed_mps)


def test_marker_pose_in_the_camera_frame_becomes_the_relative_pose() -> None:
    yaw = math.radians(7)
    q = (0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2))  # rotation about camera y
    rel = marker_rel_pose((0.05, -0.02, 0.7), q)
    assert rel.x == pytest.approx(0.7)
    assert rel.y == pytest.approx(-0.05)
    assert rel.z == pytest.approx(0.02)
    assert rel.yaw == pytest.approx(yaw)


def test_nav_control_steers_toward_the_waypoint_in_the_body_frame() -> None:
    cfg = ControlConfig(max_speed_mps=10.0)
    v = nav_control((0.0, 0.0, 0.0), math.pi / 2, (0.0, 1.0, 0.0), math.pi / 2, cfg)
    assert v.surge_mps == pytest.approx(0.5) and abs(v.sway_mps) < 1e-9


def test_clamp_feasibility_eqs_1_to_3() -> None:
    cfg = ClampConfig()
    centred = feasibility(0.0, 0.0, 0.0, cfg)
    tb = math.tan(math.radians(cfg.beta_deg))
    assert centred.delta_m == pytest.approx(cfg.l_m * tb)
    assert centred.theta_max_rad == pytest.approx(math.atan((cfg.d_eff_m + cfg.l_m * tb) / cfg.l_m))
    assert centred.feasible
    steep = feasibility(0.0, 0.0, math.radians(60), cfg)
    assert not steep.feasible and steep.phi_m > 0
    flat = feasibility(0.0, 0.0, math.radians(30), cfg.model_copy(update={"beta_deg": 0.0}))
    assert flat.theta_max_rad == pytest.approx(math.atan(cfg.d_eff_m / cfg.l_m))


def test_closure_target_never_over_compresses_and_stays_in_travel() -> None:
    cfg = ClampConfig()
    assert closure_target_m(0.2, 0.012, cfg) == pytest.approx(0.2 + 0.012 - cfg.squeeze_m)
    assert closure_target_m(0.01, 0.0, cfg) == pytest.approx(cfg.gap_min_m)
    assert closure_target_m(1.0, 0.0, cfg) == pytest.approx(cfg.gap_open_m)
