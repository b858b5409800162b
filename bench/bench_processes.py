"""The served loop in its own process: what viewers cost it, what the IPC costs the tick (issue 9 bench).

1. The machine's floor: an empty SCHED_FIFO 1 kHz sleep loop (``bench_loop.environment_floor``).
2. ``wpconsole serve`` (supervisor + control + console processes), arm enabled in follow. Every tick's
   period is read straight from the state stream (a reader of our own with a deep buffer), in phases of
   ``--seconds``: alone, with ``--clients`` plain WebSocket viewers at 50 Hz, with one Chromium on the
   viser page, alone again. Printed: period p99, periods over 1.5 x, max, and each phase's ratio to the
   first "alone" phase (goal: viewers <= 1.10) and its late fraction against the floor (goal <= 1.2 x).
3. REST command round trip (``PUT /api/gains``, waits for the tick that applied it): median, p99.
4. The IPC inside one tick, in-process over real shared memory: ``ControlIO.poll`` + ``publish``.

    .venv/bin/python bench/bench_processes.py [--seconds 15] [--clients 20] [--no-browser]
"""

from __future__ import annotations

import argparse
import asyncio
import ctypes
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import websockets

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench_loop import environment_floor

from server.ipc import bus
from server.ipc.state import SLICES, StateSample

TOKEN = "bench-processes-token"
REPO = Path(__file__).resolve().parents[1]
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-gl=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
]


class TickReader:
    """Every tick's (tick, period_s, compute_s) from the state stream, drained by a thread."""

    def __init__(self, instance: str) -> None:
        self.rows: list[tuple[int, float, float]] = []
        self._stop = threading.Event()
        self._instance = instance
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        sub = (
            bus.state_service(bus.open_node(), self._instance)
            .subscriber_builder()
            .buffer_size(bus.RECORDER_BUFFER)
            .create()
        )
        p, c, size = SLICES["period_s"].start, SLICES["compute_s"].start, ctypes.sizeof(StateSample)
        while not self._stop.wait(0.05):
            while (s := sub.receive()) is not None:
                raw = StateSample.from_buffer_copy(ctypes.string_at(s.payload_ptr, size))
                s.delete()
                self.rows.append((int(raw.tick), raw.floats[p], raw.floats[c]))

    def mark(self) -> int:
        return len(self.rows)

    def figures(self, start: int, rate_hz: float) -> dict[str, float]:
        rows = np.array(self.rows[start:])
        ticks, periods = rows[:, 0], rows[:, 1] * 1e3
        lost = int(np.sum(np.diff(ticks) - 1))
        return {
            "p99_ms": float(np.percentile(periods, 99)),
            "late_pct": 100 * float(np.mean(periods > 1.5e3 / rate_hz)),
            "max_ms": float(periods.max()),
            "compute_p99_us": float(np.percentile(rows[:, 2], 99) * 1e6),
            "ticks": len(rows),
            "lost": lost,
        }


def start_serve(recordings: str, *args: str, viser: bool = False) -> tuple[subprocess.Popen[str], str, str]:
    """``wpconsole serve`` on ephemeral ports with ``args``: the process, the REST URL and the banner it printed."""
    env = {**os.environ, "WPCONSOLE_TOKEN": TOKEN, "WPCONSOLE_FOXGLOVE_PORT": "0"}  # never 8765 in a bench
    cmd = [sys.executable, "-m", "server.cli", "serve", "--port", "0", "--recordings-dir", recordings, *args]
    cmd += ["--viser-port", "0", "--watchdog-s", "5"] if viser else ["--no-viser"]
    p = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert p.stdout is not None
    out = ""
    for line in p.stdout:
        out += line
        if "operator token" in line:
            break
    m = re.search(r"REST \+ WebSocket: (http://[\d.]+:\d+)/api", out)
    if not m:
        raise SystemExit(f"server did not start:\n{out}")
    threading.Thread(target=lambda: [None for _ in p.stdout], daemon=True).start()  # type: ignore[union-attr]
    return p, m.group(1), out


def banner_url(banner: str, label: str) -> str:
    """The URL the serve banner prints after ``label`` (e.g. "operator page", "Foxglove"); "" when absent."""
    m = re.search(rf"{label}: +(\S+)", banner)
    return m.group(1) if m else ""


async def viewer(url: str, seconds: float) -> int:
    """A plain client: reads for ``seconds``, never acknowledges."""
    n = 0
    async with websockets.connect(f"{url.replace('http', 'ws')}/api/ws?rate_hz=50", max_size=None) as ws:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            await ws.recv()
            n += 1
    return n


async def viewers(url: str, clients: int, seconds: float) -> list[int]:
    return list(await asyncio.gather(*(viewer(url, seconds) for _ in range(clients))))


def keep_lease(client: httpx.Client, h: dict[str, str], stop: threading.Event) -> None:
    while not stop.wait(1.0):
        client.post("/api/control/renew", headers=h)


