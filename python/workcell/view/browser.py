"""workcell.view.browser: the one place the project starts a browser — Debian's Chromium, headless,
through Playwright — for screenshots of the view and for the browser tests.

    with browser.open_page(url, viewport=(1280, 800)) as page:   # a Playwright Page
        browser.wait_for_scene(page, text="t = 12.500 s")       # the websocket's content is there
        page.screenshot(path=...)
    browser.screenshot(url, "frame.png", text="t = 12.500 s", camera=((1.8, -1.4, 1.2), (0.4, 0, 0.3)))

Playwright drives /usr/bin/chromium (never `playwright install`, which downloads a browser), with
software WebGL (SwiftShader: no GPU on these machines). Every page records the requests it made;
`requests_off_host(page)` lists those that left 127.0.0.1 (the view must fetch nothing from
anywhere else: viser serves its client whole, the scene has no meshes to fetch).
"""
from __future__ import annotations

import contextlib
import os
import urllib.parse
from pathlib import Path

from workcell.files import atomic_path

CHROMIUM = "/usr/bin/chromium"
# root in a container (no sandbox), WebGL in software (no GPU)
CHROMIUM_ARGS = ("--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader")
LOCAL_HOSTS = ("127.0.0.1", "localhost", "[::1]", "::1")
DEFAULT_VIEWPORT = (1280, 800)
# Long enough for a loaded 2-core host to start Chromium and software-render the first frame.
DEFAULT_TIMEOUT_S = 60.0


class BrowserError(RuntimeError):
    """The browser could not be started, or the page did not show the scene in time."""


def _playwright():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise BrowserError("Playwright is not installed in this environment: tools/workcell setup") from None
    return sync_playwright


@contextlib.contextmanager
def launch():
    """A headless Chromium (a Playwright Browser), closed at the end of the block."""
    if not os.path.exists(CHROMIUM):
        raise BrowserError("%s is missing: install Debian's chromium: tools/workcell setup" % CHROMIUM)
    with _playwright()() as playwright:
        try:
            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=list(CHROMIUM_ARGS), headless=True)
        except Exception as error:   # Playwright's own error type names what went wrong
            raise BrowserError("Chromium (%s) did not start: %s" % (CHROMIUM, str(error).splitlines()[0])) from None
        try:
            yield browser
        finally:
            browser.close()


@contextlib.contextmanager
def open_page(url, viewport=DEFAULT_VIEWPORT, *, browser=None, timeout_s=DEFAULT_TIMEOUT_S):
    """A Playwright Page showing `url` in a `viewport` (width, height) window; the page's
    requests are recorded in `page.workcell_requests` (URLs, in order). `browser`: an open
    Browser to reuse (tests open several pages), else one is launched for the block."""
    with contextlib.ExitStack() as stack:
        if browser is None:
            browser = stack.enter_context(launch())
        context = browser.new_context(viewport={"width": int(viewport[0]), "height": int(viewport[1])})
        stack.callback(context.close)
        page = context.new_page()
        page.set_default_timeout(timeout_s * 1000)
        page.workcell_requests = []
        # Websocket connections are not requests in Playwright's sense: recorded separately.
        page.on("request", lambda request: page.workcell_requests.append(request.url))
        page.on("websocket", lambda socket: page.workcell_requests.append(socket.url))
        page.goto(url, wait_until="domcontentloaded")
        yield page


def requests_off_host(page):
    """The URLs `page` requested from anywhere but this host (data: and blob: URLs stay local)."""
    off = []
    for url in page.workcell_requests:
        parts = urllib.parse.urlsplit(url)
        if parts.scheme in ("data", "blob", "about"):
            continue
        if parts.hostname not in LOCAL_HOSTS:
            off.append(url)
    return off


def wait_for_scene(page, text=None, *, timeout_s=DEFAULT_TIMEOUT_S):
    """Return when the page shows the scene: the viser client's canvas is there, its panel says
    the websocket is connected, `text` (a string the server put into the GUI after drawing what
    is to be seen, e.g. the playback's time) has arrived, and two frames were rendered after it.

    viser sends the scene and the GUI over one websocket, in order, so a GUI text set after a
    draw arrives after that draw's scene messages; the two animation frames let three.js render
    them. Without `text` only the connection is known to be up: the scene may still be on its
    way (viser's client shows no sign of the end of its first replay). Raises BrowserError
    naming what did not appear."""
    timeout = timeout_s * 1000
    steps = [("the viser canvas", lambda: page.wait_for_selector("canvas", state="attached", timeout=timeout)),
             ("the websocket connection (the panel's 'Connected')",
              lambda: page.get_by_text("Connected", exact=True).first.wait_for(state="attached", timeout=timeout))]
    if text is not None:
        steps.append(("the text %r from the server" % text,
                      lambda: page.wait_for_function(
                          "t => document.body && document.body.innerText.includes(t)", arg=text, timeout=timeout)))
    for what, step in steps:
        try:
            step()
        except Exception as error:
            raise BrowserError("the page %s did not show %s within %g s (%s)"
                               % (page.url, what, timeout_s, str(error).splitlines()[0])) from None
    page.evaluate("() => new Promise(done => requestAnimationFrame(() => requestAnimationFrame(done)))")


def camera_url(url, camera):
    """`url` with viser's initial camera set: `camera` = (position, look_at), base_link, metres."""
    if camera is None:
        return url
    position, look_at = camera
    parts = urllib.parse.urlsplit(url)
    query = urllib.parse.parse_qsl(parts.query)
    query += [("initialCameraPosition", ",".join("%g" % v for v in position)),
              ("initialCameraLookAt", ",".join("%g" % v for v in look_at))]
    return urllib.parse.urlunsplit(parts._replace(query="&".join("%s=%s" % kv for kv in query)))


def screenshot(url, png, *, text=None, camera=None, viewport=DEFAULT_VIEWPORT, timeout_s=DEFAULT_TIMEOUT_S,
               browser=None):
    """Open `url`, wait for the scene (and `text`), write a PNG of the page to `png` atomically;
    returns (the PNG's path, the URLs requested off this host: should be [])."""
    png = Path(png)
    with open_page(camera_url(url, camera), viewport, browser=browser, timeout_s=timeout_s) as page:
        wait_for_scene(page, text, timeout_s=timeout_s)
        # viser's notice that WebGL runs in software is about this headless browser, not the cell
        page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
        with atomic_path(png) as tmp:
            page.screenshot(path=str(tmp), type="png")
        return png, requests_off_host(page)
