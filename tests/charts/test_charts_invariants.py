"""Safety invariants of the charts over random event sequences (hypothesis stateful tests).

The test keeps its own record of what vision and touch have said, independent of the chart's
logic, and checks every clamp command the chart emits against it:

- the clamp never closes without both vision (a fresh, feasible gear in the touchdown zone) and
  tactile (a contact not yet followed by a detachment) confirmation;
- a locked clamp never opens except on release intent, an operator command, a static load or T_v
  of gear results without the gear: no silent stream, lost driver or clamp fault opens it;
- emergency is reachable from every state (operator e-stop at any point) and leaves the clamp open;
- no event sequence raises or makes the chart report an internal error.
"""

from __future__ import annotations

import math

from cormorant.charts.outputs import ListOutputs
from cormorant.charts.service import ChartService
from cormorant.clock import VirtualClock
from cormorant.config import Settings
from cormorant.msgs.types import (
    ClampCmd,
    ClampStatus,
    Event,
    GearResult,
    MarkerResult,
    NavPose,
    OperatorCommand,
    PressureSample,
    TactileEvent,
    TactileResult,
)
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from tests.conftest import Feed

COMMANDS = ["open", "close", "stop", "estop", "reset", "release", "start", "abort"]
TACTILE = ["contact", "settled", "release_intent", "detached", "static_load"]
OPENING_CAUSES = {"release_intent", "op_release", "op_open", "op_abort"}
#: causes of an emergency that may open a locked clamp: the rules of seed 000 that stand
LOCKED_EMERGENCY_CAUSES = {"static_load", "op_estop"}
STREAMS = ["pressure", "tactile", "clamp", "gear"]
DT = 0.05  # the service's tick while time passes (coarser than the station's, for speed)


class Watch(ListOutputs):
    def __init__(self, m: UaavMachine) -> None:
        super().__init__()
        self.m = m

    def clamp(self, cmd: ClampCmd) -> None:
        super().clamp(cmd)
        self.m.on_clamp(cmd)

    def event(self, ev: Event) -> None:
        super().event(ev)
        assert not (ev.kind == "info" and ev.name == "chart_error"), ev.reason


