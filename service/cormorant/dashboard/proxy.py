"""The 3D scene and the live Foxglove channels through the dashboard (the only one listening
beyond loopback).

viser and the Foxglove node listen on loopback only; the dashboard proxies them, so the
viewer check applies and neither is reachable around the dashboard.

viser serves one HTML file and a WebSocket on the same port; its page opens the WebSocket at its
own URL without the trailing slash. So ``/viser/`` (HTTP) and ``/viser`` (WebSocket) are forwarded
to ``127.0.0.1:<viser_port>`` and the viewer check of the door applies to both: the scene is never
reachable around the door.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from typing import Any

import httpx
import websockets
from fastapi import Depends, FastAPI, WebSocket
from fastapi.responses import RedirectResponse, Response
from starlette.websockets import WebSocketDisconnect

log = logging.getLogger("cormorant.dashboard")
_HOP = {"content-length", "transfer-encoding", "connection", "content-encoding", "keep-alive"}


def add_viser_proxy(
    app: FastAPI,
    port: int,
    viewer: Callable[..., Any],
    ws_allowed: Callable[[WebSocket], bool],
) -> None:
    upstream = f"http://127.0.0.1:{port}"
    client = httpx.AsyncClient(base_url=upstream, timeout=10.0)

    @app.get("/viser", include_in_schema=False)
    def viser_root() -> RedirectResponse:
        return RedirectResponse("/viser/")

    @app.get("/viser/{path:path}", include_in_schema=False)
    async def viser_http(path: str, _: Any = Depends(viewer)) -> Response:
        try:
            r = await client.get("/" + path)
        except httpx.HTTPError as exc:
            return Response(f"3D scene unavailable: {exc}", status_code=502)
        headers = {k: v for k, v in r.headers.items() if k.lower() not in _HOP}
        return Response(r.content, status_code=r.status_code, headers=headers)

    async def viser_ws(ws: WebSocket) -> None:
        await bridge(ws, port, ws_allowed, "3D scene")

    app.add_api_websocket_route("/viser", viser_ws)
    app.add_api_websocket_route("/viser/", viser_ws)


def add_replay_proxy(
    app: FastAPI,
    scenes: Any,
    viewer: Callable[..., Any],
    ws_allowed: Callable[[WebSocket], bool],
) -> None:
    """``/viser-replay/{session}/`` (HTTP) and ``/viser-replay/{session}`` (WebSocket) to the
    loopback viser server of one replay session (:class:`~.replay_scene.ReplayScenes`), made
    on the first request that names it."""
    client = httpx.AsyncClient(timeout=10.0)

    @app.get("/viser-replay/{session}", include_in_schema=False)
    def replay_root(session: str) -> RedirectResponse:
        return RedirectResponse(f"/viser-replay/{session}/")

    @app.get("/viser-replay/{session}/{path:path}", include_in_schema=False)
    async def replay_http(session: str, path: str, _: Any = Depends(viewer)) -> Response:
        if not scenes.valid(session):
            return Response("not a replay session", status_code=404)
        port = await asyncio.to_thread(scenes.port_of, session)
        try:
            r = await client.get(f"http://127.0.0.1:{port}/{path}")
        except httpx.HTTPError as exc:
            return Response(f"3D replay unavailable: {exc}", status_code=502)
        headers = {k: v for k, v in r.headers.items() if k.lower() not in _HOP}
        return Response(r.content, status_code=r.status_code, headers=headers)

    async def replay_ws(ws: WebSocket) -> None:
        session = ws.path_params.get("session", "")
        if not scenes.valid(session):
            await ws.close(code=1008, reason="not a replay session")
            return
        port = await asyncio.to_thread(scenes.port_of, session)
        await bridge(ws, port, ws_allowed, "3D replay")

    app.add_api_websocket_route("/viser-replay/{session}", replay_ws)
    app.add_api_websocket_route("/viser-replay/{session}/", replay_ws)


def add_foxglove_proxy(app: FastAPI, port: int, ws_allowed: Callable[[WebSocket], bool]) -> None:
    """``/foxglove`` (WebSocket) to the live Foxglove node on ``127.0.0.1:<port>``: Foxglove's
    "Foxglove WebSocket" connection opens ``ws(s)://<dashboard>/foxglove`` after the viewer has
    logged in on the dashboard (the cookie is the session)."""

    async def foxglove_ws(ws: WebSocket) -> None:
        await bridge(ws, port, ws_allowed, "live Foxglove channels")

    app.add_api_websocket_route("/foxglove", foxglove_ws)


async def bridge(
    ws: WebSocket, port: int, ws_allowed: Callable[[WebSocket], bool], what: str
) -> None:
    """Join a browser's WebSocket to ``ws://127.0.0.1:<port>`` both ways, with the subprotocol
    the client asked for, once the viewer check has passed."""
    if not ws_allowed(ws):
        await ws.close(code=1008, reason="viewing needs a token")
        return
    asked = [p.strip() for p in ws.headers.get("sec-websocket-protocol", "").split(",")]
    asked = [p for p in asked if p]
    try:
        up = await websockets.connect(
            f"ws://127.0.0.1:{port}",
            # the ignore below: websockets types the subprotocols as its Subprotocol NewType of str
            subprotocols=asked or None,  # type: ignore[arg-type]
            max_size=50 * 1024 * 1024,
            compression=None,
            open_timeout=5,
        )
    except Exception as exc:
        log.warning("%s unreachable on loopback port %d: %s", what, port, exc)
        await ws.close(code=1011, reason=f"{what} unavailable")
        return
    await ws.accept(subprotocol=up.subprotocol)

    async def down() -> None:
        async for msg in up:
            if isinstance(msg, bytes):
                await ws.send_bytes(msg)
            else:
                await ws.send_text(msg)

    async def upward() -> None:
        while True:
            m = await ws.receive()
            if m["type"] == "websocket.disconnect":
                return
            if m.get("bytes") is not None:
                await up.send(m["bytes"])
            elif m.get("text") is not None:
                await up.send(m["text"])

    tasks = [asyncio.create_task(down()), asyncio.create_task(upward())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    except (WebSocketDisconnect, Exception):
        pass
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(BaseException):
                await t
        with contextlib.suppress(Exception):
            await up.close()
        with contextlib.suppress(Exception):
            await ws.close()
