"""Who is looking and who holds control: whoami, the page's sign-in cookie, the control lease.

The cookie is ``Secure`` whenever the dashboard serves HTTPS (``dashboard.tls_certificate``), so
a browser never sends it over plain HTTP.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Request, Response

from cormorant.dashboard.auth import COOKIE, AuthError, Principal
from cormorant.dashboard.context import Dashboard
from cormorant.dashboard.models import (
    LeaseInfo,
    LeaseRequest,
    LoginAnswer,
    LoginRequest,
    LogoutAnswer,
    WhoAmI,
)
from cormorant.dashboard.problems import ProblemError, problem_responses

OPERATOR_PROBLEMS = ("unauthenticated", "forbidden", "control-disabled", "invalid-request")


def router(dash: Dashboard) -> APIRouter:
    api = APIRouter(tags=["access"])
    viewer = Depends(dash.viewer)
    operator = Depends(dash.operator)
    secure_cookie = dash.cfg.tls_certificate is not None

    @api.get(
        "/api/whoami",
        summary="your role, and who holds the lease",
        responses=problem_responses("unauthenticated", "invalid-request"),
    )
    def whoami(p: Principal = Depends(dash.named_viewer())) -> WhoAmI:
        return WhoAmI(
            role=p.role,
            name=p.name,
            control=dash.tokens.control_enabled,
            viewing_open=dash.tokens.viewing_open,
            lease=dash.lease_info(),
        )

    @api.post(
        "/api/login",
        summary="exchange a token for a viewing cookie",
        responses=problem_responses("unauthenticated", "invalid-request"),
    )
    def login(body: LoginRequest, response: Response) -> LoginAnswer:
        role = dash.tokens.role_of(body.token)
        if role is None:
            raise AuthError(401, "unknown token")
        sid = dash.sessions.open(role)
        response.set_cookie(
            COOKIE,
            sid,
            httponly=True,
            secure=secure_cookie,
            samesite="strict",
            path="/",
            max_age=int(dash.sessions.max_age_s),
        )
        return LoginAnswer(role=role)

    @api.post("/api/logout", summary="forget this browser's viewing cookie")
    def logout(request: Request, response: Response) -> LogoutAnswer:
        dash.sessions.close(request.cookies.get(COOKIE))
        response.delete_cookie(COOKIE, path="/", secure=secure_cookie, httponly=True)
        return LogoutAnswer(ok=True)

    @api.get(
        "/api/lease",
        summary="who holds the control lease",
        responses=problem_responses("unauthenticated"),
    )
    def get_lease(_: Any = viewer) -> LeaseInfo:
        return dash.lease_info()

    @api.post(
        "/api/lease",
        summary="take (or renew) the control lease",
        responses=problem_responses(*OPERATOR_PROBLEMS, "lease-held"),
    )
    def take_lease(body: LeaseRequest | None = None, p: Principal = operator) -> LeaseInfo:
        ok, why = dash.lease.acquire(p.name, force=bool(body and body.force))
        if not ok:
            raise ProblemError("lease-held", why)
        return dash.lease_info()

    @api.delete(
        "/api/lease",
        summary="give the control lease back",
        responses=problem_responses(*OPERATOR_PROBLEMS),
    )
    def drop_lease(p: Principal = operator) -> LeaseInfo:
        dash.lease.release(p.name)
        return dash.lease_info()

    return api
