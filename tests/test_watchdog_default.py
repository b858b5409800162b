"""The served loop's default watchdog (0.25 s at 1 kHz) trips on a real stall: the control process of
``wpconsole serve`` frozen with SIGSTOP for 0.6 s, then continued, reports the gap as a ``watchdog`` fault
and holds the arm stopped.
(The other server tests run with a 5 s watchdog, which a loaded CI machine cannot trip by accident.)"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
from server_support import TOKEN

REPO = Path(__file__).resolve().parents[1]


def test_the_default_watchdog_trips_on_a_stalled_process(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "WPCONSOLE_WATCHDOG_S"} | {"WPCONSOLE_TOKEN": TOKEN}
    cmd = [sys.executable, "-m", "server.cli", "serve", "--port", "0", "--no-viser", "--recordings-dir", str(tmp_path)]
    p = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    control_pid = None
    try:
        assert p.stdout is not None
        url, lines = "", []
        while "operator token" not in (line := p.stdout.readline()) and line:
            lines.append(line)
            if m := re.search(r"REST \+ WebSocket: (http://127\.0\.0\.1:\d+)/api", line):
                url = m.group(1)
        assert url, "".join(lines)
        with httpx.Client(base_url=url, timeout=10.0) as c:
            assert c.get("/api/config").status_code == 200
            t0 = c.get("/api/state").json()["tick"]
            control_pid = c.get("/api/health").json()["control"]["pid"]  # the process that runs the loop
            os.kill(control_pid, signal.SIGSTOP)
            time.sleep(0.6)
            os.kill(control_pid, signal.SIGCONT)
            deadline = time.monotonic() + 10.0
            while (s := c.get("/api/state").json())["tick"] < t0 + 10 or not s["faults"]:
                assert time.monotonic() < deadline, s
                time.sleep(0.02)
        stalls = [
            float(m.group(1))
            for f in s["faults"]
            if (m := re.fullmatch(r"loop stalled: ([\d.]+) ms between ticks", f["message"]))
        ]
        assert [f["code"] for f in s["faults"]] == ["watchdog"] and stalls and stalls[0] >= 250.0, s["faults"]
        assert s["stopped"] and not s["enabled"]
    finally:
        if control_pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(control_pid, signal.SIGCONT)  # so that it can take the SIGTERM its parent's end sends
        if p.poll() is None:
            p.kill()
            p.wait(10)
