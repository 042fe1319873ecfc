"""Headless Chromium (Debian's ``chromium``) driven over its DevTools protocol: load a page, collect its
console errors and exceptions, evaluate JavaScript in it, take a screenshot.

Used by the report-page tests (test/unit/commands/test_report_page.py) and to make the README's screenshot
(``python test/helpers/headless_browser.py PAGE.html PNG``). Nothing here reaches the network: the browser
runs with a fresh profile and every background service off, and loads ``file://`` pages.
Install the browser with ``make viz-deps`` (tools/install_viz_deps.sh: ``apt-get install chromium`` when it is missing).
"""
from __future__ import annotations

import base64
import itertools
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time

CHROMIUM = os.environ.get("ADBSMC_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-default-apps", "--disable-extensions", "--mute-audio", "--hide-scrollbars",
         "--autoplay-policy=no-user-gesture-required")


def available() -> bool:
    return os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)


class Browser:
    """One headless Chromium process and one page (tab) in it; a context manager.

    ``load(url)`` navigates and waits for the load event; ``evaluate(expr)`` returns the value of a
    JavaScript expression (promises awaited); ``errors`` lists console errors, uncaught exceptions and
    log errors since the last load; ``screenshot(path)`` writes a PNG of the whole page."""

    def __init__(self, width: int = 1400, height: int = 900, timeout: float = 60.0):
        self.width, self.height, self.timeout = width, height, timeout
        if not available():
            raise RuntimeError(f"no chromium at {CHROMIUM}: run `make viz-deps` (apt-get install chromium)")
        self.profile = tempfile.mkdtemp(prefix="adbsmc_chromium_")
        self.proc = subprocess.Popen(
            [CHROMIUM, *FLAGS, f"--user-data-dir={self.profile}", "--remote-debugging-port=0",
             "--remote-debugging-address=127.0.0.1", f"--window-size={width},{height}", "about:blank"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
        self._ids = itertools.count(1)
        self.errors: list[str] = []
        self.events: list[dict] = []
        try:
            port = self._port()
            from websockets.sync.client import connect

            self.ws = connect(f"ws://127.0.0.1:{port}{self._browser_path}", max_size=2**30,
                              open_timeout=timeout).__enter__()
            target = self._call("Target.createTarget", {"url": "about:blank"})["targetId"]
            self.session = self._call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
            for method in ("Runtime.enable", "Log.enable", "Page.enable"):
                self.send(method)
            self.send("Emulation.setDeviceMetricsOverride",
                      {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})
        except BaseException:
            self.close()
            raise

    # -- plumbing ------------------------------------------------------------------------------
    def _port(self) -> int:
        path = os.path.join(self.profile, "DevToolsActivePort")
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"chromium exited with {self.proc.returncode}: {self.proc.stderr.read().decode()[-2000:]}")
            if os.path.isfile(path):
                lines = open(path, encoding="utf-8").read().split()
                if len(lines) >= 2:
                    self._browser_path = lines[1]
                    return int(lines[0])
            time.sleep(0.05)
        raise TimeoutError("chromium did not open its DevTools port")

    def _call(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        msg_id = next(self._ids)
        msg = {"id": msg_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        self.ws.send(json.dumps(msg))
        deadline = time.monotonic() + self.timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no answer to {method} within {self.timeout} s")
            reply = json.loads(self.ws.recv(timeout=left))
            if reply.get("id") == msg_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self._event(reply)

    def send(self, method: str, params: dict | None = None) -> dict:
        return self._call(method, params, self.session)

    def _event(self, ev: dict) -> None:
        method, p = ev.get("method"), ev.get("params", {})
        if method is None:
            return
        self.events.append(ev)
        if method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            self.errors.append("console." + p["type"] + ": " + " ".join(
                str(a.get("value", a.get("description", ""))) for a in p.get("args", [])))
        elif method == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            self.errors.append("exception: " + str(d.get("exception", {}).get("description") or d.get("text")))
        elif method == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            e = p["entry"]
            self.errors.append(f"log ({e.get('source')}): {e.get('text')} {e.get('url', '')}")

    def _pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                self._event(json.loads(self.ws.recv(timeout=left)))
            except TimeoutError:
                return

    # -- what a test uses ----------------------------------------------------------------------
    def load(self, url: str) -> None:
        if os.path.exists(url):
            url = "file://" + os.path.abspath(url)
        self.errors.clear()
        self.events.clear()
        self.send("Page.navigate", {"url": url})
        deadline = time.monotonic() + self.timeout
        while not any(e.get("method") == "Page.loadEventFired" for e in self.events):
            if time.monotonic() > deadline:
                raise TimeoutError(f"{url} did not load within {self.timeout} s")
            self._pump(0.1)

    def evaluate(self, expression: str):
        r = self.send("Runtime.evaluate", {"expression": expression, "returnByValue": True, "awaitPromise": True})
        if "exceptionDetails" in r:
            raise RuntimeError(f"JavaScript error: {r['exceptionDetails']}")
        return r["result"].get("value")

    def wait_for(self, expression: str, timeout: float | None = None, poll: float = 0.1):
        """Poll ``expression`` until it is truthy; return its value (the wait is bounded, never asserted)."""
        deadline = time.monotonic() + (timeout or self.timeout)
        while True:
            v = self.evaluate(expression)
            if v:
                return v
            if time.monotonic() > deadline:
                raise TimeoutError(f"{expression!r} still false after {timeout or self.timeout} s")
            self._pump(poll)

    def screenshot(self, path: str | None = None, full_page: bool = True) -> bytes:
        params = {"format": "png"}
        if full_page:
            h = int(self.evaluate("Math.ceil(document.documentElement.scrollHeight)"))
            self.send("Emulation.setDeviceMetricsOverride",
                      {"width": self.width, "height": min(h, 16000), "deviceScaleFactor": 1, "mobile": False})
            self._pump(0.3)
        png = base64.b64decode(self.send("Page.captureScreenshot", params)["data"])
        if full_page:
            self.send("Emulation.setDeviceMetricsOverride",
                      {"width": self.width, "height": self.height, "deviceScaleFactor": 1, "mobile": False})
        if path:
            with open(path, "wb") as fh:
                fh.write(png)
        return png

    def close(self) -> None:
        ws = getattr(self, "ws", None)
        if ws is not None:
            try:
                ws.close()
            except Exception:  # noqa: BLE001
                pass
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
                self.proc.wait(timeout=10)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                try:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.proc.wait()
        if self.proc.stderr:
            self.proc.stderr.close()
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


#: JavaScript: per Plotly plot on the page, its id, traces and points (what the tests check)
PLOTS_JS = r"""
(() => Array.from(document.querySelectorAll('.js-plotly-plot')).map(d => {
  const full = d._fullData || [];
  const arr = t => (t && t.y && typeof t.y.length === 'number') ? t.y : [];
  return {
    id: d.id, kind: d.dataset.kind || '', traces: full.length,
    names: full.map(t => t.name || ''),
    points: full.map(t => arr(t).length),
    ymax: full.map(t => { let m = -1e300; for (const v of arr(t)) if (typeof v === 'number' && v > m) m = v; return m; }),
    ymin: full.map(t => { let m = 1e300; for (const v of arr(t)) if (typeof v === 'number' && v < m) m = v; return m; }),
    svg: d.querySelectorAll('path.js-line, path.point, path.box').length,
  };
}))()
"""


def screenshot_page(page: str, png: str, width: int = 1400, height: int = 900, full_page: bool = False,
                    scroll_to: str | None = None, zoom: tuple[float, float] | None = None) -> list[str]:
    """Load ``page``, wait for its plots, optionally zoom every plot to ``zoom`` [s] and scroll to the
    element ``scroll_to``, write a screenshot; return the page's errors."""
    with Browser(width, height) as b:
        b.load(page)
        b.wait_for("window.__report && (window.__report.ready || window.__report.error)")
        if zoom:
            b.evaluate(f"(async () => {{ await Plotly.relayout(document.querySelector('.js-plotly-plot'), "
                       f"{{'xaxis.range': [{zoom[0]}, {zoom[1]}]}}); await new Promise(r => setTimeout(r, 500)); }})()")
        if scroll_to:
            b.evaluate(f"document.getElementById({json.dumps(scroll_to)}).scrollIntoView()")
        b._pump(0.5)
        b.screenshot(png, full_page=full_page)
        return list(b.errors)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="screenshot of a report page in headless Chromium")
    ap.add_argument("page")
    ap.add_argument("png")
    ap.add_argument("--size", default="1400x900", help="WIDTHxHEIGHT")
    ap.add_argument("--scroll-to", default=None, help="id of the element at the top (e.g. error)")
    ap.add_argument("--zoom", default=None, help="t0,t1 [s]: every plot zoomed to this window")
    a = ap.parse_args()
    w, h = (int(x) for x in a.size.split("x"))
    errs = screenshot_page(a.page, a.png, w, h, scroll_to=a.scroll_to,
                           zoom=tuple(float(x) for x in a.zoom.split(",")) if a.zoom else None)
    print("\n".join(errs) or "no errors")
