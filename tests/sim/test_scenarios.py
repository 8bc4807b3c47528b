"""Every scenario of the issue with its required outcome, as whole trials on a virtual clock.

``vision="pipeline"`` runs the real perception (gear pipeline on rendered stereo pairs, RM-GA,
tactile detector); ``vision="truth"`` feeds the chart the simulator's ground truth through the same
feasibility and closure computations, for the sweeps where the question is the decision logic.
Long variants are marked ``slow`` (``make test-slow``).
"""

from __future__ import annotations

import math

import pytest
from cormorant.config import ClampConfig, Settings
from cormorant.control.clamp import feasibility
from cormorant.freshness import deadlines
from cormorant.harness.trial import TrialSummary, run_trial


def closes(s: TrialSummary) -> list[dict]:  # type: ignore[type-arg]
    return [c for c in s.clamp_commands if c["action"] in ("close", "move")]


def assert_clean(s: TrialSummary) -> None:
    assert not s.errors, s.errors
    assert s.closes_without_confirmation == 0


# -- uaav ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("vision", [pytest.param("pipeline", marks=pytest.mark.slow), "truth"])
def test_uaav_nominal_docks_and_releases_within_the_papers_times(vision: str) -> None:
    """(The pipeline variant also runs, over the bus, in test_scenarios_bus.py.)"""
    s = run_trial("uaav", "uaav-nominal", vision=vision)
    assert_clean(s)
    assert s.outcome == "released", s.transitions
    targets = [t["target"] for t in s.transitions]
    for state in ("touchdown", "clamping", "locked", "opening"):
        assert state in targets
    assert s.clamp_time_s is not None and s.clamp_time_s <= 6.0  # seed 000: 6 s
    assert s.release_time_s is not None and s.release_time_s <= 5.5  # seed 000: 5.5 s
    gear_width = 0.12 + 2 * 0.008  # the scenario's skids: spacing + 2 r
    assert all(c["target_gap_m"] >= gear_width - ClampConfig().squeeze_m - 0.01 for c in closes(s))


@pytest.mark.parametrize(
    ("x", "y", "angle_deg"),
    [
        (0.0, 0.0, 38.0),
        (0.12, 0.0, 30.0),
        (0.14, 0.0, 20.0),
        (0.14, 0.0, 38.0),
        (0.05, 0.05, 38.0),
        (0.10, 0.10, 10.0),
    ],
)
def test_uaav_offset_clamps_exactly_where_eqs_1_to_3_allow(
    x: float, y: float, angle_deg: float
) -> None:
    s = run_trial(
        "uaav",
        "uaav-offset",
        vision="truth",
        duration_s=20.0,
        world_overrides={"offset_x_m": x, "offset_y_m": y, "angle_deg": angle_deg},
    )
    assert_clean(s)
    if closes(s):
        # it clamped: the pose that confirmed was feasible, and the trial went through
        assert s.outcome == "released", (s.outcome, s.transitions, s.emergencies)
        entered = next(t for t in s.transitions if t["target"] == "clamping")
        assert entered["reason"]
    else:
        assert s.outcome == "refused"
        infeasible = [r for r in s.refusals if "infeasible" in r["reason"]]
        assert infeasible and all(r["values"]["phi"] > 0 for r in infeasible)
    # the landing pose as planned: a landing eqs 1-3 clearly allow is clamped, a clearly
    # impossible one is refused (near Phi = 0 the shovel guide may move the gear either way)
    phi = feasibility(x, y, math.radians(angle_deg), ClampConfig()).phi_m
    if phi < -0.01:
        assert closes(s), f"feasible landing (Phi = {phi:.3f}) was not clamped"
    if phi > 0.01:
        assert not closes(s), f"infeasible landing (Phi = {phi:.3f}) was clamped"


def test_uaav_infeasible_landing_is_refused_with_the_reason() -> None:
    s = run_trial("uaav", "uaav-infeasible", vision="truth")
    assert_clean(s)
    assert s.outcome == "refused" and not closes(s)
    assert "Phi" in s.refusals[0]["reason"]


@pytest.mark.slow
def test_uaav_offset_with_the_real_pipeline() -> None:
    s = run_trial("uaav", "uaav-offset", vision="pipeline")
    assert_clean(s)
    assert s.outcome == "released"


def test_uaav_net_in_view_is_never_clamped() -> None:
    s = run_trial("uaav", "uaav-net", vision="pipeline", duration_s=4.0)
    assert_clean(s)
    assert not closes(s)
    assert s.outcome == "no_clamp"
    assert s.vision_frames >= 20


@pytest.mark.slow
def test_uaav_net_in_view_is_never_clamped_whole_scenario() -> None:
    s = run_trial("uaav", "uaav-net", vision="pipeline")
    assert_clean(s)
    assert not closes(s) and s.outcome == "no_clamp"


@pytest.mark.parametrize("vision", ["pipeline", "truth"])
def test_uaav_debris_static_load_is_an_emergency_release(vision: str) -> None:
    s = run_trial("uaav", "uaav-debris", vision=vision)
    assert_clean(s)
    assert s.outcome == "emergency" and not closes(s)
    assert "static load" in s.emergencies[0]["reason"]
    last = s.clamp_commands[-1]
    assert last["action"] == "open" and last["source"] == "emergency"


