"""The operator page under the console's headers and as a viewer sees it (issue 22 part B), in Debian's Chromium.

``serve --tls-self-signed`` serves the page through the console's own port (``server.console.relay``), so its
answers carry the console's headers (``server.console.headers``): the page arrives with the restrictive
``Content-Security-Policy`` and ``nosniff``, and under them viser's client still works: no CSP violation, the 3D
canvas drawn, the strip following a mode changed over REST. A page that does not hold control says "Viewing"; the
token field shows dots (a password field); the viewer token typed there takes no control; the operator's does,
and then the page no longer says "Viewing". Chromium trusts the server's key alone (its SPKI hash).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from server_support import TOKEN
from test_web_console import CHROMIUM_ARGS, chromium_path, gui_input, wait_for
from tls_support import TlsServe

from server.console.headers import PAGE_CSP
from web.panel import VIEWING_TEXT

pytestmark = pytest.mark.timeout(600)
VIEWING = VIEWING_TEXT.replace("**", "").split(":")[0]  # "Viewing", as rendered
VIOLATIONS_JS = "window.__csp = []; document.addEventListener('securitypolicyviolation', (e) => "
VIOLATIONS_JS += "window.__csp.push(`${e.violatedDirective} ${e.blockedURI}`));"


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TlsServe]:
    s = TlsServe(tmp_path_factory.mktemp("rolesp"), "--tls-self-signed", viser=True)
    try:
        yield s
    finally:
        s.p.terminate()
        s.finish()


@pytest.fixture(scope="module")
def page(srv: TlsServe) -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        args = [*CHROMIUM_ARGS, f"--ignore-certificate-errors-spki-list={srv.spki}"]
        b = p.chromium.launch(executable_path=chromium_path(), headless=True, args=args)
        pg = b.new_page(viewport={"width": 1280, "height": 900})
        pg.set_default_timeout(60_000)
        pg.add_init_script(VIOLATIONS_JS)
        response = pg.goto(f"https://127.0.0.1:{srv.port}/")
        assert response is not None and response.status == 200
        pg.response_headers = response.headers  # type: ignore[attr-defined]
        pg.wait_for_function("() => document.body.innerText.includes('Control lock')", timeout=120_000, polling=100)
        yield pg
        b.close()


def test_the_page_comes_with_the_csp_and_viser_works_under_it(srv: TlsServe, page: Any) -> None:
    headers = page.response_headers
    assert headers["content-security-policy"] == PAGE_CSP and headers["x-content-type-options"] == "nosniff"
    canvases = page.evaluate("[...document.querySelectorAll('canvas')].map((c) => c.width * c.height)")
    assert max(canvases) > 100_000, canvases  # the 3D view
    lease = srv.acquire("rest")
    r = srv.client.put("/api/mode", json={"mode": "follow"}, headers=srv.h(lease))
    assert r.status_code == 200, r.text
    page.wait_for_function("() => document.querySelector('#wp-strip').innerText.includes('follow')", polling=100)
    assert srv.client.post("/api/control/release", headers=srv.h(lease)).status_code == 200
    assert page.evaluate("window.__csp") == []


def test_a_page_without_control_says_viewing_and_its_token_field_shows_dots(srv: TlsServe, page: Any) -> None:
    page.get_by_text(VIEWING, exact=False).first.wait_for()
    field = gui_input(page, "Operator token")
    assert field.evaluate("(e) => getComputedStyle(e).webkitTextSecurity") == "disc"
    viewer = "".join(srv.output).split("viewer token:")[1].split()[0]
    field.fill(viewer)
    page.get_by_role("button", name="Take control").click()
    page.get_by_text("wrong operator token").first.wait_for()
    assert srv.client.get("/api/control", headers=srv.h()).json()["held"] is False
    field.fill(TOKEN)
    page.get_by_role("button", name="Take control").click()
    wait_for(lambda: srv.client.get("/api/control", headers=srv.h()).json()["held"], 60.0, "the page to take control")
    page.get_by_role("button", name="Release control").wait_for()
    assert not page.get_by_text(VIEWING, exact=False).first.is_visible()
    assert TOKEN not in page.url and viewer not in page.url
    assert page.evaluate("window.__csp") == []
