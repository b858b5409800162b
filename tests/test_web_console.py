"""The viser operator page in Debian's Chromium (Playwright), against a served loop on the simulated arm.

One server and one browser for the module; two pages: the operator (takes control with the token)
and a viewer. Tests run in file order and build on each other's state (connect, lock, controls,
REST mirroring, STOP, hand guiding, forgery, disconnect). Screenshots go to build/screenshots/.
"""

from __future__ import annotations

import asyncio
import io
import os
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from server_support import OVERRUN_FAULT_AFTER, WATCHDOG_S, wait_until

from controller.collision_values import CollisionSetting
from hardware.world import ExternalForce

SHOTS = Path(__file__).resolve().parent.parent / "build" / "screenshots"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-gl=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
]


#: The tests' pages draw at most 10 frames a second: requestAnimationFrame batched on a 100 ms timer (as the
#: browser batches a frame's callbacks). Chromium here renders WebGL in software (SwiftShader), and two pages at
#: 60 frames a second took both cores of the 2-core machine from the console they test. viser's client applies
#: the server's messages in its frames, so a timing a test takes in the page is from when the page took the
#: update in (tests/test_browser_page_console.py times the stale warning from the last strip put in), not from
#: when the server sent it. Playwright's own waits run in an isolated world and keep the real
#: requestAnimationFrame.
FRAME_CAP_JS = """(() => {
  let queue = [], timer = null, next = 1;
  const flush = () => {
    timer = null;
    const due = queue;
    queue = [];
    const t = performance.now();
    for (const [, cb] of due) cb(t);
  };
  window.requestAnimationFrame = (cb) => {
    queue.push([next, cb]);
    if (timer === null) timer = setTimeout(flush, 100);
    return next++;
  };
  window.cancelAnimationFrame = (id) => { queue = queue.filter(([i]) => i !== id); };
})();"""


def capped(page: Any) -> Any:
    """``page`` (a new Playwright page, before its ``goto``) drawing at most 10 frames a second (FRAME_CAP_JS)."""
    page.add_init_script(FRAME_CAP_JS)
    return page


def chromium_path() -> str:
    """Debian's chromium; missing = skip locally, FAIL on CI (CI=true)."""
    path = shutil.which("chromium")
    if path is None:
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail("chromium is not installed (apt-get install -y chromium): browser tests cannot run on CI")
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    return path


def wait_for(cond: Callable[[], Any], timeout_s: float = 10.0, what: str = "condition") -> Any:
    """Poll ``cond`` until truthy (returns its value) or fail after ``timeout_s``."""
    v, _ = wait_until(cond, timeout_s, poll_s=0.01)
    if not v:
        raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
    return v


def gui_input(pg: Any, label: str) -> Any:
    """The <input> in the GUI row labelled ``label`` (viser's own e2e recipe)."""
    row = pg.locator("label", has_text=label).locator("xpath=ancestor::div[contains(@class, 'Flex-root')][1]")
    return row.locator("input:not([type='hidden'])").first


def choose(pg: Any, label: str, option: str) -> None:
    gui_input(pg, label).click()
    pg.get_by_role("option", name=option, exact=True).click()


def shot(pg: Any, name: str) -> bytes:
    SHOTS.mkdir(parents=True, exist_ok=True)
    data: bytes = pg.screenshot(path=str(SHOTS / f"{name}.png"))
    return data


@dataclass
class Served:
    """What the tests need of the server: the port (the page's only way in), the page, the token."""

    port: Any
    page: Any
    token: str
    sim: Any
    state: Callable[[], Any]
    rest: Any = None