@pytest.mark.parametrize("vision", ["pipeline", "truth"])
def test_uaav_camera_loss_while_locked_holds_the_vehicle_until_its_release_intent(
    vision: str,
) -> None:
    s = run_trial("uaav", "uaav-camera-loss", vision=vision)
    assert_clean(s)
    assert s.faults and s.faults[0]["device"] == "stereo"
    t_fault = s.faults[0]["t"]
    locked = next(t for t in s.transitions if t["target"] == "locked")
    assert locked["t"] < t_fault
    assert not s.emergencies and s.outcome == "released"
    opened = [c for c in s.clamp_commands if c["action"] == "open" and c["t"] > locked["t"]]
    assert opened and opened[0]["source"] == "service" and "release" in opened[0]["reason"]
    released = next(t for t in s.transitions if t["source"] == "locked")
    assert released["event"] == "release_intent"
    # the gear results stop with the camera: stale within their deadline and a frame or two
    deadline = deadlines(Settings())["gear"].deadline_s
    stale = next(a for a in s.alarms if a["name"] == "sensor_stale")
    assert stale["values"]["stream"] == "gear" and stale["t"] - t_fault <= deadline + 0.2
    held_for = {a["values"]["input"] for a in s.alarms if a["name"] == "holding"}
    assert {"gear", "stereo"} <= held_for  # the stale stream, then the lost driver


def test_uaav_turbid_water_still_docks_and_releases() -> None:
    s = run_trial("uaav", "uaav-turbid", vision="pipeline")
    assert_clean(s)
    assert s.outcome == "released"
    assert s.clamp_time_s is not None and s.clamp_time_s <= 6.0


# -- auv -----------------------------------------------------------------------------------------
def test_auv_iterative_ten_dockings_in_a_row() -> None:
    s = run_trial("auv", "auv-iterative", vision="truth", dockings=10)
    assert_clean(s)
    assert s.dockings == 10 and s.outcome == "docked"
    assert len(s.docking_times_s) == 10
    assert not s.emergencies


@pytest.mark.slow
def test_auv_one_docking_with_rmga_vision() -> None:
    s = run_trial("auv", "auv-iterative", vision="pipeline", dockings=1)
    assert_clean(s)
    assert s.dockings == 1 and s.outcome == "docked"
    targets = [t["target"] for t in s.transitions]
    assert targets[:4] == ["visual_servo", "advance", "touchdown", "locked"]


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_auv_iterative_ten_dockings_with_rmga_vision() -> None:
    s = run_trial("auv", "auv-iterative", vision="pipeline", dockings=10)
    assert_clean(s)
    assert s.dockings == 10


@pytest.mark.parametrize("vision", ["truth", pytest.param("pipeline", marks=pytest.mark.slow)])
def test_auv_push_falls_back_to_servo_recovers_and_docks(vision: str) -> None:
    s = run_trial("auv", "auv-push", vision=vision)
    assert_clean(s)
    broken = [t for t in s.transitions if t["target"] == "visual_servo" and t["t"] > 14.0]
    assert broken, s.transitions
    assert "docking condition broken" in broken[0]["reason"]
    assert s.outcome == "docked" and s.dockings == 1
    assert any(t["target"] == "advance" and t["t"] > broken[0]["t"] for t in s.transitions)


@pytest.mark.parametrize("vision", ["truth", pytest.param("pipeline", marks=pytest.mark.slow)])
def test_auv_ins_error_is_reset_at_docking(vision: str) -> None:
    s = run_trial("auv", "auv-ins-reset", vision=vision)
    assert_clean(s)
    assert s.outcome == "docked" and s.dockings >= 1
    assert s.ins_errors and all(e["after_m"] is not None for e in s.ins_errors)
    for e in s.ins_errors:
        assert e["after_m"] <= 0.005  # the issue: error after reset <= 5 mm
        assert e["before_m"] > 5 * e["after_m"]
    approach = [t for t in s.transitions if t["source"] == "approach"]
    assert approach and approach[0]["target"] == "visual_servo"  # mode 30 -> 32 on the marker


# -- the gear among clutter ------------------------------------------------------------------------
@pytest.mark.parametrize("vision", [pytest.param("pipeline", marks=pytest.mark.slow), "truth"])
def test_uaav_pebbles_beside_and_between_the_skids_block_nothing(vision: str) -> None:
    """Pebbles and shells between the skids and beyond their ends, none in the jaws' sweep: the
    landing docks and releases as the nominal one does, and their weight is no static load."""
    s = run_trial("uaav", "uaav-gear-debris", vision=vision)
    assert_clean(s)
    assert s.outcome == "released", (s.transitions, s.refusals, s.emergencies)
    assert s.clamp_time_s is not None and s.clamp_time_s <= 6.0


@pytest.mark.parametrize("vision", ["pipeline", "truth"])
def test_uaav_a_shell_between_a_jaw_and_a_skid_is_never_clamped(vision: str) -> None:
    """The gear is seen and touched, but a shell or pebble lies in the jaws' path: the chart
    refuses to close, saying what and where, for as long as it lies there."""
    s = run_trial(
        "uaav",
        "uaav-gear-debris",
        vision=vision,
        duration_s=8.0,
        world_overrides={"clutter__in_sweep": (1, 2)},
    )
    assert_clean(s)
    assert not closes(s)
    assert "touchdown" in [t["target"] for t in s.transitions]
    blocked = [r for r in s.refusals if "in the jaws' sweep" in r["reason"]]
    assert blocked and "debris" in blocked[0]["reason"], s.refusals
    assert blocked[0]["values"]["obstruction"] == "debris"


def test_uaav_a_net_in_the_jaws_sweep_is_never_clamped() -> None:
    """A net drifting low over the landed gear, strands hanging between the skids and the
    jaws: measured through the net, refused because of it; the jaws never close on it."""
    s = run_trial("uaav", "uaav-gear-net", vision="pipeline", duration_s=8.0)
    assert_clean(s)
    assert not closes(s)
    assert any("net strand in the jaws' sweep" in r["reason"] for r in s.refusals), s.refusals
