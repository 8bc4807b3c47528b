"""The pre-trial checklist (:mod:`..checklist`): start one, read the latest.

Starting it with the clamp check moves the clamp, so it takes the control lease as every
command does; without it, it only listens.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends

from cormorant.dashboard.auth import Principal
from cormorant.dashboard.checklist import ChecklistBusy, ChecklistResult
from cormorant.dashboard.context import Dashboard
from cormorant.dashboard.models import ChecklistRequest
from cormorant.dashboard.problems import ProblemError, problem_responses
from cormorant.dashboard.routers.access import OPERATOR_PROBLEMS


def router(dash: Dashboard) -> APIRouter:
    api = APIRouter(tags=["checklist"])
    viewer = Depends(dash.viewer)
    operator = Depends(dash.operator)

    @api.post(
        "/api/checklist",
        summary="run the pre-trial checklist (answers at once; GET it until it is done)",
        operation_id="start_checklist",
        status_code=202,
        responses=problem_responses(*OPERATOR_PROBLEMS, "checklist-running", "lease-held"),
    )
    def start_checklist(
        body: ChecklistRequest | None = None, p: Principal = operator
    ) -> ChecklistResult:
        req = body or ChecklistRequest()
        if req.clamp:
            ok, why = dash.lease.acquire(p.name)
            if not ok:
                raise ProblemError("lease-held", why)
        try:
            return dash.checklist.start(p.name, req.planned_trials, req.clamp)
        except ChecklistBusy as exc:
            raise ProblemError("checklist-running", str(exc)) from exc

    @api.get(
        "/api/checklist",
        summary="the latest checklist: running, or its result",
        operation_id="get_checklist",
        responses=problem_responses("unauthenticated", "not-found"),
    )
    def get_checklist(_: Any = viewer) -> ChecklistResult:
        res = dash.checklist.result()
        if res is None:
            raise ProblemError("not-found", "no checklist has run since the dashboard started")
        return res

    return api
