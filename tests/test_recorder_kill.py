"""``wpconsole serve`` killed with SIGKILL while recording loses at most the chunk being filled: the cut
file holds every /state sample the recorder had written up to one chunk before the kill, ticks contiguous."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
from server_support import TOKEN

from server.recorder import CHUNK_SIZE, read_messages

REPO = Path(__file__).resolve().parents[1]
#: An MCAP message record around its data: opcode 1 + length 8 + channel 2 + sequence 4 + two times 8 [bytes].
MESSAGE_OVERHEAD_BYTES = 31


def test_sigkill_loses_at_most_the_chunk_being_filled(tmp_path: Path) -> None:
    env = {**os.environ, "WPCONSOLE_TOKEN": TOKEN, "WPCONSOLE_WATCHDOG_S": "5"}
    cmd = [sys.executable, "-m", "server.cli", "serve", "--port", "0", "--no-viser", "--recordings-dir", str(tmp_path)]
    p = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert p.stdout is not None
        url, lines = "", []
        while "operator token" not in (line := p.stdout.readline()) and line:
            lines.append(line)
            if m := re.search(r"REST \+ WebSocket: (http://127\.0\.0\.1:\d+)/api", line):
                url = m.group(1)
        assert url, "".join(lines)
        auth = {"Authorization": f"Bearer {TOKEN}"}
        with httpx.Client(base_url=url, timeout=10.0) as c:
            lease = c.post("/api/control/acquire", json={"owner": "kill"}, headers=auth).json()["lease"]
            h = {**auth, "X-Control-Lease": lease}
            assert c.post("/api/enable", headers=h).status_code == 200
            rec_id = c.post("/api/recordings", json={"name": "kill"}, headers=h).json()["id"]
            deadline = time.monotonic() + 30.0
            while True:  # wait for several chunks' worth of samples (event: the recorder's own count)
                info = next(r for r in c.get("/api/recordings").json() if r["id"] == rec_id)
                if info["samples"] >= 1500:
                    break
                assert time.monotonic() < deadline, info
                time.sleep(0.05)
            written = info["samples"]  # what the recorder had handed to the MCAP writer just before the kill
            p.send_signal(signal.SIGKILL)
        p.wait(10)
        assert info["drops"] == 0
        path = tmp_path / f"{rec_id}.mcap"
        states = [m for _, m in read_messages(path, "/state")]
        ticks = [s["tick"] for s in states]
        assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))  # nothing missing inside the file
        # One chunk holds at most CHUNK_SIZE bytes of records: count the /state messages it can hold at most.
        smallest = min(len(m.encode()) for m in map(_json, states)) + MESSAGE_OVERHEAD_BYTES
        per_chunk = CHUNK_SIZE // smallest + 1
        lost = written - len(ticks)
        print(f"written {written}, in the cut file {len(ticks)}, lost {lost}, one chunk holds <= {per_chunk}")
        assert lost <= per_chunk, f"lost {lost} written samples, one chunk holds at most {per_chunk}"
        assert len(ticks) >= written - per_chunk >= 1000
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)


def _json(msg: dict) -> str:  # type: ignore[type-arg]
    import json

    return json.dumps(msg, allow_nan=False)
