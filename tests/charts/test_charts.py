"""The charts on a virtual clock, fed with messages we write ourselves."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
from cormorant.charts.diagram import describe, to_mermaid
from cormorant.charts.loader import ChartError, chart_path, load_chart
from cormorant.charts.logic import ChartLogic, chart_calls
from cormorant.charts.outputs import ListOutputs
from cormorant.charts.profiles import profile_of
from cormorant.charts.service import ChartService
from cormorant.clock import VirtualClock
from cormorant.config import Settings
from cormorant.freshness import deadlines
from cormorant.msgs.types import (
    GearResult,
    MarkerResult,
    NavPose,
    Obstruction,
    PressureSample,
)

from tests.charts.helpers import clamp, gear, land_and_lock, op, tactile
from tests.conftest import Feed

DOCS = Path(__file__).resolve().parents[2] / "docs" / "statecharts"


def test_uaav_nominal_clamps_after_vision_and_touch_then_releases(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    assert svc.configuration == ["station", "operating", "approach"]
    land_and_lock(svc, feed)
    closes = [c for c in out.clamps if c.action == "close"]
    assert closes and all(c.target_gap_m >= 0.2 + 0.012 - 0.002 - 1e-9 for c in closes)
    assert closes[-1].speed_mps == Settings().clamp.close_speed_mps  # the last part is gradual
    assert out.clamps[-1].action == "stop"  # load rise stops the jaws early
    feed.run(3.0)
    feed.send(tactile("release_intent", state="interaction"))
    assert svc.leaf == "opening" and out.clamps[-1].action == "open"
    feed.run(2.0)
    feed.send(clamp(0.36, limit_open=True))
    assert svc.leaf == "detaching"
    feed.run(1.0)
    feed.send(tactile("detached", state="empty", total=0.0))
    assert svc.leaf == "approach"
    end = [e for e in out.events if e.kind == "trial" and e.name == "end"][0]
    assert end.values["outcome"] == "released"
    assert end.values["clamp_time_s"] == pytest.approx(2.0)
    assert end.values["release_time_s"] == pytest.approx(3.0)
    kinds = {(e.kind, e.target) for e in out.events}
    assert ("transition", "clamping") in kinds and ("transition", "locked") in kinds
    locked = next(e for e in out.events if e.target == "locked")
    assert locked.values["load_n"] == pytest.approx(22.0) and locked.reason
    assert not [e for e in out.events if e.kind in ("fault", "alarm")]  # all inputs kept fresh


def test_contact_without_vision_never_closes(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    feed.send(tactile("contact", state="contact"))
    assert svc.leaf == "approach"
    assert not [c for c in out.clamps if c.action == "close"]
    assert any(e.kind == "refusal" and "without the gear" in e.reason for e in out.events)


def test_vision_without_contact_waits_and_times_out(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    feed.send(gear())
    assert svc.leaf == "touchdown"
    timeout = Settings().charts.touchdown_timeout_s
    assert feed.run(timeout + 0.1, until=lambda: svc.leaf == "approach")
    assert not [c for c in out.clamps if c.action == "close"]


def test_an_old_gear_does_not_confirm_while_results_keep_arriving(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    feed.send(gear())
    feed.send(GearResult(stamp=0.0, detected=False))  # frames processed, the gear not seen
    feed.run(Settings().charts.vision_confirm_age_s + 0.2)
    feed.send(tactile("contact", state="contact"))
    assert svc.leaf == "touchdown"
    assert not [c for c in out.clamps if c.action == "close"]


def test_processed_frames_without_the_gear_while_locked_are_an_emergency_release(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    land_and_lock(svc, feed)
    feed.send(GearResult(stamp=0.0, detected=False, rejected="no skids"))
    t_v = Settings().charts.vision_lost_s
    assert feed.run(t_v + 0.2, until=lambda: svc.leaf == "emergency")
    last = out.clamps[-1]
    assert last.action == "open" and last.source == "emergency" and "vision" in last.reason
    em = next(e for e in out.events if e.kind == "emergency")
    assert "vision lost" in em.reason and em.values["no_gear_s"] >= t_v - 0.11


def test_static_load_and_clamp_fault_are_emergencies(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    land_and_lock(svc, feed)
    feed.send(tactile("static_load"))
    assert svc.leaf == "emergency" and out.clamps[-1].source == "emergency"
    assert svc.command(op("reset")).accepted
    assert svc.leaf == "approach"
    feed.send(clamp(0.36, fault="stall"))
    assert svc.leaf == "emergency"


def test_driver_loss_is_an_emergency_and_blocks_the_reset(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    for d in ("stereo", "pressure", "clamp"):
        svc.driver_alive(d, True)
    feed.send(gear())
    assert svc.leaf == "touchdown"
    svc.driver_alive("stereo", False)
    assert svc.leaf == "emergency"
    assert "stereo" in next(e for e in out.events if e.kind == "emergency").reason
    reply = svc.command(op("reset"))
    assert not reply.accepted and "stereo" in reply.reason
    svc.driver_alive("stereo", True)
    assert svc.command(op("reset")).accepted


def test_a_contact_before_vision_closes_on_the_first_gear_result_in_the_zone(uaav) -> None:  # type: ignore[no-untyped-def]
    """Vision is the slower input: when the contact comes first, the gear result that sees the
    gear in the zone confirms both, and the jaws close on it, not on the result after."""
    svc, feed, out = uaav
    feed.send(tactile("contact", state="contact"))
    assert svc.leaf == "approach" and not out.clamps or out.clamps[-1].action != "close"
    feed.send(gear())
    assert svc.leaf == "clamping"
    assert out.clamps[-1].action == "close", out.clamps[-1]
    assert svc.logic.closed_without_confirmation == 0


def test_operator_commands_go_through_the_chart(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    r = svc.command(op("close"))
    assert not r.accepted and "not allowed in approach" in r.reason
    feed.send(gear())
    r = svc.command(op("close"))
    assert not r.accepted and "tactile contact" in r.reason
    assert svc.command(op("release")).accepted is False
    feed.send(tactile("contact", state="contact"))
    assert svc.leaf == "clamping"
    r = svc.command(op("stop"))
    assert r.accepted and svc.leaf == "touchdown" and out.clamps[-1].action == "stop"
    r = svc.command(op("close", target_gap_m=0.01))
    assert r.accepted and svc.leaf == "clamping"
    assert all(c.target_gap_m >= 0.2 for c in out.clamps if c.action == "close")
    assert svc.command(op("estop")).accepted and svc.leaf == "emergency"
    assert svc.command(op("estop")).accepted  # reachable from emergency too
    feed.stop("gear")
    assert svc.command(op("reset")).accepted and svc.leaf == "approach"


def test_operator_release_opens_a_locked_clamp(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    land_and_lock(svc, feed)
    r = svc.command(op("release", operator="ana"))
    assert r.accepted and svc.leaf == "opening"
    assert out.clamps[-1].action == "open" and out.clamps[-1].source == "operator"


def test_state_is_published_on_change_and_every_second(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    n = len(out.states)
    feed.send(gear())
    assert out.states[-1].leaf == "touchdown" and len(out.states) == n + 1
    feed.run(1.01)
    assert len(out.states) == n + 2 and out.states[-1].active[-1] == "touchdown"


# -- auv ------------------------------------------------------------------------------------------
class Kinematic:
    """A first-order vehicle: its pose relative to the marker moves with the commanded velocity."""

    def __init__(self, x: float, y: float, z: float, yaw_deg: float) -> None:
        self.x, self.y, self.z, self.yaw = x, y, z, math.radians(yaw_deg)
        self.push: tuple[float, float, float] | None = None

    def step(self, out: ListOutputs, dt: float) -> None:
        if out.thruster_cmds:
            v = out.thruster_cmds[-1]
            self.x -= v.surge_mps * dt
            self.y -= v.sway_mps * dt
            self.z -= v.heave_mps * dt
            self.yaw += v.yaw_radps * dt
        if self.push is not None:
            self.x, self.y, self.yaw = self.push
            self.push = None

    def marker(self, t: float) -> MarkerResult:
        q = (0.0, math.sin(self.yaw / 2), 0.0, math.cos(self.yaw / 2))
        return MarkerResult(
            stamp=t,
            detected=True,
            fitness=0.6,
            position_m=(-self.y, -self.z, self.x),
            quaternion_xyzw=q,
        )


def run_auv(
    svc: ChartService,
    clk: VirtualClock,
    out: ListOutputs,
    veh: Kinematic,
    seconds: float,
    until=None,
) -> None:  # type: ignore[no-untyped-def]
    dt = 1 / 30
    for _ in range(int(seconds / dt)):
        clk.advance(dt)
        veh.step(out, dt)
        svc.handle(veh.marker(clk.now()))
        svc.handle(NavPose(stamp=clk.now(), position_m=(0.3, 0.1, 0.0), yaw_rad=0.0))
        if until is not None and until():
            return


def test_auv_servo_advance_dock_reset_launch() -> None:
    clk, out = VirtualClock(0.0), ListOutputs()
    svc = ChartService(Settings(), clk, out, "auv")
    assert svc.leaf == "approach"
    veh = Kinematic(0.95, 0.08, -0.03, 8.0)
    run_auv(svc, clk, out, veh, 60, until=lambda: svc.logic.dockings >= 1)
    assert svc.leaf == "locked"
    seen = [e.target for e in out.events if e.kind == "transition"]
    assert seen[:5] == ["approach", "visual_servo", "advance", "touchdown", "locked"]
    adv = next(e for e in out.events if e.target == "advance")
    assert adv.values["held_s"] == pytest.approx(0.165)
    assert out.resets
    x_d = Settings().control.docked_position_m[0]
    assert out.resets[-1].position_m[0] == pytest.approx(x_d, abs=0.011)
    assert {c.mode for c in out.thruster_cmds} == {32}
    run_auv(svc, clk, out, veh, 60, until=lambda: svc.leaf == "visual_servo")
    assert veh.x >= 0.55
    end = next(e for e in out.events if e.kind == "trial" and e.name == "end")
    assert end.values["outcome"] == "docked" and end.values["docking_time_s"] > 10


def test_auv_push_breaks_the_conditions_freezes_x_d_and_recovers() -> None:
    clk, out = VirtualClock(0.0), ListOutputs()
    svc = ChartService(Settings(), clk, out, "auv")
    veh = Kinematic(0.6, 0.0, 0.0, 0.0)
    run_auv(svc, clk, out, veh, 5)
    assert svc.leaf == "advance"
    veh.push = (veh.x + 0.05, 0.2, math.radians(16))
    run_auv(svc, clk, out, veh, 0.1)
    assert svc.leaf == "visual_servo"
    frozen = svc.logic.setpoint.x_d_m
    run_auv(svc, clk, out, veh, 0.5)
    assert svc.logic.setpoint.x_d_m == pytest.approx(frozen)
    broken = next(e for e in out.events if e.reason.startswith("docking condition broken"))
    assert abs(broken.values["dy_m"]) > 0.1
    run_auv(svc, clk, out, veh, 60, until=lambda: svc.logic.dockings >= 1)
    assert svc.logic.dockings == 1


def test_auv_emergency_stops_and_backs_off_until_reset() -> None:
    clk, out = VirtualClock(0.0), ListOutputs()
    svc = ChartService(Settings(), clk, out, "auv")
    svc.driver_alive("stereo", True)
    veh = Kinematic(0.6, 0.0, 0.0, 0.0)
    run_auv(svc, clk, out, veh, 3)
    svc.driver_alive("stereo", False)
    assert svc.leaf == "emergency"
    run_auv(svc, clk, out, veh, 1)
    assert out.thruster_cmds[-1].surge_mps < 0 and out.thruster_cmds[-1].sway_mps == 0
    run_auv(svc, clk, out, veh, 3)
    assert out.thruster_cmds[-1].surge_mps == 0.0 and out.thruster_cmds[-1].mode == 0
    assert not svc.command(op("reset")).accepted
    svc.driver_alive("stereo", True)
    assert svc.command(op("reset")).accepted and svc.leaf == "approach"


def test_auv_marker_lost_falls_back_to_navigation() -> None:
    clk, out = VirtualClock(0.0), ListOutputs()
    svc = ChartService(Settings(), clk, out, "auv")
    svc.handle(Kinematic(0.9, 0.1, 0.0, 0.0).marker(0.0))
    assert svc.leaf == "visual_servo"
    clk.advance(Settings().control.marker_lost_s + 0.1)
    svc.tick()
    assert svc.leaf == "approach"
    svc.handle(NavPose(stamp=0.0, position_m=(-1.0, 0.0, 0.0), yaw_rad=0.0))
    clk.advance(0.1)
    svc.tick()
    assert out.thruster_cmds[-1].mode == 30 and out.thruster_cmds[-1].surge_mps > 0


# -- files, diagrams, description -----------------------------------------------------------------
@pytest.mark.parametrize("profile", ["uaav", "auv"])
def test_committed_diagram_is_current(profile: str) -> None:
    committed = (DOCS / f"{profile}.mmd").read_text()
    assert committed == to_mermaid(profile), (
        f"docs/statecharts/{profile}.mmd is stale: regenerate with "
        f"`cormorant serve --diagram {profile} > docs/statecharts/{profile}.mmd`"
    )


@pytest.mark.parametrize("profile", ["uaav", "auv"])
def test_both_profiles_share_the_vocabulary_and_emergency_is_everywhere(profile: str) -> None:
    d = describe(profile)
    names = {s["name"] for s in d["states"]}
    vocab = {
        "approach",
        "visual_servo",
        "docking",
        "advance",
        "touchdown",
        "clamping",
        "locked",
        "release",
        "opening",
        "detaching",
        "emergency",
    }
    assert vocab <= names
    parents = {s["name"]: s["parent"] for s in d["states"]}
    for s in vocab - {"emergency"}:
        p = s
        while parents[p] not in (None, "operating"):
            p = parents[p]
        assert parents[p] == "operating", s  # so operating --> emergency covers it
    assert any(t["source"] == "operating" and t["target"] == "emergency" for t in d["transitions"])
    assert any(
        t["source"] == "emergency" and t["event"] == "op_reset" and t["target"]
        for t in d["transitions"]
    )
    docking = next(s for s in d["states"] if s["name"] == "docking")
    assert docking["children"] == ["advance", "touchdown", "clamping"]


@pytest.mark.parametrize("profile", ["uaav", "auv"])
def test_the_chart_sees_the_marked_guards_and_actions_only(profile: str) -> None:
    """What a chart may call is marked where it is defined (@guard, @action): its own profile's
    marks are all named in its chart file, the common ones in one chart file at least, and no
    other method (an input handler, a helper) is in the chart's context."""
    spec = profile_of(profile)
    own = set(chart_calls(spec.logic)) - set(chart_calls(ChartLogic))
    text = chart_path(profile).read_text()
    assert own and not [n for n in own if not re.search(rf"\b{n}\b", text)]
    both = chart_path("uaav").read_text() + chart_path("auv").read_text()
    assert not [n for n in chart_calls(ChartLogic) if not re.search(rf"\b{n}\b", both)]
    svc = ChartService(Settings(), VirtualClock(0.0), ListOutputs(), profile)
    context = svc.logic.context()
    assert set(context) == set(chart_calls(spec.logic))
    assert "clear_hold" not in context and "control_tick" not in context
    assert not any(name.startswith("on_") for name in context)


