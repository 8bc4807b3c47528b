"""The operator page's second round in headless Chromium, through a real uvicorn server: alarms,
the keyboard, the aria-live region, replay on a timeline and the layout from phone to wall.

The door runs against bus peers written here (:class:`EstopService`: the browser tests'
statechart stand-in, which also walks into ``emergency`` on an e-stop), so each check is about
the page. Screenshots go to ``docs/img/`` (the operator's guide shows them).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from cormorant.bus.codec import decode, encode
from cormorant.bus.session import Bus
from cormorant.clock import WallClock
from cormorant.config import DashboardConfig, RecordConfig, Settings
from cormorant.dashboard import DashboardNode
from cormorant.msgs.types import CommandReply, Event, OperatorCommand
from cormorant.record.index import TrialIndex

from tests.conftest import (
    TRIAL_SPAN_S,
    connect_config,
    free_port,
    listen_config,
    trial_leaf_at,
    write_trial,
)
from tests.integration.test_browser import OP, FakeService, open_page, pressure_moves, sign_in
from tests.integration.test_browser_cdp import Browser, needs_chromium

pytestmark = [pytest.mark.browser, needs_chromium]
#: the screenshots docs/operator.md shows: refreshed there with CORMORANT_DOCS_SCREENSHOTS=1,
#: else written to a scratch folder, so a test run leaves the checkout as it was
DOCS_IMG = (
    Path(__file__).resolve().parents[2] / "docs" / "img"
    if os.environ.get("CORMORANT_DOCS_SCREENSHOTS") == "1"
    else Path(tempfile.mkdtemp(prefix="cormorant-shots-"))
)
#: the page is wider than the viewport by this much or less: no sideways scrolling
OVERFLOW = "document.documentElement.scrollWidth - document.documentElement.clientWidth"
T0 = 1000.0  # the recorded trial's first log time, seconds
#: every text the aria-live region took, in order (window.said)
SAID_LOG = """
(() => { if (window.said) return true; window.said = [];
  const el = document.getElementById('announce');
  new MutationObserver(() => { if (el.textContent) window.said.push(el.textContent); })
    .observe(el, {childList: true, characterData: true, subtree: true});
  return true; })()