TOKEN = "web-test-token"
#: The pages' size [px]: SwiftShader renders every pixel on the CPU, and at 1100 x 700 this file took 138-173
#: CPU-s of the machine (alone, 2 cores), at 800 x 500 106 (the panel and the arm still fit).
VIEWPORT = {"width": 800, "height": 500}
#: The page's update rate in these tests [Hz]: two software-rendered browsers share 2 cores with the loop.
SCENE_HZ = 20.0


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    """The real server: runtime (SimArm, Controller, 1 kHz loop, hub) + FastAPI app under uvicorn + the page."""
    import threading

    import httpx
    import uvicorn

    from server.console.app import create_app
    from server.inprocess import build_runtime
    from server.settings import load_settings
    from web.console import ConsolePage

    # Two software-rendered browsers share 2 cores with the loop, with or without SCHED_FIFO (CI may refuse it):
    # stalls of 0.3-0.9 s were measured there, and the default 0.25 s watchdog would stop the arm mid-test.
    # The watchdog itself is tested in test_loop.py; these tests are about the page. Likewise a script's
    # lease here lives 30 s (a browser step took 6 s at load 13): its expiry is tested in test_server_hub.py.
    settings = load_settings(
        None,
        recordings_dir=str(tmp_path_factory.mktemp("rec")),
        port=0,
        viser_port=0,
        watchdog_s=WATCHDOG_S,
        overrun_fault_after=OVERRUN_FAULT_AFTER,
        lease_timeout_s=30.0,
    )
    runtime = build_runtime(settings, token=TOKEN)
    runtime.start()
    page = ConsolePage(runtime.hub, port_num=0, scene_hz=SCENE_HZ)
    page.start()
    server = uvicorn.Server(uvicorn.Config(create_app(runtime), host="127.0.0.1", port=0, log_level="warning"))
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    try:
        wait_for(lambda: server.started, timeout_s=10.0, what="uvicorn to start")
        api = f"http://127.0.0.1:{server.servers[0].sockets[0].getsockname()[1]}"
        client = httpx.Client(base_url=api, timeout=5.0)
        page.api_url = api

        def state() -> dict[str, Any]:
            d: dict[str, Any] = client.get("/api/state").raise_for_status().json()
            d["stiffness_n_per_m"] = d["gains"]["stiffness_n_per_m"]
            d["damping_ns_per_m"] = d["gains"]["damping_ns_per_m"]
            d["owner"] = d["control"]["owner"] if d["control"]["held"] else None
            return d

        yield Served(runtime.hub, page, TOKEN, runtime.arm, state, client)
        client.close()
    finally:
        server.should_exit = True
        thread.join(5.0)
        page.stop()
        runtime.shutdown()


@pytest.fixture(scope="module")
def browser(served: Served) -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    path = chromium_path()
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=path, headless=True, args=CHROMIUM_ARGS)
        yield b
        b.close()


def open_page(browser: Any, served: Served) -> tuple[Any, int]:
    """A new browser page on the console, connected; returns (page, its client id on the server)."""
    before = set(served.page.session_ids())
    pg = capped(browser.new_page(viewport=VIEWPORT))
    pg.goto(f"http://127.0.0.1:{served.page.viser_port}/")
    pg.wait_for_function(
        "() => !document.body.innerText.includes('Connecting...') && document.body.innerText.includes('Control lock')",
        timeout=60_000,
    )
    new = wait_for(lambda: set(served.page.session_ids()) - before, what="the client to register")
    # viser's "Software WebGL" notice can cover the panel; close it in the page itself (a locator click waits for
    # actionability, up to 30 s, and timed out at load 9-15 when the notice animated or closed on its own).
    pg.evaluate("() => document.querySelectorAll('.mantine-Notification-closeButton').forEach((b) => b.click())")
    return pg, next(iter(new))


@pytest.fixture(scope="module")
def pages(browser: Any, served: Served) -> dict[str, Any]:
    op, op_id = open_page(browser, served)
    viewer, viewer_id = open_page(browser, served)
    return {"op": op, "op_id": op_id, "viewer": viewer, "viewer_id": viewer_id}


def test_page_connects_and_the_3d_view_shows_the_arm(served: Served, pages: dict[str, Any]) -> None:
    from PIL import Image

    op = pages["op"]
    stats = served.page.stats  # a still arm is sent once (unchanged frames are skipped); plots keep coming
    wait_for(lambda: stats.scene_frames >= 1 and stats.plot_frames > 5, what="scene and plot frames")
    assert "Connecting..." not in op.inner_text("body")
    shot(op, "01_viewer_connected")
    img = np.asarray(Image.open(io.BytesIO(op.locator("canvas").first.screenshot())).convert("RGB")).astype(int)
    assert img.std() > 10.0, "the 3D view is blank"
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    orange = (r > 180) & (g > 70) & (g < 170) & (b < 90)  # the arm's joint housings (URDF material orange)
    assert orange.sum() > 300, f"the arm is not in the 3D view ({orange.sum()} orange pixels)"


