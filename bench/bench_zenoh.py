"""Foxglove live and Zenoh (issue 13): what their subscribers cost the console and the loop.

1. ``wpconsole serve --zenoh --zenoh-listen tcp/127.0.0.1:P``: the console process's CPU (utime + stime from
   /proc) per state publication with 1, 10 and 50 subscriber processes (``tests/zenoh_subscriber.py``)
   connected straight to the console, and with them connected to a Zenoh router process in between
   (``--router``: the console's one session then sends each sample once, the router fans out). Printed as
   CPU per publication and its ratio to the 1-subscriber phase of the same run.
2. The loop's period p99 (every tick, read from the state stream as in ``bench_processes.py``) alone, with a
   Foxglove client subscribed to every channel, and alone again; the ratio to the first phase (goal <= 1.10-1.15).

    .venv/bin/python bench/bench_zenoh.py [--seconds 8] [--subscribers 1,10,50] [--no-router]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from bench_processes import TOKEN, TickReader, banner_url, keep_lease, start_serve
from foxglove_client import receive

REPO = Path(__file__).resolve().parents[1]
SUBSCRIBER = str(REPO / "tests" / "zenoh_subscriber.py")
PREFIX = "wpconsole/workpartner"
TICKS_S = os.sysconf("SC_CLK_TCK")

ROUTER = """
import sys, zenoh
cfg = zenoh.Config()
cfg.insert_json5("mode", '"router"')
cfg.insert_json5("listen/endpoints", '["%s"]')
cfg.insert_json5("scouting/multicast/enabled", "false")
s = zenoh.open(cfg)
print("ready", flush=True)
sys.stdin.read()
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cpu_s(pid: int) -> float:
    """utime + stime of ``pid`` (all its threads) [s]."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS_S


def spawn(args: list[str]) -> subprocess.Popen[str]:
    p = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    assert p.stdout is not None and p.stdout.readline().strip() == "ready", "subscriber did not start"
    return p


def subscriber_phase(url: str, console_pid: int, endpoint: str, n: int, seconds: float) -> tuple[float, int, float]:
    """(console CPU [s], publications inside the CPU window (seen by the first subscriber, by their loop time),
    the fewest of them any subscriber got / the first's)."""
    subs = [spawn([sys.executable, SUBSCRIBER, endpoint, PREFIX, "0"]) for _ in range(n)]
    time.sleep(1.0)  # every session connected and declared
    t0, c0 = httpx.get(f"{url}/api/state").json()["t_s"], cpu_s(console_pid)
    time.sleep(seconds)
    t1, c1 = httpx.get(f"{url}/api/state").json()["t_s"], cpu_s(console_pid)
    counts = []
    for p in subs:
        out, _ = p.communicate("", timeout=60)
        states = json.loads(out.strip().splitlines()[-1])["states"]
        counts.append(sum(1 for t, *_ in states if t0 <= t <= t1))
    return c1 - c0, counts[0], min(counts) / max(1, counts[0])


def zenoh_bench(seconds: float, counts: list[int], router: bool) -> None:
    port = free_port()
    listen = f"tcp/127.0.0.1:{port}"
    with tempfile.TemporaryDirectory() as rec:
        router_proc = None
        if router:
            rport = free_port()
            endpoint = f"tcp/127.0.0.1:{rport}"
            router_proc = spawn([sys.executable, "-c", ROUTER % endpoint])
            p, url, _ = start_serve(rec, "--zenoh", "--zenoh-connect", endpoint)
        else:
            endpoint = listen
            p, url, _ = start_serve(rec, "--zenoh", "--zenoh-listen", listen)
        try:
            console_pid = httpx.get(f"{url}/api/health").json()["console_pid"]
            where = "through a router process" if router else "connected to the console"
            print(f"\nZenoh state at 50 Hz, subscribers {where} (console pid {console_pid}), {seconds:g} s each:")
            c0 = cpu_s(console_pid)
            time.sleep(seconds)
            idle = (cpu_s(console_pid) - c0) / seconds
            print(f"  no subscriber: console CPU {100 * idle:.1f} %")
            base = None
            for n in counts:
                cpu, pubs, least = subscriber_phase(url, console_pid, endpoint, n, seconds)
                per_pub_us = 1e6 * cpu / max(1, pubs)
                above_us = 1e6 * (cpu - idle * seconds) / max(1, pubs)
                base = base or per_pub_us
                print(
                    f"  {n:3d} subscribers: console CPU {100 * cpu / seconds:5.1f} %, {per_pub_us:6.0f} us per "
                    f"publication (x{per_pub_us / base:.2f} vs 1; above idle {above_us:5.0f} us), "
                    f"each subscriber got >= {100 * least:.0f} % of them"
                )
        finally:
            p.terminate()
            p.wait(30)
            if router_proc is not None:
                router_proc.communicate("", timeout=10)


def foxglove_bench(seconds: float) -> None:
    with tempfile.TemporaryDirectory() as rec:
        p, url, banner = start_serve(rec, "--watchdog-s", "5")
        fox = banner_url(banner, "Foxglove")
        try:
            h = {"Authorization": f"Bearer {TOKEN}"}
            client = httpx.Client(base_url=url, timeout=10.0)
            r = client.post("/api/control/acquire", json={"owner": "bench", "force": True}, headers=h)
            lease = r.json()["lease"]
            h = {**h, "X-Control-Lease": lease}
            client.post("/api/enable", headers=h)
            stop = threading.Event()
            threading.Thread(target=keep_lease, args=(client, h, stop), daemon=True).start()
            reader = TickReader(f"wp{p.pid}")
            time.sleep(1.0)
            rate = 1000.0
            print(f"\nthe loop (1 kHz, enabled) with a Foxglove client ({fox}), {seconds:g} s per phase:")
            base = None
            for phase in ("alone", "Foxglove client", "alone again"):
                start = reader.mark()
                if phase == "Foxglove client":
                    got = receive(fox, ("/state", "/tf", "/hand_force", "/robot_description", "/events"), seconds)
                    extra = f", client got /state x{len(got.messages['/state'])}, /tf x{len(got.messages['/tf'])}"
                else:
                    time.sleep(seconds)
                    extra = ""
                f = reader.figures(start, rate)
                base = base or f["p99_ms"]
                print(
                    f"  {phase:16s}: period p99 {f['p99_ms']:.3f} ms (x{f['p99_ms'] / base:.3f}), "
                    f"> 1.5 ms {f['late_pct']:.2f} %, max {f['max_ms']:.1f} ms{extra}"
                )
            stop.set()
        finally:
            p.terminate()
            p.wait(30)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--subscribers", default="1,10,50")
    ap.add_argument("--no-router", action="store_true", help="skip the phases through a router process")
    args = ap.parse_args()
    counts = [int(x) for x in args.subscribers.split(",")]
    print(f"machine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}")
    foxglove_bench(args.seconds)
    zenoh_bench(args.seconds, counts, router=False)
    if not args.no_router:
        zenoh_bench(args.seconds, counts, router=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
