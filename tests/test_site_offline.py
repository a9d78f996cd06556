"""The course website works offline, as a classroom machine often is: built into a temporary folder and
opened from file:// in headless Chromium with the network blocked, physics.md's page has its equations
typeset by MathJax (shipped in the site, with its fonts), no raw LaTeX left, and its search box answers a
query. Screenshots of both go into the test's temporary folder (their paths are in the failure messages).

Chromium is driven through its DevTools protocol (a WebSocket on 127.0.0.1, the websocket-client package
of the docs extra). Every wait is for a condition, with a generous time-out, not for a fixed time.
Skips (one line) where Chromium is not installed (Debian: apt-get install chromium) or the docs extra is not.
"""
import base64
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from extras import require

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT = 60.0  # seconds for each condition awaited: generous, for a loaded machine
BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
QUERY = "Featherstone"  # a word of physics.md


def find_chromium():
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    for module in ("mkdocs", "material", "pymdownx", "mathjax", "websocket"):
        require(module, extra="docs")
    if find_chromium() is None:
        pytest.skip("no Chromium installed (Debian: apt-get install chromium)")
    site_dir = tmp_path_factory.mktemp("site")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    result = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site_dir)],
                            cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    return site_dir


class DevTools:
    """A minimal DevTools protocol client: one WebSocket to the browser, pages attached as flat sessions."""

    def __init__(self, url):
        import websocket

        self.ws = websocket.create_connection(url, timeout=TIMEOUT, suppress_origin=True,
                                              http_no_proxy=["127.0.0.1"])
        self.next_id = 0
        self.events = []

    def call(self, method, session=None, **params):
        self.next_id += 1
        message = {"id": self.next_id, "method": method, "params": params}
        if session:
            message["sessionId"] = session
        self.ws.send(json.dumps(message))
        deadline = time.monotonic() + TIMEOUT
        while time.monotonic() < deadline:
            reply = json.loads(self.ws.recv())
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            if "method" in reply:
                self.events.append(reply)
        raise TimeoutError(method)

    def close(self):
        self.ws.close()


class Page:
    def __init__(self, devtools, session):
        self.devtools, self.session = devtools, session

    def call(self, method, **params):
        return self.devtools.call(method, self.session, **params)

    def evaluate(self, expression, await_promise=False):
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True,
                           awaitPromise=await_promise)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression[:80]}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def wait_for(self, expression):
        """Poll a JavaScript condition until it is truthy (or TIMEOUT): no fixed sleeps to tune."""
        deadline = time.monotonic() + TIMEOUT
        while True:
            value = self.evaluate(expression)
            if value:
                return value
            if time.monotonic() > deadline:
                return value
            time.sleep(0.2)

    def screenshot(self, path):
        self.wait_for("document.getAnimations().every(a => a.playState !== 'running')")  # the header's fade
        data = self.call("Page.captureScreenshot", format="png")["data"]
        Path(path).write_bytes(base64.b64decode(data))
        return path

    def click(self, selector):
        box = self.evaluate(f"(() => {{ const r = document.querySelector({json.dumps(selector)})"
                            ".getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2]; })()")
        for kind in ("mousePressed", "mouseReleased"):
            self.call("Input.dispatchMouseEvent", type=kind, x=box[0], y=box[1], button="left", clickCount=1)

    def type(self, text):
        for char in text:
            self.call("Input.dispatchKeyEvent", type="keyDown", text=char, key=char)
            self.call("Input.dispatchKeyEvent", type="keyUp", key=char)


@pytest.fixture
def browser(tmp_path):
    """Headless Chromium with the network blocked (every host unresolvable, a dead proxy): a DevTools page."""
    profile = tmp_path / "profile"
    log = open(tmp_path / "chromium.log", "wb")
    process = subprocess.Popen(
        [find_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
         "--no-default-browser-check", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", "--disable-extensions", "--disable-dev-shm-usage", "--hide-scrollbars",
         f"--user-data-dir={profile}", "--host-resolver-rules=MAP * ~NOTFOUND",
         "--proxy-server=127.0.0.1:9", "--window-size=1280,900", "--remote-debugging-port=0",
         "about:blank"],
        stdin=subprocess.DEVNULL, stdout=log, stderr=log, start_new_session=True)
    devtools = None
    try:
        port_file = profile / "DevToolsActivePort"  # Chromium writes its port and path there when it listens
        deadline = time.monotonic() + TIMEOUT
        while not (port_file.is_file() and len(port_file.read_text().split()) >= 2):
            assert process.poll() is None, (tmp_path / "chromium.log").read_text(errors="replace")[-3000:]
            assert time.monotonic() < deadline, "Chromium did not open its DevTools port"
            time.sleep(0.2)
        port, path = port_file.read_text().split()[:2]
        devtools = DevTools(f"ws://127.0.0.1:{port}{path}")
        target = devtools.call("Target.createTarget", url="about:blank")["targetId"]
        session = devtools.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        page = Page(devtools, session)
        for domain in ("Page", "Runtime", "Network"):
            page.call(f"{domain}.enable")
        page.call("Emulation.setDeviceMetricsOverride", width=1280, height=900, deviceScaleFactor=1, mobile=False)
        yield page
    finally:
        if devtools is not None:
            devtools.close()
        try:
            os.killpg(process.pid, signal.SIGTERM)  # Chromium and the helpers it started (its own group)
            process.wait(timeout=30)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=30)
        log.close()


