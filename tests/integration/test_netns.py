"""Station and shore in separate network namespaces, through a router: a trial, a cut, a recovery.

The test builds three namespaces of its own, joined by veth pairs that exist only inside them::

    station ns                      router ns                         shore ns
    cormorant serve --sim all  ──  cormorant router  ──  cormorant dashboard (client)
    (peer, + a station-local        10.213.1.1 / 10.213.2.1          10.213.2.2
     echo of state and events)
    10.213.1.2

It runs a simulated uaav trial across them, watches it from the dashboard's REST API (queried
inside the shore namespace), then takes the station's link down while the vehicle is held. The
documented safe behaviour of a station that loses the shore (docs/deployment.md, "Losing the
link") is: no emergency, the station keeps working on its own (a held vehicle stays held until
its own take-off intent releases it), its recorder keeps recording; the dashboard shows the
station offline. When the link comes back the dashboard shows live state again, without a
restart. A second test splits the service from its drivers across the cut: then the link loss
IS a driver loss, and the service enters emergency within its liveliness timeout.

Skipped with the reason when namespaces cannot be made (not root, no iproute2, no CAP_NET_ADMIN).
Ports are fixed: they live in namespaces that belong to this test alone.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import wait_for

pytestmark = pytest.mark.netns

CLI = str(Path(sys.executable).with_name("cormorant"))
ROUTER_PORT = 7447
STATION_PORT = 7450
DASHBOARD_PORT = 8000


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10, check=check)


class Namespaces:
    """Network namespaces and veth links of one test run, named after the test's pid; every
    process started in them is stopped and every namespace deleted by :meth:`close`."""

    def __init__(self, tag: str) -> None:
        self.tag = tag
        self.names: list[str] = []
        self.procs: list[subprocess.Popen] = []

    def ns(self, role: str) -> str:
        return f"corm-{self.tag}-{role}"

    def add(self, role: str) -> str:
        name = self.ns(role)
        _ip("netns", "add", name)
        self.names.append(name)
        _ip("-n", name, "link", "set", "lo", "up")
        return name

    def link(self, a: str, a_if: str, a_addr: str, b: str, b_if: str, b_addr: str) -> None:
        """A veth pair created inside namespace ``a`` with its peer moved straight into ``b``
        (it never exists in the host's namespace), each end with its /30 address."""
        na, nb = self.ns(a), self.ns(b)
        _ip("-n", na, "link", "add", a_if, "type", "veth", "peer", "name", b_if, "netns", nb)
        for n, ifname, addr in ((na, a_if, a_addr), (nb, b_if, b_addr)):
            _ip("-n", n, "addr", "add", f"{addr}/30", "dev", ifname)
            _ip("-n", n, "link", "set", ifname, "up")

    def set_link(self, role: str, ifname: str, up: bool) -> None:
        _ip("-n", self.ns(role), "link", "set", ifname, "up" if up else "down")

    def run(
        self, role: str, args: list[str], log: Path, env: dict[str, str] | None = None
    ) -> subprocess.Popen:
        out = log.open("w")
        proc = subprocess.Popen(
            ["ip", "netns", "exec", self.ns(role), *args],
            stdout=out,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,
        )
        out.close()
        self.procs.append(proc)
        return proc

    def python(self, role: str, code: str, *args: str, timeout: float = 10.0) -> str:
        res = subprocess.run(
            ["ip", "netns", "exec", self.ns(role), sys.executable, "-c", code, *args],
            capture_output=True,
            text=True,
            timeout=timeout,
        )
        return res.stdout

    def close(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in reversed(self.procs):
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        for name in reversed(self.names):  # deleting a namespace deletes its veth ends
            _ip("netns", "delete", name, check=False)


def _can_make_namespaces() -> str | None:
    if shutil.which("ip") is None:
        return "iproute2 (`ip`) is not installed"
    probe = f"corm-probe-{os.getpid()}"
    res = _ip("netns", "add", probe, check=False)
    if res.returncode != 0:
        return f"cannot create a network namespace: {res.stderr.strip() or 'ip netns add failed'}"
    _ip("netns", "delete", probe, check=False)
    return None


def _delete_orphans() -> None:
    """Namespaces left by an earlier run that was killed before its cleanup (its pid is gone)."""
    listing = _ip("netns", "list", check=False).stdout
    for name in {line.split()[0] for line in listing.splitlines() if line.strip()}:
        parts = name.split("-")
        if len(parts) == 3 and parts[0] == "corm" and parts[1].isdigit():
            try:
                os.kill(int(parts[1]), 0)
            except ProcessLookupError:
                _ip("netns", "delete", name, check=False)
            except PermissionError:
                pass


@pytest.fixture
def namespaces() -> Iterator[Namespaces]:
    why = _can_make_namespaces()
    if why:
        pytest.skip(why)
    _delete_orphans()
    spaces = Namespaces(str(os.getpid()))
    try:
        yield spaces
    finally:
        spaces.close()


def base_env(**extra: str) -> dict[str, str]:
    """The environment of a process under test: no CORMORANT_* from the caller, then ``extra``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("CORMORANT_")}
    env.update(
        {
            "CORMORANT_RECORD__ENABLED": "false",
            "CORMORANT_DASHBOARD__VISER_ENABLED": "false",
            # the trials are paced by a test machine shared with other work: perception runs at
            # 10 pairs/s, and the chart's vision-lost timeout (a perception matter, not a link
            # matter) is widened so a starved gear node cannot end the trial before the cut
            "CORMORANT_DRIVERS__STEREO_RATE_HZ": "10",
            "CORMORANT_CHARTS__VISION_LOST_S": "60",
        }
    )
    env.update(extra)
    return env


_HTTP = (
    "import sys, urllib.request\n"
    "method, url, token = sys.argv[1:4]\n"
    "req = urllib.request.Request(url, method=method, data=b'' if method == 'POST' else None)\n"
    "if token:\n"
    "    req.add_header('Authorization', 'Bearer ' + token)\n"
    "try:\n"
    "    print(urllib.request.urlopen(req, timeout=3).read().decode())\n"
    "except urllib.error.HTTPError as exc:\n"
    "    print(exc.read().decode() or '{}')\n"
    "except Exception as exc:\n"
    "    print('{\"error\": %r}' % str(exc).replace('\"', ''))\n"
)


def get_json(
    spaces: Namespaces, role: str, path: str, method: str = "GET", token: str = ""
) -> dict[str, Any]:
    """The dashboard's REST ``path``, asked from inside namespace ``role`` ({"error": ...} when
    nothing answers)."""
    url = f"http://127.0.0.1:{DASHBOARD_PORT}{path}"
    text = spaces.python(role, _HTTP, method, url, token)
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return {"error": text.strip() or "no answer"}


def echo_lines(path: Path) -> list[dict[str, Any]]:
    """The messages a station-local ``cormorant echo`` wrote (one JSON line each)."""
    out = []
    for line in path.read_text().splitlines():
        try:
            item = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(item, dict) and "value" in item:
            out.append(item)
    return out


def _tail(path: Path, n: int = 15) -> str:
    return "\n".join(path.read_text(errors="replace").splitlines()[-n:]) if path.exists() else ""


def _start_router(spaces: Namespaces, tmp: Path) -> None:
    spaces.run(
        "rt",
        [CLI, "router", "--listen", f"tcp/0.0.0.0:{ROUTER_PORT}"],
        tmp / "router.log",
        env=base_env(),
    )


def _start_dashboard(spaces: Namespaces, tmp: Path, router_addr: str, **env: str) -> None:
    spaces.run(
        "sh",
        [
            CLI,
            "dashboard",
            "--host",
            "127.0.0.1",
            "--port",
            str(DASHBOARD_PORT),
            "-e",
            f"tcp/{router_addr}:{ROUTER_PORT}",
        ],
        tmp / "dashboard.log",
        env=base_env(CORMORANT_BUS__MODE="client", **env),
    )


def _state(spaces: Namespaces) -> dict[str, Any]:
    return get_json(spaces, "sh", "/api/state")


def _leaf(st: dict[str, Any]) -> str | None:
    return (st.get("state") or {}).get("leaf")


def test_station_and_shore_through_a_router_survive_a_cut_link(
    namespaces: Namespaces, tmp_path: Path
) -> None:
    sp = namespaces
    for role in ("rt", "st", "sh"):
        sp.add(role)
    sp.link("rt", "to-st", "10.213.1.1", "st", "to-rt", "10.213.1.2")
    sp.link("rt", "to-sh", "10.213.2.1", "sh", "to-rt", "10.213.2.2")
    _start_router(sp, tmp_path)
    station_env = base_env(
        CORMORANT_BUS__MODE="peer",
        CORMORANT_BUS__CONNECT=json.dumps([f"tcp/10.213.1.1:{ROUTER_PORT}"]),
        CORMORANT_BUS__LISTEN=json.dumps([f"tcp/127.0.0.1:{STATION_PORT}"]),
    )
    sp.run(
        "st",
        [CLI, "serve", "--sim", "all", "--perception", "--speed", "1.5"],
        tmp_path / "station.log",
        env=station_env,
    )
    # what the station itself sees, on its side of the link (its own local session)
    station_echo = tmp_path / "station-echo.jsonl"
    sp.run(
        "st",
        [CLI, "echo", "cormorant/dock1/*", "-e", f"tcp/127.0.0.1:{STATION_PORT}"],
        station_echo,
        env=base_env(),
    )
    _start_dashboard(sp, tmp_path, "10.213.2.1")
    logs = lambda: "\n".join(  # noqa: E731
        f"--- {n}\n{_tail(tmp_path / n)}"
        for n in ("router.log", "station.log", "dashboard.log", "station-echo.jsonl")
    )

    # 1. the trial runs across the router: the shore's dashboard sees it reach `locked`
    seen: list[str] = []

    def locked() -> dict[str, Any] | None:
        st = _state(sp)
        leaf = _leaf(st)
        if leaf and (not seen or seen[-1] != leaf):
            seen.append(leaf)
        return st if leaf == "locked" and st.get("status") == "live" else None

    st = wait_for(locked, 75)
    assert st, f"dashboard never showed locked (saw {seen})\n{logs()}"
    trial_id = st["state"]["trial_id"]
    assert trial_id and "approach" in seen
    health = get_json(sp, "sh", "/api/health")
    assert health["nodes"]["service"]["alive"] and health["drivers"]["clamp"]["status"] == "alive"

    # 2. cut the station's link while the vehicle is held
    sp.set_link("st", "to-rt", up=False)
    t_cut = time.monotonic()
    cut_wall = time.time()
    offline = wait_for(
        lambda: (
            not get_json(sp, "sh", "/api/health")
            .get("nodes", {})
            .get("service", {})
            .get("alive", True)
        ),
        6,
    )
    lost_after = time.monotonic() - t_cut
    assert offline, f"dashboard still shows the service alive after the cut\n{logs()}"
    shown = wait_for(lambda: _state(sp).get("status") in ("stale", "offline"), 8)
    assert shown, f"the dashboard's state stream did not go stale\n{logs()}"
    time.sleep(max(0.0, 6.0 - (time.monotonic() - t_cut)))  # the station alone for 6 s

    # during the cut the station kept deciding on its own: its local state stream continued,
    # and nothing turned the lost shore into an emergency
    during = [
        m["value"]
        for m in echo_lines(station_echo)
        if m["key"].endswith("/state") and m["value"]["stamp"] >= cut_wall - 0.5
    ]
    assert len(during) >= 3, f"the station's own state stream stopped during the cut\n{logs()}"
    assert all(s["leaf"] != "emergency" for s in during), [s["leaf"] for s in during]

    # 3. the link comes back: the dashboard shows live state again, no restart
    sp.set_link("st", "to-rt", up=True)
    t_up = time.monotonic()

    def live_again() -> dict[str, Any] | None:
        st = _state(sp)
        h = get_json(sp, "sh", "/api/health")
        ok = st.get("status") == "live" and h.get("nodes", {}).get("service", {}).get("alive")
        return st if ok else None

    back = wait_for(live_again, 20)
    recovered_after = time.monotonic() - t_up
    assert back, f"dashboard did not recover after the link returned\n{logs()}"
    stamp0 = back["state"]["stamp"]
    assert wait_for(lambda: (_state(sp).get("state") or {}).get("stamp", 0) > stamp0, 5)

    # 4. the trial completes (released during or after the cut) and the dashboard sees it end
    ended = wait_for(lambda: (_state(sp).get("state") or {}).get("trial_id") != trial_id, 40)
    assert ended, f"trial {trial_id} never ended as seen from the shore\n{logs()}"
    events = [m["value"] for m in echo_lines(station_echo) if m["key"].endswith("/event")]
    end = [e for e in events if e["kind"] == "trial" and e["name"] == "end"]
    assert end and end[0]["trial_id"] == trial_id, events[-5:]
    assert end[0]["values"]["outcome"] == "released", end[0]
    assert not [e for e in events if e["kind"] == "emergency"], "an emergency on the station"
    print(
        json.dumps(
            {
                "service_lost_on_dashboard_s": round(lost_after, 2),
                "dashboard_live_again_s": round(recovered_after, 2),
            }
        )
    )


TOKEN = "netns-operator-token"


def test_drivers_cut_off_from_the_service_is_an_emergency_within_the_liveliness_timeout(
    namespaces: Namespaces, tmp_path: Path
) -> None:
    """The service and its drivers on different sides of the cut: for the service the link loss
    is a driver loss (liveliness), so it enters emergency; when the link returns the drivers'
    tokens come back by themselves and an operator can reset from the same dashboard."""
    sp = namespaces
    for role in ("rt", "st", "dv", "sh"):
        sp.add(role)
    sp.link("rt", "to-st", "10.213.1.1", "st", "to-rt", "10.213.1.2")
    sp.link("rt", "to-sh", "10.213.2.1", "sh", "to-rt", "10.213.2.2")
    sp.link("rt", "to-dv", "10.213.3.1", "dv", "to-rt", "10.213.3.2")
    _start_router(sp, tmp_path)
    client = lambda addr: base_env(  # noqa: E731
        CORMORANT_BUS__MODE="client",
        CORMORANT_BUS__CONNECT=json.dumps([f"tcp/{addr}:{ROUTER_PORT}"]),
    )
    sp.run(
        "st",
        [CLI, "serve", "--profile", "uaav"],
        tmp_path / "service.log",
        env=client("10.213.1.1"),
    )
    sp.run("dv", [CLI, "driver", "station"], tmp_path / "drivers.log", env=client("10.213.3.1"))
    _start_dashboard(sp, tmp_path, "10.213.2.1", CORMORANT_OPERATOR_TOKEN=TOKEN)
    logs = lambda: "\n".join(  # noqa: E731
        f"--- {n}\n{_tail(tmp_path / n)}"
        for n in ("router.log", "service.log", "drivers.log", "dashboard.log")
    )
    watched = ("stereo", "pressure", "clamp")

    def all_alive() -> bool:
        h = get_json(sp, "sh", "/api/health")
        drivers = h.get("drivers", {})
        return bool(
            h.get("nodes", {}).get("service", {}).get("alive")
            and all(drivers.get(d, {}).get("token") for d in watched)
        )

    assert wait_for(all_alive, 40), f"service and drivers never all alive\n{logs()}"

    def operating() -> dict[str, Any] | None:  # state comes on change and at 1 Hz
        st = _state(sp)
        return st if "operating" in (st.get("state") or {}).get("active", []) else None

    assert wait_for(operating, 10), f"the dashboard never saw the service operating\n{logs()}"

    sp.set_link("dv", "to-rt", up=False)
    cut_wall = time.time()

    def in_emergency() -> dict[str, Any] | None:
        st = _state(sp)
        return st if _leaf(st) == "emergency" else None

    emergency = wait_for(in_emergency, 10)
    assert emergency, f"no emergency after the drivers were cut off\n{logs()}"
    # the service's own clock stamps the entry into emergency (wall clock, speed 1)
    latency = emergency["state"]["since"] - cut_wall
    timeout = 1.0  # bus.liveliness_timeout_s, the documented bound
    assert latency <= timeout + 1.0, f"emergency {latency:.2f} s after the cut"
    assert emergency["state"]["last_event"] == "driver_lost"
    refused = get_json(sp, "sh", "/api/reset", method="POST", token=TOKEN)
    assert "still lost" in json.dumps(refused), refused  # no way out while they are gone

    sp.set_link("dv", "to-rt", up=True)
    assert wait_for(all_alive, 20), f"the drivers did not come back\n{logs()}"
    reply = get_json(sp, "sh", "/api/reset", method="POST", token=TOKEN)
    assert reply.get("accepted") is True, reply
    assert wait_for(lambda: _leaf(_state(sp)) not in (None, "emergency"), 5)
    print(json.dumps({"emergency_after_cut_s": round(latency, 2)}))
