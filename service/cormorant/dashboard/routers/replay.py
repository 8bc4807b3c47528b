"""A recorded trial in the browser: its timeline, any moment of it, its bookmarks.

The page at ``/trials/{id}`` asks for the trial's timeline once (span, state lane, events,
traces, bookmarks) and for a moment each time its playhead moves; both read the file through its
index (:mod:`cormorant.record.timeline`). A moment asked with ``session`` also moves that
session's own 3D view (:mod:`cormorant.dashboard.replay_scene`). Bookmarks and notes go to the
trial index, never into the finished file; a download of the trial carries them
(:mod:`cormorant.record.notes`).
"""

from __future__ import annotations

import base64
import logging
from typing import Annotated, Any

import cv2
import numpy as np
from fastapi import APIRouter, Depends, Query
from fastapi import Path as PathParam

from cormorant.charts.profiles import profile_or
from cormorant.dashboard.auth import Principal
from cormorant.dashboard.context import Dashboard
from cormorant.dashboard.hub import envelope_of
from cormorant.dashboard.models import (
    BookmarkRequest,
    LaneEntry,
    ReplayImage,
    TrialMoment,
    TrialTimelineAnswer,
)
from cormorant.dashboard.problems import ProblemError, problem_responses
from cormorant.dashboard.replay_scene import SESSION_PATTERN
from cormorant.dashboard.routers.access import OPERATOR_PROBLEMS
from cormorant.dashboard.routers.trials import ONE_TRIAL_PROBLEMS, TrialId, read_index, trial_path
from cormorant.msgs.types import (
    ClampStatus,
    GearResult,
    MarkerResult,
    Message,
    NavPose,
    TactileResult,
    ThrusterCmd,
)
from cormorant.record.index import Bookmark, TrialIndex
from cormorant.record.reader import LogReadError
from cormorant.record.timeline import TrialTimeline

log = logging.getLogger("cormorant.dashboard")
REPLAY_PROBLEMS = (*ONE_TRIAL_PROBLEMS, "log-unreadable")
BookmarkId = Annotated[int, PathParam(ge=1, le=2**53, description="the bookmark's id")]
_TYPES: dict[str, type[Message]] = {
    "gear": GearResult,
    "marker": MarkerResult,
    "clamp": ClampStatus,
    "nav": NavPose,
    "tactile": TactileResult,
    "thrusters": ThrusterCmd,
}


def _index(dash: Dashboard) -> TrialIndex:
    """The trial index bookmarks are kept in (a folder of files without one has none)."""
    idx = getattr(dash.trials, "index", None)
    if not isinstance(idx, TrialIndex) or not idx.path.exists():
        raise ProblemError(
            "index-unavailable", "this folder of trials has no trial index to keep bookmarks in"
        )
    return idx


def _known(dash: Dashboard, trial_id: str) -> None:
    if read_index(dash.trials.get, trial_id) is None:
        raise ProblemError("not-found", f"no trial {trial_id}")


