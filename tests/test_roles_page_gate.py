"""The page behind a token off loopback (issue 22 part B): ``serve --host 0.0.0.0 --tls-self-signed`` serves the
page through the console's port, and without a session a browser gets a login form (401), not viser's client, and
the page's WebSocket is refused; the viewer's or the operator's token posted in the form (never in a URL) opens a
session (an ``HttpOnly; Secure; SameSite=Strict`` cookie) and then the page and its socket work; a wrong one is a
401, counted per address (429 past the limit) like any other. The API keeps its own checks: the cookie is no
token. Clients trust the generated CA and connect through 127.0.0.1 (127.0.0.4 for the wrong logins).

In Chromium (trusting the server's key alone, its SPKI hash) a viewer logs in and gets the page with the console's
restrictive ``Content-Security-Policy`` (``server.console.headers``), under which viser's client still works; a page
without control says "Viewing", its token field is a password field, and the viewer token takes no control.
"""

from __future__ import annotations

import ssl
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import viser
from server_support import TOKEN
from test_web_console import CHROMIUM_ARGS, capped, chromium_path, gui_input, wait_for
from tls_support import TlsServe
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from server.console.headers import PAGE_CSP
from server.console.page_gate import LOGIN_PATH, SESSION_COOKIE


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TlsServe]:
    s = TlsServe(tmp_path_factory.mktemp("gate"), "--host", "0.0.0.0", "--tls-self-signed", viser=True)
    try:
        yield s
    finally:
        s.p.terminate()
        s.finish()


def viewer_token(srv: TlsServe) -> str:
    return "".join(srv.output).split("viewer token:")[1].split()[0]


def client(srv: TlsServe, source: str = "127.0.0.1") -> httpx.Client:
    transport = httpx.HTTPTransport(local_address=source, verify=srv.trusting())
    return httpx.Client(base_url=srv.url, timeout=30.0, transport=transport)


def page_socket(srv: TlsServe, ctx: ssl.SSLContext, cookie: str | None = None) -> object:
    headers = {"Cookie": f"{SESSION_COOKIE}={cookie}"} if cookie else {}
    subprotocol = f"viser-v{viser.__version__}"
    return connect(
        f"wss://127.0.0.1:{srv.port}/",
        ssl=ctx,
        additional_headers=headers,
        subprotocols=[subprotocol],  # type: ignore[list-item]
        open_timeout=60.0,  # the TLS handshake, the relay and viser on a loaded 2-core machine (10 s ran out once)
    )


def test_without_a_session_the_page_is_a_login_form_and_its_socket_is_refused(srv: TlsServe) -> None:
    with client(srv) as c:
        r = c.get("/")
        assert r.status_code == 401 and 'type="password"' in r.text and f'action="{LOGIN_PATH}"' in r.text
        assert len(r.content) < 5000  # not viser's client (800 kB)
        assert r.headers["content-security-policy"] == PAGE_CSP and r.headers["x-content-type-options"] == "nosniff"
        assert c.get("/api/health").status_code == 200
    with pytest.raises(InvalidStatus) as info:
        page_socket(srv, srv.trusting())
    assert info.value.response.status_code == 403


def test_a_token_posted_in_the_form_opens_the_page_and_its_socket(srv: TlsServe) -> None:
    with client(srv) as c:
        wrong = c.post(LOGIN_PATH, data={"token": "not-a-token-at-all"})
        assert (
            wrong.status_code == 401
            and 'type="password"' in wrong.text
            and SESSION_COOKIE not in wrong.headers.get("set-cookie", "")
        )
        r = c.post(LOGIN_PATH, data={"token": viewer_token(srv)})
        assert r.status_code == 303 and r.headers["location"] == "/", r.text
        cookie = r.headers["set-cookie"]
        for attribute in ("HttpOnly", "Secure", "SameSite=Strict", "Path=/"):
            assert attribute in cookie, cookie
        sid = c.cookies[SESSION_COOKIE]
        page = c.get("/")
        assert page.status_code == 200 and len(page.content) > 100_000  # viser's client
        assert c.get("/api/state").status_code == 401  # the cookie is no token: the API keeps its own checks
    with page_socket(srv, srv.trusting(), sid) as ws:  # type: ignore[attr-defined]
        assert ws.recv(timeout=30.0)  # viser's first message
    with client(srv) as c:
        r = c.post(LOGIN_PATH, data={"token": TOKEN})
        assert r.status_code == 303 and c.get("/").status_code == 200


