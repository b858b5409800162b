"""``wpconsole serve --backend can-sim --can-log F.blf`` (a real process, SIGTERM'd) writes a CAN log that
``wpconsole can-replay F.blf`` decodes, SYNC and the console's own heartbeat 0x77F included."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from hardware.elmo import replay

ROOT = Path(__file__).resolve().parents[1]


def test_serve_can_log_is_decoded_by_can_replay(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "traffic.blf"
    argv = ["serve", "--backend", "can-sim", "--port", "0", "--no-viser", "--can-log", str(log)]
    argv += ["--recordings-dir", str(tmp_path / "rec")]
    proc = subprocess.Popen(
        [sys.executable, "-m", "server.cli", *argv],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    lines: list[str] = []
    up = threading.Event()

    def reader() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if "operator token" in line:
                up.set()

    t = threading.Thread(target=reader, daemon=True)
    t.start()
    try:
        assert up.wait(60.0), "".join(lines)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30.0) == 0, "".join(lines)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    t.join(timeout=5.0)
    assert log.stat().st_size > 0
    assert replay.main([str(log)]) == 0
    out = capsys.readouterr().out
    assert "console heartbeat (node 127) operational" in out
    syncs = sum(1 for line in out.splitlines() if line.endswith("SYNC"))
    assert syncs >= 25, syncs  # the loop ran for at least 0.1 s at 250 Hz before the SIGTERM
    assert "NMT reset communication -> node 1" in out and "node 5 TPDO1 statusword" in out
    assert "NMT enter pre-operational -> node 3" in out  # the safe shutdown is in the log too