def test_a_viewer_sees_everything_but_its_inputs_are_disabled(served: Served, pages: dict[str, Any]) -> None:
    viewer = pages["viewer"]
    for label in ("Mode", "Kx [N/m]", "Target force [N]"):
        assert gui_input(viewer, label).is_disabled(), label
    assert viewer.get_by_role("button", name="Enable").is_disabled()
    assert viewer.get_by_role("button", name="STOP", exact=True).is_visible()
    assert "loop" in viewer.inner_text("body")  # the status strip


def test_take_control_then_mode_and_stiffness_in_the_page_change_the_server(
    served: Served, pages: dict[str, Any]
) -> None:
    op = pages["op"]
    t0 = time.monotonic()
    take_control(served, op, pages["op_id"])
    print(f"take control {time.monotonic() - t0:.1f} s")
    assert served.port.control_status().owner == f"browser-{pages['op_id']}"
    assert gui_input(pages["viewer"], "Mode").is_disabled()
    choose(op, "Mode", "follow")
    wait_for(
        lambda: served.state()["mode"] == "follow",
        what=f"mode follow on the server (refused: {served.page.stats.refused})",
    )
    print(f"mode {time.monotonic() - t0:.1f} s")
    k = gui_input(op, "Kx [N/m]")
    wait_for(lambda: k.input_value() == "0", what="the follow preset's Kx = 0 mirrored into the page")
    k.fill("1234")
    k.press("Enter")
    wait_for(lambda: served.state()["stiffness_n_per_m"][0] == pytest.approx(1234.0), what="Kx = 1234 on the server")
    print(f"K {time.monotonic() - t0:.1f} s")
    shot(op, "02_operator_in_control")


def take_control(served: Served, pg: Any, client_id: int) -> None:
    click_take_control(served.page, served.token, pg, client_id)


def click_take_control(page: Any, token: str, pg: Any, client_id: int, timeout_s: float = 30.0) -> None:
    """Type the token, click "Take control" and wait for the inputs to enable; when they do not, say what the
    server and the page saw (the inputs stayed disabled in a soak run at load 5.7, and once in
    test_browser_teach: whether the click reached the server is the question)."""
    gui_input(pg, "Operator token").fill(token)
    wait_for(lambda: page.panel(client_id).token.value == token, what="the typed token to reach the server")
    pg.get_by_role("button", name="Take control").click()
    try:
        wait_for(lambda: not gui_input(pg, "Mode").is_disabled(), timeout_s, "the operator's inputs to enable")
    except AssertionError as exc:
        seen = f"lock holder {page.holder()}, sessions {page.session_ids()}, this one {client_id}"
        seen += f", its lease {page.lease_of(client_id)}, refusals {page.stats.refused[-5:]}"
        raise AssertionError(f"{exc}; {seen}; the page: {pg.inner_text('body')}") from exc


def test_a_rest_mode_change_appears_in_the_page_without_feedback(served: Served, pages: dict[str, Any]) -> None:
    op, op_id, rest = pages["op"], pages["op_id"], served.rest
    op.get_by_role("button", name="Release control").click()
    wait_for(lambda: not served.port.control_status().held, what="the page to release the lock")
    auth = {"Authorization": f"Bearer {served.token}"}
    lease = rest.post("/api/control/acquire", json={"owner": "script"}, headers=auth).raise_for_status().json()["lease"]
    hdr = {**auth, "X-Control-Lease": lease}
    op_panel, stats = served.page.panel(op_id), served.page.stats
    refused_before = len(stats.refused)
    t0 = time.monotonic()
    rest.put("/api/mode", json={"mode": "adapt", "axis": "y"}, headers=hdr).raise_for_status()
    t_rest = time.monotonic() - t0
    # "Within a frame", counted in the page's own passes (wall time on a loaded 2-core CI says little):
    # the pass after the one running when the PUT returned shows the new mode.
    after = stats.updates + 2
    wait_for(lambda: stats.updates >= after, 5.0, "two passes of the page")
    assert (op_panel.mode.value, op_panel.axis.value) == ("adapt", "y")
    dt_model = time.monotonic() - t0
    op.wait_for_function("() => [...document.querySelectorAll('input')].some(i => i.value === 'adapt')", timeout=10_000)
    dt_dom = time.monotonic() - t0
    print(f"REST mode change: PUT {t_rest * 1e3:.0f} ms, page model {dt_model * 1e3:.0f} ms, DOM {dt_dom * 1e3:.0f} ms")
    assert gui_input(op, "Mode").is_disabled()  # the script holds the lock now
    # No echo: the page sends nothing back. An echo from a page without the lock would be refused and
    # counted; ten more passes later there is none, and the loop still has the REST value.
    later = stats.updates + 10
    wait_for(lambda: stats.updates >= later, 5.0, "ten more passes of the page")
    assert stats.refused[refused_before:] == []
    assert served.state()["mode"] == "adapt" and served.state()["axis"] == "y"
    assert served.state()["owner"] == "script"
    rest.post("/api/control/release", headers=hdr).raise_for_status()
    take_control(served, op, op_id)
    assert served.state()["owner"] == f"browser-{op_id}"


