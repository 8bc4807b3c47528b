"""The AUV docking world: thrust signs, inertia, push, INS drift and reset, poles in holes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from cormorant.msgs.types import NavReset, ThrusterCmd
from cormorant.sim import make_world

DT = 0.005


def steer(w, seconds: float, **cmd) -> None:
    w.thruster_command(ThrusterCmd(stamp=w.t, mode=32, **cmd))
    for _ in range(int(round(seconds / DT))):
        w.step(DT)


def servo(w, seconds: float, xd0: float = 0.6, advance: bool = True) -> list:
    """A seed-001-like P controller on the true relative pose (the tests' stand-in for the
    service): align, then advance x_d at 30 mm/s while aligned."""
    xd = xd0
    log = []
    for k in range(int(round(seconds / DT))):
        if k % 7 == 0:  # ~30 Hz
            tr = w.truth()
            p = tr.marker_position_m
            lat = p[0] - w.b / 2  # marker offset from the body axis, metres
            yaw = -tr.vehicle_yaw_rad
            aligned = abs(lat) < 0.03 and abs(p[1]) < 0.03 and abs(yaw) < math.radians(4)
            if advance and aligned:
                xd = max(0.20, xd - 0.03 * 7 * DT)
            w.thruster_command(
                ThrusterCmd(
                    stamp=w.t,
                    surge_mps=0.5 * (p[2] - xd),
                    sway_mps=-0.4 * lat,
                    heave_mps=-1.0 * p[1],
                    yaw_radps=0.4 * yaw,
                    mode=32,
                )
            )
            log.append((w.t, tr))
        w.step(DT)
    return log


def quiet(scenario: str = "auv-iterative", **kw):
    """The scenario with the vehicle squarely in front of the marker (unless ``kw`` says)."""
    start = {"start_lateral_m": 0.0, "start_vertical_m": 0.0, "start_yaw_deg": 0.0}
    return make_world(scenario, 1, **{**start, **kw})


def test_aligned_start_sees_the_marker_squarely() -> None:
    w = quiet()
    tr = w.truth()
    assert tr.marker_quaternion_xyzw == pytest.approx((0.0, 0.0, 0.0, 1.0), abs=1e-9)
    # the marker is b/2 to the right of the left camera, 0.95 m ahead
    assert tr.marker_position_m == pytest.approx((w.b / 2, 0.0, 0.95), abs=1e-9)
    assert tr.phase == "free" and not tr.held


@pytest.mark.parametrize(
    "axis, index, sign",
    [("surge_mps", 0, 1.0), ("sway_mps", 1, 1.0), ("heave_mps", 2, 1.0), ("surge_mps", 0, -1.0)],
)
def test_thrust_commands_move_the_vehicle_the_right_way(axis: str, index: int, sign: float):
    w = quiet()
    p0 = w.truth().vehicle_position_m
    steer(w, 3.0, **{axis: 0.05 * sign})
    tr = w.truth()
    moved = np.array(tr.vehicle_position_m) - np.array(p0)
    assert sign * moved[index] > 0.05
    others = [i for i in range(3) if i != index]
    assert np.all(np.abs(moved[others]) < 0.005)
    # the body velocity settles near the command (first-order thrusters, velocity loop)
    assert tr.extras["velocity_body"][index] == pytest.approx(0.05 * sign, abs=0.01)


def test_yaw_rate_turns_the_vehicle_and_the_marker_moves_opposite() -> None:
    w = quiet()
    steer(w, 2.0, yaw_radps=0.05)
    tr = w.truth()
    assert tr.vehicle_yaw_rad > 0.05  # counter-clockwise seen from above (REP-103)
    # turning left moves the marker to the right in the image
    assert tr.marker_position_m[0] > w.b / 2 + 0.02


def test_inertia_lags_and_overshoots_nothing_without_command() -> None:
    w = quiet()
    w.thruster_command(ThrusterCmd(stamp=0.0, surge_mps=0.1, mode=32))
    w.step(0.1)
    assert 0 < w.truth().extras["velocity_body"][0] < 0.05  # not instantaneous
    steer(w, 0.0)
    stopped = quiet()
    steer(stopped, 5.0)  # zero command: the vehicle stays
    assert np.allclose(stopped.truth().vehicle_position_m, (-0.95, 0.0, 0.0), atol=1e-9)


def test_current_drifts_a_vehicle_that_does_not_fight_it() -> None:
    w = quiet(water__current_mps=(0.0, 0.05, 0.0))
    w.thruster_command(ThrusterCmd(stamp=0.0, mode=0))
    for _ in range(int(5.0 / DT)):
        w.step(DT)
    assert w.truth().vehicle_position_m[1] > 0.05


def test_servo_docks_and_counts_dockings() -> None:
    w = make_world("auv-iterative", 2)
    log = servo(w, 40.0)
    phases = [tr.phase for _, tr in log]
    assert "inserting" in phases and "docked" in phases
    tr = w.truth()
    assert tr.held and tr.extras["dockings"] == 1
    assert tr.extras["distance_m"] == pytest.approx(w.a.d_f_m, abs=0.01)
    assert abs(tr.extras["lateral_m"]) < 0.01
    # back out and come in again: a second docking
    servo(w, 12.0, xd0=0.6, advance=False)
    assert not w.truth().held and w.truth().phase == "free"
    servo(w, 40.0)
    assert w.truth().extras["dockings"] == 2


def test_misaligned_poles_hit_the_face_and_block() -> None:
    w = quiet(start_distance_m=0.4, start_lateral_m=0.07)
    steer(w, 10.0, surge_mps=0.05)
    tr = w.truth()
    assert tr.phase == "blocked" and not tr.held
    assert tr.extras["distance_m"] == pytest.approx(w.a.d_f_m + 0.02, abs=0.002)


def test_push_displaces_the_vehicle_in_sway_and_yaw() -> None:
    w = make_world("auv-push", 1)
    p = w.a.push
    assert p is not None
    servo(w, p.t_s - 0.5, advance=False)
    before = w.truth()
    servo(w, p.duration_s + 2.5, advance=False)
    after = w.truth()
    dy = after.vehicle_position_m[1] - before.vehicle_position_m[1]
    dyaw = after.vehicle_yaw_rad - before.vehicle_yaw_rad
    assert dy > 0.05 and math.degrees(dyaw) > 3.0


def test_ins_error_grows_and_reset_clears_it() -> None:
    w = make_world("auv-ins-reset", 3)
    steer(w, 30.0)
    tr = w.truth()
    assert tr.ins_error_m > 0.1
    nav = w.nav_pose()
    true = np.array(tr.vehicle_position_m)
    assert np.linalg.norm(np.array(nav.position_m) - true) == pytest.approx(tr.ins_error_m)
    w.nav_reset(NavReset(stamp=w.t, position_m=tuple(true), yaw_rad=tr.vehicle_yaw_rad))
    assert w.truth().ins_error_m < 1e-9 and w.nav_pose().resets == 1
    steer(w, 5.0)
    assert 0 < w.truth().ins_error_m < tr.ins_error_m  # drifts again, from zero


def test_auv_world_is_deterministic() -> None:
    a, b = make_world("auv-push", 9), make_world("auv-push", 9)
    la = servo(a, 16.0, advance=False)
    lb = servo(b, 16.0, advance=False)
    assert [x[1].model_dump() for x in la] == [x[1].model_dump() for x in lb]
    assert np.array_equal(a.render_stereo()[0], b.render_stereo()[0])
    assert a.nav_pose() == b.nav_pose()
