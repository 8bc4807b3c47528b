"""``cormorant status``, ``cormorant cmd`` and ``cormorant selftest``: the dashboard's REST API
from a terminal, for an operator on a shell over SSH or a script.

They talk to a running dashboard (``--url``, else ``CORMORANT_DASHBOARD_URL``, else
``http://127.0.0.1:8000``) exactly as the page does, so a command goes through the statechart
and the lease like any other; the tokens come from the environment (``CORMORANT_OPERATOR_TOKEN``,
``CORMORANT_VIEWER_TOKEN``), never from the command line, where ``ps`` would show them. A
problem the dashboard answers (a refusal, a lease held by someone else) is printed with its
reason and exits 1; no dashboard at all exits 2.
"""

from __future__ import annotations

import getpass
import json
import os
import time
from typing import Any, Literal

import typer

DEFAULT_URL = "http://127.0.0.1:8000"
COMMANDS = ("estop", "open", "close", "stop", "release", "reset", "start", "abort")
#: the route and the JSON body of each command
_ROUTES: dict[str, tuple[str, dict[str, Any] | None]] = {
    "estop": ("/api/estop", None),
    "reset": ("/api/reset", None),
    "release": ("/api/release", None),
    "start": ("/api/start", None),
    "abort": ("/api/abort", None),
    "open": ("/api/clamp", {"action": "open"}),
    "close": ("/api/clamp", {"action": "close"}),
    "stop": ("/api/clamp", {"action": "stop"}),
}


class Door:
    """The dashboard's REST API with the environment's token and the operator's name."""

    def __init__(self, url: str | None, role: Literal["viewer", "operator"], name: str) -> None:
        import httpx

        self.url = (url or os.environ.get("CORMORANT_DASHBOARD_URL") or DEFAULT_URL).rstrip("/")
        token = os.environ.get("CORMORANT_OPERATOR_TOKEN")
        if role == "viewer":
            token = os.environ.get("CORMORANT_VIEWER_TOKEN") or token
        elif not token:
            _fail("set CORMORANT_OPERATOR_TOKEN to the operator token", 2)
        headers = {"X-Operator": name}
        if token:
            headers["Authorization"] = f"Bearer {token}"
        self.client = httpx.Client(base_url=self.url, headers=headers, timeout=15.0)

    def call(self, method: str, path: str, body: dict[str, Any] | None = None) -> Any:
        import httpx

        try:
            r = self.client.request(method, path, json=body)
        except httpx.HTTPError as exc:
            _fail(f"no dashboard at {self.url}: {exc}", 2)
        if r.status_code >= 400:
            try:
                p = r.json()
                why = f"{p.get('title', r.reason_phrase)}: {p.get('detail', '')}".rstrip(": ")
            except ValueError:
                why = r.text[:200]
            _fail(f"{method} {path}: {r.status_code} {why}", 1)
        return r.json()


def _fail(message: str, code: int) -> None:
    typer.echo(f"cormorant: error: {message}", err=True)
    raise typer.Exit(code)


def _default_name() -> str:
    try:
        return getpass.getuser()
    except Exception:  # no user name in a bare container
        return "operator"


def _ago(stamp: float | None) -> str:
    return "–" if stamp is None else f"{max(0.0, time.time() - stamp):.1f} s ago"