def test_stop_stops_the_arm(served: Served, pages: dict[str, Any]) -> None:
    op = pages["op"]
    if served.state()["faults"]:  # e.g. an overrun while the browser started on 2 cores
        op.get_by_role("button", name="Reset faults").click()
        wait_for(lambda: not served.state()["faults"], what="faults to clear")
    op.get_by_role("button", name="Enable").click()
    wait_for(lambda: served.state()["enabled"], what="the arm to enable")
    op.get_by_role("button", name="STOP", exact=True).click()
    wait_for(lambda: served.state()["stopped"] and not served.state()["enabled"], what="the arm to stop")
    op.wait_for_function("() => document.body.innerText.includes('STOPPED')", timeout=10_000)
    shot(op, "03_stopped")
    op.get_by_role("button", name="Reset faults").click()
    wait_for(lambda: not served.state()["stopped"], what="reset to clear the stop latch")
    assert not served.state()["enabled"], "reset must not enable"


def test_a_refusal_from_the_loop_shows_on_the_page(served: Served, pages: dict[str, Any]) -> None:
    """Enable while stopped: the loop refuses it, and the page that clicked shows the loop's reason."""
    op = pages["op"]
    op.get_by_role("button", name="STOP", exact=True).click()
    wait_for(lambda: served.state()["stopped"], what="the arm to stop")
    refused = len(served.page.stats.refused)
    op.get_by_role("button", name="Enable").click()
    reason = "enable refused: the arm is stopped; reset first"
    op.wait_for_function("(r) => document.body.innerText.includes(r)", arg=reason, timeout=10_000)
    assert [r for _, r in served.page.stats.refused[refused:]] == [f"Enable: {reason}"]
    shot(op, "06_refused_by_the_loop")
    op.get_by_role("button", name="Reset faults").click()
    wait_for(lambda: not served.state()["stopped"], what="reset to clear the stop latch")


def test_record_start_stop_downloads_the_file(served: Served, pages: dict[str, Any]) -> None:
    op = pages["op"]
    op.get_by_role("button", name="Start recording").click()
    wait_for(lambda: any(r["running"] for r in served.rest.get("/api/recordings").json()), what="a running recording")
    refused = len(served.page.stats.refused)
    try:
        with op.expect_download(timeout=15_000) as dl:
            op.get_by_role("button", name="Stop recording").click()
        download = dl.value
    except Exception as exc:
        raise AssertionError(f"no download; the page refused: {served.page.stats.refused[refused:]}") from exc
    assert download.suggested_filename.endswith(".mcap")
    data = Path(download.path()).read_bytes()
    assert data[:8] == b"\x89MCAP0\r\n" and len(data) > 1000, len(data)
    recs = served.rest.get("/api/recordings").json()
    assert len(recs) == 1 and not recs[0]["running"] and recs[0]["samples"] > 0