def test_bad_chart_files_give_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(ChartError, match="unknown profile"):
        load_chart("boat")
    with pytest.raises(ChartError, match="does not exist"):
        load_chart("uaav", tmp_path)
    (tmp_path / "uaav.yaml").write_text("statechart: [1, 2")
    with pytest.raises(ChartError, match="cannot be loaded"):
        load_chart("uaav", tmp_path)


def test_locked_gear_must_stay_seen_a_rejected_view_is_not_the_gear(uaav) -> None:  # type: ignore[no-untyped-def]
    """While locked, T_v is restarted only by a detected gear: a big structure that breaks the
    priors (what the jaws and skids looked like before the pipeline left the jaws out) is not
    the held gear."""
    svc, feed, out = uaav
    land_and_lock(svc, feed)
    t_v = Settings().charts.vision_lost_s
    rejected = GearResult(stamp=0.0, detected=False, points=5000, rejected="breaks the priors")
    for _ in range(3):  # seen now and then: each sighting restarts T_v
        feed.send(rejected)
        feed.run(t_v * 0.6)
        feed.send(gear())
        feed.run(0.1)
    assert svc.leaf == "locked"
    feed.send(rejected)
    assert feed.run(t_v * 1.2, until=lambda: svc.leaf == "emergency")
    # and a rejected view never confirms a close
    assert svc.command(op("reset")).accepted
    feed.send(tactile("contact", state="contact"))
    assert svc.leaf == "approach"


