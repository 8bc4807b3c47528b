"""Stale inputs as the charts see them: each state's reaction, both profiles, on a virtual clock.

A stream silent past its freshness deadline is a ``sensor_stale`` fault event naming it (and a
chart event), its return ``sensor_fresh``. While locked nothing but an operator, the vehicle's
release intent, a static load or T_v of processed frames without the gear opens the clamp: a
stale input, a lost driver, a clamp fault or a slow station hold the vehicle with an alarm.
"""

from __future__ import annotations

import math

import pytest
from cormorant.charts.outputs import ListOutputs
from cormorant.charts.service import ChartService
from cormorant.clock import VirtualClock
from cormorant.config import Settings
from cormorant.freshness import deadlines
from cormorant.msgs.types import (
    ClampStatus,
    MarkerResult,
    NavPose,
)

from tests.charts import helpers
from tests.charts.helpers import clamp, gear, land, named, op, tactile
from tests.conftest import Feed, SteppedClock

S = Settings()
DEADLINE_S = S.freshness.floor_s  # the drivers' streams' deadline with the shipped rates
DL = {name: d.deadline_s for name, d in deadlines(S).items()}  # every stream's
T_V = S.charts.vision_lost_s


def land_and_lock(svc: ChartService, feed: Feed) -> None:
    """Landed and locked with one closing step (:func:`tests.charts.helpers.land_and_lock`)."""
    helpers.land_and_lock(svc, feed, gaps_m=(0.3,))


def opened(out: ListOutputs, since: int = 0) -> list[ClampStatus]:
    return [c for c in out.clamps[since:] if c.action == "open"]