def test_the_wall_and_payload_appear_in_the_3d_view(served: Served, pages: dict[str, Any]) -> None:
    page, op_id, viewer = served.page, pages["op_id"], pages["viewer"]
    page.world(op_id, "wall", (True, 0.75))  # what the Sim world tab's checkbox calls
    page.world(op_id, "payload", 2.0)
    sim = served.sim  # applied by the loop at its next tick
    wait_for(lambda: sim.world.wall.enabled and sim.world.payload.mass_kg == 2.0, what="the loop to apply the world")
    visible = "(n) => { const o = window.__viserMutable.nodeRefFromName[n]; return !!o && o.visible; }"
    viewer.wait_for_function(visible, arg="/wall", timeout=10_000)  # every client sees the world
    viewer.wait_for_function(visible, arg="/payload", timeout=10_000)
    page.world(op_id, "wall", (False, 0.75))
    page.world(op_id, "payload", 0.0)
    viewer.wait_for_function(f"(n) => !({visible})(n)", arg="/wall", timeout=10_000)


def _mode_request(mode: str, axis: str = "x") -> Any:
    from controller.types import ControlRequest, ModeCommand

    return ControlRequest(mode=ModeCommand(mode, axis))  # type: ignore[arg-type]


def _drag_displacement(
    served: Served,
    op_id: int,
    mode: str,
    during: Callable[[], None] | None = None,
    pull_m: tuple[float, float, float] = (0.0, 0.08, 0.0),
    axis: str = "x",
) -> np.ndarray:
    """Hold the gizmo ``pull_m`` away from the hand for 1.5 s of arm time in ``mode``; the hand's displacement [m].

    Arm (simulated) time, not wall time: on a starved machine the loop runs fewer ticks per second."""
    from controller.types import ControlRequest, ModeCommand

    page = served.page
    assert page.send(op_id, ControlRequest(mode=ModeCommand(mode, axis)), "test")  # type: ignore[arg-type]
    wait_for(lambda: served.state()["mode"] == mode and served.state()["axis"] == axis, what=f"mode {mode}")
    p0 = np.array(served.sim.hand_position_m())
    target = p0 + np.array(pull_m)
    assert page.hand_drag(op_id, (float(target[0]), float(target[1]), float(target[2])))
    t_end = served.port.latest().t_s + 1.5
    if during is not None:
        during()
    wait_for(lambda: served.port.latest().t_s > t_end, timeout_s=30.0, what="1.5 s of dragging")
    moved = np.array(served.sim.hand_position_m()) - p0
    st = served.state()
    assert st["enabled"] and not st["faults"], f"{mode}: the arm was stopped during the drag: {st['faults']}"
    assert page.hand_drag(op_id, None)
    wait_for(lambda: served.sim.world.spring.target_m is None, what="the loop to release the hand spring")
    return moved


def test_dragging_the_hand_gizmo_moves_the_arm_in_follow_not_in_hold(served: Served, pages: dict[str, Any]) -> None:
    op, op_id = pages["op"], pages["op_id"]
    if served.state()["faults"] or served.state()["stopped"]:
        op.get_by_role("button", name="Reset faults").click()
        wait_for(lambda: not served.state()["faults"] and not served.state()["stopped"], what="reset")
    op.get_by_role("button", name="Enable").click()
    wait_for(lambda: served.state()["enabled"], what="the arm to enable")
    assert served.page.session_gizmo(op_id) is not None  # the operator has the hand gizmo
    assert served.page.session_gizmo(pages["viewer_id"]) is None

    def screenshot_with_plots() -> None:
        op.get_by_role("tab", name="Plots").click()
        n = served.page.stats.plot_frames
        wait_for(lambda: served.page.stats.plot_frames >= n + 8, what="plot updates for the picture")
        shot(op, "05_hand_guiding")
        op.get_by_role("tab", name="Controls").click()

    follow = np.linalg.norm(_drag_displacement(served, op_id, "follow", during=screenshot_with_plots))
    hold = np.linalg.norm(_drag_displacement(served, op_id, "hold"))
    # adapt along y, pulled diagonally in x-y: it slides along y, holds along x.
    adapt = _drag_displacement(served, op_id, "adapt", pull_m=(0.06, 0.06, 0.0), axis="y")
    print(
        f"hand drag for 1.5 s: follow moved {follow * 1e3:.1f} mm, hold {hold * 1e3:.2f} mm, "
        f"adapt(y) dx {adapt[0] * 1e3:.2f} mm dy {adapt[1] * 1e3:.1f} mm"
    )
    assert follow > 0.03, f"follow: the hand moved only {follow * 1e3:.1f} mm"
    assert hold < 0.003, f"hold: the hand moved {hold * 1e3:.2f} mm"
    assert adapt[1] > 0.02 and abs(adapt[0]) < 0.003, f"adapt(y): {adapt * 1e3} mm"


