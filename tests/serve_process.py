"""Test support: ``wpconsole serve`` as a real subprocess (supervisor, control process, console process)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import httpx
from server_support import OVERRUN_FAULT_AFTER, TOKEN, wait_until

REPO = Path(__file__).resolve().parents[1]


class ServeProcess:
    """``wpconsole serve`` on free ports; ``output`` collects what it prints (read by a thread). Settings come
    from ``args`` alone: ``WPCONSOLE_*`` variables of the calling shell are not passed (the token is set).

    ``console_timeout_s`` (default 5 s): the control process's ``console_lost`` timeout. The real default,
    0.5 s, was tripped by a console starved for CPU on a loaded 2-core machine (load 8) in the middle of a test
    about something else; the tests of a lost console pass None to keep it (and prove it trips).
    ``lease_timeout_s`` (default 60 s): the control lock's lease. The real default, 5 s without a request, ran
    out in a soak run (load 5) between a test's ``acquire`` and its third request; None keeps it.

    ``realtime`` (default False): the loop under SCHED_FIFO, the real default; the tests pass ``--no-rt``
    (tests/conftest.py says why) but the one that proves the default. Under normal scheduling a starved loop
    overruns: its overrun limit is ``OVERRUN_FAULT_AFTER``, as in the in-process test servers.

    ``kill()`` and ``finish()`` print the last lines it printed (pytest shows them when the test fails)."""

    def __init__(
        self,
        tmp: Path,
        *args: str,
        viser: bool = False,
        console_timeout_s: float | None = 5.0,
        lease_timeout_s: float | None = 60.0,
        realtime: bool = False,
    ) -> None:
        env = {k: v for k, v in os.environ.items() if not k.startswith("WPCONSOLE_")} | {"WPCONSOLE_TOKEN": TOKEN}
        if console_timeout_s is not None:
            env["WPCONSOLE_CONSOLE_TIMEOUT_S"] = f"{console_timeout_s:g}"
        if lease_timeout_s is not None:
            env["WPCONSOLE_LEASE_TIMEOUT_S"] = f"{lease_timeout_s:g}"
        if not realtime:
            env["WPCONSOLE_OVERRUN_FAULT_AFTER"] = str(OVERRUN_FAULT_AFTER)
        cmd = [sys.executable, "-m", "server.cli", "serve", "--port", "0", "--recordings-dir", str(tmp), *args]
        cmd += ["--viser-port", "0"] if viser else ["--no-viser"]
        cmd += [] if realtime else ["--no-rt"]
        cmd[4:4] = ["--foxglove-port", "0"]  # never 8765 in a test (an explicit --foxglove-port in args wins)
        self.p = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.output: list[str] = []
        self._announced = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._announced.wait(90.0)
        out = "".join(self.output)
        m = re.search(r"REST \+ WebSocket: (http://127\.0\.0\.1:\d+)/api", out)
        assert m and "operator token" in out, out
        self.url = m.group(1)
        self.client = httpx.Client(base_url=self.url, timeout=10.0)

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            self.output.append(line)
            if "operator token" in line:
                self._announced.set()
        self._announced.set()

    def h(self, lease: str | None = None) -> dict[str, str]:
        h = {"Authorization": f"Bearer {TOKEN}"}
        if lease:
            h["X-Control-Lease"] = lease
        return h

    def acquire(self, owner: str = "t") -> str:
        r = self.client.post("/api/control/acquire", json={"owner": owner, "force": True}, headers=self.h())
        assert r.status_code == 200, r.text
        lease: str = r.json()["lease"]
        return lease

    def start_recording(self, lease: str | None = None, name: str = "sig") -> str:
        lease = lease or self.acquire()
        assert self.client.post("/api/enable", headers=self.h(lease)).json()["enabled"]
        r = self.client.post("/api/recordings", json={"name": name}, headers=self.h(lease))
        assert r.status_code == 200, r.text
        rec_id: str = r.json()["id"]
        return rec_id

    def health(self) -> dict | None:  # type: ignore[type-arg]
        try:
            r = self.client.get("/api/health", timeout=1.0)
        except httpx.HTTPError:
            return None
        return r.json() if r.status_code == 200 else None  # type: ignore[no-any-return]

    def finish(self, timeout: float = 30.0) -> tuple[int, str]:
        self.client.close()
        self.p.wait(timeout)
        self._reader.join(5.0)
        self._print_tail()
        self.assert_nothing_left()
        return self.p.returncode, "".join(self.output)

    def kill(self) -> None:
        """SIGKILL the supervisor; its control and console processes must end by themselves (the kernel's
        parent-death signal), and any left behind fail the test."""
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(10)
        self._print_tail()
        self.assert_nothing_left()

    def _print_tail(self, lines: int = 40) -> None:
        print(f"--- the last {lines} lines of wpconsole serve (pid {self.p.pid}) ---")
        print("".join(self.output[-lines:]), end="")

    def assert_nothing_left(self, timeout_s: float = 10.0) -> None:
        """No process started for this supervisor outlives it (a control process holding the arm for nobody)."""
        left, _ = wait_until(lambda: not children_of(self.p.pid), timeout_s)
        if not left:
            pids = children_of(self.p.pid)
            for pid in pids:
                os.kill(pid, signal.SIGKILL)
            raise AssertionError(f"processes left behind by wpconsole serve (pid {self.p.pid}): {pids}")


def fault_codes(state: dict) -> list[str]:  # type: ignore[type-arg]
    """The codes of the faults in a ``GET /api/state`` answer, in order."""
    return [f["code"] for f in state["faults"]]


def alive(pid: int) -> bool:
    """``pid`` runs (a zombie its parent has not reaped yet has exited: not alive)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"  # the state follows the name in parentheses


def children_of(supervisor_pid: int) -> list[int]:
    """Live processes started for the supervisor ``supervisor_pid``: their arguments hold ``wp<pid>``."""
    tag = f"wp{supervisor_pid}".encode()
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            argv = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if tag in argv and alive(int(d.name)):
            out.append(int(d.name))
    return out
