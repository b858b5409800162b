"""A recorder that stalls (``wpconsole serve``, where it runs, stopped by SIGSTOP for 1.5 s, a starved process on
a loaded machine) loses no tick of the recording it is making (the state stream's deep buffer), answers the
console once it runs again, and the console says which request waited and how long."""

from __future__ import annotations

import re
import signal
import threading
import time
from pathlib import Path

from serve_process import ServeProcess, wait_until

from server.formats.recording import read_messages

STALL_S = 1.5


def test_a_stalled_recorder_loses_no_tick_and_the_console_says_how_long_it_waited(tmp_path: Path) -> None:
    served = ServeProcess(tmp_path, "--watchdog-s", "5")
    try:
        lease = served.acquire()
        rec_id = served.start_recording(lease, name="stall")
        statuses: list[int] = []
        tick_stopped = served.client.get("/api/state").json()["tick"]  # the console runs on: it sees the loop tick
        served.p.send_signal(signal.SIGSTOP)
        try:
            lister = threading.Thread(target=lambda: statuses.append(served.client.get("/api/recordings").status_code))
            lister.start()
            time.sleep(STALL_S)  # the stimulus: how long the recorder does not run
        finally:
            served.p.send_signal(signal.SIGCONT)
        tick_continued = served.client.get("/api/state").json()["tick"]
        lister.join(15.0)
        assert statuses == [200]
        said = r"the recorder took (\S+) s to answer 'list'"
        slow, _ = wait_until(lambda: re.search(said, "".join(served.output)), 10.0)
        assert slow and float(slow.group(1)) >= STALL_S - 0.1, served.output[-20:]
        r = served.client.post(f"/api/recordings/{rec_id}/stop", headers=served.h(lease))
        assert r.status_code == 200 and r.json()["drops"] == 0, r.text
        ticks = [m["tick"] for _, m in read_messages(tmp_path / f"{rec_id}.mcap", "/state")]
        assert ticks == list(range(ticks[0], ticks[0] + len(ticks))), "a tick is missing"
        # the ticks of the stall are in it (how many the loop made in 1.5 s depends on the machine's load)
        assert ticks[0] <= tick_stopped and ticks[-1] >= tick_continued > tick_stopped + 100, (tick_stopped, ticks[0])
        gaps = [m for _, m in read_messages(tmp_path / f"{rec_id}.mcap", "/events") if m["event"] == "gap"]
        assert gaps == []
    finally:
        served.kill()
