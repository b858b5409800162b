"""``wpconsole serve`` as a subprocess: SIGTERM finalises the recording and disables the arm; SIGKILL
leaves everything but the last chunk readable; bad command-line input exits with code 2."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from serve_process import ServeProcess, wait_until
from server_support import TOKEN

from server.formats.recording import read_messages

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture()
def proc(tmp_path: Path) -> Iterator[ServeProcess]:
    p = ServeProcess(tmp_path, "--watchdog-s", "5")  # a loaded CI stalls the loop 0.25 s (ServeProcess says more)
    yield p
    p.kill()


def test_sigterm_finalises_the_recording_and_disables_the_arm(proc: ServeProcess, tmp_path: Path) -> None:
    assert TOKEN in "".join(proc.output)  # printed once at start
    rec_id = proc.start_recording()
    tick0 = proc.client.get("/api/state").json()["tick"]
    ran, _ = wait_until(lambda: proc.client.get("/api/state").json()["tick"] > tick0 + 600, 60.0)
    assert ran, "the loop did not run 600 ticks while recording"
    proc.p.send_signal(signal.SIGTERM)
    code, out = proc.finish()
    assert code == 0, out
    assert "arm disabled" in out
    path = tmp_path / f"{rec_id}.mcap"
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()  # a finalised file has its summary
    assert summary is not None and summary.statistics is not None
    states = [m for _, m in read_messages(path, "/state")]
    assert len(states) > 500
    ticks = [s["tick"] for s in states]
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))
    assert states[0]["enabled"] and not states[-1]["enabled"]  # the arm was disabled before the file closed
    events = [m["event"] for _, m in read_messages(path, "/events")]
    assert "shutdown" in events and events[-1] == "recording_stopped"


def test_sigkill_leaves_all_but_the_last_chunk_readable(proc: ServeProcess, tmp_path: Path) -> None:
    rec_id = proc.start_recording()
    path = tmp_path / f"{rec_id}.mcap"

    def ticks_on_disk() -> int:
        return sum(1 for _ in read_messages(path, "/state")) if path.is_file() else 0

    # kill once over 1000 ticks are in complete chunks on disk (awaited: a loaded machine writes later)
    on_disk, _ = wait_until(lambda: (n := ticks_on_disk()) > 1000 and n, 60.0, poll_s=0.1)
    assert on_disk, "1000 ticks never reached the disk"
    proc.p.send_signal(signal.SIGKILL)
    proc.finish()
    with open(path, "rb") as f, pytest.raises(McapError):  # no summary: the seeking reader refuses it
        make_reader(f).get_summary()
    ticks = [m["tick"] for _, m in read_messages(path, "/state")]
    assert len(ticks) >= on_disk  # every complete chunk written before the kill is still readable
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))


def test_serve_with_the_viser_page_prints_both_urls_and_stops_cleanly(tmp_path: Path) -> None:
    proc = ServeProcess(tmp_path, "--watchdog-s", "5", viser=True)
    try:
        out = "".join(proc.output)
        m = re.search(r"operator page: +(http://127\.0\.0\.1:\d+)", out)
        assert m, out
        page = httpx.get(m.group(1), timeout=10.0)
        assert page.status_code == 200 and "<html" in page.text.lower()
        assert proc.client.get("/api/health").json()["status"] == "ok"
        proc.p.send_signal(signal.SIGTERM)
        code, out = proc.finish()
        assert code == 0, out
    finally:
        if proc.p.poll() is None:
            proc.p.kill()
            proc.p.wait(10)


@pytest.mark.parametrize(
    "args",
    [["--backend", "warp"], ["--port", "-5"], ["--rate-hz", "abc"], ["--config", "/nonexistent.toml"]],
    ids=["backend", "port", "rate", "config"],
)
def test_bad_input_exits_with_2(args: list[str]) -> None:
    cmd = [sys.executable, "-m", "server.cli", "serve", "--no-viser", *args]
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "error" in r.stderr.lower()