"""


#: every visible text on the page below WCAG 2.2 AA contrast against what is behind it: 4.5:1,
#: 3:1 for large text (24 px, or 18.66 px bold); disabled controls are exempt (WCAG 1.4.3)
LOW_CONTRAST = """
(() => {
  const rgb = (c) => { const m = c.match(/[\\d.]+/g) || []; return m.map(Number); };
  const lum = ([r, g, b]) => { const f = (v) => { v /= 255;
    return v <= 0.03928 ? v / 12.92 : ((v + 0.055) / 1.055) ** 2.4; };
    return 0.2126 * f(r) + 0.7152 * f(g) + 0.0722 * f(b); };
  const bgOf = (el) => { for (let e = el; e; e = e.parentElement) {
      const c = rgb(getComputedStyle(e).backgroundColor);
      if (c.length === 3 || (c.length === 4 && c[3] > 0.5)) return c.slice(0, 3); }
    return [255, 255, 255]; };
  const bad = [];
  const walk = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
  for (let n = walk.nextNode(); n; n = walk.nextNode()) {
    const el = n.parentElement;
    if (!el || !n.textContent.trim()) continue;
    if (el.closest('[hidden], .sr-only, svg, .skip, iframe')) continue;
    if (el.closest('button:disabled, input:disabled, select:disabled')) continue;
    const r = el.getBoundingClientRect();
    if (!r.width || !r.height) continue;
    const st = getComputedStyle(el);
    if (st.visibility === 'hidden' || Number(st.opacity) === 0) continue;
    const a = lum(rgb(st.color)), b = lum(bgOf(el));
    const ratio = (Math.max(a, b) + 0.05) / (Math.min(a, b) + 0.05);
    const px = parseFloat(st.fontSize), bold = Number(st.fontWeight) >= 700;
    const need = px >= 24 || (bold && px >= 18.66) ? 3 : 4.5;
    if (ratio < need) bad.push(`${el.tagName}#${el.id}.${el.className}: `
      + `${n.textContent.trim().slice(0, 30)} ${ratio.toFixed(2)} < ${need}`);
  }
  return bad;
})()
"""


def said(b: Browser, text: str, timeout: float = 10.0) -> bool:
    """The aria-live region said something with ``text`` in it."""
    return bool(b.wait_for(f"window.said.some((s) => s.includes({text!r}))", timeout))


class EstopService(FakeService):
    """:class:`FakeService`, and an e-stop takes the chart to ``emergency`` with its event."""

    def _on_query(self, query: zenoh.Query) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        cmd = decode(payload, OperatorCommand)
        if cmd.command != "estop":
            super()._on_query(query)
            return
        self.commands.append(cmd.command)
        src = self.leaf[-1]
        self.leaf = ["station", "emergency"]
        rep = CommandReply(
            stamp=time.time(), accepted=True, reason="operator e-stop", state="emergency"
        )
        query.reply(query.key_expr, encode(rep))
        ev = Event(
            stamp=time.time(),
            kind="emergency",
            name="op_estop",
            source=src,
            target="emergency",
            reason=f"e-stop by {cmd.operator}",
        )
        self.bus.publish("event", ev)
        self.bus.publish("state", self._state())


Door = tuple[DashboardNode, EstopService, list[Event]]


@contextlib.contextmanager
def open_door(tmp_path: Path, zport: int, viser: bool = False) -> Iterator[Door]:
    """The door with open viewing (and its 3D scenes when ``viser``), a recorded trial ``t-1``
    in its folder, and the events the bus carried."""
    trials = tmp_path / "trials"
    trials.mkdir()
    write_trial(trials / "t-1.mcap", dock="test", t0=T0, trial_id="t-1")
    index = TrialIndex(trials / "index.sqlite")
    index.begin("t-1", T0, "t-1.mcap", profile="uaav", scenario="test-replay")
    size = (trials / "t-1.mcap").stat().st_size
    index.finish("t-1", T0 + TRIAL_SPAN_S, "released", {}, size, {})
    settings = Settings(
        dock="test",
        dashboard=DashboardConfig(
            port=free_port(),
            operator_token=OP,
            viser_enabled=viser,
            viser_port=free_port(),
        ),
        record=RecordConfig(directory=trials),
    )
    bus = Bus(listen_config(zport), dock="test")
    peer = Bus(connect_config(zport), dock="test")
    events: list[Event] = []
    lock = threading.Lock()

    def keep(e: Event) -> None:
        with lock:
            events.append(e)

    peer.subscribe("event", Event, keep)
    node = DashboardNode(bus, settings, WallClock())
    node.start()
    svc = EstopService(peer)
    try:
        yield node, svc, events
    finally:
        svc.close()
        node.close()
        peer.close()
        bus.close()


@pytest.fixture
def door(tmp_path: Path, zport: int) -> Iterator[Door]:
    """:func:`open_door` without the 3D scenes."""
    with open_door(tmp_path, zport) as d:
        yield d


def test_an_estop_raises_the_alarm_banner_and_an_operator_acknowledges_it(
    door: tuple[DashboardNode, EstopService, list[Event]],
) -> None:
    node, svc, events = door
    b = Browser()
    try:
        open_page(b, node.url + "/")
        sign_in(b, OP, "ana")
        b.eval(SAID_LOG)
        assert b.eval("document.getElementById('alarmbar').hidden") is True
        b.click("#estop")
        assert b.wait_for("!document.getElementById('alarmbar').hidden", 20), b.console
        bar = "document.getElementById('alarmbar')"
        assert b.eval(f"{bar}.getAttribute('role')") == "alert"
        assert "Emergency" in b.eval(f"{bar}.textContent")
        assert "e-stop by ana" in b.eval(f"{bar}.textContent")
        assert b.eval("document.title").startswith("⚠ 1 alarm")
        assert said(b, "Alarm: Emergency"), b.eval("window.said")
        # the tone is due every few seconds while unacknowledged, and muting stops it
        assert b.wait_for("window.cormorantView.alarms.beeps > 0", 10), b.console
        b.click("#mute")
        assert b.eval("document.getElementById('mute').getAttribute('aria-pressed')") == "true"
        beeps = b.eval("window.cormorantView.alarms.beeps")
        time.sleep(5.0)
        assert b.eval("window.cormorantView.alarms.beeps") == beeps
        b.click("#mute")  # the next operator hears it again
        shot = b.screenshot(DOCS_IMG / "operator-alarm.png", full=False)
        assert shot.stat().st_size > 10_000
        # acknowledged: the banner goes while the emergency lasts; who and when is on the bus
        b.click("#alarmbar [data-ack=emergency]")
        assert b.wait_for(f"{bar}.hidden", 10), b.eval(f"{bar}.textContent")
        assert not b.eval("document.title").startswith("⚠")
        assert b.wait_for(
            "document.querySelector('#alarms li[data-alarm=emergency]')"
            ".textContent.includes('acknowledged by ana')",
            10,
        )
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not [
            e for e in list(events) if e.name == "alarm_acknowledged"
        ]:
            time.sleep(0.1)
        ack = next(e for e in list(events) if e.name == "alarm_acknowledged")
        assert ack.kind == "alarm" and "ana" in str(ack.values), ack
        assert svc.commands.count("estop") == 1
    finally:
        b.close()


def test_hold_to_confirm_from_the_keyboard_and_state_changes_announced(
    door: tuple[DashboardNode, EstopService, list[Event]],
) -> None:
    node, svc, _events = door
    b = Browser()
    try:
        open_page(b, node.url + "/")
        sign_in(b, OP, "kim")
        b.eval(SAID_LOG)
        assert b.wait_for("document.getElementById('leaf').textContent === 'locked'", 20)
        b.eval("document.body.focus()")
        presses = b.tab_to("[data-testid=release]")
        assert presses > 0
        # a short press of Enter sends nothing and says so; held past the hold it sends
        b.press("Enter", 0.3)
        time.sleep(0.5)
        assert "release" not in svc.commands
        assert said(b, "let go early, nothing sent"), b.eval("window.said")
        b.press(" ", 1.4)
        assert b.wait_for("window.leafLog.includes('approach')", 20), b.eval("window.leafLog")
        assert svc.commands.count("release") == 1
        # the aria-live region said the confirmation and each state change as it came
        assert b.eval("document.getElementById('announce').getAttribute('aria-live')") == "polite"
        assert said(b, "confirmed"), b.eval("window.said")
        assert said(b, "State opening"), b.eval("window.said")
        assert said(b, "State approach"), b.eval("window.said")
        # the diagram: the chart's transitions drawn, the state lit, the last transition marked
        assert b.eval("document.querySelectorAll('#chart path.tr').length") >= 20
        assert b.wait_for(
            "document.querySelector('#chart rect[data-state=approach]')"
            ".classList.contains('leafon')",
            5,
        )
        assert b.eval("!!document.querySelector('#chart [data-testid=last-transition]')")
        last = b.eval("document.getElementById('lasttr').textContent")
        assert last.startswith("last transition: detaching → approach on detached"), last
    finally:
        b.close()


@pytest.mark.parametrize(("width", "height"), [(390, 844), (1600, 1000)])
def test_no_sideways_scrolling_and_the_estop_in_reach(
    door: tuple[DashboardNode, EstopService, list[Event]], width: int, height: int
) -> None:
    node, _svc, _events = door
    b = Browser()
    try:
        b.viewport(width, height, 2.0 if width < 600 else 1.0)
        open_page(b, node.url + "/")
        for control in ("token", "login", "estop"):  # nothing covers them
            hit = b.eval(
                f"(() => {{ const e = document.getElementById('{control}');"
                " e.scrollIntoView({block: 'center'}); const r = e.getBoundingClientRect();"
                " const h = document.elementFromPoint(r.x + r.width / 2, r.y + r.height / 2);"
                " return h && (h.id || h.tagName); })()"
            )
            assert hit == control, (control, hit)
        sign_in(b, OP)
        assert b.wait_for("document.getElementById('leaf').textContent === 'locked'", 20)
        time.sleep(1.0)  # the plots and the camera have drawn
        assert b.eval(OVERFLOW) <= 0, b.eval(OVERFLOW)
        for y in (0, 2000, 10_000):  # the e-stop is on screen wherever the page is scrolled
            b.eval(f"window.scrollTo(0, {y})")
            time.sleep(0.2)
            box = b.eval(
                "(() => { const r = document.getElementById('estop').getBoundingClientRect();"
                " return [r.left, r.top, r.right, r.bottom]; })()"
            )
            assert box[0] >= 0 and box[1] >= 0 and box[2] <= width and box[3] <= height, box
        b.screenshot(DOCS_IMG / f"operator-live-{width}.png")
        open_page(b, node.url + "/trials/t-1")
        assert b.wait_for("!!window.cormorant.replay && window.cormorant.replay.moments > 0", 30)
        assert b.eval(OVERFLOW) <= 0, b.eval(OVERFLOW)
    finally:
        b.close()


def test_text_contrast_meets_wcag_aa_in_both_themes(
    door: tuple[DashboardNode, EstopService, list[Event]],
) -> None:
    """Every visible text against its background, in the dark and the light theme, with an
    alarm on the banner and an operator signed in (so the controls are enabled)."""
    node, _svc, _events = door
    b = Browser()
    try:
        open_page(b, node.url + "/")
        sign_in(b, OP)
        assert b.wait_for("document.getElementById('leaf').textContent === 'locked'", 20)
        b.click("#estop")
        assert b.wait_for("!document.getElementById('alarmbar').hidden", 20)
        time.sleep(1.0)
        # the check itself sees a grey text on grey (2.9:1)
        b.eval(
            "(() => { const p = document.createElement('p'); p.id = 'planted';"
            " p.textContent = 'grey on grey'; p.style.cssText = 'color:#666;background:#bbb';"
            " document.getElementById('main').prepend(p); })()"
        )
        assert [x for x in b.eval(LOW_CONTRAST) if x.startswith("P#planted")]
        b.eval("document.getElementById('planted').remove()")
        for theme in ("dark", "light"):
            if b.eval("document.documentElement.dataset.theme") != theme:
                b.click("#theme")
            assert b.wait_for(f"document.documentElement.dataset.theme === '{theme}'", 5)
            time.sleep(0.5)
            assert b.eval(LOW_CONTRAST) == [], theme
    finally:
        b.close()


def test_a_replay_scrubbed_shows_the_state_recorded_then(
    door: tuple[DashboardNode, EstopService, list[Event]],
) -> None:
    node, _svc, _events = door
    b = Browser()
    try:
        open_page(b, node.url + "/trials/t-1")
        rp = "window.cormorant.replay"
        assert b.wait_for(f"!!{rp} && !!{rp}.tl && {rp}.moments > 0", 30), b.console
        scrub = "document.getElementById('scrub')"
        assert b.eval(f"{scrub}.type") == "range"
        assert float(b.eval(f"{scrub}.min")) == pytest.approx(T0, abs=0.1)
        assert float(b.eval(f"{scrub}.max")) == pytest.approx(T0 + TRIAL_SPAN_S, abs=0.1)
        for dt in (4.0, 20.0, 32.0):  # approach, locked, opening
            before = b.eval(f"{rp}.moments")
            b.eval(
                f"(() => {{ const s = {scrub}; s.value = '{T0 + dt}';"
                " s.dispatchEvent(new Event('input', {bubbles: true})); })()"
            )
            want = trial_leaf_at(dt)
            assert b.wait_for(
                f"{rp}.moments > {before} && !{rp}.inflight && {rp}.pending === null"
                f" && document.getElementById('leaf').textContent === '{want}'",
                20,
            ), (dt, want, b.eval("document.getElementById('leaf').textContent"))
            # the recorded camera frame of that moment is the one shown
            assert b.eval(f"Math.abs({rp}.moment.image.t - {T0 + dt}) <= 0.5")
            assert b.eval(f"{scrub}.getAttribute('aria-valuetext')").startswith(f"t+{dt:.1f} s")
        # health and latency are the live station's, and say so (not the trial's)
        now = b.eval("document.getElementById('healthnow').textContent")
        assert now == "live: the station now, not the recorded trial", now
        b.screenshot(DOCS_IMG / "operator-replay.png")
    finally:
        b.close()


def test_replay_plays_at_each_speed_pauses_and_jumps_to_the_next_event(
    door: tuple[DashboardNode, EstopService, list[Event]],
) -> None:
    """The playhead advances by the time on its clock times the speed: the page's clock is
    swapped for one the test moves (``window.vt``, milliseconds), so the positions reached are
    exact whatever the machine's load and however often the page's timer fires."""
    node, _svc, _events = door
    b = Browser()
    try:
        open_page(b, node.url + "/trials/t-1")
        rp = "window.cormorant.replay"
        assert b.wait_for(f"!!{rp} && !!{rp}.tl && {rp}.moments > 0", 30), b.console
        b.eval(f"window.vt = 0; {rp}.now = () => window.vt")
        at = f"Math.abs({rp}.t - %r) < 1e-6"

        def speed(x: str) -> None:
            b.eval(
                "(() => { const s = document.getElementById('speed');"
                f" s.value = '{x}'; s.dispatchEvent(new Event('change')); }})()"
            )

        assert b.eval(at % T0)
        speed("0.5")
        b.click("#play")
        assert b.wait_for(f"{rp}.timer !== null", 10)
        assert b.eval("document.getElementById('play').getAttribute('aria-label')") == "pause"
        want = T0
        for x, dt in (("0.5", 1.0), ("1", 2.0), ("2", 4.0), ("4", 8.0)):
            speed(x)  # what played so far counted at the speed before
            b.eval("window.vt += 2000")  # two seconds on the replay's clock
            want += dt
            assert b.wait_for(at % want, 10), (x, want, b.eval(f"{rp}.t"))
        assert want == T0 + 15.0
        # paused, time on the clock moves the playhead no further; played again, it goes on
        # from where it stood
        b.click("#play")
        assert b.wait_for(f"{rp}.timer === null", 10)
        assert b.eval("document.getElementById('play').getAttribute('aria-label')") == "play"
        b.eval("window.vt += 10000")
        assert b.eval(at % want)
        b.click("#play")
        assert b.wait_for(f"{rp}.timer !== null", 10)
        b.eval("window.vt += 500")
        want += 2.0  # half a second at 4x
        assert b.wait_for(at % want, 10), (want, b.eval(f"{rp}.t"))
        b.click("#play")
        assert b.wait_for(f"{rp}.timer === null", 10)
        assert b.eval(at % want)
        # the views show the moment at the playhead: its state and camera frame
        settled = (
            f"!{rp}.inflight && {rp}.pending === null && Math.abs({rp}.moment.t - {rp}.t) < 1e-3"
        )
        assert b.wait_for(settled, 20), b.eval(f"[{rp}.t, {rp}.moment.t]")
        assert b.eval("document.getElementById('leaf').textContent") == trial_leaf_at(17.0)
        assert b.eval(f"Math.abs({rp}.moment.image.t - {T0 + 17.0}) <= 0.5")
        text = b.eval("document.getElementById('scrub').getAttribute('aria-valuetext')")
        assert text.startswith("t+17.0 s of 40.0 s"), text
        # next event: the first recorded event after the playhead, shown with its state
        events = b.eval(f"{rp}.tl.events.map((e) => [e.t, e.name, e.target || ''])")
        ahead = [e for e in events if e[0] > want + 0.05]
        assert ahead, events
        t_ev, _name, target = ahead[0]
        b.click("#nextev")
        assert b.wait_for(at % t_ev, 10), (t_ev, b.eval(f"{rp}.t"))
        assert b.wait_for(settled, 20)
        assert target and b.eval("document.getElementById('leaf').textContent") == target
        assert b.eval("document.getElementById('leaf').textContent") == trial_leaf_at(t_ev - T0)
        # played to the end, the replay stops there
        b.click("#play")
        assert b.wait_for(f"{rp}.timer !== null", 10)
        b.eval("window.vt += 60000")
        assert b.wait_for(f"{rp}.timer === null && {rp}.t === {rp}.tl.end_s", 10)
    finally:
        b.close()


def test_a_replays_3d_view_is_its_viewers_own(tmp_path: Path, zport: int) -> None:
    """Two viewers in one browser: one watches the live 3D scene, the other replays the trial
    and drags its playhead. Each page's scene is served by its own viser server (the live one,
    and the replay session's), with that page's client connected; the replay's jaws follow
    the recorded clamp at the playhead while the live jaws stay where the live clamp is."""
    from cormorant.frames import jaw_boxes
    from cormorant.msgs.types import ClampStatus

    with open_door(tmp_path, zport, viser=True) as (node, svc, _events):
        assert node.scene is not None, "viser did not start"
        dash = node.app.state.dash
        live_gap = 0.061  # a gap no recorded moment has
        c = node.settings.clamp

        def left_jaw(gap: float) -> tuple[float, ...]:
            centre = jaw_boxes(gap, c.jaw_thickness_m, 2 * c.l_m, c.jaw_height_m)[0][0]
            return tuple(float(v) for v in centre)

        def live_jaw_at(gap: float) -> bool:
            h = node.scene.handles.get("/platform/jaw_left")
            return h is not None and tuple(h.position) == pytest.approx(left_jaw(gap))

        svc.bus.publish("actuator/clamp/status", ClampStatus(stamp=time.time(), gap_m=live_gap))
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not live_jaw_at(live_gap):
            time.sleep(0.1)
        assert live_jaw_at(live_gap)

        live = Browser()
        replay: Browser | None = None
        try:
            open_page(live, node.url + "/")
            # (a click in script: the pointer's input goes to the page in front only)
            live.eval("document.getElementById('showscene').click()")
            assert live.wait_for("!!document.querySelector('#scenewrap iframe')", 10)
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not node.scene.server.get_clients():
                time.sleep(0.2)
            assert len(node.scene.server.get_clients()) == 1
            # the second viewer's page, in front (a page behind does not draw: viser's client
            # starts on its first frame)
            replay = live.tab()
            open_page(replay, node.url + "/trials/t-1")
            rp = "window.cormorant.replay"
            assert replay.wait_for(f"!!{rp} && !!{rp}.tl && {rp}.moments > 0", 30)
            session = replay.eval(f"{rp}.session")
            replay.eval("document.getElementById('showscene').click()")
            src = replay.wait_for("document.querySelector('#scenewrap iframe').src", 10)
            assert src.endswith(f"/viser-replay/{session}/"), src
            assert live.eval("document.querySelector('#scenewrap iframe').src").endswith("/viser/")
            scenes = dash.replay_scenes
            sc = scenes.get(session)
            assert len(scenes) == 1
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not sc.server.get_clients():
                time.sleep(0.2)
            assert len(sc.server.get_clients()) == 1, "the replay page's 3D view did not connect"
            assert sc.server.get_port() != node.scene.server.get_port()

            scrub = "document.getElementById('scrub')"
            for dt in (4.0, 20.0, 32.0):  # open, closed on the vehicle, opening
                before = replay.eval(f"{rp}.moments")
                replay.eval(
                    f"(() => {{ const s = {scrub}; s.value = '{T0 + dt}';"
                    " s.dispatchEvent(new Event('input', {bubbles: true})); })()"
                )
                assert replay.wait_for(
                    f"{rp}.moments > {before} && !{rp}.inflight && {rp}.pending === null"
                    f" && Math.abs({rp}.moment.t - {T0 + dt}) < 1e-3",
                    20,
                )
                gap = float(replay.eval(f"{rp}.moment.clamp.gap_m"))
                assert sc.shown_t == pytest.approx(T0 + dt, abs=1e-3)
                jaw = sc.drawer.handles["/platform/jaw_left"]
                assert tuple(jaw.position) == pytest.approx(left_jaw(gap)), dt
                # the live view did not move: its jaws stay at the live clamp's gap
                assert live_jaw_at(live_gap), dt
            assert len(scenes) == 1  # the live page opened no replay scene
            assert len(node.scene.server.get_clients()) == 1
            assert len(sc.server.get_clients()) == 1
        finally:
            if replay is not None:
                replay.close()
            live.close()


#: the live pressure plot (uPlot) and its time scale, seconds
PLOT = "window.cormorantView.traces.get('pressure').plot"
SCALE = f"[{PLOT}.scales.x.min, {PLOT}.scales.x.max]"
NEWEST = "window.cormorantView.traces.get('pressure').cols[0].at(-1)"


def test_plots_are_sharp_pause_show_values_on_hover_zoom_and_take_a_window(
    door: tuple[DashboardNode, EstopService, list[Event]],
) -> None:
    node, _svc, _events = door
    b = Browser()
    try:
        b.viewport(1400, 1200, 2.0)
        open_page(b, node.url + "/")
        assert pressure_moves(b), b.console
        # sharp: the canvas has a device pixel for each of the screen's
        canvas = b.eval(
            f"(() => {{ const c = {PLOT}.ctx.canvas;"
            " return [c.width, c.getBoundingClientRect().width, devicePixelRatio]; })()"
        )
        assert canvas[2] == 2.0 and abs(canvas[0] - canvas[1] * 2.0) <= 2, canvas
        # a chosen window: 10 s, ending at the newest sample
        b.eval(
            "(() => { const s = document.getElementById('window'); s.value = '10';"
            " s.dispatchEvent(new Event('change')); })()"
        )
        assert b.wait_for(f"Math.abs({SCALE}[1] - {SCALE}[0] - 10) < 1e-6", 10), b.eval(SCALE)
        # paused, the window holds still while samples keep coming
        b.click("#pause")
        assert b.eval("document.getElementById('pause').getAttribute('aria-pressed')") == "true"
        held = b.eval(SCALE)
        assert b.wait_for(f"{NEWEST} > {held[1]!r} + 0.5", 15), (held, b.eval(NEWEST))
        b.eval("window.cormorantView.traces.redraw()")
        assert b.eval(SCALE) == held
        # hover: the legend shows the values of the sample under the pointer
        b.eval(f"{PLOT}.over.scrollIntoView({{block: 'center'}})")
        box = b.eval(
            f"(() => {{ const r = {PLOT}.over.getBoundingClientRect();"
            " return [r.left, r.top, r.width, r.height]; })()"
        )
        x, y = box[0] + box[2] * 0.6, box[1] + box[3] / 2
        b.send("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y)
        assert b.wait_for(f"{PLOT}.cursor.idx != null", 5)
        shown = b.eval(
            f"(() => {{ const u = {PLOT}, i = u.cursor.idx;"
            " const vals = [...u.root.querySelectorAll('.u-legend .u-series .u-value')]"
            "   .map((e) => e.textContent);"
            " const at = u.posToVal(u.cursor.left, 'x');"
            " const gap = Math.min(...u.data[0].map((t) => Math.abs(t - at)));"
            " return {i, t: u.data[0][i], at, gap,"
            "   want: u.data[1][i] == null ? '–' : u.data[1][i].toFixed(2), vals}; })()"
        )
        assert shown["vals"][1] == shown["want"], shown
        # the sample nearest the pointer (the trace may have gaps: a busy machine drops samples)
        assert abs(shown["t"] - shown["at"]) <= shown["gap"] + 1e-6, shown
        assert held[0] + 5.0 < shown["at"] < held[1], (held, shown)
        # zoom: dragging across a plot narrows every plot to that span and pauses
        x0, x1 = box[0] + box[2] * 0.2, box[0] + box[2] * 0.5
        lo, hi = b.eval(
            f"[{PLOT}.posToVal({x0 - box[0]!r}, 'x'), {PLOT}.posToVal({x1 - box[0]!r}, 'x')]"
        )
        b.send("Input.dispatchMouseEvent", type="mouseMoved", x=x0, y=y)
        b.send(
            "Input.dispatchMouseEvent", type="mousePressed", x=x0, y=y, button="left", clickCount=1
        )
        for k in range(1, 11):
            b.send(
                "Input.dispatchMouseEvent",
                type="mouseMoved",
                x=x0 + (x1 - x0) * k / 10,
                y=y,
                button="left",
                buttons=1,
            )
        b.send(
            "Input.dispatchMouseEvent", type="mouseReleased", x=x1, y=y, button="left", clickCount=1
        )
        assert b.wait_for("window.cormorantView.traces._zoom !== null", 5)
        zoom = b.eval("window.cormorantView.traces._zoom")
        assert zoom == pytest.approx([lo, hi], abs=0.05), (zoom, lo, hi)
        b.eval("window.cormorantView.traces.redraw()")
        assert b.eval(SCALE) == pytest.approx(zoom, abs=1e-6)
        clamp = "window.cormorantView.traces.get('clamp').plot"
        assert b.eval(f"[{clamp}.scales.x.min, {clamp}.scales.x.max]") == pytest.approx(zoom)
        assert b.eval("window.cormorantView.traces.paused") is True
        # double-click: zoomed out, live again, the chosen window ending at the newest sample
        for n in (1, 2):
            for kind in ("mousePressed", "mouseReleased"):
                b.send("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=n)
        assert b.wait_for("window.cormorantView.traces.paused === false", 5)
        assert b.eval("window.cormorantView.traces._zoom") is None
        assert b.eval("document.getElementById('pause').getAttribute('aria-pressed')") == "false"
        end = b.eval(  # in one script, so no sample comes between the redraw and the reading
            "(() => { const T = window.cormorantView.traces; T.redraw();"
            " const ends = [...T.traces.values()].map((t) => t.cols[0].at(-1) || 0);"
            f" return [{SCALE}, Math.max(...ends)]; }})()"
        )
        assert end[0][1] == pytest.approx(end[1], abs=1e-6), end
        assert end[0][1] - end[0][0] == pytest.approx(10.0), end
    finally:
        b.close()


#: every browser notification the page made (title, body, tag): the real Notification, with a
#: record kept of each, installed before the page's scripts run
NOTIFIED = """
(() => { const N = window.Notification; window.notified = []; if (!N) return;
  class Kept extends N { constructor(title, opts) { super(title, opts);
    window.notified.push([title, (opts || {}).body || '', (opts || {}).tag || '']); } }
  Object.defineProperty(Kept, 'permission', { get: () => N.permission });
  Kept.requestPermission = (...a) => N.requestPermission(...a);
  window.Notification = Kept; })()