def obstructed(kind: str = "strand", x: float = 0.12) -> GearResult:
    """A gear in the zone with something between a jaw and a skid."""
    return gear(
        obstructions=[
            Obstruction(
                kind=kind,  # type: ignore[arg-type]
                center_m=(0.1, 0.05, 0.4),
                center_platform_m=(x, 0.03, 0.02),
                length_m=0.06,
                width_m=0.004,
                height_m=0.03,
                points=120,
            )
        ],
    )


def test_uaav_never_closes_while_something_lies_in_the_jaws_sweep(uaav) -> None:  # type: ignore[no-untyped-def]
    """Vision and touch confirm, but a strand lies between a jaw and a skid: no close, whatever
    the event (contact, gear, operator), with the obstruction in the refusal; once the sweep is
    clear the jaws close, and a stone seen while they close stops them."""
    svc, feed, out = uaav
    feed.send(obstructed())
    assert svc.leaf == "touchdown"
    feed.run(0.1)
    feed.send(tactile("contact", state="contact"))
    feed.run(0.3)  # the results keep reporting the strand
    assert svc.leaf == "touchdown"
    assert not svc.command(op("close")).accepted
    assert not [c for c in out.clamps if c.action == "close"]
    blocked = [e for e in out.events if e.kind == "refusal" and "in the jaws' sweep" in e.reason]
    assert blocked and "net strand" in blocked[0].reason and "x 120 mm" in blocked[0].reason
    assert blocked[0].values["obstruction"] == "strand"
    feed.send(gear(sweep_checked=False))  # results that did not see the sweep: no close
    feed.run(0.3)
    assert svc.leaf == "touchdown"
    feed.send(gear())  # the strand is not seen: it may have drifted away, or be missed
    feed.run(0.1)
    assert svc.leaf == "touchdown"
    feed.run(Settings().charts.sweep_clear_s)  # nothing in the sweep for sweep_clear_s
    assert svc.leaf == "clamping"
    assert out.clamps[-1].action == "close"
    feed.run(0.2)
    feed.send(obstructed("debris", -0.13))
    assert svc.leaf == "touchdown" and out.clamps[-1].action == "stop"
    assert "debris" in out.clamps[-1].reason
    assert svc.logic.closed_without_confirmation == 0


