"""A small Chrome DevTools Protocol driver for the browser tests (headless Debian Chromium).

No Playwright and no downloaded browser: ``/usr/bin/chromium`` is started headless with a fresh
profile and driven over its DevTools WebSocket with ``websocket-client``. The tests in this file
check the driver itself against a static page so that a failure in
tests/integration/test_browser.py is about the dashboard, not the harness.
"""

from __future__ import annotations

import base64
import itertools
import json
import os
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest
import websocket

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
HAVE_CHROMIUM = os.path.exists(CHROMIUM)
needs_chromium = pytest.mark.skipif(
    not HAVE_CHROMIUM, reason="Debian chromium not installed (deploy/install-system-deps.sh)"
)


class Browser:
    """One headless Chromium with one page, driven over CDP."""

    def __init__(self, width: int = 1400, height: int = 1500) -> None:
        from tests.conftest import free_port

        self.port = free_port()
        self.profile = tempfile.mkdtemp(prefix="cormorant-chromium-")
        args = [
            CHROMIUM,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-quic",
            "--no-first-run",
            "--disable-component-update",
            "--disable-sync",
            "--disable-dev-shm-usage",
            f"--user-data-dir={self.profile}",
            f"--remote-debugging-port={self.port}",
            "--remote-allow-origins=*",
            f"--window-size={width},{height}",
            "about:blank",
        ]
        self.proc: subprocess.Popen[bytes] | None = subprocess.Popen(
            args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        self._ids = itertools.count(1)
        self.console: list[str] = []
        self.target = ""
        self.ws = self._connect_page()
        self.send("Page.enable")
        self.send("Runtime.enable")

    def _connect_page(self) -> websocket.WebSocket:
        end = time.monotonic() + 20
        last: Exception | None = None
        while time.monotonic() < end:
            try:
                with urllib.request.urlopen(
                    f"http://127.0.0.1:{self.port}/json/list", timeout=2
                ) as r:
                    targets = json.load(r)
                pages = [t for t in targets if t.get("type") == "page"]
                if pages:
                    return websocket.create_connection(
                        pages[0]["webSocketDebuggerUrl"], timeout=30, suppress_origin=True
                    )
            except Exception as exc:  # not up yet
                last = exc
            time.sleep(0.2)
        raise RuntimeError(f"chromium DevTools did not come up: {last}")

    def tab(self) -> Browser:
        """A second page of the same Chromium (another viewer, without another browser's
        start-up); closing it closes the page only."""
        req = urllib.request.Request(
            f"http://127.0.0.1:{self.port}/json/new?about:blank", method="PUT"
        )
        with urllib.request.urlopen(req, timeout=10) as r:
            target = json.load(r)
        other = object.__new__(Browser)
        other.port, other.profile, other.proc = self.port, self.profile, None
        other._ids = itertools.count(1)
        other.console = []
        other.ws = websocket.create_connection(
            target["webSocketDebuggerUrl"], timeout=30, suppress_origin=True
        )
        other.target = target["id"]
        other.send("Page.enable")
        other.send("Runtime.enable")
        return other

    def send(self, method: str, **params: Any) -> dict[str, Any]:
        i = next(self._ids)
        self.ws.send(json.dumps({"id": i, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("method") == "Runtime.consoleAPICalled":
                args = msg["params"].get("args", [])
                self.console.append(
                    " ".join(str(a.get("value", a.get("description"))) for a in args)
                )
            elif msg.get("method") == "Runtime.exceptionThrown":
                d = msg["params"]["exceptionDetails"]
                self.console.append(
                    "EXCEPTION " + str(d.get("exception", {}).get("description", d))
                )
            if msg.get("id") == i:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def goto(self, url: str) -> None:
        self.send("Page.navigate", url=url)
        self.wait_for("document.readyState === 'complete'", 20)

    def eval(self, expr: str) -> Any:
        r = self.send("Runtime.evaluate", expression=expr, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"JS error in {expr!r}: {r['exceptionDetails']}")
        return r.get("result", {}).get("value")

    def wait_for(self, expr: str, timeout: float, poll: float = 0.2) -> Any:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            v = self.eval(expr)
            if v:
                return v
            time.sleep(poll)
        return self.eval(expr)

    def center_of(self, selector: str) -> tuple[float, float]:
        box = self.eval(
            f"(() => {{ const e = document.querySelector({json.dumps(selector)});"
            " e.scrollIntoView({block: 'center'}); const r = e.getBoundingClientRect();"
            " return [r.x + r.width / 2, r.y + r.height / 2]; })()"
        )
        return float(box[0]), float(box[1])

    def hold(self, selector: str, seconds: float) -> None:
        """Press the mouse on an element, keep it down ``seconds``, release (hold-to-confirm)."""
        x, y = self.center_of(selector)
        self.send("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y)
        self.send(
            "Input.dispatchMouseEvent", type="mousePressed", x=x, y=y, button="left", clickCount=1
        )
        time.sleep(seconds)
        self.send(
            "Input.dispatchMouseEvent", type="mouseReleased", x=x, y=y, button="left", clickCount=1
        )

    def hold_until(self, selector: str, done_js: str, timeout: float = 10.0) -> bool:
        """Press on an element and keep it down until ``done_js`` is true, as an operator holds
        a hold-to-confirm button until its bar fills and the page answers; then release. A
        fixed hold would race the page's own timer when a loaded machine delays the events."""
        x, y = self.center_of(selector)
        self.send("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y)
        self.send(
            "Input.dispatchMouseEvent", type="mousePressed", x=x, y=y, button="left", clickCount=1
        )
        try:
            return bool(self.wait_for(done_js, timeout))
        finally:
            self.send(
                "Input.dispatchMouseEvent",
                type="mouseReleased",
                x=x,
                y=y,
                button="left",
                clickCount=1,
            )

    def type_into(self, selector: str, text: str) -> None:
        self.eval(f"document.querySelector({json.dumps(selector)}).focus()")
        self.send("Input.insertText", text=text)

    def click(self, selector: str) -> None:
        self.hold(selector, 0.05)

    def screenshot(self, path: Path, full: bool = True) -> Path:
        """The page (``full``) or what the viewport shows, as PNG."""
        if full:
            self.eval("window.scrollTo(0, 0)")  # the sticky header belongs at the top of the shot
        time.sleep(0.2)
        r = self.send("Page.captureScreenshot", format="png", captureBeyondViewport=full)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(base64.b64decode(r["data"]))
        return path

    def viewport(self, width: int, height: int, scale: float = 1.0) -> None:
        """Show the page as a screen of this size (CSS pixels) and pixel ratio would."""
        self.send(
            "Emulation.setDeviceMetricsOverride",
            width=width,
            height=height,
            deviceScaleFactor=scale,
            mobile=width < 600,
        )
        time.sleep(0.3)

    _KEYS = {
        "Enter": ("Enter", 13, "\r"),
        " ": ("Space", 32, " "),
        "Tab": ("Tab", 9, ""),
    }

    def key(self, kind: str, key: str, shift: bool = False) -> None:
        code, vk, text = self._KEYS[key]
        params: dict[str, Any] = {
            "type": kind,
            "key": key,
            "code": code,
            "windowsVirtualKeyCode": vk,
            "nativeVirtualKeyCode": vk,
            "modifiers": 8 if shift else 0,
        }
        if kind == "keyDown" and text:
            params["text"] = text
        self.send("Input.dispatchKeyEvent", **params)

    def press(self, key: str, seconds: float = 0.05, shift: bool = False) -> None:
        """Press a key, keep it down ``seconds``, let it go (no auto-repeat)."""
        self.key("keyDown", key, shift)
        time.sleep(seconds)
        self.key("keyUp", key, shift)

    def tab_to(self, selector: str, limit: int = 300) -> int:
        """Press Tab until the element is focused (as a keyboard user would); the presses."""
        is_it = f"document.activeElement === document.querySelector({json.dumps(selector)})"
        for i in range(limit):
            if self.eval(is_it):
                return i
            self.press("Tab", 0.01)
        raise AssertionError(f"{selector} is not reachable with Tab in {limit} presses")

    def close(self) -> None:
        try:
            self.ws.close()
        except Exception:
            pass
        if self.proc is None:  # a tab: the page goes, the browser stays
            try:
                urllib.request.urlopen(
                    f"http://127.0.0.1:{self.port}/json/close/{self.target}", timeout=5
                ).close()
            except Exception:
                pass
            return
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)


@needs_chromium
@pytest.mark.browser
def test_the_cdp_driver_evaluates_clicks_and_screenshots(tmp_path: Path) -> None:
    page = tmp_path / "p.html"
    page.write_text(
        "<button id=b onpointerdown='window.t0=Date.now()'"
        " onpointerup='window.held=Date.now()-window.t0'>hold</button>"
    )
    b = Browser(400, 300)
    try:
        b.goto(page.as_uri())
        assert b.eval("1 + 1") == 2
        b.hold("#b", 0.4)
        assert b.wait_for("window.held", 2) >= 350
        png = b.screenshot(tmp_path / "s.png")
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    finally:
        b.close()
