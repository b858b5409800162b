"""Issue 25's "Must show", in Debian's Chromium (Playwright) against the real console on the simulated arm.

One server and one browser for the module, two pages for all of it: the operator at 1024 x 700 (the tight one)
and a viewer at 1400 x 850 that reaches the page through a TCP relay the test can pause (its socket stalls as
on a bad network). The tests run in file order and build on each other's state: a name and REC, STOP and the
status strip in view at every scroll position (STOP pressed from the bottom), bad numbers, push in free space,
a fault, the viewer's disabled inputs and STOP by the token alone, a fixture plane edited on the page, and
last the stalled page. Screenshots go to build/screenshots/3x_*.png.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from server_support import OVERRUN_FAULT_AFTER, WATCHDOG_S
from test_web_console import CHROMIUM_ARGS, capped, choose, chromium_path, click_take_control, gui_input, shot, wait_for

from controller.collision_values import CollisionSetting
from hardware.world import ExternalForce

#: Each test builds on a page that a software renderer draws on a shared 2-core machine: a step took 60 s at load
#: 15 here. The first test also opens both pages (the module's fixtures), within its limit. The waits poll every
#: 100 ms: requestAnimationFrame polling waits on a software-rendered frame.
pytestmark = pytest.mark.timeout(600)
TOKEN = "page-test-token"
OPERATOR = {"width": 1024, "height": 700}
VIEWER = {"width": 1400, "height": 850}
NAME = "Alice Tester"
FAULT_RED = "rgb(201, 42, 42)"  # web.layout.STATE_COLORS["FAULT"]


class PausableRelay:
    """A TCP relay in front of the page's port. ``pause()`` stops carrying what the server sends to the browser
    (nothing is dropped: it waits in the sockets, as on a stalled network); ``resume()`` carries it again."""

    def __init__(self, target_port: int) -> None:
        self.target_port = target_port
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.flowing = threading.Event()
        self.flowing.set()
        threading.Thread(target=self._accept, name="relay", daemon=True).start()

    def pause(self) -> None:
        self.flowing.clear()

    def resume(self) -> None:
        self.flowing.set()

    def _accept(self) -> None:
        while True:
            try:
                browser, _ = self.listener.accept()
            except OSError:
                return
            server = socket.create_connection(("127.0.0.1", self.target_port))
            threading.Thread(target=self._pump, args=(browser, server, False), daemon=True).start()
            threading.Thread(target=self._pump, args=(server, browser, True), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket, gated: bool) -> None:
        try:
            while True:
                if gated:
                    self.flowing.wait()
                data = src.recv(65536)
                if not data:
                    break
                if gated:
                    self.flowing.wait()
                dst.sendall(data)
        except OSError:
            pass
        for s in (src, dst):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            s.close()

    def close(self) -> None:
        self.listener.close()


@dataclass
class Served:
    runtime: Any
    page: Any
    relay: PausableRelay
    rest: Any

    def state(self) -> dict[str, Any]:
        d: dict[str, Any] = self.rest.get("/api/state").raise_for_status().json()
        return d


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    import httpx
    import uvicorn

    from server.console.app import create_app
    from server.inprocess import build_runtime
    from server.settings import load_settings
    from web.console import ConsolePage

    settings = load_settings(
        None,
        recordings_dir=str(tmp_path_factory.mktemp("rec")),
        watchdog_s=WATCHDOG_S,
        overrun_fault_after=OVERRUN_FAULT_AFTER,
        lease_timeout_s=30.0,
    )
    runtime = build_runtime(settings, token=TOKEN)
    runtime.start()
    page = ConsolePage(runtime.hub, port_num=0, scene_hz=20.0, teach=runtime.teach)
    page.start()
    relay = PausableRelay(page.viser_port)
    server = uvicorn.Server(uvicorn.Config(create_app(runtime), host="127.0.0.1", port=0, log_level="warning"))
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    try:
        wait_for(lambda: server.started, 10.0, "uvicorn to start")
        api = f"http://127.0.0.1:{server.servers[0].sockets[0].getsockname()[1]}"
        page.api_url = api
        with httpx.Client(base_url=api, timeout=10.0) as rest:
            yield Served(runtime, page, relay, rest)
    finally:
        relay.resume()
        relay.close()
        server.should_exit = True
        thread.join(5.0)
        page.stop()
        runtime.shutdown()


def _open(browser: Any, served: Served, viewport: dict[str, int], port: int) -> tuple[Any, int]:
    before = set(served.page.session_ids())
    pg = capped(browser.new_page(viewport=viewport))
    pg.set_default_timeout(60_000)  # a loaded 2-core machine renders the 3D view in software
    pg.goto(f"http://127.0.0.1:{port}/")
    pg.wait_for_function("() => !!document.getElementById('wp-strip')?.dataset.seq", timeout=120_000, polling=100)
    new = wait_for(lambda: set(served.page.session_ids()) - before, 30.0, "the client to register")
    pg.evaluate("() => document.querySelectorAll('.mantine-Notification-closeButton').forEach((b) => b.click())")
    return pg, next(iter(new))


@pytest.fixture(scope="module")
def pages(served: Served) -> Iterator[dict[str, Any]]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium_path(), headless=True, args=CHROMIUM_ARGS)
        op, op_id = _open(browser, served, OPERATOR, served.page.viser_port)
        viewer, viewer_id = _open(browser, served, VIEWER, served.relay.port)
        yield {"op": op, "op_id": op_id, "viewer": viewer, "viewer_id": viewer_id, "browser": browser}
        browser.close()


def _text_shown(pg: Any, text: str, timeout_ms: int = 60_000) -> None:
    pg.wait_for_function("(t) => document.body.innerText.includes(t)", arg=text, timeout=timeout_ms, polling=100)


def _enable(served: Served, op_id: int) -> None:
    if served.state()["faults"] or served.state()["stopped"]:
        served.page.arm_action(op_id, "reset")
        wait_for(lambda: not served.state()["faults"] and not served.state()["stopped"], 30.0, "reset")
    served.page.arm_action(op_id, "enable")
    wait_for(lambda: served.state()["enabled"], 30.0, "the arm enabled")


def test_the_operator_types_a_name_everyone_sees_it_and_a_recording_shows_rec(
    served: Served, pages: dict[str, Any]
) -> None:
    from server.formats.recording import read_messages

    op, op_id, viewer = pages["op"], pages["op_id"], pages["viewer"]
    gui_input(op, "Your name").fill(NAME)
    wait_for(lambda: served.page.panel(op_id).name.value == NAME, 30.0, "the typed name to reach the server")
    click_take_control(served.page, TOKEN, op, op_id, timeout_s=60.0)
    assert served.rest.get("/api/control").json() == {"held": True, "owner": NAME}
    _text_shown(viewer, f"Control: {NAME}")  # the lock folder and the strip of every page
    assert f"control: {NAME}" in viewer.inner_text("#wp-strip")
    op.get_by_role("button", name="Start recording").click()
    rec = wait_for(lambda: served.runtime.hub.recordings_running(), 30.0, "a running recording")[0]
    rec_shown = r"/● REC console \S+ \d+:\d\d · [\d.]+ (B|kB|MB)/.test(document.getElementById('wp-strip').innerText)"
    viewer.wait_for_function(f"() => {rec_shown}", timeout=60_000, polling=100)
    shot(viewer, "31_name_and_rec_1400x850")
    choose(op, "Mode", "follow")  # a command of the named operator, in the recording's /events
    wait_for(lambda: served.state()["mode"] == "follow", 30.0, "mode follow")
    with op.expect_download(timeout=60_000) as dl:
        op.get_by_role("button", name="Stop recording").click()
    path = Path(dl.value.path())
    events = [m for _, m in read_messages(path, "/events")]
    assert any(
        e.get("event") == "command" and e.get("owner") == NAME and e.get("kind") == "ControlRequest" for e in events
    )
    assert rec.id in dl.value.suggested_filename
    no_rec = "() => !document.getElementById('wp-strip').innerText.includes('REC')"
    viewer.wait_for_function(no_rec, timeout=60_000, polling=100)


HEAD_JS = """() => {
  const button = (t) => [...document.querySelectorAll('button')].find((b) => b.innerText.trim() === t);
  const box = (e) => { const b = e.getBoundingClientRect(); return [b.left, b.top, b.right, b.bottom]; };
  const hit = (e) => { const b = e.getBoundingClientRect();
    const h = document.elementFromPoint((b.left + b.right) / 2, (b.top + b.bottom) / 2); return !!h && e.contains(h); };
  const parts = [button('STOP'), button('Reset faults'), document.getElementById('wp-strip')];
  const v = document.querySelector('.mantine-ScrollArea-viewport');
  return {vw: innerWidth, vh: innerHeight, boxes: parts.map(box), hits: parts.map(hit), top: v.scrollTop,
          max: v.scrollHeight - v.clientHeight};
}"""
SCROLL_TO_JS = """(title) => {
  const v = document.querySelector('.mantine-ScrollArea-viewport');
  if (title === null) { v.scrollTop = v.scrollHeight; return v.scrollTop; }
  const walk = document.createTreeWalker(v, NodeFilter.SHOW_TEXT);
  while (walk.nextNode()) if (walk.currentNode.textContent.trim() === title) {
    walk.currentNode.parentElement.scrollIntoView({block: 'start'}); return v.scrollTop; }
  return -1;
}"""
FOLDERS = ("Control lock", "Stiffness K [N/m]", "Arm", "Recording", "Teach and replay")


def _head_in_view(pg: Any, where: str) -> dict[str, Any]:
    """Scroll the panel to ``where`` (a folder's title, or None: the bottom); the head's boxes, checked."""
    top = pg.evaluate(SCROLL_TO_JS, where)
    assert top != -1, f"no folder {where!r} on the page"
    m: dict[str, Any] = pg.evaluate(HEAD_JS)  # its boxes and hit tests lay the page out first
    for name, (left, top_px, right, bottom), hit in zip(("STOP", "Reset", "strip"), m["boxes"], m["hits"], strict=True):
        inside = left >= 0 and right <= m["vw"] and top_px >= 0 and bottom <= m["vh"] and bottom > top_px
        assert inside, f"{name} is not in the {m['vw']} x {m['vh']} viewport at {where!r}: {m['boxes']}"
        assert hit, f"{name} is covered at {where!r} (scrolled to {m['top']} of {m['max']})"
    return m


def test_stop_and_the_status_strip_stay_in_view_at_every_scroll_position(served: Served, pages: dict[str, Any]) -> None:
    op, op_id, viewer = pages["op"], pages["op_id"], pages["viewer"]
    for pg, size in ((viewer, "1400x850"), (op, "1024x700")):
        scrolled = []
        for where in (*FOLDERS, None):
            m = _head_in_view(pg, where)
            scrolled.append(m["top"])
        assert max(scrolled) > 300, f"the panel did not scroll at {size}: {scrolled}"  # the rest does scroll
        assert scrolled[-1] >= max(scrolled) - 1  # the last one is the bottom
        shot(pg, f"32_head_at_the_bottom_{size}")
    _enable(served, op_id)
    op.get_by_role("button", name="STOP", exact=True).click()  # from the bottom of the panel
    wait_for(lambda: served.state()["stopped"] and not served.state()["enabled"], 30.0, "STOP to stop the arm")
    stopped = "() => document.getElementById('wp-strip').dataset.state === 'STOPPED'"
    op.wait_for_function(stopped, timeout=60_000, polling=100)
    _head_in_view(op, None)
    op.get_by_role("button", name="Reset faults").click()
    wait_for(lambda: not served.state()["stopped"], 30.0, "Reset beside STOP to clear the latch")


BAD_NUMBERS = (
    ("Kx [N/m]", "500000", "Kx: stiffness_n_per_m must be within [0, 100000]"),
    ("Ky [N/m]", "-5", "Ky: stiffness_n_per_m must be within [0, 100000]"),
    ("Target force [N]", "150", "Mode: target_force_n must be finite and within +-100 N, got 150.0"),
    ("Damping D [N s/m]", "-1", "Gains: damping_ns_per_m must be within [0, 10000]"),
    ("Virtual mass M [kg]", "0", "Gains: mass_kg must be within [0.1, 100]"),
)


def test_each_bad_number_shows_its_bounds_and_changes_nothing(served: Served, pages: dict[str, Any]) -> None:
    op, page = pages["op"], served.page
    op.evaluate("() => document.querySelector('.mantine-ScrollArea-viewport').scrollTop = 0")
    before = served.state()
    for label, value, message in BAD_NUMBERS:
        refused = len(page.stats.refused)
        box = gui_input(op, label)
        box.fill(value)
        box.press("Enter")
        _text_shown(op, message)
        wait_for(lambda n=refused: len(page.stats.refused) > n, 30.0, f"the page to refuse {label} = {value}")
        assert page.stats.refused[refused][1].startswith(message)
        assert page.stats.refused[refused][1].endswith("nothing was changed")
        if label == "Kx [N/m]":
            shot(op, "33_bad_number_1024x700")
        after = served.state()
        assert (after["gains"], after["mode"], after["target_force_n"]) == (
            before["gains"], before["mode"], before["target_force_n"],
        ), label  # fmt: skip
    k = gui_input(op, "Kx [N/m]")  # the entry shows the gains in force again
    wait_for(lambda: float(k.input_value()) == before["gains"]["stiffness_n_per_m"][0], 30.0, "Kx to revert")


def test_push_in_free_space_warns_within_its_first_second(served: Served, pages: dict[str, Any]) -> None:
    op, op_id = pages["op"], pages["op_id"]
    _enable(served, op_id)
    t0 = served.runtime.loop.latest().t_s
    served.page.set_mode(op_id, "push", "x", 4.0)  # 4 N against D = 200 N s/m: 2 cm/s into free space
    _text_shown(op, "no contact for")
    assert "Push: no contact" in op.inner_text("body")  # the toast, and the strip's warning
    assert "toward the reach limit" in op.inner_text("#wp-strip")
    t_warned = served.runtime.loop.latest().t_s
    assert t_warned - t0 >= 1.0  # not before its first second without contact
    shot(op, "34_push_no_contact_1024x700")
    served.page.set_mode(op_id, "hold", "x", 0.0)
    wait_for(lambda: served.state()["mode"] == "hold", 30.0, "hold")


def _teach_a_path(served: Served, op_id: int) -> str:
    """A short taught path, through the teach service with the operator's lease (as a script would)."""
    rt, creds = served.runtime, served.page.lease_of(op_id)
    assert creds is not None
    served.page.set_mode(op_id, "follow", "x", 0.0)
    wait_for(lambda: served.state()["mode"] == "follow", 30.0, "follow")
    rt.teach.start_teach(*creds, "to fault")
    rt.loop.submit(ExternalForce((0.0, 6.0, 0.0), rt.loop.latest().t_s, 0.4))
    t0 = rt.loop.latest().t_s
    wait_for(lambda: rt.loop.latest().t_s > t0 + 0.6, 30.0, "0.6 s of teaching")
    info = rt.teach.stop_teach(*creds)
    served.page.set_mode(op_id, "hold", "x", 0.0)
    return str(info.id)


WATCH_FAULT_JS = """() => { window.__wp = {fault: null, toast: null};
  const seq = () => Number(document.getElementById('wp-strip')?.dataset.seq || -1);
  new MutationObserver(() => {
    const s = document.getElementById('wp-strip');
    if (window.__wp.fault === null && s && s.dataset.state === 'FAULT') window.__wp.fault = seq();
    if (window.__wp.toast === null && [...document.querySelectorAll('.mantine-Notification-root')]
        .some((n) => n.innerText.includes('FAULT force_limit'))) window.__wp.toast = seq();
  }).observe(document.body, {childList: true, subtree: true});
}"""


def test_a_fault_is_red_with_a_toast_and_a_refused_replay_names_it(served: Served, pages: dict[str, Any]) -> None:
    op, op_id, rt = pages["op"], pages["op_id"], served.runtime
    _enable(served, op_id)
    path_id = _teach_a_path(served, op_id)
    op.evaluate(WATCH_FAULT_JS)
    rt.loop.submit(CollisionSetting(enabled=False)).result(timeout=5.0)  # the force limit's own fault, not a contact's
    rt.loop.submit(ExternalForce((260.0, 0.0, 0.0), rt.loop.latest().t_s, 0.5))  # over the 150 N limit
    wait_for(lambda: any(f["code"] == "force_limit" for f in served.state()["faults"]), 30.0, "the force fault")
    op.wait_for_function("() => window.__wp.fault !== null && window.__wp.toast !== null", timeout=60_000, polling=100)
    seen = op.evaluate("() => window.__wp")
    assert seen["toast"] - seen["fault"] <= 1, f"the toast came {seen} (strip updates) after the red word"
    color = op.evaluate("() => getComputedStyle(document.querySelector('#wp-strip .wp-state')).backgroundColor")
    assert color == FAULT_RED
    assert "force_limit" in op.inner_text("#wp-strip")  # the active fault and its reason, in the strip
    shot(op, "35_fault_1024x700")
    panel = served.page.teach._panels[op_id]
    label = next(k for k, v in panel.labels.items() if v == path_id)
    choose(op, "Taught path", label)
    op.get_by_role("button", name="Replay", exact=True).click()
    _text_shown(op, "replay refused: the arm is faulted (force_limit")
    assert served.state()["replay"] is None
    op.get_by_role("tab", name="Faults").click()
    n_active = len(served.state()["faults"])  # the push may trip more than the force limit
    _text_shown(op, f"Active faults ({n_active})")
    assert "force_limit (controller, loop" in op.inner_text("body")
    shot(op, "36_faults_tab_1024x700")
    op.get_by_role("button", name="Reset faults").click()
    _text_shown(op, "Active faults (0)")
    rt.loop.submit(CollisionSetting()).result(timeout=5.0)
    op.get_by_role("tab", name="Controls").click()


ENABLED_INPUTS_JS = """() => {
  const v = document.querySelector('.mantine-ScrollArea-content');
  const out = [];
  for (const e of v.querySelectorAll('input:not([type=hidden]), button, textarea, [role=slider]')) {
    if (!e.getClientRects().length || e.closest('[aria-hidden=true]') || e.getAttribute('role') === 'tab') continue;
    if (e.closest('.mantine-NumberInput-controls')) continue;
    const off = e.disabled || e.hasAttribute('data-disabled') || e.getAttribute('aria-disabled') === 'true';
    if (off) continue;
    const row = e.closest('.mantine-Flex-root');
    const label = row && row.querySelector('label')?.innerText.trim();
    const text = (e.innerText || '').trim();
    const name = e.getAttribute('role') === 'slider' ? label : text || label || e.outerHTML.slice(0, 80);
    out.push(name);
  }
  return out;
}"""
#: What a viewer may use: STOP, and what lets it take control or arm STOP; pausing its own plots.
VIEWER_MAY_USE = {"STOP", "Your name", "Operator token", "Take control", "Pause plots"}


def test_a_viewer_has_every_input_disabled_and_the_token_alone_arms_stop(served: Served, pages: dict[str, Any]) -> None:
    viewer, viewer_id, op_id = pages["viewer"], pages["viewer_id"], pages["op_id"]
    tabs = ("Controls", "Fixtures", "Sim world")  # the tabs with inputs (Plots has its own pause box only)
    for tab in tabs:
        viewer.get_by_role("tab", name=tab).click()
        viewer.get_by_role("tab", name=tab, selected=True).wait_for()  # React renders a click's tab at once
        enabled = set(viewer.evaluate(ENABLED_INPUTS_JS))
        assert enabled <= VIEWER_MAY_USE, f"{tab}: a viewer can use {sorted(enabled - VIEWER_MAY_USE)}"
    viewer.get_by_role("tab", name="Controls").click()
    assert "Type the operator token to arm STOP" in viewer.inner_text("body")
    _enable(served, op_id)
    gui_input(viewer, "Operator token").fill(TOKEN)
    wait_for(lambda: served.page.panel(viewer_id).token.value == TOKEN, 30.0, "the typed token to reach the server")
    _text_shown(viewer, "STOP is armed with the token you typed")
    shot(viewer, "37_viewer_stop_armed_1400x850")
    viewer.get_by_role("button", name="STOP", exact=True).click()
    wait_for(lambda: served.state()["stopped"] and not served.state()["enabled"], 30.0, "the viewer's STOP")
    assert served.state()["control"] == {"held": True, "owner": NAME}  # stopping does not take control
    served.page.arm_action(op_id, "reset")
    wait_for(lambda: not served.state()["stopped"], 30.0, "reset")


def test_a_fixture_plane_is_added_and_removed_on_the_page(served: Served, pages: dict[str, Any]) -> None:
    op, viewer = pages["op"], pages["viewer"]
    op.get_by_role("tab", name="Fixtures").click()
    gui_input(op, "Plane name").fill("table")
    op.get_by_role("button", name="Use the hand's position").click()
    z = round(served.state()["setpoint_m"][2] - 0.05, 3)  # 5 cm under the hand, in the entry's mm steps
    row = op.locator("label", has_text="Point [m]").locator("xpath=ancestor::div[contains(@class, 'Flex-root')][1]")
    wait_for(lambda: row.locator("input").nth(2).input_value() not in ("", "0"), 30.0, "the hand's position filled in")
    row.locator("input").nth(2).fill(f"{z:.3f}")
    row.locator("input").nth(2).press("Enter")
    point = served.page.panel(pages["op_id"]).fixtures.point
    wait_for(lambda: abs(point.value[2] - z) < 1e-6, 30.0, f"z = {z} in the entry (it has {point.value})")
    op.get_by_role("button", name="Add plane").click()
    got = wait_for(lambda: served.rest.get("/api/fixtures").json()["planes"], 30.0, "the plane in GET /api/fixtures")
    assert [p["name"] for p in got] == ["table"] and got[0]["normal"] == [0.0, 0.0, 1.0]
    assert got[0]["point_m"][2] == pytest.approx(z, abs=1e-3)
    visible = "(n) => { const o = window.__viserMutable.nodeRefFromName[n]; return !!o && o.visible; }"
    viewer.wait_for_function(visible, arg="/fixtures/plane_0", timeout=60_000, polling=100)
    listed = "() => [...document.querySelectorAll('td')].some((c) => c.innerText.trim() === 'table')"
    op.wait_for_function(listed, polling=100)
    shot(op, "38_fixture_plane_1024x700")
    choose(op, "Plane to remove", "table")
    op.get_by_role("button", name="Remove plane").click()
    wait_for(lambda: served.rest.get("/api/fixtures").json()["planes"] == [], 30.0, "the plane removed")
    viewer.wait_for_function(f"(n) => !({visible})(n)", arg="/fixtures/plane_0", timeout=60_000, polling=100)
    op.get_by_role("tab", name="Controls").click()


#: Installed before the stall: the wall-clock time [ms] at which the page last put a new strip in (an update
#: reaching the page's script; a loaded machine's software-rendered page can be behind what it was sent).
WATCH_STRIPS_JS = """() => { window.wpLastStripMs = null;
  new MutationObserver((records) => { if (records.some((r) => [...r.addedNodes].some((n) =>
      n.nodeType === 1 && (n.matches('.wp-stale') || n.querySelector('.wp-stale')))))
    window.wpLastStripMs = performance.timeOrigin + performance.now(); })
  .observe(document.body, {childList: true, subtree: true}); }"""
#: When the stale warning became visible (its animation's start + the delay) and the last strip's arrival [ms].
STALE_AT_JS = """() => new Promise((resolve) => {
  const at = () => { const a = document.getAnimations().find((x) => x.animationName === 'wp-show'
                       && x.effect.target.closest('#wp-strip'));
                     return a ? performance.timeOrigin + a.startTime + 1000 * %s : null; };
  const poll = () => { const s = document.querySelector('#wp-strip .wp-stale');
    if (s && getComputedStyle(s).visibility === 'visible') resolve([at(), window.wpLastStripMs]);
    else setTimeout(poll, 20); };
  poll();
})"""


def test_a_stalled_page_says_it_is_stale_and_the_console_closes_it_so_it_reconnects(
    served: Served, pages: dict[str, Any]
) -> None:
    """The viewer's socket stops carrying the server's data. The page itself shows the stale warning once no
    update has reached it for 0.5 s (its own CSS clock): within 1 s of the last update it took in (the measure is
    when its animation made the warning visible; how far behind the stall that last update came is printed: on a
    loaded machine a software-rendered page works through what it was sent before it runs dry). The console
    notices that its pings go unanswered for 1 s: it closes the connection (counted in /api/health: a page merely
    behind, on this loaded machine, counts too), and once the network carries data again the page reconnects,
    gets the whole page and is fresh."""
    from web.layout import STALE_AFTER_S

    viewer, vid, page = pages["viewer"], pages["viewer_id"], served.page
    before = served.rest.get("/api/health").json()["pages_resynced"]
    wait_for(lambda: vid in page.delivery.round_trip_s, 30.0, "a ping answered by the viewer")
    viewer.evaluate(WATCH_STRIPS_JS)
    stalled_at = time.time()
    served.relay.pause()
    try:
        shown_ms, last_strip_ms = viewer.evaluate(STALE_AT_JS % STALE_AFTER_S)
        shown_at, last_strip_at = shown_ms / 1000.0, last_strip_ms / 1000.0
        print(
            f"stale warning visible {shown_at - last_strip_at:.3f} s after the last update reached the page, "
            f"{shown_at - stalled_at:.3f} s after the socket stalled"
        )
        # (an animation's times are its frame's: on a loaded machine one long frame before the script that made it)
        assert STALE_AFTER_S / 2 < shown_at - last_strip_at < 1.0
        closed = wait_for(lambda: vid not in page.session_ids(), 30.0, "the console to close the stalled page")
        print(f"closed {time.time() - stalled_at:.2f} s after the stall")
        assert closed and served.rest.get("/api/health").json()["pages_resynced"] >= before + 1
        assert "NOT UPDATING" in viewer.inner_text("#wp-strip")
        shot(viewer, "39_stalled_page_1400x850")
    finally:
        served.relay.resume()
    new = wait_for(lambda: set(page.session_ids()) - {pages["op_id"]}, 120.0, "the viewer to reconnect")
    viewer.wait_for_function(
        "() => { const s = document.querySelector('#wp-strip .wp-stale');"
        " return !!s && getComputedStyle(s).visibility === 'hidden'; }",
        timeout=120_000,
        polling=100,
    )
    assert new and served.state()["control"]["owner"] == NAME  # the operator's page was not touched
