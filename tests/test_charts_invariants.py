"""Safety invariants of the charts over random event sequences (hypothesis stateful tests).

The test keeps its own record of what vision and touch have said, independent of the chart's
logic, and checks every clamp command the chart emits against it:

- the clamp never closes without both vision (a fresh, feasible gear in the touchdown zone) and
  tactile (a contact not yet followed by a detachment) confirmation;
- a locked clamp never opens except on release intent, an operator command or an emergency;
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
    TactileEvent,
    TactileResult,
)
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

COMMANDS = ["open", "close", "stop", "estop", "reset", "release", "start", "abort"]
TACTILE = ["contact", "settled", "release_intent", "detached", "static_load"]
OPENING_CAUSES = {"release_intent", "op_release", "op_open", "op_abort"}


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
        self.gear_t: float | None = None
        self.gear_ok = False
        self.contact = False
        self.contact_event = False
        self.episode_ok = False
        self.violations: list[str] = []
        self.svc = ChartService(self.s, self.clk, self.out, "uaav")
        self.gap = 0.36

    # -- the independent record -----------------------------------------------------------------
    def confirmed_now(self) -> bool:
        fresh = self.gear_t is not None and (
            self.clk.now() - self.gear_t <= self.s.charts.vision_confirm_age_s
        )
        return bool(fresh and self.gear_ok and self.contact)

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
            if self.cause not in OPENING_CAUSES and cmd.source != "emergency":
                self.violations.append(f"opened a locked clamp on {self.cause}")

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
        if detected:
            self.gear_t = self.clk.now()
            if feasible is None:
                from cormorant.control.clamp import feasibility

                feasible = feasibility(0.01, 0.0, 0.1, self.s.clamp).feasible
            self.gear_ok = in_zone and bool(feasible)
        self._step("gear", lambda: self.svc.handle(g))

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
        self._step(kind, lambda: self.svc.handle(msg))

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
        self._step("clamp_fault" if fault else "clamp_status", lambda: self.svc.handle(stt))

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

    @rule(dt=st.floats(0.0, 3.0))
    def time_passes(self, dt: float) -> None:
        self.clk.advance(dt)
        self._step("timeout", self.svc.tick)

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

    @rule()
    def nav(self) -> None:
        self.svc.handle(NavPose(stamp=self.clk.now(), position_m=(1.0, 0.0, 0.0), yaw_rad=0.2))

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
