"""The served loop's default watchdog (0.25 s at 1 kHz) trips on a real stall: the control process of
``wpconsole serve`` frozen with SIGSTOP for 0.6 s, then continued, reports the gap as a ``watchdog`` fault
and holds the arm stopped.
(The other server tests run with a 5 s watchdog, which a loaded CI machine cannot trip by accident.)"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import time
from pathlib import Path

from serve_process import ServeProcess, fault_codes, wait_until


def test_the_default_watchdog_trips_on_a_stalled_process(tmp_path: Path) -> None:
    served = ServeProcess(tmp_path)  # no --watchdog-s: the default
    control_pid = None
    try:
        c = served.client
        t0 = c.get("/api/state").json()["tick"]
        control_pid = c.get("/api/health").json()["control"]["pid"]  # the process that runs the loop
        os.kill(control_pid, signal.SIGSTOP)
        time.sleep(0.6)  # the stall itself, not a wait for an event
        os.kill(control_pid, signal.SIGCONT)
        # While it is frozen the console reports ``control_lost`` (its view, with the last tick it got); the
        # control process's own state after the stall carries the watchdog fault.
        s, _ = wait_until(
            lambda: (s := c.get("/api/state").json())["tick"] >= t0 + 10 and "watchdog" in fault_codes(s) and s, 10.0
        )
        assert s, f"no watchdog fault after the stall: {c.get('/api/state').json()['faults']}"
        stalls = [
            float(m.group(1))
            for f in s["faults"]
            if (m := re.fullmatch(r"loop stalled: ([\d.]+) ms between ticks", f["message"]))
        ]
        assert fault_codes(s) == ["watchdog"] and stalls and stalls[0] >= 250.0, s["faults"]
        assert s["stopped"] and not s["enabled"]
    finally:
        if control_pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(control_pid, signal.SIGCONT)  # so that it can take the SIGTERM its parent's end sends
        served.kill()