def _image(data: bytes, fmt: str, width_px: int) -> tuple[int, int, bytes] | None:
    """The logged image as the live page gets it: JPEG, at most ``width_px`` wide."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        return None
    h, w = img.shape[:2]
    if w <= width_px and fmt == "jpeg":
        return w, h, data
    scale = min(1.0, width_px / float(w))
    if scale < 1.0:
        img = cv2.resize(img, (int(w * scale), int(h * scale)), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 70])
    return (w, h, buf.tobytes()) if ok else None


def router(dash: Dashboard) -> APIRouter:
    api = APIRouter(tags=["replay"])
    viewer = Depends(dash.viewer)
    operator = Depends(dash.operator)

    def timeline(trial_id: str) -> TrialTimeline:
        path = trial_path(dash, trial_id)
        try:
            return dash.timelines.get(path)
        except (LogReadError, OSError, ValueError) as exc:
            why = f"the log of trial {trial_id} cannot be replayed: {exc}"
            raise ProblemError("log-unreadable", why) from exc

    def bookmarks_of(trial_id: str) -> list[Bookmark]:
        idx = getattr(dash.trials, "index", None)
        if not isinstance(idx, TrialIndex):
            return []
        return read_index(idx.bookmarks, trial_id)

    @api.get(
        "/api/trials/{trial_id}/timeline",
        summary="a recorded trial for replay: span, state lane, events, traces, bookmarks",
        operation_id="get_trial_timeline",
        responses=problem_responses(*REPLAY_PROBLEMS),
    )
    def get_timeline(trial_id: TrialId, _: Any = viewer) -> TrialTimelineAnswer:
        tl = timeline(trial_id)
        try:
            ov = tl.overview()
        except Exception as exc:  # a file the index reads but whose chunks do not
            raise ProblemError("log-unreadable", f"trial {trial_id}: {exc}") from exc
        return TrialTimelineAnswer.model_validate(
            {**ov, "id": trial_id, "bookmarks": bookmarks_of(trial_id)}
        )

    @api.get(
        "/api/trials/{trial_id}/at",
        summary="what the station showed at one moment of a recorded trial",
        operation_id="get_trial_moment",
        responses=problem_responses(*REPLAY_PROBLEMS),
    )
    def get_moment(
        trial_id: TrialId,
        t: float = Query(
            ge=0.0, le=1e11, description="the moment, seconds (log time; clamped to the trial)"
        ),
        session: str | None = Query(
            None, pattern=SESSION_PATTERN, description="the replay session whose 3D view moves"
        ),
        _: Any = viewer,
    ) -> TrialMoment:
        tl = timeline(trial_id)
        t = min(max(t, tl.start_s), tl.end_s)
        try:
            raw = tl.moment(t)
            lane = tl.state_at(t)
            img = tl.image(t)
        except Exception as exc:
            raise ProblemError("log-unreadable", f"trial {trial_id} at {t:.3f} s: {exc}") from exc
        msgs: dict[str, Any] = {}
        for name, mtype in _TYPES.items():
            if name in raw:
                try:
                    msgs[name] = mtype.model_validate(raw[name])
                except ValueError:
                    pass  # a malformed recorded message: shown as absent
        profile = profile_or(tl.overview().get("profile"), dash.settings.sim.profile)
        result = msgs.get(profile.vision)
        env = envelope_of(result, dash.settings.control) if result is not None else None
        image = None
        if img is not None:
            got = _image(img[2], img[1], dash.cfg.image_width_px)
            if got is not None:
                w, h, jpeg = got
                b64 = base64.b64encode(jpeg).decode()
                image = ReplayImage(t=round(img[0], 4), width=w, height=h, jpeg_b64=b64)
        if session is not None and dash.replay_scenes is not None:
            try:
                dash.replay_scenes.get(session).show(t, raw)
            except Exception:  # the 2D replay works without its 3D view
                log.exception("replay scene of session %s not drawn", session)
        return TrialMoment(
            t=round(t, 4),
            state=None if lane is None else LaneEntry.model_validate(lane),
            envelope=env,
            image=image,
            **msgs,
        )

    @api.get(
        "/api/trials/{trial_id}/bookmarks",
        summary="the trial's bookmarks and notes, by time",
        operation_id="list_bookmarks",
        responses=problem_responses(*ONE_TRIAL_PROBLEMS),
    )
    def get_bookmarks(trial_id: TrialId, _: Any = viewer) -> list[Bookmark]:
        _known(dash, trial_id)
        return bookmarks_of(trial_id)

    @api.post(
        "/api/trials/{trial_id}/bookmarks",
        summary="mark a moment of a trial, with a note (kept in the trial index)",
        operation_id="add_bookmark",
        status_code=201,
        responses=problem_responses(*OPERATOR_PROBLEMS, *ONE_TRIAL_PROBLEMS),
    )
    def add_bookmark(trial_id: TrialId, body: BookmarkRequest, p: Principal = operator) -> Bookmark:
        _known(dash, trial_id)
        idx = _index(dash)
        now = dash.door_clock.now()
        bid = read_index(idx.add_bookmark, trial_id, body.t, body.note, p.name, now)
        return Bookmark(
            id=bid, trial_id=trial_id, t=body.t, note=body.note, author=p.name, created=now
        )

    @api.delete(
        "/api/trials/{trial_id}/bookmarks/{bookmark_id}",
        summary="remove a bookmark",
        operation_id="remove_bookmark",
        responses=problem_responses(*OPERATOR_PROBLEMS, *ONE_TRIAL_PROBLEMS),
    )
    def remove_bookmark(
        trial_id: TrialId, bookmark_id: BookmarkId, _p: Principal = operator
    ) -> list[Bookmark]:
        _known(dash, trial_id)
        idx = _index(dash)
        if not read_index(idx.remove_bookmark, trial_id, bookmark_id):
            raise ProblemError("not-found", f"no bookmark {bookmark_id} of trial {trial_id}")
        return bookmarks_of(trial_id)

    return api