def test_a_viewer_cannot_change_anything_through_the_page_or_a_forged_callback(
    served: Served, pages: dict[str, Any]
) -> None:
    import viser._messages as msgs

    page, vid = served.page, pages["viewer_id"]
    before = served.state()
    refused = len(page.stats.refused)
    viewer = pages["viewer"]
    assert gui_input(viewer, "Mode").is_disabled()
    # Forge what a tampered browser would send: GUI updates on the viewer's own (disabled) inputs,
    # delivered through viser's message handler exactly as from the viewer's websocket.
    vpanel = page.panel(vid)
    loop = page.server.get_event_loop()
    gui = page.server.get_clients()[vid].gui
    forged = [
        (vpanel.mode, "push"),
        (vpanel.k_number[0], 77.0),
        (vpanel.damping, (1.0, 2.0, 3.0)),
        (vpanel.enable, True),
        (vpanel.payload_kg, 5.0),
    ]
    for handle, value in forged:
        msg = msgs.GuiUpdateMessage(handle._impl.uuid, {"value": value})
        asyncio.run_coroutine_threadsafe(gui._handle_gui_updates(vid, msg), loop).result(2.0)
    # The gizmo path with the viewer's id, and a take-over with a wrong token.
    assert page.hand_drag(vid, (0.5, 0.0, 0.5)) is False
    page.take_control(vid, "not-the-token")
    wait_for(lambda: len(page.stats.refused) >= refused + len(forged) + 2, what="every forged action refused")
    assert all(cid == vid for cid, _ in page.stats.refused[refused:])
    after = served.state()
    for key in ("mode", "stiffness_n_per_m", "damping_ns_per_m", "enabled", "owner"):
        assert after[key] == before[key], key
    assert served.sim.world.spring.target_m is None
    assert served.sim.world.payload.mass_kg == 0.0  # the wall/payload test put it back to 0
    shot(viewer, "04_viewer_refused")


def test_a_viewer_with_the_token_can_stop_the_arm_without_taking_control(served: Served, pages: dict[str, Any]) -> None:
    """STOP needs the operator token, never the lock: a person by the arm stops it from any page."""
    op, viewer, vid = pages["op"], pages["viewer"], pages["viewer_id"]
    if served.state()["faults"]:
        op.get_by_role("button", name="Reset faults").click()
        wait_for(lambda: not served.state()["faults"], what="faults to clear")
    op.get_by_role("button", name="Enable").click()
    wait_for(lambda: served.state()["enabled"], what="the arm to enable")
    owner = served.state()["owner"]
    refused = len(served.page.stats.refused)
    viewer.get_by_role("button", name="STOP", exact=True).click()  # no token typed: refused
    wait_for(lambda: len(served.page.stats.refused) > refused, what="the token-less STOP to be refused")
    assert served.state()["enabled"] and not served.state()["stopped"]
    gui_input(viewer, "Operator token").fill(served.token)
    wait_for(lambda: served.page.panel(vid).token.value == served.token, what="the typed token to reach the server")
    viewer.get_by_role("button", name="STOP", exact=True).click()
    wait_for(lambda: served.state()["stopped"] and not served.state()["enabled"], what="the viewer's STOP")
    assert served.state()["owner"] == owner, "stopping does not take the lock"
    op.get_by_role("button", name="Reset faults").click()
    wait_for(lambda: not served.state()["stopped"], what="the operator's reset")
    assert not served.state()["enabled"]


def test_closing_the_operator_page_releases_the_lock(served: Served, pages: dict[str, Any]) -> None:
    assert served.port.control_status().held
    pages["op"].close()
    wait_for(lambda: not served.port.control_status().held, timeout_s=10.0, what="the lock to be released")
    assert pages["op_id"] not in served.page.session_ids()


