"""WebSocket fan-out: N clients at R Hz while the loop runs at 1 kHz on the simulated arm (issue 5 bench).

Starts ``wpconsole serve`` as a subprocess (so the clients do not share its GIL), enables the arm in
follow mode, then measures the loop's period p99 (from ``GET /api/state``, a 2000-tick window sampled
every 2 s) for ``--seconds`` without clients and again with ``--clients`` WebSocket clients at
``--rate-hz`` (each acknowledging every sample). Prints the delivered rate per client, the p95
latency (server send stamp -> client receive) and the loop p99 both ways. Goal: p99 worse by <= 10 %.

    .venv/bin/python bench/bench_ws.py [--clients 20] [--rate-hz 50] [--seconds 20]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import websockets

TOKEN = "bench-token-0123456789"
REPO = Path(__file__).resolve().parents[1]


def start_server() -> tuple[subprocess.Popen[str], str]:
    env = {**os.environ, "WPCONSOLE_TOKEN": TOKEN, "WPCONSOLE_FOXGLOVE_PORT": "0"}  # never 8765 in a bench
    cmd = [sys.executable, "-m", "server.cli", "serve", "--port", "0", "--no-viser", "--recordings-dir", "/tmp/wsb"]
    p = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert p.stdout is not None
    url = ""
    for line in p.stdout:
        m = re.search(r"REST \+ WebSocket: (http://[\d.]+:\d+)/api", line)
        url = m.group(1) if m else url
        if "operator token" in line:
            break
    if not url:
        raise SystemExit("server did not start")
    return p, url


async def sample_loop(client: httpx.AsyncClient, seconds: float) -> tuple[list[float], int, int]:
    """(period p99 per 2 s window [ms], overruns during the phase, ticks during the phase)."""
    first = (await client.get("/api/state")).json()["loop"]
    p99s = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        await asyncio.sleep(2.0)
        p99s.append((await client.get("/api/state")).json()["loop"]["period_p99_ms"])
    last = (await client.get("/api/state")).json()["loop"]
    return p99s, last["overruns"] - first["overruns"], last["ticks"] - first["ticks"]


async def ws_client(url: str, rate_hz: float, seconds: float, out: list[tuple[int, list[float]]]) -> None:
    lat: list[float] = []
    n = 0
    async with websockets.connect(f"{url}/api/ws?rate_hz={rate_hz:g}&ack=1", max_size=None) as ws:
        await ws.recv()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            raw = await ws.recv()
            now = time.time()
            msg = json.loads(raw)
            await ws.send(json.dumps({"ack": msg["seq"]}))
            lat.append(now - msg["stamp_s"])
            n += 1
    out.append((n, lat))


async def run(args: argparse.Namespace, url: str) -> None:
    async with httpx.AsyncClient(base_url=url, timeout=10.0) as client:
        h = {"Authorization": f"Bearer {TOKEN}"}
        lease = (await client.post("/api/control/acquire", json={"owner": "bench"}, headers=h)).json()["lease"]
        h["X-Control-Lease"] = lease
        await client.post("/api/enable", headers=h)
        await client.put("/api/mode", json={"mode": "follow"}, headers=h)
        renew = asyncio.create_task(keep_lease(client, h, args.seconds * 2 + 10))
        await asyncio.sleep(2.0)
        base_p99, base_over, base_ticks = await sample_loop(client, args.seconds)
        results: list[tuple[int, list[float]]] = []
        ws_url = url.replace("http://", "ws://")
        clients = [ws_client(ws_url, args.rate_hz, args.seconds, results) for _ in range(args.clients)]
        (with_p99, with_over, with_ticks), *_ = await asyncio.gather(sample_loop(client, args.seconds), *clients)
        renew.cancel()
    rates = np.array([n / args.seconds for n, _ in results])
    lat_ms = np.concatenate([np.array(lat) for _, lat in results]) * 1e3
    print(f"WebSocket fan-out: {args.clients} clients at {args.rate_hz:g} Hz, {args.seconds:g} s per phase, loop 1 kHz")
    print(f"  delivered rate per client  min {rates.min():.1f} / mean {rates.mean():.1f} / max {rates.max():.1f} Hz")
    print(
        f"  latency (send -> receive)  p50 {np.percentile(lat_ms, 50):.2f} ms, p95 {np.percentile(lat_ms, 95):.2f} ms"
    )
    b, w = float(np.median(base_p99)), float(np.median(with_p99))
    print(
        f"  loop period p99 (median of 2 s windows)  without {b:.3f} ms, with {w:.3f} ms ({100 * (w / b - 1):+.1f} %)"
    )
    print(f"  loop period p99 (worst 2 s window)       without {max(base_p99):.3f} ms, with {max(with_p99):.3f} ms")
    print(f"  loop overruns                            without {base_over}/{base_ticks}, with {with_over}/{with_ticks}")
    print(f"  goal (p99 worse by <= 10 %): {'met' if w <= 1.1 * b else 'NOT met'}")


async def keep_lease(client: httpx.AsyncClient, h: dict[str, str], seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        await asyncio.sleep(1.0)
        await client.post("/api/control/renew", headers=h)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clients", type=int, default=20)
    ap.add_argument("--rate-hz", type=float, default=50.0)
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    p, url = start_server()
    try:
        asyncio.run(run(args, url))
    finally:
        p.send_signal(signal.SIGTERM)
        p.wait(30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
