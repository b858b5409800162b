"""``wpconsole serve`` killed with SIGKILL while recording loses at most the chunk being filled: the cut
file holds every /state sample the recorder had written up to one chunk before the kill, ticks contiguous."""

from __future__ import annotations

import signal
import time
from pathlib import Path

from serve_process import ServeProcess

from server.formats.recording import read_messages
from server.recorder.writer import CHUNK_SIZE

#: An MCAP message record around its data: opcode 1 + length 8 + channel 2 + sequence 4 + two times 8 [bytes].
MESSAGE_OVERHEAD_BYTES = 31


def test_sigkill_loses_at_most_the_chunk_being_filled(tmp_path: Path) -> None:
    served = ServeProcess(tmp_path, "--watchdog-s", "5")
    try:
        c = served.client
        rec_id = served.start_recording(name="kill")
        deadline = time.monotonic() + 30.0
        while True:  # wait for several chunks' worth of samples (event: the recorder's own count)
            info = next(r for r in c.get("/api/recordings").json() if r["id"] == rec_id)
            if info["samples"] >= 1500:
                break
            assert time.monotonic() < deadline, info
            time.sleep(0.05)
        written = info["samples"]  # what the recorder had handed to the MCAP writer just before the kill
        served.p.send_signal(signal.SIGKILL)
        served.p.wait(10)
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
        served.kill()


def _json(msg: dict) -> str:  # type: ignore[type-arg]
    import json

    return json.dumps(msg, allow_nan=False)