class UaavMachine(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.s = Settings()
        self.clk = VirtualClock(50.0)
        self.out = Watch(self)
        self.cause = "start"
        self.pre_leaf = "approach"
        self.gear_ok = False
        self.gear_detected = False
        self.detected_t: float | None = None  # when the last detected gear was sent
        self.detected_until: float | None = None  # its last repeat, once a negative followed
        self.contact = False
        self.contact_event = False
        self.episode_ok = False
        self.violations: list[str] = []
        self.svc = ChartService(self.s, self.clk, self.out, "uaav")
        self.feed = Feed(self.svc, self.clk, dt=DT)
        self.gap = 0.36
        # the periodic streams arrive from the start (an empty platform, the clamp open)
        self.feed.send(PressureSample(stamp=0.0, forces_n=(0.0, 0.0, 0.0, 0.0)))
        self.feed.send(TactileResult(stamp=0.0, state="empty", total_n=0.0))
        self.feed.send(ClampStatus(stamp=0.0, gap_m=self.gap, limit_open=True))

    # -- the independent record -----------------------------------------------------------------
    def last_detected_arrival(self) -> float | None:
        """When a detected gear last reached the service (the feed repeats the last result)."""
        if self.gear_detected:
            arrived = self.feed.arrivals.get("gear", [])
            return arrived[-1] if arrived else None
        return self.detected_until

    def confirmed_now(self) -> bool:
        seen = self.last_detected_arrival()
        fresh = seen is not None and (self.clk.now() - seen <= self.s.charts.vision_confirm_age_s)
        return bool(fresh and self.gear_ok and self.contact)

    def negative_run_s(self) -> float | None:
        """The longest the chart could count gear results without the gear, up to now: from the
        last detected gear (or the first result), restarted after any silence the chart must
        have seen as stale (its deadline plus a tick, to allow for the tick grid)."""
        if self.gear_detected:
            return None
        arrived = self.feed.arrivals.get("gear", [])
        limit = self.s.freshness.floor_s + DT + 1e-6
        if not arrived or self.clk.now() - arrived[-1] > limit:
            return None
        start_i = 0
        if self.detected_t is not None:
            start_i = max(i for i, t in enumerate(arrived) if t <= self.detected_t)
        start = arrived[start_i]
        for a, b in zip(arrived[start_i:], arrived[start_i + 1 :], strict=False):
            if b - a > limit:
                start = b
        return self.clk.now() - start

    def on_clamp(self, cmd: ClampCmd) -> None:
        if not hasattr(self, "svc"):  # the initial entry of approach opens the clamp
            assert cmd.action == "open"
            return
        leaf = self.svc.runtime.leaf  # mid-step: the state being left or its parent
        if cmd.action in ("close", "move"):
            if leaf in ("touchdown", "docking"):
                if not self.confirmed_now():
                    self.violations.append(f"close on entering clamping without both ({cmd})")
                self.episode_ok = self.confirmed_now()
            elif leaf == "clamping":
                if not self.episode_ok:
                    self.violations.append("close in an unconfirmed clamping episode")
            else:
                self.violations.append(f"close from {leaf}")
        if cmd.action == "open" and self.pre_leaf == "locked":
            if self.cause in OPENING_CAUSES or self.cause in LOCKED_EMERGENCY_CAUSES:
                return
            run = self.negative_run_s()
            t_v = self.s.charts.vision_lost_s
            if self.cause == "time" and run is not None and run >= t_v - 0.15:
                return  # T_v of processed frames without the gear: the rule that stands
            self.violations.append(f"opened a locked clamp on {self.cause} ({cmd.reason})")

    def _step(self, cause: str, fn) -> None:  # type: ignore[no-untyped-def]
        self.cause, self.pre_leaf = cause, self.svc.leaf
        fn()

    # -- rules ------------------------------------------------------------------------------------
    @rule(
        in_zone=st.booleans(),
        feasible=st.sampled_from([True, False, None]),
        detected=st.booleans(),
    )
    def gear(self, in_zone: bool, feasible: bool | None, detected: bool) -> None:
        g = GearResult(
            stamp=self.clk.now(),
            detected=detected,
            in_touchdown_zone=in_zone,
            feasible=feasible,
            spacing_m=0.12,
            center_platform_m=(0.01, 0.0, 0.02),
            yaw_platform_rad=0.1,
        )
        if not detected:
            self.detected_until = self.last_detected_arrival()
        self.gear_detected = detected
        if detected:
            self.detected_t = self.clk.now()
            if feasible is None:
                from cormorant.control.clamp import feasibility

                feasible = feasibility(0.01, 0.0, 0.1, self.s.clamp).feasible
            self.gear_ok = in_zone and bool(feasible)
        self._step("gear", lambda: self.feed.send(g))

    @rule(dt=st.floats(0.0, 1.0), state=st.sampled_from(["empty", "contact", "stable"]))
    def landing(self, dt: float, state: str) -> None:
        """The common path, so that random runs reach clamping and locked often: the gear in the
        zone, some time, then a contact."""
        self.gear(in_zone=True, feasible=True, detected=True)
        self.time_passes(dt)
        self.tactile("contact", state)

    @rule(kind=st.sampled_from(TACTILE), state=st.sampled_from(["empty", "contact", "stable"]))
    def tactile(self, kind: str, state: str) -> None:
        # touch confirms: a contact event not yet followed by a detachment, and a load now
        if kind == "contact":
            self.contact_event = True
        if kind == "detached":
            self.contact_event = False
        self.contact = self.contact_event and state != "empty"
        msg = TactileResult(
            stamp=self.clk.now(),
            state=state,
            total_n=9.0,  # type: ignore[arg-type]
            events=[TactileEvent(t=self.clk.now(), type=kind)],  # type: ignore[arg-type]
        )
        self._step(kind, lambda: self.feed.send(msg))

    @rule(
        dgap=st.floats(-0.1, 0.1),
        moving=st.booleans(),
        load=st.floats(0, 70),
        fault=st.sampled_from([None] * 9 + ["stall"]),
    )
    def clamp_status(self, dgap: float, moving: bool, load: float, fault: str | None) -> None:
        self.gap = min(0.36, max(0.05, self.gap + dgap))
        stt = ClampStatus(
            stamp=self.clk.now(),
            gap_m=self.gap,
            moving=moving,
            load_n=load,
            fault=fault,
            limit_open=self.gap >= 0.36,
        )
        self._step("clamp_fault" if fault else "clamp_status", lambda: self.feed.send(stt))

    @rule(command=st.sampled_from(COMMANDS), gap=st.none() | st.floats(0.0, 0.4))
    def operator(self, command: str, gap: float | None) -> None:
        cmd = OperatorCommand(stamp=self.clk.now(), command=command, target_gap_m=gap)  # type: ignore[arg-type]
        reply = {}
        self._step(f"op_{command}", lambda: reply.setdefault("r", self.svc.command(cmd)))
        r = reply["r"]
        assert r.accepted or r.reason, "a refusal always says why"
        if command == "estop":
            assert r.accepted and self.svc.leaf == "emergency"
            last = self.out.clamps[-1]
            assert last.action == "open" and last.source == "emergency"

    @rule(driver=st.sampled_from(["stereo", "pressure", "clamp", "nav"]), alive=st.booleans())
    def liveliness(self, driver: str, alive: bool) -> None:
        self._step("driver_lost", lambda: self.svc.driver_alive(driver, alive))

    @rule(stream=st.sampled_from(STREAMS))
    def stream_stops(self, stream: str) -> None:
        """A process stops (or stalls): its stream falls silent."""
        self.feed.stop(stream)

    @rule(stream=st.sampled_from(STREAMS))
    def stream_resumes(self, stream: str) -> None:
        self.feed.start(stream)

    @rule(dt=st.floats(0.0, 3.0))
    def time_passes(self, dt: float) -> None:
        self._step("time", lambda: self.feed.run(dt))

    # -- invariants -------------------------------------------------------------------------------
    @invariant()
    def no_violation(self) -> None:
        assert not self.violations, self.violations
        assert getattr(self.svc.logic, "closed_without_confirmation", 0) == 0

    @invariant()
    def emergency_leaves_the_clamp_open(self) -> None:
        if self.svc.leaf == "emergency":
            closing = [c for c in self.out.clamps if c.action in ("close", "move")]
            opens = [c for c in self.out.clamps if c.action == "open" and c.source == "emergency"]
            assert opens, "entering emergency opened the clamp"
            assert not closing or closing[-1].stamp <= opens[-1].stamp

    @invariant()
    def one_leaf_of_the_vocabulary(self) -> None:
        assert self.svc.leaf in {
            "approach",
            "touchdown",
            "clamping",
            "locked",
            "opening",
            "detaching",
            "emergency",
        }


class AuvMachine(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.clk = VirtualClock(0.0)
        self.out = ListOutputs()
        self.svc = ChartService(Settings(), self.clk, self.out, "auv")
        self.heard: dict[str, list[float]] = {"marker": [], "nav": []}
        self.checked = 0

    def heard_within(self, stream: str, t: float, deadline: float) -> bool:
        return any(t - deadline <= a <= t for a in self.heard[stream])

    @rule(
        x=st.floats(0.1, 1.5),
        y=st.floats(-0.3, 0.3),
        z=st.floats(-0.2, 0.2),
        yaw=st.floats(-0.5, 0.5),
        fitness=st.floats(-1.0, 1.0),
    )
    def marker(self, x: float, y: float, z: float, yaw: float, fitness: float) -> None:
        q = (0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2))
        self.svc.handle(
            MarkerResult(
                stamp=self.clk.now(),
                detected=fitness >= 0.3,
                fitness=fitness,
                position_m=(-y, -z, x),
                quaternion_xyzw=q,
            )
        )
        self.heard["marker"].append(self.clk.now())

    @rule()
    def nav(self) -> None:
        self.svc.handle(NavPose(stamp=self.clk.now(), position_m=(1.0, 0.0, 0.0), yaw_rad=0.2))
        self.heard["nav"].append(self.clk.now())

    @rule(command=st.sampled_from(COMMANDS))
    def operator(self, command: str) -> None:
        r = self.svc.command(OperatorCommand(stamp=self.clk.now(), command=command))  # type: ignore[arg-type]
        if command in ("estop", "stop"):
            assert r.accepted and self.svc.leaf == "emergency"

    @rule(driver=st.sampled_from(["stereo", "nav", "thrusters"]), alive=st.booleans())
    def liveliness(self, driver: str, alive: bool) -> None:
        self.svc.driver_alive(driver, alive)

    @rule(dt=st.floats(0.0, 3.0))
    def time_passes(self, dt: float) -> None:
        self.clk.advance(dt)
        self.svc.tick()

    @precondition(lambda self: self.svc.leaf == "emergency")
    @invariant()
    def emergency_commands_stop(self) -> None:
        self.clk.advance(0.05)
        self.svc.tick()
        c = self.out.thruster_cmds[-1]
        assert c.surge_mps <= 0 and c.sway_mps == c.heave_mps == c.yaw_radps == 0
        assert c.mode == 0 or (c.mode == 30 and c.surge_mps < 0)  # backing off, then stopped

    @invariant()
    def no_chart_error(self) -> None:
        assert not [e for e in self.out.events if e.name == "chart_error"]

    @invariant()
    def driven_toward_the_dock_only_on_fresh_inputs(self) -> None:
        """Servoing (mode 32) needs the marker and the nav pose heard within their deadlines,
        navigating (mode 30, not backing off) the nav pose; otherwise zero thrust."""
        deadline = Settings().freshness.floor_s
        for c in self.out.thruster_cmds[self.checked :]:
            moving = any((c.surge_mps, c.sway_mps, c.heave_mps, c.yaw_radps))
            backing_off = c.mode == 30 and c.surge_mps < 0 and not (c.sway_mps or c.yaw_radps)
            if not moving or backing_off:
                continue
            need = ["marker", "nav"] if c.mode == 32 else ["nav"]
            for stream in need:
                assert self.heard_within(stream, c.stamp, deadline), (stream, c)
        self.checked = len(self.out.thruster_cmds)


_cfg = settings(
    max_examples=150,
    stateful_step_count=50,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
TestUaavInvariants = UaavMachine.TestCase
TestUaavInvariants.settings = _cfg
TestAuvInvariants = AuvMachine.TestCase
TestAuvInvariants.settings = settings(max_examples=60, stateful_step_count=40, deadline=None)
