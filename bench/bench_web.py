"""Bench: the viser operator page with two browser clients while the control loop runs at 1 kHz.

Runs the real server runtime (SimArm, Controller, 1 kHz paced loop, hub) and prints:
- the loop's period p99 and overruns without the page, then with the page and two headless Chromium
  clients (software WebGL) connected while the arm is hand-guided in follow mode (moving every frame);
- what the page pushed (scene frames, plot updates per second), and per browser what it received
  (message batches with scene moves / plot data that viser's websocket worker handed the page) and the
  frames it rendered per second.

    .venv/bin/python bench/bench_web.py [--seconds 10] [--scene-hz 40]
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import sys
import tempfile
import threading
import time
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
#: Before the page loads: count what viser's websocket worker hands the page (batches carrying plot
#: data, batches carrying scene moves), as received by the browser.
JS_INIT = """(() => {
  const W = window.Worker;
  const c = {plot: 0, scene: 0, batches: 0, per_plot: {}};
  window.__recv = c;
  window.Worker = function (url, opts) {
    const w = new W(url, opts);
    w.addEventListener("message", (e) => {
      const d = e.data;
      if (!d || d.type !== "message_batch") return;
      c.batches++;
      let scene = false;
      for (const m of d.messages) {
        if (m.type === "GuiUpdateMessage" && m.updates && "data" in m.updates) {
          c.per_plot[m.uuid] = (c.per_plot[m.uuid] || 0) + 1;
        }
        if (m.type === "SetPositionMessage" || m.type === "SceneNodeUpdateMessage") scene = true;
      }
      c.plot = Math.max(0, ...Object.values(c.per_plot));  // updates of the busiest plot
      if (scene) c.scene++;
    });
    return w;
  };
  window.Worker.prototype = W.prototype;
})();"""
#: Start counting rendered frames (requestAnimationFrame) and received batches.
JS_START = """() => {
  const r = window.__recv;
  const b = {frames: 0, t0: performance.now(), run: true, recv0: {scene: r.scene, plot: r.plot}};
  window.__bench = b;
  const tick = () => { b.frames++; if (b.run) requestAnimationFrame(tick); };
  requestAnimationFrame(tick);
}"""
JS_READ = """() => {
  const b = window.__bench; b.run = false;
  const s = (performance.now() - b.t0) / 1000, r = window.__recv;
  return {fps: b.frames / s, scene: (r.scene - b.recv0.scene) / s, plot: (r.plot - b.recv0.plot) / s};
}"""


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


def guide_in_circles(hub: Any, sim: Any, lease: str, stop: threading.Event) -> None:
    """Pull the hand around a 4 cm circle at 0.25 Hz with the hand spring (the gizmo's path); ``sim``: the SimArm."""
    from hardware.world import HandSpring

    p0 = sim.hand_position_m().copy()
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
    ap.add_argument("--width", type=int, default=1280, help="browser viewport [px]")
    ap.add_argument("--height", type=int, default=760)
    ap.add_argument(
        "--nice-browsers", action="store_true", help="run the browsers at nice 19 (separates the page's own cost)"
    )
    args = ap.parse_args()
    chromium = shutil.which("chromium")
    if chromium is None:
        print("chromium not found (apt-get install -y chromium)", file=sys.stderr)
        return 1
    from playwright.sync_api import sync_playwright

    from controller.commands import ArmCommand
    from controller.types import ControlRequest, ModeCommand
    from server.inprocess import build_runtime
    from server.settings import load_settings
    from web.console import ConsolePage

    with tempfile.TemporaryDirectory() as rec_dir:
        if args.nice_browsers:
            wrapper = Path(rec_dir) / "chromium-nice"
            wrapper.write_text(f'#!/bin/sh\nexec nice -n 19 "{chromium}" "$@"\n')
            wrapper.chmod(0o755)
            chromium = str(wrapper)
        runtime = build_runtime(load_settings(None, recordings_dir=rec_dir), token=TOKEN)
        runtime.start()
        hub = runtime.hub
        try:
            lease = hub.acquire(TOKEN, "bench")
            hub.send(TOKEN, lease, ArmCommand("enable"))
            hub.send(TOKEN, lease, ControlRequest(mode=ModeCommand("follow")))
            stop = threading.Event()
            guide = threading.Thread(target=guide_in_circles, args=(hub, runtime.arm, lease, stop), daemon=True)
            guide.start()
            time.sleep(2.0)
            base = loop_figures(runtime.loop, args.seconds)
            page = ConsolePage(hub, port_num=0, scene_hz=args.scene_hz)
            page.start()
            with sync_playwright() as p:
                browsers = [
                    p.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_ARGS) for _ in range(2)
                ]  # two browser processes: two operators' machines, no background-tab throttling between them
                tabs = []
                for browser in browsers:
                    tab = browser.new_page(viewport={"width": args.width, "height": args.height})
                    tab.add_init_script(JS_INIT)
                    tab.goto(f"http://127.0.0.1:{page.viser_port}/")
                    tab.wait_for_function("() => !document.body.innerText.includes('Connecting...')", timeout=60_000)
                    tabs.append(tab)
                time.sleep(3.0)
                frames0 = (page.stats.scene_frames, page.stats.plot_frames, page.stats.busy_s)
                t0 = time.monotonic()
                for tab in tabs:
                    tab.evaluate(JS_START)
                loaded = loop_figures(runtime.loop, args.seconds)
                results = [tab.evaluate(JS_READ) for tab in tabs]
                dt = time.monotonic() - t0
                pushed_scene = (page.stats.scene_frames - frames0[0]) / dt
                pushed_plot = (page.stats.plot_frames - frames0[1]) / dt
                busy = (page.stats.busy_s - frames0[2]) / dt
                for browser in browsers:
                    browser.close()
            page.stop()
            stop.set()
            guide.join(2.0)
        finally:
            runtime.shutdown()
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    nice = " (browsers at nice 19)" if args.nice_browsers else ""
    print(f"loop 1 kHz, {args.seconds:g} s windows, this machine ({_cores()} cores, load average {load}){nice}")
    for name, f in (("without the page", base), ("with page + 2 browsers", loaded)):
        print(
            f"  {name:24s} period p99 median {f['p99_median_ms']:.2f} ms, worst {f['p99_worst_ms']:.2f} ms, "
            f"rate {f['rate_hz']:.0f} Hz, overruns {f['overruns']:.0f} / {f['ticks']:.0f} ticks"
        )
    print(
        f"  page pushed: scene {pushed_scene:.1f} frames/s, plots {pushed_plot:.1f} updates/s "
        f"(scene_hz {args.scene_hz:g}); update thread CPU {busy * 100:.0f} % of a core"
    )
    for i, r in enumerate(results):
        print(f"  browser {i}: received scene {r['scene']:.1f}/s, plot {r['plot']:.1f}/s, rendered {r['fps']:.1f} fps")
    return 0


def _cores() -> int:
    return os.cpu_count() or 0


if __name__ == "__main__":
    sys.exit(main())