def network_requests(page):
    """The URLs the page asked for that are not files of the site (an offline site asks for none)."""
    urls = [event["params"]["request"]["url"] for event in page.devtools.events
            if event.get("method") == "Network.requestWillBeSent"]
    return sorted({url for url in urls if not url.startswith(("file:", "data:", "blob:", "about:"))})


def page_errors(page):
    return [event["params"]["exceptionDetails"].get("exception", {}).get("description")
            or event["params"]["exceptionDetails"].get("text")
            for event in page.devtools.events if event.get("method") == "Runtime.exceptionThrown"]


def open_typeset(page, site, name, screenshot):
    """Open site/NAME from file://, wait for MathJax to typeset it; the screenshot, and what the page shows."""
    page.call("Page.navigate", url=(site / name).as_uri())
    loaded = page.wait_for(f"location.href.endsWith({json.dumps(name)}) && document.readyState === 'complete'"
                           " && !!window.MathJax && !!(MathJax.startup && MathJax.startup.promise)")
    assert loaded, (f"{name}: MathJax did not load from the site; errors: {page_errors(page)}, network: "
                    f"{network_requests(page)} (screenshot: {page.screenshot(screenshot)})")
    page.evaluate("MathJax.startup.promise.then(() => document.fonts.ready).then(() => true)", await_promise=True)
    page.wait_for("document.querySelectorAll('.arithmatex').length > 0 && [...document.querySelectorAll("
                  "'.arithmatex')].every(e => e.querySelector('mjx-container'))")
    page.evaluate("document.querySelector('div.arithmatex').scrollIntoView({block: 'center'}), true")
    page.evaluate("document.fonts.ready.then(() => true)", await_promise=True)
    page.screenshot(screenshot)
    return page.evaluate("""(() => {
        const math = [...document.querySelectorAll('.arithmatex')];
        const fonts = [...document.fonts].filter(f => f.family.replace(/"/g, '').startsWith('MJX'));
        return {math: math.length, display: document.querySelectorAll('div.arithmatex').length,
                typeset: math.filter(e => e.querySelector('mjx-container')).length,
                errors: document.querySelectorAll('mjx-merror').length,
                text: document.querySelector('article').innerText,
                fonts_loaded: fonts.filter(f => f.status === 'loaded').length,
                fonts_failed: fonts.filter(f => f.status === 'error').map(f => f.family)};
    })()""")


def assert_typeset(state, name, screenshot, min_display):
    where = f"{name} (screenshot: {screenshot})"
    assert state["display"] >= min_display, f"{state['display']} display equations in {where}"
    assert state["typeset"] == state["math"], f"{state['typeset']} of {state['math']} equations typeset in {where}"
    assert state["errors"] == 0, f"{state['errors']} MathJax errors in {where}"
    for raw in ("\\[", "\\]", "$$", "\\(", "\\frac", "\\tau"):
        assert raw not in state["text"], f"raw LaTeX {raw!r} visible in {where}"
    assert state["fonts_loaded"] > 0 and not state["fonts_failed"], (
        f"MathJax fonts: {state['fonts_loaded']} loaded, failed: {state['fonts_failed']}, in {where}")


def test_physics_page_offline_typesets_equations_and_searches(site, browser, tmp_path):
    page = browser
    shot = tmp_path / "ppo-equations.png"  # the other chapter of equations first
    assert_typeset(open_typeset(page, site, "ppo.html", shot), "ppo.html", shot, min_display=3)
    shot = tmp_path / "physics-equations.png"
    assert_typeset(open_typeset(page, site, "physics.html", shot), "physics.html", shot, min_display=10)

    # Search: click the search box, type a query key by key, wait for the results.
    page.evaluate("window.scrollTo(0, 0), true")
    page.click("input.md-search__input")
    page.type(QUERY)
    found = page.wait_for("[...document.querySelectorAll('.md-search-result__item a')].map(a => a.href)"
                          ".filter(h => h.includes('physics.html'))")
    shot = page.screenshot(tmp_path / "physics-search.png")
    meta = page.evaluate("(document.querySelector('.md-search-result__meta') || {}).textContent || ''")
    assert found, f"no search result for {QUERY!r} ({meta!r}); errors: {page_errors(page)} (screenshot: {shot})"
    assert not network_requests(page), f"asked the network for {network_requests(page)} (screenshot: {shot})"
    assert not page_errors(page), f"{page_errors(page)} (screenshot: {shot})"
