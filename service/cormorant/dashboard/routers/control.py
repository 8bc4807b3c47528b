"""Commands, always through the statechart: the service may refuse them (409 chart-refused).

Every command but e-stop takes (or renews) the control lease first; another operator's lease is
a 409 ``lease-held``, a different problem from the chart's refusal. The dashboard never
publishes an actuator command itself (:mod:`cormorant.dashboard.commands`). Routes are plain
functions, run in FastAPI's worker threads: a command holds its thread for up to
``dashboard.command_timeout_s`` while the service answers.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends

from cormorant.dashboard.auth import Principal
from cormorant.dashboard.commands import send_command
from cormorant.dashboard.context import Dashboard
from cormorant.dashboard.models import ClampClose, ClampRequest, CommandAnswer
from cormorant.dashboard.problems import ProblemError, problem_responses
from cormorant.dashboard.routers.access import OPERATOR_PROBLEMS

COMMAND_PROBLEMS = problem_responses(
    *OPERATOR_PROBLEMS, "lease-held", "chart-refused", "service-unavailable"
)


def router(dash: Dashboard) -> APIRouter:
    api = APIRouter(tags=["control"], responses=COMMAND_PROBLEMS)
    operator = Depends(dash.operator)

    def command(p: Principal, name: str, target_gap_m: float | None = None) -> CommandAnswer:
        if name != "estop":  # anyone with the operator role may stop the station
            ok, why = dash.lease.acquire(p.name)
            if not ok:
                raise ProblemError("lease-held", why)
        out = send_command(
            dash.bus, dash.clock, name, p.name, dash.cfg.command_timeout_s, target_gap_m
        )
        if out.status == 409:
            raise ProblemError("chart-refused", out.reason)
        if out.status != 200:
            raise ProblemError("service-unavailable", out.reason)
        rep = out.reply
        return CommandAnswer(
            accepted=True,
            reason=out.reason,
            state=rep.state if rep else "",
            command=name,
            operator=p.name,
        )

    @api.post("/api/clamp", summary="open, close (to a gap) or stop the clamp")
    def post_clamp(body: ClampRequest, p: Principal = operator) -> CommandAnswer:
        gap = body.target_gap_m if isinstance(body, ClampClose) else None
        return command(p, body.action, gap)

    @api.post("/api/estop", summary="emergency stop (any operator, lease or not)")
    def post_estop(p: Principal = operator) -> CommandAnswer:
        return command(p, "estop")

    @api.post("/api/reset", summary="leave emergency")
    def post_reset(p: Principal = operator) -> CommandAnswer:
        return command(p, "reset")

    @api.post("/api/release", summary="release the vehicle")
    def post_release(p: Principal = operator) -> CommandAnswer:
        return command(p, "release")

    @api.post("/api/start", summary="start a trial")
    def post_start(p: Principal = operator) -> CommandAnswer:
        return command(p, "start")

    @api.post("/api/abort", summary="abort the trial")
    def post_abort(p: Principal = operator) -> CommandAnswer:
        return command(p, "abort")

    return api
