"""The operator page over TLS in Debian's Chromium (issue 22): ``serve --host 0.0.0.0 --tls-self-signed`` with the
page, one origin (``https://127.0.0.1:PORT/`` the page, its WebSocket ``wss://127.0.0.1:PORT/`` relayed to viser on
loopback, ``/api`` the API). Chromium trusts the server's key alone (``--ignore-certificate-errors-spki-list``
with its SPKI hash, never a blanket ignore): the page loads, the 3D view shows the arm, the plots and the strip
update, take control and Enable work (the arm enabled, seen over REST). Off loopback the page first asks for a
token (part B's login form): the test logs in with the operator's. A Chromium without the key's hash refuses
the page. viser's own port is on 127.0.0.1 only.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from server_support import TOKEN, wait_until
from test_web_console import CHROMIUM_ARGS, capped, chromium_path, gui_input, wait_for
from tls_support import TlsServe, listeners

pytestmark = pytest.mark.timeout(600)


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TlsServe]:
    s = TlsServe(tmp_path_factory.mktemp("tlsb"), "--host", "0.0.0.0", "--tls-self-signed", viser=True)
    try:
        yield s
    finally:
        s.p.terminate()
        s.finish()


@pytest.fixture(scope="module")
def browser(srv: TlsServe) -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    path = chromium_path()
    with sync_playwright() as p:
        trusting = [*CHROMIUM_ARGS, f"--ignore-certificate-errors-spki-list={srv.spki}"]
        b = p.chromium.launch(executable_path=path, headless=True, args=trusting)
        stranger = p.chromium.launch(executable_path=path, headless=True, args=CHROMIUM_ARGS)
        yield b, stranger
        b.close()
        stranger.close()


@pytest.fixture(scope="module")
def page(srv: TlsServe, browser: Any) -> Any:
    pg = capped(browser[0].new_page(viewport={"width": 1024, "height": 700}))
    pg.set_default_timeout(120_000)  # software GL on a shared 2-core machine: a click took over 60 s at load 18
    sockets: list[str] = []
    pg.on("websocket", lambda ws: sockets.append(ws.url))
    response = pg.goto(f"https://127.0.0.1:{srv.port}/")
    assert response is not None and response.headers.get("strict-transport-security", "").startswith("max-age=")
    if response.status == 401:  # off loopback the page wants a session first (part B's login form, page_gate)
        pg.fill("input[name=token]", TOKEN)
        with pg.expect_navigation(timeout=120_000):
            pg.click("button[type=submit]")
    assert pg.url.startswith(f"https://127.0.0.1:{srv.port}/")
    pg.wait_for_function(
        "() => !document.body.innerText.includes('Connecting...') && document.body.innerText.includes('Control lock')",
        timeout=120_000,
    )
    pg.evaluate("() => document.querySelectorAll('.mantine-Notification-closeButton').forEach((b) => b.click())")
    pg.sockets = sockets  # type: ignore[attr-defined]
    return pg


def _clip(page: Any, locator: Any) -> bytes:
    """A screenshot of the page clipped to ``locator``'s box (an element screenshot waits for a still element:
    a live canvas never is, under load)."""
    box = locator.bounding_box()
    assert box is not None and box["width"] > 10 and box["height"] > 10, box
    return page.screenshot(clip=box, timeout=180_000)  # type: ignore[no-any-return]


def _pixels(png: bytes) -> np.ndarray:  # type: ignore[type-arg]
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def test_the_page_comes_over_one_https_origin(srv: TlsServe, page: Any) -> None:
    assert page.url.startswith(f"https://127.0.0.1:{srv.port}/")
    assert page.sockets and all(u.startswith(f"wss://127.0.0.1:{srv.port}") for u in page.sockets), page.sockets
    out = "".join(srv.output)
    viser_port = int(out.split("http://127.0.0.1:")[1].split()[0].rstrip("│ "))  # viser's own banner
    assert listeners(viser_port) == {"127.0.0.1"} and listeners(srv.port) == {"0.0.0.0"}


def test_a_browser_without_the_keys_hash_refuses_the_page(srv: TlsServe, browser: Any) -> None:
    pg = capped(browser[1].new_page())
    with pytest.raises(Exception, match="ERR_CERT_AUTHORITY_INVALID"):
        pg.goto(f"https://127.0.0.1:{srv.port}/", timeout=30_000)
    pg.close()


def test_the_3d_view_shows_the_arm_and_the_plots_update(page: Any) -> None:
    img = _pixels(_clip(page, page.locator("canvas").first))
    assert img.std() > 10.0, "the 3D view is blank"
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    orange = (r > 180) & (g > 70) & (g < 170) & (b < 90)  # the arm's joint housings (URDF material orange)
    assert orange.sum() > 300, f"the arm is not in the 3D view ({orange.sum()} orange pixels)"
    page.get_by_role("tab", name="Plots").click()
    page.get_by_role("tab", name="Plots", selected=True).wait_for()
    plots = page.locator(".uplot canvas")
    assert wait_until(lambda: plots.count() > 0, 60.0, poll_s=0.2)[0], "no plot on the page"
    plots.first.scroll_into_view_if_needed()

    def plot_png() -> str:  # the chart's pixels as the page holds them (uPlot draws on a 2D canvas)
        return str(plots.first.evaluate("(c) => c.toDataURL('image/png')"))

    before = plot_png()
    text_before = page.inner_text("body")

    def changed() -> bool:
        return plot_png() != before

    assert wait_until(changed, 60.0, poll_s=0.5)[0], "the first plot did not redraw with new samples"
    assert wait_until(lambda: page.inner_text("body") != text_before, 30.0, poll_s=0.2)[0], "the strip did not update"
    page.get_by_role("tab", name="Controls").click()
    page.get_by_role("tab", name="Controls", selected=True).wait_for()


def test_take_control_and_enable_over_tls(srv: TlsServe, page: Any) -> None:
    gui_input(page, "Operator token").fill(TOKEN)

    def in_control() -> bool:
        return bool(srv.get("/api/control").json().get("owner"))

    for _ in range(3):  # the typed token reaches the server over the relayed socket; a click before it is refused
        page.get_by_role("button", name="Take control").click(timeout=180_000)
        if wait_until(in_control, 30.0, poll_s=0.25)[0]:
            break
    assert in_control(), page.inner_text("body")
    wait_for(lambda: not gui_input(page, "Mode").is_disabled(), 120.0, "the operator's inputs to enable")
    page.get_by_role("button", name="Enable").click(timeout=180_000)
    wait_for(lambda: srv.get("/api/state").json()["enabled"], 120.0, "the arm enabled (REST over TLS)")
    owner = srv.get("/api/control").json()
    assert owner["owner"].startswith("browser"), owner
