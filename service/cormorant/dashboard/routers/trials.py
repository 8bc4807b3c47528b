"""Recorded trials: the list, one trial, and its MCAP file.

To serve more of a trial (another format, a live view), add a route to :func:`router`; the
helpers :func:`read_index` and :func:`trial_path` turn an unreadable index into a 503 problem and
an unknown trial into a 404, so a new route answers as these do.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

from fastapi import APIRouter, Depends
from fastapi import Path as PathParam
from fastapi.responses import FileResponse

from cormorant.dashboard.context import Dashboard
from cormorant.dashboard.problems import ProblemError, problem_responses
from cormorant.dashboard.trial_log import MEDIA_TYPE as MCAP
from cormorant.dashboard.trial_log import trial_log_response
from cormorant.dashboard.trials import TRIAL_ID_PATTERN
from cormorant.record.index import TrialInfo

T = TypeVar("T")
TrialId = Annotated[
    str, PathParam(pattern=TRIAL_ID_PATTERN, description="letters, digits and ._- (max 128)")
]
TRIAL_PROBLEMS = ("unauthenticated", "index-unavailable")
ONE_TRIAL_PROBLEMS = (*TRIAL_PROBLEMS, "invalid-request", "not-found")
LOG_PROBLEMS = (*ONE_TRIAL_PROBLEMS, "log-unreadable")
#: OpenAPI links (runtime expressions) from a listing or a trial to the routes of one trial
BINARY = {"type": "string", "format": "binary"}
FIRST_ID = "$response.body#/0/id"
THIS_ID = "$response.body#/id"


def read_index(fn: Callable[..., T], *args: Any) -> T:
    """Call the trial source; a locked or damaged index is a 503 problem, never a 500."""
    try:
        return fn(*args)
    except Exception as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ProblemError("index-unavailable", f"the trial index cannot be read: {first}") from exc


def trial_path(dash: Dashboard, trial_id: str) -> Path:
    """The MCAP file of a trial, or a 404 problem."""
    path = read_index(dash.trials.path_of, trial_id)
    if path is None or not Path(path).is_file():
        raise ProblemError("not-found", f"no log for trial {trial_id}")
    return Path(path)


def router(dash: Dashboard) -> APIRouter:
    api = APIRouter(tags=["trials"])
    viewer = Depends(dash.viewer)

    @api.get(
        "/api/trials",
        summary="recorded trials, newest first",
        operation_id="list_trials",
        responses={
            200: {
                "description": "the trials",
                "links": {
                    "trial": {"operationId": "get_trial", "parameters": {"trial_id": FIRST_ID}},
                    "log": {"operationId": "get_trial_log", "parameters": {"trial_id": FIRST_ID}},
                },
            },
            **problem_responses(*TRIAL_PROBLEMS),
        },
    )
    def get_trials(_: Any = viewer) -> list[TrialInfo]:
        return read_index(dash.trials.list)

    @api.get(
        "/api/trials/{trial_id}",
        summary="one trial",
        operation_id="get_trial",
        responses={
            200: {
                "description": "the trial",
                "links": {
                    "log": {"operationId": "get_trial_log", "parameters": {"trial_id": THIS_ID}},
                },
            },
            **problem_responses(*ONE_TRIAL_PROBLEMS),
        },
    )
    def get_trial(trial_id: TrialId, _: Any = viewer) -> TrialInfo:
        rec = read_index(dash.trials.get, trial_id)
        if rec is None:
            raise ProblemError("not-found", f"no trial {trial_id}")
        return rec

    @api.get(
        "/api/trials/{trial_id}/log",
        summary="the trial's MCAP file (supports HTTP Range; a trial still recording gives a "
        "complete copy of what is recorded so far, X-Cormorant-Partial: recording; a trial with "
        "bookmarks gives a copy with them as the metadata cormorant.bookmarks)",
        operation_id="get_trial_log",
        response_class=FileResponse,
        responses={
            200: {
                "description": "the whole file",
                "content": {MCAP: {"schema": BINARY}},
            },
            206: {
                "description": "the byte range asked for (Range: bytes=...)",
                "content": {MCAP: {"schema": BINARY}},
            },
            416: {
                "description": "the range asked for is outside the file",
                "content": {"text/plain": {"schema": {"type": "string"}}},
            },
            **problem_responses(*LOG_PROBLEMS),
        },
    )
    def get_trial_log(trial_id: TrialId, _: Any = viewer) -> FileResponse:
        path = trial_path(dash, trial_id)
        rec = read_index(dash.trials.get, trial_id)
        marks = rec.bookmarks if rec is not None else []
        try:
            return trial_log_response(path, trial_id, marks, dash.notes_cache)
        except Exception as exc:  # a file that is not MCAP at all: say so, no 500
            why = f"the log of trial {trial_id} cannot be read: {exc}"
            raise ProblemError("log-unreadable", why) from exc

    return api
