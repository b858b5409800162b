"""The control process stops cleanly on any SIGTERM / SIGINT, however many and whenever they come, and
stops by itself when its supervisor is gone: it never outlives ``wpconsole serve`` holding the arm.

A soak run found a control process left running after ``test_recorder_kill``'s SIGKILL of the supervisor:
its main thread was deadlocked inside its own signal handler (``threading.Event.set`` re-entered while the
same thread held the event's lock). A continuous stream of signals reproduced it (one burst in four)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from serve_process import REPO, ServeProcess, alive, wait_until
from server_support import TOKEN

from server.settings import Settings


def _storm(pid: int) -> int:
    """SIGINT and SIGTERM back to back at ``pid`` until it has exited (at most 3 s); the number sent."""
    deadline = time.monotonic() + 3.0
    sent = 0
    while alive(pid) and time.monotonic() < deadline:
        try:
            os.kill(pid, signal.SIGTERM if sent % 2 else signal.SIGINT)
        except ProcessLookupError:
            break
        sent += 1
    return sent


def test_a_stream_of_signals_stops_the_control_process_cleanly(tmp_path: Path) -> None:
    """Twice: the first control process, then the one the supervisor started in its place. (The handler
    that took a lock failed about one storm in four: deadlocked, or a RecursionError and exit -15.)"""
    served = ServeProcess(tmp_path, "--watchdog-s", "5")
    try:
        health = served.health()
        assert health is not None
        pid = health["control"]["pid"]
        for _ in range(2):
            sent = _storm(pid)
            gone, waited_s = wait_until(lambda pid=pid: not alive(pid), 10.0)
            assert gone, f"the control process {pid} still runs after {sent} signals: deadlocked in its handler?"
            print(f"{sent} signals, gone {waited_s:.2f} s after the last")
            # Stopped cleanly (code 0: the arm disabled, the loop stopped, the arm closed), and replaced.
            ended, _ = wait_until(lambda pid=pid: f"(pid {pid}) ended with code 0" in "".join(served.output), 10.0)
            assert ended, "".join(served.output)
            restarted, _ = wait_until(
                lambda pid=pid: (h := served.health()) and h["control"]["alive"] and h["control"]["pid"] != pid and h,
                30.0,
            )
            assert restarted, served.health()
            pid = restarted["control"]["pid"]
    finally:
        served.kill()


def test_a_stream_of_signals_stops_wpconsole_serve_cleanly(tmp_path: Path) -> None:
    """The supervisor's own handler takes no lock either: it shuts down in order (console, control process,
    recordings) and exits 0."""
    served = ServeProcess(tmp_path, "--watchdog-s", "5")
    sent = _storm(served.p.pid)
    rc, out = served.finish(30.0)  # also: nothing of it is left running
    assert rc == 0 and "arm disabled, recordings finalised, bye" in out, (sent, out)


def test_a_control_process_whose_supervisor_is_gone_stops_by_itself(tmp_path: Path) -> None:
    """Started with the pid of a supervisor that is not its parent (as if it had died before the
    parent-death signal was armed): the process sees it and stops, instead of holding the arm for nobody."""
    settings = Settings(backend="sim", recordings_dir=tmp_path, foxglove=False, viser=False)
    env = dict(os.environ, WPCONSOLE_CHILD_SETTINGS=settings.model_dump_json(exclude={"token"}), WPCONSOLE_TOKEN=TOKEN)
    not_ours = os.getppid()  # alive, and not the parent of the process started here
    cmd = [sys.executable, "-m", "server.control", f"wpgone{os.getpid()}", "--supervisor-pid", str(not_ours)]
    p = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out, _ = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 0, out
    assert f"the supervisor (pid {not_ours}) is gone: stopping" in out, out
