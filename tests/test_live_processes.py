"""Foxglove live and Zenoh through the real ``wpconsole serve`` (supervisor, control process, console process):
a Foxglove protocol client gets /state at >= 45 Hz of loop time, a Zenoh subscriber in another process
gets the state at the configured rate +-10 % (as it receives them), the config queryable, the
liveliness token and the events, and both again from the standby console promoted after a kill; bad values
exit 2, a port in use exits 1, both with a message."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from foxglove_client import rate_from_t_s, receive
from serve_process import REPO, ServeProcess, wait_until

SUBSCRIBER = str(REPO / "tests" / "zenoh_subscriber.py")
ZENOH_RATE_HZ = 25.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_foxglove_and_zenoh_across_the_processes(tmp_path: Path) -> None:
    zport = _free_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    served = ServeProcess(
        tmp_path, "--watchdog-s", "5", "--zenoh", "--zenoh-listen", endpoint, "--zenoh-rate-hz", f"{ZENOH_RATE_HZ:g}"
    )
    sub = None
    try:
        out = "".join(served.output)
        m = re.search(r"Foxglove: +(ws://127\.0\.0\.1:(\d+))", out)
        assert m and int(m.group(2)) != 8765, out
        assert f"Zenoh:            wpconsole/workpartner/state, listen {endpoint}" in out, out
        sub = subprocess.Popen(
            [sys.executable, SUBSCRIBER, endpoint, "wpconsole/workpartner", "4"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        assert sub.stdout is not None
        assert sub.stdout.readline().strip() == "ready"
        served.acquire(owner="zen")  # an event while the subscriber listens
        got = receive(m.group(1), ("/state", "/tf"), duration_s=2.5)
        rate = rate_from_t_s(got.messages["/state"])
        print(f"/state over Foxglove across the processes: {rate:.1f} Hz of loop time")
        assert rate >= 45.0
        assert len(got.messages["/tf"]) >= 0.9 * len(got.messages["/state"])
        result = json.loads(sub.communicate(timeout=30)[0].strip().splitlines()[-1])
        # the console dies: the promoted standby serves Foxglove and Zenoh on the same port and endpoint
        pid = served.health()["console_pid"]  # type: ignore[index]
        os.kill(pid, signal.SIGKILL)
        _, waited = wait_until(lambda: (h := served.health()) is not None and h["console_pid"] != pid, 30.0)
        print(f"console promoted after {waited:.2f} s")
        after = receive(m.group(1), ("/state",), duration_s=1.0)
        assert rate_from_t_s(after.messages["/state"]) >= 45.0
        cmd = [sys.executable, SUBSCRIBER, endpoint, "wpconsole/workpartner", "1"]
        again = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
        assert len(json.loads(again.stdout.strip().splitlines()[-1])["states"]) >= 0.9 * ZENOH_RATE_HZ
    finally:
        if sub is not None and sub.poll() is None:
            sub.kill()
        served.kill()
    arrived_s = [a for _, _, a in result["states"]]
    ticks = [k for _, k, _ in result["states"]]
    # The feed wakes on the wall clock: its rate is the subscriber's clock's (in loop time it reads higher when a
    # loop without SCHED_FIFO lags real time on a loaded machine: 28 Hz in a soak run).
    zrate = (len(arrived_s) - 1) / (arrived_s[-1] - arrived_s[0])
    print(f"Zenoh state in another process: {len(ticks)} samples, {zrate:.1f} Hz as received (configured 25)")
    assert zrate == pytest.approx(ZENOH_RATE_HZ, rel=0.10)
    assert ticks == sorted(set(ticks))  # each snapshot once, in order
    assert result["config"][0]["arm"] == "workpartner" and result["config"][0]["backend"] == "sim"
    assert result["alive"] == ["wpconsole/workpartner/alive"]
    assert any(e["event"] in ("lock_acquired", "lock_forced") and e["owner"] == "zen" for e in result["events"])


def _serve(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "server.cli", "serve", "--port", "0", "--no-viser", *args]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=timeout_s)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--zenoh", "--zenoh-rate-hz", "500"), "zenoh_rate_hz: Input should be less than or equal to 200"),
        (("--zenoh", "--zenoh-listen", "127.0.0.1:7447"), "zenoh_listen: String should match pattern"),
        (("--zenoh-connect", "tcp/127.0.0.1:7447"), "zenoh_listen / zenoh_connect need zenoh on (--zenoh)"),
        (("--foxglove-rate-hz", "0"), "foxglove_rate_hz: Input should be greater than or equal to 1"),
    ],
)
def test_bad_live_values_exit_2_with_a_message(args: tuple[str, ...], message: str) -> None:
    r = _serve(*args)
    assert r.returncode == 2 and message in r.stderr, (r.returncode, r.stderr)


def test_a_live_port_in_use_exits_1_naming_it(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = _serve("--recordings-dir", str(tmp_path), "--foxglove-port", str(port))
        assert r.returncode == 1, r.stdout + r.stderr
        assert f"the Foxglove port 127.0.0.1:{port} is not free" in r.stderr, r.stderr
        r = _serve("--recordings-dir", str(tmp_path), "--zenoh", "--zenoh-listen", f"tcp/127.0.0.1:{port}")
        assert r.returncode == 1, r.stdout + r.stderr
        assert f"the Zenoh port 127.0.0.1:{port} is not free" in r.stderr, r.stderr
