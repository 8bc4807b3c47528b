"""The alarm board: what needs an operator's answer, and the answer (:mod:`..alarms`).

Viewers see the board; an operator acknowledges an alarm (no lease needed: anyone with the
operator role may answer an alarm, as anyone may press the e-stop). The acknowledgement, with
who and when, goes to the event log and into the trial's file.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends
from fastapi import Path as PathParam

from cormorant.dashboard.alarms import ALARM_ID_PATTERN, Alarm
from cormorant.dashboard.auth import Principal
from cormorant.dashboard.context import Dashboard
from cormorant.dashboard.models import AlarmAck
from cormorant.dashboard.problems import ProblemError, problem_responses
from cormorant.dashboard.routers.access import OPERATOR_PROBLEMS

AlarmId = Annotated[
    str,
    PathParam(pattern=ALARM_ID_PATTERN, description="kind, then :what (e.g. driver_lost:stereo)"),
]


def router(dash: Dashboard) -> APIRouter:
    api = APIRouter(tags=["alarms"])
    viewer = Depends(dash.viewer)
    operator = Depends(dash.operator)

    @api.get(
        "/api/alarms",
        summary="the alarm board: unacknowledged first, then by priority",
        operation_id="list_alarms",
        responses=problem_responses("unauthenticated"),
    )
    def get_alarms(_: Any = viewer) -> list[Alarm]:
        return dash.alarms.alarms()

    @api.post(
        "/api/alarms/{alarm_id}/ack",
        summary="acknowledge an alarm (who and when go to the event log and the trial)",
        operation_id="ack_alarm",
        responses=problem_responses(*OPERATOR_PROBLEMS, "not-found"),
    )
    def ack_alarm(
        alarm_id: AlarmId, body: AlarmAck | None = None, p: Principal = operator
    ) -> Alarm:
        got = dash.alarms.acknowledge(alarm_id, p.name, note=body.note if body else "")
        if got is None:
            raise ProblemError("not-found", f"no alarm {alarm_id} on the board")
        return got

    return api
