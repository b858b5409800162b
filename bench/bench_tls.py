"""TLS against plain HTTP on the same machine in the same run (issue 22 bench): two ``wpconsole serve`` processes on
loopback, one plain, one ``--tls-self-signed``, both with the operator page.

- REST round trip: ``GET /api/state`` on one kept-alive connection (median and p95 [ms]), and with a new connection
  per request (the TLS handshake's cost).
- The WebSocket stream: ``--clients`` clients of ``/api/ws`` at ``--rate-hz`` for ``--seconds``: the console
  process's CPU time per second [ms/s] (``/proc/<pid>/stat``, its own threads only) and the samples delivered.
- The page: ``--pages`` Chromium pages per server (plain: viser's own port; TLS: ``https://`` on the console's port,
  the socket through the relay, ``server.console.relay``; Chromium trusts the key by its SPKI hash): the frames
  per second each page's socket receives, and the console's CPU per page [ms/s] beyond the console's without
  pages (measured before they open).

``--caddy``: also the plain console behind Debian's Caddy (TLS there, the same certificate; the reverse-proxy
alternative to the relay), its CPU figures the console's and Caddy's together. Prints every figure for each and
the ratios against plain. Wall-clock figures are medians over ``--repeat`` runs.

    .venv/bin/python bench/bench_tls.py [--clients 10] [--pages 2] [--rate-hz 50] [--seconds 10] [--repeat 3]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import re
import shutil
import socket
import ssl
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import httpx
import websockets

TOKEN = "bench-token-0123456789abcdef"
REPO = Path(__file__).resolve().parents[1]
TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


@dataclass
class Server:
    p: subprocess.Popen[str]
    base: str
    ws_base: str
    page_http: str
    ctx: ssl.SSLContext | None
    console_pid: int
    spki: str | None
    banner: str = ""
    #: Other processes whose CPU counts with the console's (a reverse proxy in front of it).
    extra_pids: tuple[int, ...] = ()
    pages: tuple[list[object], list[int]] = ([], [])


def start(tmp: Path, tls: bool) -> Server:
    env = {**os.environ, "WPCONSOLE_TOKEN": TOKEN}
    cmd = [sys.executable, "-m", "server.cli", "serve", "--port", "0", "--viser-port", "0", "--foxglove-port", "0"]
    cmd += ["--recordings-dir", str(tmp), "--no-rt", *(["--tls-self-signed"] if tls else [])]
    p = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert p.stdout is not None
    out = ""
    for line in p.stdout:
        out += line
        if "operator token" in line:
            break
    threading.Thread(target=lambda: [None for _ in p.stdout], daemon=True).start()  # type: ignore[union-attr]
    m = re.search(r"REST \+ WebSocket: (https?://[\d.]+:\d+)/api", out)
    if not m:
        raise SystemExit(f"server did not start:\n{out}")
    ca = re.search(r"CA \(self-signed\): (\S+)", out)
    ctx = ssl.create_default_context(cafile=ca.group(1)) if ca else None
    base = m.group(1)
    page = re.search(r"operator page: +(https?://[\d.]+:\d+)/?", out)
    spki = re.search(r"SPKI SHA-256 \(base64\): (\S+)", out)
    assert page is not None, out
    health = httpx.get(f"{base}/api/health", verify=ctx or True).json()
    return Server(
        p,
        base,
        base.replace("http", "ws"),
        page.group(1) + "/",
        ctx,
        health["console_pid"],
        spki and spki.group(1),
        out,
    )


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) * TICK_S  # utime, stime (all its threads)


def server_cpu(s: Server) -> float:
    return sum(cpu_s(pid) for pid in (s.console_pid, *s.extra_pids))


CADDYFILE = """{{
    admin off
    auto_https off
}}
https://127.0.0.1:{port} {{
    tls {cert} {key}
    handle /api/* {{
        reverse_proxy {api}
    }}
    handle {{
        reverse_proxy {page}
    }}
}}
"""


def start_caddy(tmp: Path, plain: Server, tls: Server) -> tuple[subprocess.Popen[str], Server]:
    """Caddy in front of the plain console (its API and viser's own port) with the TLS console's certificate: the
    reverse-proxy alternative to the relay, on one HTTPS origin too."""
    cert = re.search(r"TLS: +certificate (\S+) for", tls.banner)
    assert cert is not None, tls.banner
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    conf = tmp / "Caddyfile"
    key = Path(cert.group(1)).with_suffix(".key")
    api, page = plain.base.split("//")[1], plain.page_http.split("//")[1].rstrip("/")
    conf.write_text(CADDYFILE.format(port=port, cert=cert.group(1), key=key, api=api, page=page))
    cmd = [shutil.which("caddy") or "caddy", "run", "--config", str(conf), "--adapter", "caddyfile"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True)
    base = f"https://127.0.0.1:{port}"
    for _ in range(100):
        try:
            httpx.get(f"{base}/api/health", verify=tls.ctx or True)
            break
        except httpx.HTTPError:
            time.sleep(0.1)
    proxied = Server(p, base, base.replace("https", "wss"), base + "/", tls.ctx, plain.console_pid, tls.spki)
    proxied.extra_pids = (p.pid,)
    return p, proxied


def rest_round_trips(s: Server, n: int, fresh: bool) -> list[float]:
    """``n`` timed ``GET /api/state`` [ms]: on one kept-alive connection, or (``fresh``) a new one each."""
    limits = httpx.Limits(max_keepalive_connections=0) if fresh else httpx.Limits()
    headers = {"Authorization": f"Bearer {TOKEN}"}
    out = []
    with httpx.Client(base_url=s.base, verify=s.ctx or False, headers=headers, limits=limits) as c:
        for _ in range(n):
            t0 = time.perf_counter()
            c.get("/api/state").raise_for_status()
            out.append((time.perf_counter() - t0) * 1000.0)
    return out


async def _stream(s: Server, url: str, seconds: float) -> tuple[int, int]:
    headers = {"Authorization": f"Bearer {TOKEN}"}
    n = size = 0
    async with websockets.connect(url, ssl=s.ctx, max_size=None, compression=None, additional_headers=headers) as ws:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                msg = await asyncio.wait_for(ws.recv(), left)
            except TimeoutError:
                break
            n += 1
            size += len(msg)
    return n, size


def stream_cpu(s: Server, url: str, clients: int, seconds: float) -> tuple[float, float, float]:
    """(console CPU [ms per s], messages per s per client, bytes per s per client)."""

    async def run() -> list[tuple[int, int]]:
        return await asyncio.gather(*(_stream(s, url, seconds) for _ in range(clients)))

    c0, t0 = server_cpu(s), time.monotonic()
    got = asyncio.run(run())
    dt = time.monotonic() - t0
    cpu_ms = (server_cpu(s) - c0) / dt * 1000.0
    return cpu_ms, sum(g[0] for g in got) / clients / seconds, sum(g[1] for g in got) / clients / seconds


def idle_cpu(s: Server, seconds: float) -> float:
    c0, t0 = server_cpu(s), time.monotonic()
    time.sleep(seconds)
    return (server_cpu(s) - c0) / (time.monotonic() - t0) * 1000.0


def page_figures(s: Server, pages: list[object], counts: list[int], seconds: float) -> tuple[float, float]:
    """(console CPU [ms/s], WebSocket frames per second per page) while ``pages`` (open, connected) run."""
    pages[0].wait_for_timeout(500)  # type: ignore[attr-defined]  # the frames so far counted
    n0, c0, t0 = sum(counts), server_cpu(s), time.monotonic()
    pages[0].wait_for_timeout(seconds * 1000.0)  # type: ignore[attr-defined]  # Playwright delivers events meanwhile
    dt = time.monotonic() - t0
    return (server_cpu(s) - c0) / dt * 1000.0, (sum(counts) - n0) / dt / max(1, len(counts))


def open_pages(browser: object, s: Server, n: int) -> tuple[list[object], list[int]]:
    """``n`` Chromium pages on the console's page, connected; per page a count of the frames its socket received."""
    counts = [0] * n
    pages = []
    for i in range(n):
        pg = browser.new_page(viewport={"width": 1024, "height": 760})  # type: ignore[attr-defined]

        def on_socket(ws: object, i: int = i) -> None:
            ws.on("framereceived", lambda _payload: counts.__setitem__(i, counts[i] + 1))  # type: ignore[attr-defined]

        pg.on("websocket", on_socket)
        pg.goto(s.page_http, timeout=180_000)
        pg.wait_for_function("() => document.body.innerText.includes('Control lock')", timeout=180_000)
        pages.append(pg)
    return pages, counts


def measure(s: Server, args: argparse.Namespace) -> dict[str, float]:
    """The figures without pages: REST round trips, the console's idle CPU, the WebSocket stream's CPU."""
    kept = rest_round_trips(s, 200, fresh=False)
    fresh = rest_round_trips(s, 40, fresh=True)
    idle = idle_cpu(s, args.seconds / 2)
    ws_cpu, ws_rate, _ = stream_cpu(s, f"{s.ws_base}/api/ws?rate_hz={args.rate_hz:g}", args.clients, args.seconds)
    return {
        "rest kept-alive median [ms]": statistics.median(kept),
        "rest kept-alive p95 [ms]": sorted(kept)[int(0.95 * len(kept))],
        "rest new connection median [ms]": statistics.median(fresh),
        "console idle CPU [ms/s]": idle,
        f"ws x{args.clients} console CPU above idle [ms/s]": ws_cpu - idle,
        "ws samples/s per client": ws_rate,
    }


def measure_pages(s: Server, args: argparse.Namespace, idle: float) -> dict[str, float]:
    page_cpu, page_rate = page_figures(s, *s.pages, args.seconds)  # type: ignore[misc]
    return {
        f"page x{args.pages} console CPU above idle per page [ms/s]": (page_cpu - idle) / args.pages,
        "page frames/s per page (Chromium)": page_rate,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--clients", type=int, default=10)
    ap.add_argument("--pages", type=int, default=2)
    ap.add_argument("--rate-hz", type=float, default=50.0)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--caddy", action="store_true", help="also Caddy (Debian's) in front of the plain console")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_tls_"))
    servers = {"plain": start(tmp / "plain", tls=False), "tls": start(tmp / "tls", tls=True)}
    caddy = None
    if args.caddy:
        caddy, servers["caddy"] = start_caddy(tmp, servers["plain"], servers["tls"])
    runs: dict[str, list[dict[str, float]]] = {k: [] for k in servers}
    from playwright.sync_api import sync_playwright

    chromium = ["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]
    pw = None
    try:
        time.sleep(3.0)  # both loops ticking
        for _ in range(args.repeat):
            for name, s in servers.items():  # interleaved: the machine's load falls on both alike
                runs[name].append(measure(s, args))
        pw = sync_playwright().start()  # its event loop in this thread: after the asyncio phases
        for s in servers.values():
            trust = [f"--ignore-certificate-errors-spki-list={s.spki}"] if s.spki else []
            browser = pw.chromium.launch(executable_path=shutil.which("chromium"), headless=True, args=chromium + trust)
            s.pages = open_pages(browser, s, args.pages)
        time.sleep(5.0)  # the pages built
        for i in range(args.repeat):
            for name, s in servers.items():
                runs[name][i] |= measure_pages(s, args, runs[name][i]["console idle CPU [ms/s]"])
    finally:
        if pw is not None:
            pw.stop()
        if caddy is not None:
            caddy.terminate()
            caddy.wait(10)
        for name in ("plain", "tls"):
            servers[name].p.terminate()
            servers[name].p.wait(30)
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"load average {os.getloadavg()[0]:.1f}; medians of {args.repeat} interleaved runs")
    if caddy is not None:
        print("caddy: the plain console behind Caddy (TLS at Caddy); its CPU counts the console's and Caddy's")
    names = list(servers)
    head = "".join(f"{n:>9s}" for n in names) + "".join(f"{n + '/plain':>13s}" for n in names[1:])
    print(f"{'figure':58s} {head}")
    for key in runs["plain"][0]:
        med = {n: statistics.median(r[key] for r in runs[n]) for n in names}
        ratios = "".join(f"{med[n] / med['plain']:13.2f}" if med["plain"] > 0 else f"{'-':>13s}" for n in names[1:])
        print(f"{key:58s} {''.join(f'{med[n]:9.2f}' for n in names)}{ratios}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