def print_status(state: dict[str, Any], health: dict[str, Any], events: list[dict]) -> None:
    st = state.get("state") or {}
    typer.echo(f"dock {health['dock']}: {st.get('leaf', '–')} ({state['status']})")
    if st:
        typer.echo(f"  active   {' > '.join(st.get('active', []))}")
        typer.echo(f"  trial    {st.get('trial_id') or '–'}")
        for name, left in (st.get("timers_s") or {}).items():
            typer.echo(f"  timer    {name}: {left:.1f} s left")
    lease = health["lease"]
    holder = lease.get("holder")
    typer.echo(
        f"  lease    {holder} ({lease['expires_in_s']:.0f} s left)" if holder else "  lease    free"
    )
    typer.echo(f"  health   {'ok' if health['ok'] else 'NOT OK'}")
    for name, d in sorted(health["drivers"].items()):
        typer.echo(f"    driver {name:<10} {d['status']}")
    for name, n in sorted(health["nodes"].items()):
        typer.echo(f"    node   {name:<10} {'alive' if n['alive'] else 'absent'}")
    procs = health.get("processes")
    if procs:
        for p in procs["nodes"]:
            typer.echo(
                f"    process {p['name']:<9} {p['state']} pid {p.get('pid') or '–'}, "
                f"{p['restarts']} restarts"
            )
    if health.get("alarms"):
        typer.echo(f"  alarms   {health['alarms']} to acknowledge")
    if events:
        typer.echo("  last events")
        for e in events:
            what = f"{e['kind']} {e['name']}"
            if e.get("source") or e.get("target"):
                what += f" {e.get('source') or ''} -> {e.get('target') or ''}"
            typer.echo(f"    {_ago(e.get('stamp')):>10}  {what}  {e.get('reason') or ''}".rstrip())


def register(app: typer.Typer) -> None:
    url_opt = typer.Option(None, "--url", help="the dashboard (else CORMORANT_DASHBOARD_URL)")
    json_opt = typer.Option(False, "--json", help="the answers as JSON")
    name_opt = typer.Option(None, "--name", help="your name for the record (default: login)")

    @app.command()
    def status(
        url: str = url_opt,
        events: int = typer.Option(5, "--events", min=0, max=500, help="last events shown"),
        as_json: bool = json_opt,
    ) -> None:
        """The station's state, health, lease and last events, from a running dashboard."""
        door = Door(url, "viewer", _default_name())
        state = door.call("GET", "/api/state")
        health = door.call("GET", "/api/health")
        evs = door.call("GET", f"/api/events?limit={events}")["events"] if events else []
        if as_json:
            typer.echo(json.dumps({"state": state, "health": health, "events": evs}))
            return
        print_status(state, health, evs)

    @app.command()
    def cmd(
        command: str = typer.Argument(..., help="estop | open | close | stop | release | reset "),
        gap_m: float = typer.Option(None, "--gap-m", help="close: to this gap, metres"),
        url: str = url_opt,
        name: str = name_opt,
        as_json: bool = json_opt,
    ) -> None:
        """Send an operator command through the dashboard (token: CORMORANT_OPERATOR_TOKEN)."""
        if command not in _ROUTES:
            _fail(f"unknown command {command!r}: one of {', '.join(COMMANDS)}", 2)
        path, body = _ROUTES[command]
        if gap_m is not None:
            if command != "close":
                _fail("--gap-m goes with close only", 2)
            body = {"action": "close", "target_gap_m": gap_m}
        door = Door(url, "operator", name or _default_name())
        ans = door.call("POST", path, body)
        if as_json:
            typer.echo(json.dumps(ans))
            return
        typer.echo(f"{ans['command']}: accepted, now {ans['state']} ({ans['reason']})")

    @app.command()
    def selftest(
        planned_trials: int = typer.Option(
            None, "--planned-trials", min=1, help="trials the disk must hold"
        ),
        clamp: bool = typer.Option(
            False, "--clamp", help="also close the EMPTY clamp to its limit and open it again"
        ),
        url: str = url_opt,
        name: str = name_opt,
        as_json: bool = json_opt,
    ) -> None:
        """The pre-trial checklist, run by the dashboard; exits 1 when a check fails."""
        door = Door(url, "operator", name or _default_name())
        body: dict[str, Any] = {"clamp": clamp}
        if planned_trials is not None:
            body["planned_trials"] = planned_trials
        res = door.call("POST", "/api/checklist", body)
        run = res["id"]
        while res["running"]:
            time.sleep(0.5)
            res = door.call("GET", "/api/checklist")
            if res["id"] != run:
                _fail("another checklist replaced this one", 1)
        if as_json:
            typer.echo(json.dumps(res))
        else:
            for c in res["checks"]:
                mark = {True: "ok  ", False: "FAIL", None: "skip"}[c["ok"]]
                typer.echo(f"{mark} {c['name']:<12} {c['detail']}")
            typer.echo("ready" if res["ok"] else "NOT ready")
        if not res["ok"]:
            raise typer.Exit(1)
