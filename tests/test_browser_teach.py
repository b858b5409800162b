"""The page's teach panel (web/teach_panel.py) in Debian's Chromium against the real server: teach start and
stop, the path in the list and drawn in 3D, replay with its progress, stop replay, all clicked in the page."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from types import SimpleNamespace
from typing import Any

import pytest
from server_support import OVERRUN_FAULT_AFTER, WATCHDOG_S
from test_web_console import (
    CHROMIUM_ARGS,
    choose,
    chromium_path,
    click_take_control,
    gui_input,
    open_page,
    shot,
    wait_for,
)

from hardware.world import ExternalForce

TOKEN = "teach-test-token"


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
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
    server = uvicorn.Server(uvicorn.Config(create_app(runtime), host="127.0.0.1", port=0, log_level="warning"))
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    try:
        wait_for(lambda: server.started, 10.0, "uvicorn to start")
        yield runtime, page
    finally:
        server.should_exit = True
        thread.join(5.0)
        page.stop()
        runtime.shutdown()


def _sim_after(runtime: Any, dt_s: float) -> None:
    t0 = runtime.loop.latest().t_s
    wait_for(lambda: runtime.loop.latest().t_s >= t0 + dt_s, 30.0, f"{dt_s} s of sim time")


@pytest.fixture(scope="module")
def operator(served: Any) -> Iterator[tuple[Any, int]]:
    """(browser page, its client id): connected, in control, the arm enabled in follow (clicked in the page)."""
    from playwright.sync_api import sync_playwright

    runtime, page = served
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium_path(), headless=True, args=CHROMIUM_ARGS)
        pg, client_id = open_page(browser, SimpleNamespace(page=page))  # test_web_console's: connected, ready
        pg.set_default_timeout(60_000)  # a loaded 2-core machine (other suites, Chromium's software GL)
        pg.wait_for_function("() => document.body.innerText.includes('Teach and replay')", timeout=60_000)
        click_take_control(page, TOKEN, pg, client_id, timeout_s=60.0)
        pg.get_by_role("button", name="Enable").click()
        wait_for(lambda: runtime.loop.latest().enabled, 30.0, "the arm enabled")
        choose(pg, "Mode", "follow")
        wait_for(lambda: runtime.loop.latest().step.mode.mode == "follow", 30.0, "follow")
        yield pg, client_id
        browser.close()


def test_teach_start_and_stop_in_the_page(served: Any, operator: tuple[Any, int]) -> None:
    runtime, page = served
    pg, client_id = operator
    teach = runtime.teach
    gui_input(pg, "Path name").fill("from the page")
    wait_for(lambda: page.teach._panels[client_id].name.value == "from the page", 30.0, "the name to reach the server")
    pg.get_by_role("button", name="Teach start").click()
    wait_for(lambda: teach.teaching is not None, 30.0, "teaching to start")
    runtime.loop.submit(ExternalForce((0.0, 8.0, 0.0), runtime.loop.latest().t_s, 0.6))  # a person's push
    _sim_after(runtime, 0.8)
    pg.get_by_role("button", name="Teach stop").click()
    paths = wait_for(lambda: teach.paths(), 30.0, "the taught path saved")
    assert teach.teaching is None and len(paths) == 1 and paths[0].name == "from the page"
    pg.wait_for_function(f"() => document.body.innerText.includes('{paths[0].id}')", timeout=60_000)
    wait_for(lambda: page.teach._line is not None, 30.0, "the path drawn in 3D")  # the selected path


def test_replay_in_the_page_shows_its_progress_and_ends_in_hold(served: Any, operator: tuple[Any, int]) -> None:
    runtime, page = served
    pg, client_id = operator
    pg.get_by_role("button", name="Replay", exact=True).click()
    wait_for(lambda: runtime.loop.latest().step.replay is not None, 30.0, "the replay to start")
    panel = page.teach._panels[client_id]
    wait_for(lambda: panel.progress.value > 0.0, 30.0, "progress in the page")
    pg.wait_for_function("() => document.body.innerText.includes('Replay ')", timeout=60_000)
    shot(pg, "20_teach_replay")
    wait_for(lambda: runtime.loop.latest().step.replay is None, 60.0, "the replay to end")
    assert runtime.loop.latest().step.mode.mode == "hold" and not runtime.loop.latest().faults


def test_stop_replay_in_the_page_ends_it(served: Any, operator: tuple[Any, int]) -> None:
    runtime, page = served
    pg, _ = operator
    pg.get_by_role("button", name="Replay", exact=True).click()
    wait_for(lambda: runtime.loop.latest().step.replay is not None, 30.0, "the second replay")
    pg.get_by_role("button", name="Stop replay").click()
    wait_for(lambda: runtime.loop.latest().step.replay is None, 30.0, "Stop replay to end it")
    assert page.stats.refused == []