# -- the events ------------------------------------------------------------------------------------
def test_a_silent_stream_is_a_stale_event_naming_it_and_its_return_a_fresh_one(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    feed.stop("pressure")
    feed.run(1.0)
    [stale] = named(out, "sensor_stale")
    assert stale.kind == "fault" and stale.values["stream"] == "pressure"
    assert stale.values["key"] == "sensor/pressure"
    assert stale.values["deadline_s"] == DEADLINE_S
    assert DEADLINE_S < stale.values["age_s"] <= DEADLINE_S + 2 * feed.dt
    assert stale.reason.startswith("pressure stale: nothing for ")
    assert "stale" in stale.model_dump_json() and "pressure" in stale.model_dump_json()
    assert svc.info()["freshness"]["pressure"]["stale"]
    feed.start("pressure")
    feed.run(0.1)
    [fresh] = named(out, "sensor_fresh")
    assert fresh.kind == "fault" and fresh.values["stream"] == "pressure"
    assert fresh.values["age_s"] == pytest.approx(1.0, abs=0.05)
    assert not svc.info()["freshness"]["pressure"]["stale"]
    assert svc.runtime.last_event == "sensor_fresh"  # the chart heard both


def test_a_stream_never_heard_is_reported_after_the_grace_but_moves_no_state(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav  # pressure, tactile and the clamp arrive; no gear result ever
    feed.run(S.freshness.startup_grace_s - 0.5)
    assert not named(out, "sensor_stale")
    feed.run(1.0)
    [stale] = named(out, "sensor_stale")
    assert stale.values["stream"] == "gear" and stale.values["age_s"] is None
    assert "never heard" in stale.reason
    assert svc.leaf == "approach" and svc.runtime.last_event != "sensor_stale"
    feed.send(gear())  # its first result: fresh, and a landing can begin
    assert named(out, "sensor_fresh", stream="gear") and svc.leaf == "touchdown"


def test_only_the_streams_the_profile_consumes_are_watched() -> None:
    uaav = ChartService(S, VirtualClock(0.0), ListOutputs(), "uaav")
    auv = ChartService(S, VirtualClock(0.0), ListOutputs(), "auv")
    assert set(uaav.logic.freshness.streams) == {"pressure", "tactile", "clamp", "gear"}
    assert set(auv.logic.freshness.streams) == {"marker", "nav"}


def test_a_wall_clock_step_of_an_hour_neither_fires_nor_masks_staleness(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    clk: SteppedClock = svc.clock  # type: ignore[assignment]
    land_and_lock(svc, feed)
    n_events = len(out.events)
    for step in (3600.0, -7200.0):
        clk.wall_offset += step
        feed.run(1.0)
        assert svc.leaf == "locked"
        assert not [e for e in out.events[n_events:] if e.kind in ("fault", "alarm", "emergency")]
    feed.stop("pressure")
    feed.run(DEADLINE_S + 0.05)
    [stale] = named(out, "sensor_stale")
    assert stale.values["stream"] == "pressure"
    assert DEADLINE_S < stale.values["age_s"] <= DEADLINE_S + 2 * feed.dt
    clk.wall_offset += 3600.0  # a step forward does not make it fresh
    feed.run(0.3)
    assert svc.logic.freshness.stale("pressure") and not named(out, "sensor_fresh")


# -- uaav: approach and touchdown -------------------------------------------------------------
def test_approach_does_not_start_a_landing_while_an_input_is_stale(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    feed.stop("clamp")
    feed.run(DEADLINE_S + 0.1)
    assert named(out, "sensor_stale", stream="clamp") and svc.leaf == "approach"
    feed.send(gear())
    feed.run(0.5)
    assert svc.leaf == "approach"
    feed.start("clamp")
    assert feed.run(0.3, until=lambda: svc.leaf == "touchdown")


@pytest.mark.parametrize("stream", ["pressure", "tactile", "clamp", "gear"])
def test_touchdown_goes_back_to_approach_on_a_stale_input_and_never_clamps(  # type: ignore[no-untyped-def]
    uaav, stream: str
) -> None:
    svc, feed, out = uaav
    feed.send(gear())
    assert svc.leaf == "touchdown"
    feed.stop(stream)
    assert feed.run(DL[stream] + 0.5, until=lambda: svc.leaf == "approach")
    back = [e for e in out.events if e.kind == "transition" and e.target == "approach"][-1]
    assert back.name == "sensor_stale" and f"{stream} stale" in back.reason
    if stream != "tactile":
        feed.send(tactile("contact", state="contact"))
    feed.run(0.5)
    assert not [c for c in out.clamps if c.action == "close"]


def test_an_old_contact_does_not_confirm_once_touch_has_gone_quiet(uaav) -> None:  # type: ignore[no-untyped-def]
    """The service itself stalled (so no stale event yet): the last tactile result is too old
    to confirm a close, and so is the clamp status."""
    svc, feed, out = uaav
    feed.send(gear())
    assert svc.leaf == "touchdown"
    feed.send(gear(in_zone=False))  # sliding: vision does not confirm the contact
    feed.send(tactile("contact", state="contact"))
    assert svc.leaf == "touchdown"
    feed.stop("tactile", "clamp", "pressure")
    svc.clock.advance(DEADLINE_S + 0.1)  # type: ignore[attr-defined]
    feed.send(gear())  # back in the zone, but touch and the clamp status are too old
    assert svc.leaf == "touchdown" and not named(out, "sensor_stale")
    assert not svc.logic.tactile_confirms()  # type: ignore[attr-defined]
    assert not [c for c in out.clamps if c.action == "close"]
    reply = svc.command(op("close"))
    assert not reply.accepted and "not fresh" in reply.reason


# -- uaav: clamping ------------------------------------------------------------------------------
@pytest.mark.parametrize("stream", ["pressure", "tactile", "gear"])
def test_clamping_goes_on_when_an_input_it_does_not_use_is_stale(uaav, stream: str) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    land(svc, feed)
    feed.stop(stream)
    feed.run(DL[stream] + 0.5)
    assert svc.leaf == "clamping" and named(out, "sensor_stale", stream=stream)
    feed.send(clamp(0.215, load=22.0))
    assert svc.leaf == "locked" and not opened(out, 1)


def test_clamping_with_the_clamp_status_stale_keeps_the_command_and_never_opens(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    land(svc, feed)
    n = len(out.clamps)
    feed.stop("clamp")
    feed.run(S.charts.clamp_timeout_s + 1.0)
    assert svc.leaf == "clamping" and not out.clamps[n:]  # no open, no stop
    [holding] = named(out, "holding", input="clamp")
    assert holding.kind == "alarm" and "clamp status stale while closing" in holding.reason
    feed.send(clamp(0.215, load=22.0))  # the status is back: the jaws did hold the gear
    assert svc.leaf == "locked"
    assert named(out, "hold_cleared", input="clamp")


def test_clamping_timeout_with_a_fresh_status_is_still_an_emergency(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    land(svc, feed)
    assert feed.run(S.charts.clamp_timeout_s + 0.5, until=lambda: svc.leaf == "emergency")
    assert opened(out)[-1].source == "emergency"


# -- uaav: locked ----------------------------------------------------------------------------------
@pytest.mark.parametrize("stream", ["pressure", "tactile", "clamp", "gear"])
def test_locked_holds_the_vehicle_when_an_input_goes_stale_and_clears_when_back(  # type: ignore[no-untyped-def]
    uaav, stream: str
) -> None:
    svc, feed, out = uaav
    land_and_lock(svc, feed)
    n = len(out.clamps)
    feed.stop(stream)
    feed.run(2 * T_V)
    assert svc.leaf == "locked" and not out.clamps[n:]
    holding = named(out, "holding", input=stream)
    assert holding and holding[0].kind == "alarm" and f"{stream} stale" in holding[0].reason
    assert len(holding) == 1  # raised once
    feed.start(stream)
    feed.run(0.2)
    assert named(out, "hold_cleared", input=stream)
    assert svc.leaf == "locked" and not out.clamps[n:]
    assert svc.command(op("release")).accepted and opened(out, n)[-1].source == "operator"


def test_locked_holds_when_a_driver_is_lost_and_clears_when_it_is_back(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    for d in ("stereo", "pressure", "clamp"):
        svc.driver_alive(d, True)
    land_and_lock(svc, feed)
    n = len(out.clamps)
    svc.driver_alive("stereo", False)
    feed.stop("gear")  # the camera's frames stop with it
    feed.run(2 * T_V)
    assert svc.leaf == "locked" and not out.clamps[n:]
    assert named(out, "holding", input="stereo") and named(out, "holding", input="gear")
    svc.driver_alive("stereo", True)
    assert named(out, "hold_cleared", input="stereo")
    feed.start("gear")
    feed.run(0.3)
    assert named(out, "hold_cleared", input="gear") and named(out, "hold_cleared", input="vision")
    assert svc.leaf == "locked" and not out.clamps[n:]


WATCHED = ("stereo", "pressure", "clamp")
CONFIRM_S = S.charts.driver_lost_confirm_s


@pytest.mark.parametrize("phase", ["approach", "locked"])
def test_a_stopped_service_that_sees_every_token_go_blames_no_driver(uaav, phase: str) -> None:  # type: ignore[no-untyped-def]
    """SIGSTOP of the service, then SIGCONT: its own side of every link finds the lease expired,
    so the watcher reports every driver's token gone at once, before the service has ticked
    again; the tokens come back as the links reconnect. The drivers were fine: no driver is
    lost, nothing is held for one, no emergency, no clamp command (before, the losses were
    acted on at once: an emergency in approach, holds while locked)."""
    svc, feed, out = uaav
    for d in WATCHED:
        svc.liveliness(d, True)
    if phase == "locked":
        land_and_lock(svc, feed)
    n = len(out.clamps)
    svc.clock.advance(3.0)  # type: ignore[attr-defined]  # stopped: no tick, no message
    for d in WATCHED:  # delivered on resuming, before the service's next tick
        svc.liveliness(d, False)
    feed.run(0.2)  # the service runs again, its inputs arriving, the links reconnecting
    for d in WATCHED:
        svc.liveliness(d, True)
    feed.run(2.0)
    assert svc.leaf == phase
    assert not named(out, "driver_lost") and not named(out, "emergency")
    assert not [e for e in named(out, "holding") if e.values.get("input") in WATCHED]
    assert not out.clamps[n:]
    assert {e.values["driver"] for e in named(out, "driver_loss_unconfirmed")} == set(WATCHED)


def test_a_token_that_stays_gone_is_a_lost_driver_once_confirmed(uaav) -> None:  # type: ignore[no-untyped-def]
    """The confirmation delays a real loss by ``charts.driver_lost_confirm_s`` of the service's
    running time, and a stall of the service meanwhile starts that count again."""
    svc, feed, out = uaav
    for d in WATCHED:
        svc.liveliness(d, True)
    svc.liveliness("stereo", False)
    feed.run(CONFIRM_S - 0.05)
    assert svc.leaf == "approach" and not named(out, "driver_lost")
    svc.clock.advance(1.0)  # type: ignore[attr-defined]  # the service stalled: count again
    feed.run(CONFIRM_S - 0.05)
    assert svc.leaf == "approach" and not named(out, "driver_lost")
    feed.run(0.1)
    assert svc.leaf == "emergency"
    assert "stereo" in next(e for e in out.events if e.kind == "emergency").reason
    assert not svc.command(op("reset")).accepted
    svc.liveliness("stereo", True)
    assert svc.command(op("reset")).accepted


def test_locked_holds_on_a_clamp_fault_report(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    land_and_lock(svc, feed)
    n = len(out.clamps)
    feed.send(clamp(0.215, load=22.0, fault="stall"))
    feed.run(1.0)
    assert svc.leaf == "locked" and not out.clamps[n:]
    [holding] = named(out, "holding", input="clamp_fault")
    assert "stall" in holding.reason
    feed.send(clamp(0.215, load=22.0))
    assert named(out, "hold_cleared", input="clamp_fault")


def test_locked_with_no_gear_results_holds_the_vehicle_a_silence_is_not_a_negative(uaav) -> None:  # type: ignore[no-untyped-def]
    """A dead gear process or a slow station: no result is not "no gear seen"."""
    svc, feed, out = uaav
    land_and_lock(svc, feed)
    n = len(out.clamps)
    feed.stop("gear")
    feed.run(3 * T_V)
    assert svc.leaf == "locked" and not out.clamps[n:]
    [vision] = named(out, "holding", input="vision")
    assert "a silence is not a negative" in vision.reason
    # the results come back without the gear: T_v of those is the emergency release
    feed.send(gear(detected=False))
    feed.run(T_V - 0.2)
    assert svc.leaf == "locked"
    assert feed.run(0.5, until=lambda: svc.leaf == "emergency")
    assert opened(out, n)[-1].source == "emergency"


def test_locked_slow_gear_results_without_silences_still_count_as_negative(uaav) -> None:  # type: ignore[no-untyped-def]
    """Gear results at 3 a second (a busy station) that do not see the gear are processed
    frames: T_v of them releases the vehicle, as the paper says."""
    svc, feed, out = uaav
    feed.RATES_HZ = {**Feed.RATES_HZ, "gear": 3.0}
    land_and_lock(svc, feed)
    feed.send(gear(detected=False))
    assert feed.run(T_V + 0.5, until=lambda: svc.leaf == "emergency")
    assert not named(out, "sensor_stale")


def test_locked_two_results_without_the_gear_spanning_t_v_are_not_enough(uaav) -> None:  # type: ignore[no-untyped-def]
    """The soak's unasked emergency: after the lock, two results without the gear about a
    second apart (a loaded station), each within the gear's deadline, spanned T_v from the last
    frame that saw it, and that was taken for T_v of processed frames. It needs
    ``charts.vision_lost_frames`` of them: until then the vehicle is held, with the alarm."""
    svc, feed, out = uaav
    land_and_lock(svc, feed)
    n = len(out.clamps)
    gap = 0.55 * T_V  # within the gear's deadline, and two such gaps make T_v
    assert gap < DL["gear"]
    feed.stop("gear")
    for _ in range(2):
        feed.run(gap)
        feed.send(gear(detected=False))
        feed.stop("gear")
    feed.run(0.5)
    assert svc.leaf == "locked" and not out.clamps[n:] and not named(out, "sensor_stale")
    assert named(out, "holding", input="vision")
    assert svc.logic.negatives == 2  # type: ignore[attr-defined]
    # enough processed frames without the gear (results at 10 a second again): released
    feed.send(gear(detected=False))
    assert feed.run(1.0, until=lambda: svc.leaf == "emergency")
    assert svc.logic.negatives >= S.charts.vision_lost_frames  # type: ignore[attr-defined]
    assert opened(out, n)[-1].source == "emergency"


def test_locked_gear_results_with_gaps_past_the_deadline_do_not_add_up_to_a_negative(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    land_and_lock(svc, feed)
    feed.send(gear(detected=False))
    for _ in range(4):  # 1.5 s of results without the gear, then more than the deadline of nothing
        feed.start("gear")
        feed.run(1.5)
        feed.stop("gear")
        feed.run(DL["gear"] + 0.2)
    assert svc.leaf == "locked"
    assert len(named(out, "sensor_stale", stream="gear")) == 4


def test_static_load_still_releases_a_locked_vehicle_with_stale_gear(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    land_and_lock(svc, feed)
    feed.stop("gear")
    feed.run(1.0)
    feed.send(tactile("static_load"))
    assert svc.leaf == "emergency" and opened(out)[-1].source == "emergency"
    assert not svc.logic.holds  # the clamp opens: nothing is held any more


# -- uaav: release and emergency -----------------------------------------------------------------
def test_opening_goes_on_with_the_clamp_status_stale_and_times_out_to_emergency(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    land_and_lock(svc, feed)
    feed.send(tactile("release_intent", state="interaction"))
    assert svc.leaf == "opening"
    feed.stop("clamp")
    feed.run(S.charts.open_timeout_s - 1.0)
    assert svc.leaf == "opening" and named(out, "sensor_stale", stream="clamp")
    assert feed.run(2.0, until=lambda: svc.leaf == "emergency")
    assert opened(out)[-1].source == "emergency"  # open again: the direction it was going


def test_detaching_with_touch_stale_ends_the_trial_at_its_timeout(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    land_and_lock(svc, feed)
    feed.send(tactile("release_intent", state="interaction"))
    feed.send(clamp(0.36, limit_open=True))
    assert svc.leaf == "detaching"
    feed.stop("tactile", "gear")
    assert feed.run(S.charts.detach_timeout_s + 1.0, until=lambda: svc.leaf == "approach")
    end = next(e for e in out.events if e.kind == "trial" and e.name == "end")
    assert end.values["outcome"] == "open_no_detach"


def test_emergency_keeps_its_safe_state_when_inputs_go_stale(uaav) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = uaav
    assert svc.command(op("estop")).accepted
    n = len(out.clamps)
    feed.stop("pressure", "clamp")
    feed.run(1.0)
    assert svc.leaf == "emergency" and not out.clamps[n:]
    assert len(named(out, "sensor_stale")) == 2
    assert svc.command(op("reset")).accepted and svc.leaf == "approach"


# -- auv -------------------------------------------------------------------------------------------
class Vehicle:
    """Markers as the stereo pipeline would report a vehicle ``x`` metres off the dock, on the
    dock axis, facing it; navigation samples alongside."""

    def __init__(self, x: float) -> None:
        self.x = x

    def marker(self) -> MarkerResult:
        return MarkerResult(
            stamp=0.0,
            detected=True,
            fitness=0.6,
            position_m=(0.03, 0.0, self.x),
            quaternion_xyzw=(0.0, 0.0, 0.0, 1.0),
        )


@pytest.fixture
def auv() -> tuple[ChartService, Feed, ListOutputs]:
    clk = VirtualClock(0.0)
    out = ListOutputs()
    svc = ChartService(S, clk, out, "auv")
    feed = Feed(svc, clk)
    feed.send(NavPose(stamp=0.0, position_m=(-1.5, 0.0, 0.0), yaw_rad=0.0))
    feed.run(0.1)
    return svc, feed, out


def last_thrust(out: ListOutputs) -> tuple[float, int]:
    c = out.thruster_cmds[-1]
    return math.hypot(c.surge_mps, c.sway_mps, c.heave_mps, c.yaw_radps), c.mode


def test_auv_approach_stops_when_navigation_is_stale(auv) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = auv
    assert svc.leaf == "approach" and last_thrust(out) > (0.0, 0)
    feed.stop("nav")
    feed.run(1.0)
    assert last_thrust(out) == (0.0, 30) and named(out, "sensor_stale", stream="nav")
    feed.start("nav")
    feed.run(0.2)
    assert last_thrust(out)[0] > 0 and named(out, "sensor_fresh", stream="nav")


def test_auv_visual_servo_stops_servoing_on_a_stale_input(auv) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = auv
    feed.send(Vehicle(0.9).marker())
    assert svc.leaf == "visual_servo"
    feed.run(0.2)
    assert last_thrust(out)[0] > 0 and last_thrust(out)[1] == 32
    feed.stop("marker")
    feed.run(DEADLINE_S + 0.1)
    assert svc.leaf == "visual_servo" and last_thrust(out) == (0.0, 32)
    assert feed.run(S.control.marker_lost_s, until=lambda: svc.leaf == "approach")


def test_auv_visual_servo_does_not_start_the_advance_with_navigation_stale(auv) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = auv
    feed.stop("nav")
    feed.run(DEADLINE_S + 0.1)
    feed.send(Vehicle(0.6).marker())  # at d_s, on the axis: the conditions hold
    feed.run(1.0)
    assert svc.leaf == "visual_servo" and last_thrust(out) == (0.0, 32)
    feed.start("nav")
    assert feed.run(1.0, until=lambda: svc.leaf == "advance")


@pytest.mark.parametrize("stream", ["marker", "nav"])
def test_auv_advance_stops_and_backs_off_on_a_stale_input(auv, stream: str) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = auv
    feed.send(Vehicle(0.6).marker())
    assert feed.run(1.0, until=lambda: svc.leaf == "advance")
    feed.stop(stream)
    assert feed.run(1.0, until=lambda: svc.leaf == "visual_servo")
    back = next(e for e in out.events if e.kind == "transition" and e.source == "advance")
    assert back.name == "sensor_stale" and f"{stream} stale" in back.reason
    feed.run(0.1)
    c = out.thruster_cmds[-1]
    assert c.surge_mps == -S.control.backoff_mps and c.sway_mps == c.yaw_radps == 0
    feed.run(S.control.backoff_s)
    if stream == "nav":  # backed off, then stopped until the inputs are fresh
        assert svc.leaf == "visual_servo" and last_thrust(out) == (0.0, 32)
    else:  # the marker lost for marker_lost_s: INS/DVL navigation, as before
        assert svc.leaf == "approach"


def test_auv_docked_holds_and_does_not_launch_while_an_input_is_stale(auv) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = auv
    veh = Vehicle(0.6)
    feed.send(veh.marker())
    assert feed.run(1.0, until=lambda: svc.leaf == "advance")
    while svc.leaf != "locked":  # the vehicle follows x_d to d_f
        veh.x = max(S.control.d_f_m, svc.logic.setpoint.x_d_m)  # type: ignore[attr-defined]
        feed.send(veh.marker())
        feed.run(0.1)
    feed.stop("marker")
    feed.run(S.control.docked_hold_s + 1.0)
    assert svc.leaf == "locked" and last_thrust(out)[0] == 0.0
    assert named(out, "holding", input="marker")
    svc.driver_alive("stereo", True)
    svc.driver_alive("stereo", False)
    assert svc.leaf == "locked" and named(out, "holding", input="stereo")
    svc.driver_alive("stereo", True)
    feed.start("marker")
    assert feed.run(S.control.docked_hold_s + 0.5, until=lambda: svc.leaf == "opening")
    assert named(out, "hold_cleared", input="marker")


def test_auv_launch_stops_when_the_marker_is_stale(auv) -> None:  # type: ignore[no-untyped-def]
    svc, feed, out = auv
    veh = Vehicle(0.6)
    feed.send(veh.marker())
    assert feed.run(1.0, until=lambda: svc.leaf == "advance")
    while svc.leaf != "locked":
        veh.x = max(S.control.d_f_m, svc.logic.setpoint.x_d_m)  # type: ignore[attr-defined]
        feed.send(veh.marker())
        feed.run(0.1)
    assert feed.run(S.control.docked_hold_s + 0.5, until=lambda: svc.leaf == "opening")
    feed.run(0.5)
    assert last_thrust(out)[0] > 0
    feed.stop("marker")
    feed.run(DEADLINE_S + 0.1)
    assert svc.leaf == "opening" and last_thrust(out) == (0.0, 32)
