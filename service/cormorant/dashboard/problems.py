"""Every error of the REST API as an RFC 9457 problem document (``application/problem+json``).

A client tells problems apart by ``type`` (a URN, stable), shows ``detail`` to a person, and may
read ``status`` and ``title`` without knowing the type. "Lease held" and "chart refused" are both
409, and a client that retries the one must not retry the other, so they are different types.
Validation problems also list each offending field in ``errors`` (``loc`` as FastAPI gives it).

:data:`PROBLEMS` is the catalogue; :func:`problem_responses` documents a route's problems in its
OpenAPI operation, so that the schema names every status the route can answer.
"""

from __future__ import annotations

from dataclasses import dataclass
from http import HTTPStatus
from typing import Any

from pydantic import BaseModel, ConfigDict, Field
from starlette.responses import JSONResponse

MEDIA_TYPE = "application/problem+json"
URN = "urn:cormorant:problem:"


@dataclass(frozen=True)
class ProblemType:
    """One kind of problem: its URN suffix, its HTTP status and a fixed title."""

    name: str
    status: int
    title: str

    @property
    def uri(self) -> str:
        return URN + self.name


def _kinds(*kinds: ProblemType) -> dict[str, ProblemType]:
    return {k.name: k for k in kinds}


PROBLEMS = _kinds(
    ProblemType("unauthenticated", 401, "A token is needed"),
    ProblemType("forbidden", 403, "Not allowed with this role"),
    ProblemType("control-disabled", 403, "Control is disabled"),
    ProblemType("not-found", 404, "No such resource"),
    ProblemType("invalid-request", 422, "The request is not valid"),
    ProblemType("lease-held", 409, "Another operator holds the control lease"),
    ProblemType("chart-refused", 409, "The statechart refused the command"),
    ProblemType("service-unavailable", 503, "The statechart service did not answer"),
    ProblemType("index-unavailable", 503, "The trial index cannot be read"),
    ProblemType("log-unreadable", 503, "The trial's log cannot be read"),
    ProblemType("chart-unavailable", 503, "The statechart description is not available"),
    ProblemType("not-ready", 503, "Not ready"),
    ProblemType("checklist-running", 409, "A checklist is already running"),
    ProblemType("replay-unavailable", 503, "The 3D replay view is not available"),
    ProblemType("internal", 500, "Internal error"),
)


class ValidationIssue(BaseModel):
    loc: list[str | int] = Field(description="where: body, path, query or header, then names")
    msg: str = Field(description="what is wrong with it")


class Problem(BaseModel):
    """RFC 9457 problem details."""

    model_config = ConfigDict(extra="allow")

    type: str = Field(description="URN of the problem type (about:blank for plain HTTP errors)")
    title: str = Field(description="short summary of the problem type")
    status: int = Field(description="the HTTP status code")
    detail: str = Field(description="what happened, for a person")
    errors: list[ValidationIssue] | None = Field(
        None, description="invalid-request only: each offending field"
    )


class ProblemError(Exception):
    """Raise from a route to answer with a problem document of one of :data:`PROBLEMS`."""

    def __init__(self, name: str, detail: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(detail)
        self.kind = PROBLEMS[name]
        self.detail = detail
        self.headers = headers


def problem_response(
    kind: ProblemType | None,
    status: int,
    detail: str,
    headers: dict[str, str] | None = None,
    errors: list[dict[str, Any]] | None = None,
) -> JSONResponse:
    """A problem document; ``kind`` None is a plain HTTP error (``about:blank``, RFC 9457 4.2)."""
    if kind is None:
        body: dict[str, Any] = {
            "type": "about:blank",
            "title": HTTPStatus(status).phrase,
            "status": status,
        }
    else:
        body = {"type": kind.uri, "title": kind.title, "status": kind.status}
    body["detail"] = detail
    if errors is not None:
        body["errors"] = errors
    return JSONResponse(body, status_code=status, headers=headers, media_type=MEDIA_TYPE)


def problem_responses(*names: str) -> dict[int | str, dict[str, Any]]:
    """The ``responses`` of a route that may answer with these problems (grouped by status)."""
    by_status: dict[int, list[ProblemType]] = {}
    for n in names:
        kind = PROBLEMS[n]
        by_status.setdefault(kind.status, []).append(kind)
    out: dict[int | str, dict[str, Any]] = {}
    for status, kinds in sorted(by_status.items()):
        out[status] = {
            "description": "; ".join(f"{k.title} ({k.uri})" for k in kinds),
            "model": Problem,
            "content": {MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/Problem"}}},
        }
    return out
