"""Benchmark: the served loop as a user runs it (issue 20's scenario), with the defaults unless told otherwise.

Starts ``wpconsole serve`` (simulated arm; extra arguments after ``--`` go to it, e.g. ``-- --force-source current``
or ``-- --rate-hz 2000``) on free ports, takes control, enables follow and pushes the hand 10 N for 0.8 s every 1.4 s
(turning through +-x, +-y, +-z) through ``PUT /api/sim/external_force`` for ``--seconds``; with ``--pages N`` that
many headless Chromium pages watch the operator page meanwhile. Records ``--record-s`` seconds from the middle of the
run and reads its ``/timing`` back. Prints the overrun fraction (``/api/state`` ``loop.overruns``), every fault the
loop latched (each is reset and the run goes on), the recording's ``compute_s`` median and p99, and the last
``budget_used``. Usage: ``.venv/bin/python bench/bench_served.py [--seconds 60] [--pages 0] [-- serve args]``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from server.formats.recording import read_messages

TOKEN = "bench-served-token"
PUSHES_N = ((10.0, 0.0, 0.0), (0.0, 10.0, 0.0), (0.0, 0.0, 10.0), (-10.0, 0.0, 0.0), (0.0, -10.0, 0.0), (0, 0, -10.0))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def served(extra: list[str], recordings: Path) -> Iterator[tuple[str, str]]:
    """``wpconsole serve`` with ``extra`` arguments; yields the API's and the page's URLs; stopped on exit."""
    port, vport, fport = _free_port(), _free_port(), _free_port()
    cmd = [str(Path(sys.executable).with_name("wpconsole")), "serve", "--port", str(port), "--viser-port", str(vport),
           "--foxglove-port", str(fport), *extra]  # fmt: skip
    env = dict(os.environ, WPCONSOLE_TOKEN=TOKEN, WPCONSOLE_RECORDINGS_DIR=str(recordings))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(base + "/api/state", timeout=2).status_code == 200:
                    break
            time.sleep(0.3)
        else:
            raise SystemExit("wpconsole serve did not answer in 60 s")
        yield base, f"http://127.0.0.1:{vport}"
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)


@contextlib.contextmanager
def pages(url: str, n: int) -> Iterator[None]:
    """``n`` headless Chromium pages on ``url`` (Debian's chromium through Playwright), closed on exit."""
    if n == 0:
        yield
        return
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        flags = ["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]
        browser = pw.chromium.launch(executable_path=shutil.which("chromium"), args=flags)
        for _ in range(n):
            browser.new_page(viewport={"width": 1400, "height": 850}).goto(url)
        try:
            yield
        finally:
            browser.close()


def scenario(base: str, seconds: float, record_s: float, out: Path) -> dict[str, Any]:
    """The pushes for ``seconds``; a recording of ``record_s`` in the middle; the figures."""
    c = httpx.Client(base_url=base, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=10)
    lease = c.post("/api/control/acquire", json={"owner": "bench-served"}).raise_for_status().json()["lease"]
    c.headers["X-Control-Lease"] = lease
    c.put("/api/mode", json={"mode": "follow"}).raise_for_status()
    c.post("/api/enable").raise_for_status()
    time.sleep(1.0)
    first = c.get("/api/state").json()["loop"]
    faults: dict[str, int] = {}
    rec_id, rec_at, k, t0 = None, (seconds - record_s) / 2, 0, time.monotonic()
    while (now := time.monotonic() - t0) < seconds:
        c.put("/api/sim/external_force", json={"force_n": list(PUSHES_N[k % 6]), "duration_s": 0.8})
        k += 1
        until = time.monotonic() + 1.4
        while time.monotonic() < until:
            state = c.get("/api/state").json()
            for f in state["faults"]:
                faults[f["code"]] = faults.get(f["code"], 0) + 1
            if state["faults"]:
                c.post("/api/reset")
                c.put("/api/mode", json={"mode": "follow"})
                c.post("/api/enable")
            now = time.monotonic() - t0
            if rec_id is None and now >= rec_at:
                rec_id = c.post("/api/recordings", json={"name": "bench-served"}).raise_for_status().json()["id"]
            elif rec_id is not None and not out.exists() and now >= rec_at + record_s:
                c.post(f"/api/recordings/{rec_id}/stop").raise_for_status()
                out.write_bytes(c.get(f"/api/recordings/{rec_id}.mcap").raise_for_status().content)
            time.sleep(0.2)
    last = c.get("/api/state").json()["loop"]
    ticks = max(last["ticks"] - first["ticks"], 1)
    compute_us = np.array([m["compute_s"] for _, m in read_messages(out, "/timing")]) * 1e6 if out.exists() else None
    return {"ticks": ticks, "overruns": last["overruns"] - first["overruns"], "faults": faults,
            "budget_used": last["budget_used"], "compute_us": compute_us}  # fmt: skip


def main() -> None:
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1 :] if "--" in argv else []
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--record-s", type=float, default=20.0)
    p.add_argument("--pages", type=int, default=0)
    args = p.parse_args(argv[: argv.index("--")] if "--" in argv else argv)
    tmp = Path(tempfile.mkdtemp(prefix="bench-served-"))
    try:
        with served(extra, tmp) as (base, page_url), pages(page_url, args.pages):
            r = scenario(base, args.seconds, min(args.record_s, args.seconds / 2), tmp / "timing.mcap")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    cu = r["compute_us"]
    timing = "no recording" if cu is None else (f"/timing compute_s median {np.median(cu):.0f} us, p99 "
                                                f"{np.percentile(cu, 99):.0f} us over {len(cu)} ticks")  # fmt: skip
    faults = ", ".join(f"{k} x{v}" for k, v in sorted(r["faults"].items())) or "none"
    print(
        f"served {args.seconds:.0f} s ({' '.join(extra) or 'defaults'}, {args.pages} pages, load "
        f"{os.getloadavg()[0]:.1f}): {r['overruns']} of {r['ticks']} ticks overran ({r['overruns'] / r['ticks']:.3%}); "
        f"faults seen: {faults}; {timing}; budget_used {r['budget_used']:.2f}"
    )


if __name__ == "__main__":
    main()