def test_wrong_tokens_in_the_form_are_limited_like_any_other(srv: TlsServe, tmp_path: Path) -> None:
    with client(srv, "127.0.0.4") as c:
        codes = [c.post(LOGIN_PATH, data={"token": f"guess-{i:03d}-token"}).status_code for i in range(7)]
        assert codes == [401] * 5 + [429] * 2, codes
        r = c.post(LOGIN_PATH, data={"token": TOKEN})
        assert r.status_code == 429 and 1 <= int(r.headers["Retry-After"]) <= 60
        assert "too many failed authentications" in r.text
    with client(srv, "127.0.0.5") as c:
        assert c.post(LOGIN_PATH, data={"token": TOKEN}).status_code == 303


def log_in(pg: Any, url: str, token: str) -> Any:
    """Open the page at ``url`` in Chromium (``pg``) through the login form with ``token``; the page's response."""
    pg.goto(url)
    with pg.expect_response(lambda r: r.url == url and r.request.method == "GET" and r.status == 200) as page:
        pg.fill("input[name=token]", token)
        pg.click("button[type=submit]")
    return page.value


VIOLATIONS_JS = "window.__csp = []; document.addEventListener('securitypolicyviolation', (e) => "
VIOLATIONS_JS += "window.__csp.push(`${e.violatedDirective} ${e.blockedURI}`));"


@pytest.mark.timeout(900)
def test_in_chromium_a_viewer_logs_in_sees_the_page_under_the_csp_and_changes_nothing(srv: TlsServe) -> None:
    """The viewer logs in through the form and gets the page with the CSP, under which viser's client works (no
    violation, the 3D canvas, the strip following a mode set over REST); the page says "Viewing", its token field
    shows dots, the viewer token typed there takes no control, the operator's does and "Viewing" goes."""
    from playwright.sync_api import sync_playwright

    url, viewer = f"https://127.0.0.1:{srv.port}/", viewer_token(srv)
    with sync_playwright() as p:
        args = [*CHROMIUM_ARGS, f"--ignore-certificate-errors-spki-list={srv.spki}"]
        b = p.chromium.launch(executable_path=chromium_path(), headless=True, args=args)
        try:
            pg = capped(b.new_page(viewport={"width": 1280, "height": 900}))
            pg.set_default_timeout(120_000)
            pg.add_init_script(VIOLATIONS_JS)
            headers = log_in(pg, url, viewer).headers
            assert headers["content-security-policy"] == PAGE_CSP and headers["x-content-type-options"] == "nosniff"
            pg.wait_for_function("() => document.body.innerText.includes('Control lock')", polling=100)
            assert pg.url == url  # no token in it
            assert max(pg.evaluate("[...document.querySelectorAll('canvas')].map((c) => c.width * c.height)")) > 100_000
            lease = srv.acquire("rest")
            assert srv.client.put("/api/mode", json={"mode": "follow"}, headers=srv.h(lease)).status_code == 200
            pg.wait_for_function("() => document.querySelector('#wp-strip').innerText.includes('follow')", polling=100)
            assert srv.client.post("/api/control/release", headers=srv.h(lease)).status_code == 200
            pg.get_by_text("Viewing", exact=False).first.wait_for()
            field = gui_input(pg, "Operator token")
            assert field.evaluate("(e) => getComputedStyle(e).webkitTextSecurity") == "disc"
            field.fill(viewer)
            pg.get_by_role("button", name="Take control").click()
            pg.get_by_text("wrong operator token").first.wait_for()
            assert srv.client.get("/api/control", headers=srv.h()).json()["held"] is False
            field.fill(TOKEN)
            pg.get_by_role("button", name="Take control").click()
            held = lambda: srv.client.get("/api/control", headers=srv.h()).json()["held"]  # noqa: E731
            wait_for(held, 60.0, "the page to take control")
            pg.get_by_role("button", name="Release control").wait_for()
            assert not pg.get_by_text("Viewing", exact=False).first.is_visible()
            assert pg.evaluate("window.__csp") == []
        finally:
            b.close()