def test_uaav_after_a_release_the_departing_gear_is_no_new_landing(uaav) -> None:  # type: ignore[no-untyped-def]
    """The released gear still seen in the touchdown zone does not start a touchdown; once it
    has left the zone (or a fresh contact came) the next landing does."""
    svc, feed, out = uaav
    land_and_lock(svc, feed)
    feed.run(3.0)
    feed.send(tactile("release_intent", state="interaction"))
    feed.run(2.0)
    feed.send(clamp(0.36, limit_open=True))
    assert svc.leaf == "detaching"
    feed.send(gear())  # lifting off, still low over the deck
    feed.send(tactile("detached", state="empty", total=0.0))
    assert svc.leaf == "approach"
    feed.run(1.0)  # still seen in the zone, result after result
    assert svc.leaf == "approach"
    feed.send(gear(in_zone=False))  # it rose out of the zone
    feed.run(0.2)
    feed.send(gear())  # a new landing
    assert svc.leaf == "touchdown"


def test_uaav_a_fresh_contact_after_a_release_is_a_new_landing(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    land_and_lock(svc, feed)
    feed.send(tactile("release_intent", state="interaction"))
    feed.run(2.0)
    feed.send(tactile("detached", state="empty", total=0.0))
    feed.send(clamp(0.36, limit_open=True))
    assert svc.leaf == "approach"
    feed.run(0.3)
    assert svc.leaf == "approach"
    feed.send(tactile("contact", state="contact"))  # a new vehicle landed
    feed.run(0.3)
    assert svc.leaf == "clamping"  # in the zone, touched, feasible, sweep clear


def test_a_restarted_service_with_the_clamp_closed_holds_and_never_opens() -> None:
    """A service (re)started while a vehicle is held commands nothing before it hears the
    clamp; the jaws are closed, so it resumes the hold (a trial of its own, an alarm), and the
    vehicle is released only as from any hold: here its release intent."""
    clk, out = VirtualClock(1000.0), ListOutputs()
    svc = ChartService(Settings(), clk, out, "uaav")
    feed = Feed(svc, clk)
    assert svc.leaf == "starting" and not out.clamps  # nothing commanded yet
    feed.send(PressureSample(stamp=0.0, forces_n=(5.0, 5.0, 5.0, 5.0)))
    feed.send(tactile(state="stable", total=20.0))
    feed.send(clamp(0.215, load=22.0))
    assert svc.leaf == "locked"
    feed.run(2.0)
    assert not out.clamps, out.clamps  # no open, no close: the jaws stay as they are
    start = next(e for e in out.events if e.kind == "trial" and e.name == "start")
    assert start.values["resumed"] is True
    alarm = next(e for e in out.events if e.name == "holding")
    assert alarm.kind == "alarm" and alarm.values["input"] == "restart"
    feed.send(tactile("release_intent", state="interaction", total=30.0))
    assert svc.leaf == "opening" and out.clamps[-1].action == "open"
    assert any(e.name == "hold_cleared" and e.values["input"] == "restart" for e in out.events)


def test_a_started_service_with_the_clamp_open_goes_to_approach() -> None:
    clk, out = VirtualClock(1000.0), ListOutputs()
    svc = ChartService(Settings(), clk, out, "uaav")
    svc.handle(clamp(0.36, limit_open=True))
    assert svc.leaf == "approach" and not out.clamps  # open already: nothing to command


def test_each_profile_declares_the_result_it_perceives_by_and_its_camera_mount() -> None:
    """The views (page, replay, Foxglove) ask the declaration, not the profile's name."""
    from cormorant.charts.profile import Profile

    assert profile_of("uaav").streams[profile_of("uaav").vision] is GearResult
    assert profile_of("auv").streams[profile_of("auv").vision] is MarkerResult
    assert (profile_of("uaav").camera_mount, profile_of("auv").camera_mount) == ("up", "forward")
    uaav = profile_of("uaav")
    fields = {f: getattr(uaav, f) for f in uaav.__dataclass_fields__}
    with pytest.raises(ValueError, match="vision 'marker' is none of its streams"):
        Profile(**{**fields, "vision": "marker"})


# -- the clamp test (the pre-trial checklist's clamp step) ----------------------------------------
def test_uaav_clamp_test_closes_the_empty_clamp_to_its_limit_and_opens_it_again(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    c = Settings().clamp
    trial = svc.logic.trial_id
    r = svc.command(op("clamp_test", operator="ana"))
    assert r.accepted and svc.leaf == "test_closing", r
    close = out.clamps[-1]
    assert close.action == "close" and close.source == "operator"
    assert close.target_gap_m == pytest.approx(c.gap_min_m)
    assert close.max_load_n == pytest.approx(c.hold_load_n)
    feed.send(clamp(0.2, moving=True))
    feed.run(0.5)
    assert svc.leaf == "test_closing"
    feed.send(clamp(c.gap_min_m, limit_closed=True))
    assert svc.leaf == "test_opening" and out.clamps[-1].action == "open"
    feed.run(0.5)
    feed.send(clamp(0.2, moving=True))
    assert svc.leaf == "test_opening"
    feed.send(clamp(c.gap_open_m, limit_open=True))
    assert svc.leaf == "approach"
    moves = [(e.target, e.reason) for e in out.events if e.kind == "transition"]
    assert ("test_opening", "clamp test - closed limit reached") in moves, moves
    assert ("approach", "clamp test - open limit reached") in moves, moves
    # the trial being watched for is the same one: the test neither ends nor starts a trial
    assert svc.logic.trial_id == trial
    assert not [e for e in out.events if e.kind == "trial" and e.name == "end"]
    assert svc.logic.closed_without_confirmation == 0


@pytest.mark.parametrize(
    "setup, why",
    [
        ("contact", "the platform is not empty"),
        ("loaded", "the platform is not empty"),
        ("gear", "a gear is in the touchdown zone"),
        ("no_tactile", "no fresh tactile result"),
    ],
)
def test_uaav_clamp_test_is_refused_unless_the_platform_is_empty(
    uaav, setup: str, why: str
) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    if setup == "contact":  # touched, no gear seen: the chart stays in approach
        feed.send(tactile("contact", state="contact"))
    elif setup == "loaded":
        feed.send(tactile(state="stable", total=9.0))
    elif setup == "gear":  # seen in the zone, yet infeasible: approach, a gear on the deck
        feed.send(gear(feasible=False))
    else:
        feed.stop("tactile")
        feed.run(deadlines(Settings())["tactile"].deadline_s + 0.1)
    assert svc.leaf == "approach"
    n = len(out.clamps)
    r = svc.command(op("clamp_test", operator="ana"))
    assert not r.accepted and why in r.reason, r
    assert svc.leaf == "approach" and len(out.clamps) == n
    assert not [c for c in out.clamps if c.action == "close"]


def test_uaav_clamp_test_is_refused_with_a_vehicle_held(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    land_and_lock(svc, feed)
    n = len(out.clamps)
    r = svc.command(op("clamp_test"))
    assert not r.accepted and "not allowed in locked" in r.reason, r
    assert svc.leaf == "locked" and len(out.clamps) == n


def test_uaav_clamp_test_stops_and_opens_on_a_contact_or_a_load(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    assert svc.command(op("clamp_test")).accepted
    feed.send(clamp(0.25, moving=True))
    feed.run(0.3)
    feed.send(tactile("contact", state="contact"))
    assert svc.leaf == "test_opening" and out.clamps[-1].action == "open"
    assert any(e.kind == "refusal" and "contact on the platform" in e.reason for e in out.events)
    feed.send(tactile("detached", state="empty", total=0.0))
    feed.send(clamp(0.36, limit_open=True))
    assert svc.leaf == "approach"
    assert svc.command(op("clamp_test")).accepted
    feed.send(clamp(0.2, moving=True))
    feed.run(0.3)
    feed.send(clamp(0.12, moving=False, load=25.0))
    assert svc.leaf == "test_opening" and out.clamps[-1].action == "open"
    assert any(e.kind == "refusal" and "load on the jaws" in e.reason for e in out.events)


def test_uaav_clamp_test_that_never_reaches_its_limit_times_out_to_approach(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    assert svc.command(op("clamp_test")).accepted
    feed.send(clamp(0.3, moving=True))  # moving, never arriving
    limit = Settings().charts.clamp_timeout_s
    assert feed.run(limit + 0.5, until=lambda: svc.leaf == "approach")
    assert any(e.kind == "refusal" and "did not reach its limit" in e.reason for e in out.events)
