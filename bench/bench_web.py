"""Bench: the viser operator page with two browser clients while the control loop runs at 1 kHz.

Runs the real server runtime (SimArm, Controller, 1 kHz paced loop, hub) and prints:
- the loop's period p99 and overruns without the page, then with the page and two headless Chromium
  clients (software WebGL) connected while the arm is hand-guided in follow mode (moving every frame);
- per client, the scene and plot updates as sent over its websocket (counted in viser's outgoing
  windows), and in the browser the rendered frames and the end-effector frame's distinct positions
  per second (what the operator actually sees).

    .venv/bin/python bench/bench_web.py [--seconds 10] [--scene-hz 40]
"""

from __future__ import annotations

import argparse
import math
import shutil
import statistics
import sys
import tempfile
import threading
import time
from collections import defaultdict
from collections.abc import AsyncGenerator, Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

TOKEN = "bench-web-token"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-gl=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
]
#: In the browser: count rendered frames and distinct positions of the /ee frame from now on.
JS_START = """() => {
  const m = window.__viserMutable;
  const b = {frames: 0, changes: 0, last: null, t0: performance.now(), run: true};
  window.__bench = b;
  const tick = () => {
    b.frames++;
    const o = m && m.nodeRefFromName ? m.nodeRefFromName["/ee"] : null;
    if (o) {
      const k = o.position.x.toFixed(5) + "," + o.position.y.toFixed(5) + "," + o.position.z.toFixed(5);
      if (k !== b.last) { b.changes++; b.last = k; }
    }
    if (b.run) requestAnimationFrame(tick);
  };
  requestAnimationFrame(tick);
}"""
JS_READ = """() => {
  const b = window.__bench; b.run = false;
  const s = (performance.now() - b.t0) / 1000;
  return {fps: b.frames / s, ee_changes_per_s: b.changes / s};
}"""


class WindowCounter:
    """Counts, per client, outgoing viser windows that carry scene moves and plot data."""

    def __init__(self) -> None:
        self.scene: dict[int, int] = defaultdict(int)
        self.plot: dict[int, int] = defaultdict(int)

    def install(self) -> None:
        import viser._messages as msgs
        from viser.infra._async_message_buffer import AsyncMessageBuffer

        orig = AsyncMessageBuffer.window_generator
        counter = self

        def window_generator(self: Any, client_id: int, backlog_done_message: Any = None) -> Any:
            gen = orig(self, client_id, backlog_done_message)

            async def counted() -> AsyncGenerator[Sequence[Any], None]:
                try:
                    async for window in gen:
                        if any(isinstance(m, msgs.SetPositionMessage | msgs.SceneNodeUpdateMessage) for m in window):
                            counter.scene[client_id] += 1
                        if any(isinstance(m, msgs.GuiUpdateMessage) and "data" in m.updates for m in window):
                            counter.plot[client_id] += 1
                        yield window
                finally:
                    await gen.aclose()

            return counted()

        AsyncMessageBuffer.window_generator = window_generator  # type: ignore[method-assign]

    def snapshot(self) -> tuple[dict[int, int], dict[int, int]]:
        return dict(self.scene), dict(self.plot)


def loop_figures(loop: Any, seconds: float) -> dict[str, float]:
    """Sample the loop's statistics once a second for ``seconds``: p99 period (median and worst)."""
    first = loop.stats
    p99s, rates = [], []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        time.sleep(1.0)
        st = loop.stats
        p99s.append(st.period_p99_ms)
        rates.append(st.achieved_rate_hz)
    last = loop.stats
    return {
        "p99_median_ms": statistics.median(p99s),
        "p99_worst_ms": max(p99s),
        "rate_hz": statistics.median(rates),
        "overruns": float(last.overruns - first.overruns),
        "ticks": float(last.ticks - first.ticks),
    }