def test_the_fixtures_are_drawn_and_the_guard_shows_in_the_status(served: Served, pages: dict[str, Any]) -> None:
    """A keep-out plane and the keep-in box set through REST appear in every client's 3D view; the status strip
    shows the stability guard and the distance to the nearest fixture."""
    viewer, rest = pages["viewer"], served.rest
    auth = {"Authorization": f"Bearer {served.token}"}
    lease = rest.post("/api/control/acquire", json={"owner": "fixtures", "force": True}, headers=auth).json()["lease"]
    h = {**auth, "X-Control-Lease": lease}
    p = served.state()["ee_position_m"]
    body = {
        "planes": [{"name": "table", "point_m": [p[0], p[1], p[2] - 0.05], "normal": [0.0, 0.0, 1.0]}],
        "box": {"min_m": [p[0] - 0.3, p[1] - 0.3, p[2] - 0.3], "max_m": [p[0] + 0.3, p[1] + 0.3, p[2] + 0.3]},
    }
    try:
        assert rest.put("/api/fixtures", json=body, headers=h).status_code == 200
        visible = "(n) => { const o = window.__viserMutable.nodeRefFromName[n]; return !!o && o.visible; }"
        viewer.wait_for_function(visible, arg="/fixtures/plane_0", timeout=10_000)
        viewer.wait_for_function(visible, arg="/fixtures/box", timeout=10_000)
        assert not viewer.evaluate(visible, "/fixtures/plane_1")
        want = "nearest fixture 50.0 mm"
        try:  # by interval: requestAnimationFrame polling waits on a software-rendered frame
            viewer.wait_for_function(f"() => document.body.innerText.includes({want!r})", timeout=10_000, polling=100)
        except Exception as e:  # say which side lost it: what the server sent, what the loop measured
            panel = served.page.panel(pages["viewer_id"])
            sent = "(no session for the viewer)" if panel is None else panel.status.content
            d = served.state()["fixture_distance_m"]
            raise AssertionError(f"the page never showed {want!r}: distance {d} m, the status sent: {sent!r}") from e
        assert "stability guard on" in viewer.inner_text("body")
        shot(viewer, "09_fixtures")
        assert rest.put("/api/fixtures", json={"planes": [], "box": None}, headers=h).status_code == 200
        viewer.wait_for_function(f"(n) => !({visible})(n)", arg="/fixtures/box", timeout=10_000)
    finally:
        rest.post("/api/control/release", headers=h)


# --- whole-arm contact detection on the page (issue 23) ---------------------------------------------------------
# The settings (on/off, reaction, sensitivity) are disabled until the page takes control, then change the loop; a
# setting sent from elsewhere shows in them; the detector's state is in the status details and its residuals as bars
# against the thresholds; a push on link3 latches ``collision`` (a toast naming the link) and paints link3 red on the
# 3D arm until Reset faults. Its own page, after the tests above (this module's server: no second one to start).
#: The red copy of link3's housing (web.link_highlight: ``<ViserUrdf's mesh node>_hit``).
LINK3_HIT = "/arm/visual/link1/link2/link3/geometry_4_hit"
VISIBLE_JS = "(n) => { const o = window.__viserMutable.nodeRefFromName[n]; return !!o && o.visible; }"


@pytest.fixture(scope="module")
def collision_page(browser: Any, served: Served) -> Iterator[tuple[Any, int]]:
    before = set(served.page.session_ids())
    pg = capped(browser.new_page(viewport=VIEWPORT))
    pg.set_default_timeout(60_000)
    pg.goto(f"http://127.0.0.1:{served.page.viser_port}/")
    pg.wait_for_function("() => !!document.getElementById('wp-strip')?.dataset.seq", timeout=120_000, polling=100)
    new = wait_for(lambda: set(served.page.session_ids()) - before, 30.0, "the client to register")
    pg.evaluate("() => document.querySelectorAll('.mantine-Notification-closeButton').forEach((b) => b.click())")
    yield pg, next(iter(new))
    pg.close()


def _shown(pg: Any, text: str, timeout_ms: int = 30_000) -> None:
    pg.wait_for_function("(t) => document.body.innerText.includes(t)", arg=text, timeout=timeout_ms, polling=100)


def _slider(pg: Any, label: str) -> Any:
    """The thumb of the slider labelled ``label`` (its number box is hidden: web.panel)."""
    row = pg.locator("label", has_text=label).locator("xpath=ancestor::div[contains(@class, 'Flex-root')][1]")
    return row.locator("[role=slider]").first