"""
#: where the page's panels lie (document coordinates, CSS pixels)
LAYOUT = """
(() => { const y = (id) => document.getElementById(id).getBoundingClientRect().top + scrollY;
  return [y('main'), y('p-camera'), y('p-plots'), y('p-alarms')]; })()
"""


def test_disk_low_alarm_notified_overlaid_and_kept_cleared_until_acknowledged(
    door: tuple[DashboardNode, EstopService, list[Event]],
) -> None:
    """The recorder's free-space report below its threshold raises the disk alarm: a browser
    notification (permission granted), a banner over the page's foot that moves nothing, the
    health panel's note. When the space comes back the alarm stays, cleared, until an operator
    acknowledges it (ISA-18.2: return to normal, unacknowledged); then it leaves the board."""
    from cormorant.msgs.types import RecorderStatus

    node, svc, _events = door
    gib = 1024**3
    stop = threading.Event()
    b = Browser()
    try:
        b.send("Browser.grantPermissions", origin=node.url, permissions=["notifications"])
        b.send("Page.addScriptToEvaluateOnNewDocument", source=NOTIFIED)
        open_page(b, node.url + "/")
        # the header settled (the state shown) before a click on it
        assert b.wait_for("document.getElementById('leaf').textContent === 'locked'", 20)
        sign_in(b, OP, "eva")
        assert b.eval("Notification.permission") == "granted"
        assert b.eval("document.getElementById('notify').textContent") == "notifications on"
        b.eval("window.scrollTo(0, 0)")
        before = b.eval(LAYOUT)
        bar = "document.getElementById('alarmbar')"
        disk = "#alarmbar [data-alarm=disk_low]"

        free = [2 * gib]

        def recorder() -> None:
            """The recorder's report, twice a second (it sends one a second)."""
            while not stop.is_set():
                svc.bus.publish(
                    "recorder/status",
                    RecorderStatus(
                        stamp=time.time(),
                        free_bytes=free[0],
                        total_bytes=100 * gib,
                        low_free_bytes=5 * gib,
                        disk_low=free[0] < 5 * gib,
                    ),
                )
                stop.wait(0.5)

        reporter = threading.Thread(target=recorder, daemon=True)
        reporter.start()
        assert b.wait_for(f"!!document.querySelector('{disk}')", 20), b.eval(f"{bar}.textContent")
        text = b.eval(f"document.querySelector('{disk}').textContent")
        assert "ALARM: Trial disk nearly full" in text and "2.00 GiB free, below 5.00 GiB" in text
        assert b.eval("document.title").startswith("⚠")
        assert b.wait_for("window.notified.some((n) => n[2] === 'disk_low')", 10), b.eval(
            "window.notified"
        )
        n = b.eval("window.notified.find((n) => n[2] === 'disk_low')")
        assert n[0] == "Cormorant: Trial disk nearly full" and "below 5.00 GiB" in n[1], n
        # the banner lies over the page: nothing moved, and the E-STOP is still on top
        assert b.eval(LAYOUT) == before
        box = b.eval(
            f"(() => {{ const r = {bar}.getBoundingClientRect(); return [r.top, r.bottom,"
            " innerHeight]; })()"
        )
        assert box[0] > 0 and box[1] == pytest.approx(box[2], abs=1), box
        hit = b.eval(
            "(() => { const r = document.getElementById('estop').getBoundingClientRect();"
            " const h = document.elementFromPoint(r.x + r.width / 2, r.y + r.height / 2);"
            " return h && h.id; })()"
        )
        assert hit == "estop"
        assert b.wait_for(
            "document.getElementById('health').textContent.includes('2.0 GiB free (nearly full)')",
            10,
        )
        # space again: cleared, but on the banner and the board until acknowledged
        free[0] = 50 * gib
        assert b.wait_for(
            "(document.querySelector('#alarms li[data-alarm=disk_low] .chip') || {}).textContent"
            " === 'cleared'",
            20,
        )
        assert "CLEARED: Trial disk nearly full" in b.eval(
            f"document.querySelector('{disk}').textContent"
        )
        assert not b.eval(f"{bar}.hidden")
        assert b.eval("document.title").startswith("⚠")
        b.click(f"{disk} [data-ack=disk_low]")
        assert b.wait_for("!document.querySelector('#alarms li[data-alarm=disk_low]')", 10)
        assert b.wait_for(f"{bar}.hidden", 10), b.eval(f"{bar}.textContent")
        assert not b.eval("document.title").startswith("⚠")
        b.eval("window.scrollTo(0, 0)")
        assert b.eval(LAYOUT) == before
        assert svc.commands == []
    finally:
        stop.set()
        b.close()