def guide_in_circles(hub: Any, lease: str, stop: threading.Event) -> None:
    """Pull the hand around a 4 cm circle at 0.25 Hz with the hand spring (the gizmo's path)."""
    from hardware.sim.world import HandSpring

    p0 = hub.world.hand_position_m().copy()
    t0 = time.monotonic()
    while not stop.wait(0.02):
        a = 2 * math.pi * 0.25 * (time.monotonic() - t0)
        target = (float(p0[0]), float(p0[1] + 0.04 * math.sin(a)), float(p0[2] + 0.04 * (1 - math.cos(a))))
        hub.send(TOKEN, lease, HandSpring(target, stiffness_n_per_m=300.0))
    hub.send(TOKEN, lease, HandSpring(None))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--scene-hz", type=float, default=40.0)
    args = ap.parse_args()
    chromium = shutil.which("chromium")
    if chromium is None:
        print("chromium not found (apt-get install -y chromium)", file=sys.stderr)
        return 1
    from playwright.sync_api import sync_playwright

    from controller.types import ControlRequest, ModeCommand
    from server.runtime import build_runtime
    from server.settings import load_settings
    from web.console import ConsolePage
    from web.port import ArmCommand

    counter = WindowCounter()
    counter.install()
    with tempfile.TemporaryDirectory() as rec_dir:
        runtime = build_runtime(load_settings(None, recordings_dir=rec_dir), token=TOKEN)
        runtime.start()
        hub = runtime.hub
        try:
            lease = hub.acquire(TOKEN, "bench")
            hub.send(TOKEN, lease, ArmCommand("enable"))
            hub.send(TOKEN, lease, ControlRequest(mode=ModeCommand("follow")))
            stop = threading.Event()
            guide = threading.Thread(target=guide_in_circles, args=(hub, lease, stop), daemon=True)
            guide.start()
            time.sleep(2.0)
            base = loop_figures(runtime.loop, args.seconds)
            page = ConsolePage(hub, port_num=0, scene_hz=args.scene_hz)
            page.start()
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_ARGS)
                tabs = []
                for _ in range(2):
                    tab = browser.new_page(viewport={"width": 1280, "height": 760})
                    tab.goto(f"http://127.0.0.1:{page.viser_port}/")
                    tab.wait_for_function("() => !document.body.innerText.includes('Connecting...')", timeout=60_000)
                    tabs.append(tab)
                time.sleep(3.0)
                scene0, plot0 = counter.snapshot()
                frames0 = (page.stats.scene_frames, page.stats.plot_frames)
                t0 = time.monotonic()
                for tab in tabs:
                    tab.evaluate(JS_START)
                loaded = loop_figures(runtime.loop, args.seconds)
                results = [tab.evaluate(JS_READ) for tab in tabs]
                dt = time.monotonic() - t0
                scene1, plot1 = counter.snapshot()
                pushed_scene = (page.stats.scene_frames - frames0[0]) / dt
                pushed_plot = (page.stats.plot_frames - frames0[1]) / dt
                browser.close()
            page.stop()
            stop.set()
            guide.join(2.0)
        finally:
            runtime.shutdown()
    print(f"loop 1 kHz, {args.seconds:g} s windows, this machine ({_cores()} cores)")
    for name, f in (("without the page", base), ("with page + 2 browsers", loaded)):
        print(
            f"  {name:24s} period p99 median {f['p99_median_ms']:.2f} ms, worst {f['p99_worst_ms']:.2f} ms, "
            f"rate {f['rate_hz']:.0f} Hz, overruns {f['overruns']:.0f} / {f['ticks']:.0f} ticks"
        )
    print(
        f"  page pushed: scene {pushed_scene:.1f} frames/s, plots {pushed_plot:.1f} updates/s "
        f"(scene_hz {args.scene_hz:g})"
    )
    for i, cid in enumerate(sorted(scene1)):
        s = (scene1.get(cid, 0) - scene0.get(cid, 0)) / dt
        pl = (plot1.get(cid, 0) - plot0.get(cid, 0)) / dt
        r = results[i] if i < len(results) else None
        browser_side = f", browser {r['fps']:.1f} fps, /ee moved {r['ee_changes_per_s']:.1f}/s" if r else ""
        print(f"  client {cid}: sent scene {s:.1f}/s, plot {pl:.1f}/s{browser_side}")
    return 0


def _cores() -> int:
    import os

    return os.cpu_count() or 0


if __name__ == "__main__":
    sys.exit(main())