def browser_phase(page_url: str, seconds: float) -> str:
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    if chromium is None:
        return "chromium not found"
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(page_url)
        page.wait_for_function("() => !document.body.innerText.includes('Connecting')", timeout=60_000)
        time.sleep(seconds)
        browser.close()
    return "one Chromium on the page"


def rest_round_trip(client: httpx.Client, h: dict[str, str], n: int = 200) -> tuple[float, float]:
    times = []
    for i in range(n):
        t0 = time.perf_counter()
        r = client.put("/api/gains", json={"damping_ns_per_m": [100.0 + i % 2, 100.0, 100.0]}, headers=h)
        times.append((time.perf_counter() - t0) * 1e3)
        assert r.status_code == 200, r.text
    return float(np.median(times)), float(np.percentile(times, 99))


def ipc_in_tick(ticks: int = 5000) -> tuple[float, float, float]:
    """Median and p99 [us] of ControlIO.poll + publish per tick, and the median tick without it [us]."""
    from hardware.backends import open_backend
    from server.control.build import build_loop
    from server.control.io import ControlIO
    from server.settings import Settings

    arm = open_backend("sim")
    loop = build_loop(Settings(realtime=False), arm)
    loop.paced = False
    instance = f"benchio{os.getpid()}"
    node = bus.open_node()
    io = ControlIO(node, instance, os.getpid(), world_state=loop.world_state, clock=time.monotonic)
    sub = bus.state_service(node, instance).subscriber_builder().buffer_size(2).create()  # a viewer
    costs, bare = [], []
    for _ in range(ticks):
        snap = loop.tick()
        bare.append(snap.compute_s)
        t0 = time.perf_counter()
        io.poll(loop)
        io.publish(snap)
        costs.append(time.perf_counter() - t0)
        while (s := sub.receive()) is not None:
            s.delete()
    arm.close()
    return float(np.median(costs) * 1e6), float(np.percentile(costs, 99) * 1e6), float(np.median(bare) * 1e6)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--clients", type=int, default=20)
    ap.add_argument("--no-browser", action="store_true")
    args = ap.parse_args()
    rate = 1000.0
    print(f"machine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}")
    print(f"floor (empty SCHED_FIFO loop, 5 s): {environment_floor(rate, 10)}")
    floor_late = float(re.search(r"1.5 x ([\d.]+) %", environment_floor(rate, 10, args.seconds)).group(1))  # type: ignore[union-attr]
    print(f"floor over {args.seconds:g} s: periods > 1.5 x {floor_late:.2f} %")
    with tempfile.TemporaryDirectory() as rec:
        p, url, banner = start_serve(rec, viser=not args.no_browser)
        page_url = banner_url(banner, "operator page")
        try:
            reader = TickReader(f"wp{p.pid}")
            client = httpx.Client(base_url=url, timeout=10.0)
            h = {"Authorization": f"Bearer {TOKEN}"}
            lease = client.post("/api/control/acquire", json={"owner": "bench"}, headers=h).json()["lease"]
            h["X-Control-Lease"] = lease
            client.post("/api/enable", headers=h)
            client.put("/api/mode", json={"mode": "follow"}, headers=h)
            stop = threading.Event()
            threading.Thread(target=keep_lease, args=(client, h, stop), daemon=True).start()
            time.sleep(2.0)
            phases: list[tuple[str, dict[str, float]]] = []

            def phase(name: str, work: object) -> None:
                start = reader.mark()
                note = work() if callable(work) else time.sleep(args.seconds)
                time.sleep(0.2)
                phases.append((f"{name}{f' ({note})' if isinstance(note, str) else ''}", reader.figures(start, rate)))

            phase("alone", None)
            phase(
                f"{args.clients} WS viewers",
                lambda: f"{min(asyncio.run(viewers(url, args.clients, args.seconds))) / args.seconds:.1f} msg/s min",
            )
            if not args.no_browser:
                phase("browser", lambda: browser_phase(page_url, args.seconds))
            phase("alone again", None)
            med, p99 = rest_round_trip(client, h)
            stop.set()
            base = phases[0][1]
            print(f"\nserved loop at {rate:g} Hz, {args.seconds:g} s per phase (every tick from the state stream):")
            for name, f in phases:
                print(
                    f"  {name:42s} p99 {f['p99_ms']:.3f} ms (x{f['p99_ms'] / base['p99_ms']:.2f}), "
                    f"late {f['late_pct']:.2f} % ({f['late_pct'] / max(floor_late, 1e-3):.2f} x floor), "
                    f"max {f['max_ms']:.1f} ms, compute p99 {f['compute_p99_us']:.0f} us, ticks {f['ticks']}, "
                    f"lost by the reader {f['lost']}"
                )
            print(f"REST PUT /api/gains round trip (applied by the loop): median {med:.2f} ms, p99 {p99:.2f} ms")
        finally:
            p.send_signal(signal.SIGTERM)
            p.wait(60)
    med, p99, bare = ipc_in_tick()
    print(f"IPC inside one tick (poll + publish, in-process, one viewer): median {med:.1f} us, p99 {p99:.1f} us")
    print(f"  against the tick's own work: median {bare:.0f} us (IPC = {100 * med / bare:.0f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
