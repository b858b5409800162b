"""Whole-arm contact detection on the operator page (issue 23), in Chromium (Playwright) against the real console on
the simulated arm: the settings (on/off, reaction, sensitivity) are disabled until the page takes control, then
change the loop; a setting sent from elsewhere shows in them; the detector's state is in the status details and its
residuals as bars against the thresholds; a push on link3 latches ``collision`` (a toast naming the link) and paints
link3 red on the 3D arm until Reset faults. One server, one page (the module's of tests/test_web_console.py)."""

from __future__ import annotations

import io
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from test_web_console import (  # noqa: F401  (browser, served: the fixtures of that module, one each here)
    VIEWPORT,
    Served,
    browser,
    capped,
    choose,
    click_take_control,
    gui_input,
    served,
    shot,
    wait_for,
)

from controller.collision_values import CollisionSetting
from hardware.world import ExternalForce

pytestmark = pytest.mark.timeout(300)
#: The red copy of link3's housing (web.link_highlight: ``<ViserUrdf's mesh node>_hit``).
LINK3_HIT = "/arm/visual/link1/link2/link3/geometry_4_hit"
VISIBLE_JS = "(n) => { const o = window.__viserMutable.nodeRefFromName[n]; return !!o && o.visible; }"


@pytest.fixture(scope="module")
def page(browser: Any, served: Served) -> Iterator[tuple[Any, int]]:  # noqa: F811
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


def test_the_settings_are_the_holders_and_reach_the_loop(served: Served, page: tuple[Any, int]) -> None:  # noqa: F811
    pg, cid = page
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


def test_a_push_on_link3_shows_the_bars_the_fault_and_the_red_link_until_reset(
    served: Served,  # noqa: F811
    page: tuple[Any, int],
) -> None:
    pg, cid = page
    served.page.arm_action(cid, "enable")
    wait_for(lambda: served.state()["collision"]["armed"], 30.0, "the detector armed")
    pg.get_by_role("tab", name="Plots").click()
    _shown(pg, "Contact residual / threshold")
    pg.wait_for_function("() => document.getElementById('wp-collision-bars').innerText.includes('j5')", polling=100)
    assert not pg.evaluate(VISIBLE_JS, LINK3_HIT)
    red_before = _red_pixels(pg)
    t_s = served.state()["t_s"]
    served.page.send(cid, ExternalForce((0.0, 0.0, -40.0), t_s, link="link3", point_m=(0.1, 0.0, 0.0)), "push")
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