def _red_pixels(pg: Any) -> int:
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(pg.locator("canvas").first.screenshot())).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(((r > 110) & (r > 2.5 * g) & (r > 2.5 * b)).sum())


def test_the_settings_are_the_holders_and_reach_the_loop(served: Served, collision_page: tuple[Any, int]) -> None:
    pg, cid = collision_page
    for label in ("Detect contacts", "Reaction"):
        assert gui_input(pg, label).is_disabled(), f"{label} is enabled on a page that does not hold control"
    assert _slider(pg, "Sensitivity").get_attribute("aria-disabled") == "true"
    _shown(pg, "contact detection")  # the detector's line in the status details
    click_take_control(served.page, served.token, pg, cid)
    assert not gui_input(pg, "Detect contacts").is_disabled()
    assert _slider(pg, "Sensitivity").get_attribute("aria-disabled") != "true"
    t0 = time.monotonic()
    choose(pg, "Reaction", "retract")
    wait_for(lambda: served.state()["collision"]["reaction"] == "retract", 30.0, "reaction retract in the loop")
    gui_input(pg, "Detect contacts").click()
    wait_for(lambda: served.state()["collision"]["enabled"] is False, 30.0, "detection off in the loop")
    _shown(pg, "contact detection off")
    print(f"page -> loop: {time.monotonic() - t0:.1f} s for both")
    # A setting sent from elsewhere (here through the page's lease, as REST would) shows in the inputs.
    served.page.send(cid, CollisionSetting(True, "stop", 2.0), "test")
    wait_for(lambda: served.page.panel(cid).controls.collision.sensitivity.value == 2.0, 30.0, "the slider mirrored")
    _shown(pg, "sensitivity x2.00")
    assert _slider(pg, "Sensitivity").get_attribute("aria-valuenow") == "2"
    assert gui_input(pg, "Detect contacts").is_checked()
    served.page.send(cid, CollisionSetting(), "test")  # the default again (at x2 the thresholds meet the noise)
    wait_for(lambda: served.state()["collision"]["sensitivity"] == 1.0, 30.0, "the default sensitivity")


def test_a_push_on_link3_shows_the_bars_the_fault_and_the_red_link_until_reset(
    served: Served,
    collision_page: tuple[Any, int],
) -> None:
    pg, cid = collision_page
    served.page.arm_action(cid, "reset")  # the tests above may leave the arm stopped
    served.page.arm_action(cid, "enable")
    wait_for(lambda: served.state()["collision"]["armed"], 30.0, "the detector armed")
    pg.get_by_role("tab", name="Plots").click()
    _shown(pg, "Contact residual / threshold")
    pg.wait_for_function("() => document.getElementById('wp-collision-bars').innerText.includes('j5')", polling=100)
    assert not pg.evaluate(VISIBLE_JS, LINK3_HIT)
    red_before = _red_pixels(pg)
    t_s = served.state()["t_s"]
    served.page.send(cid, ExternalForce((0.0, 0.0, -80.0), t_s, link="link3", point_m=(0.25, 0.0, 0.0)), "push")
    wait_for(lambda: served.state()["collision"]["link"] == "link3", 30.0, "a collision on link3")
    served.page.send(cid, ExternalForce((0.0, 0.0, 0.0), served.state()["t_s"]), "let go")
    t0 = time.monotonic()
    _shown(pg, "FAULT collision")  # the toast, with the controller's message
    _shown(pg, "CONTACT on link3")
    pg.wait_for_function(VISIBLE_JS, arg=LINK3_HIT, timeout=30_000, polling=100)
    print(f"collision -> page: {time.monotonic() - t0:.2f} s")
    assert "link3" in pg.inner_text("body").split("FAULT collision", 1)[1][:300]
    pg.evaluate("() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))")  # drawn red
    red_hit = _red_pixels(pg)
    shot(pg, "collision_link3_red")
    print(f"red pixels: {red_before} before, {red_hit} with link3 marked")
    assert red_hit > red_before + 200, (red_before, red_hit)
    pg.get_by_role("button", name="Reset faults").click()
    wait_for(lambda: served.state()["collision"]["link"] is None, 30.0, "the reset to clear the link")
    pg.wait_for_function(f"(n) => !({VISIBLE_JS})(n)", arg=LINK3_HIT, timeout=30_000, polling=100)
