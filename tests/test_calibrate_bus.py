"""``calibrate identify --backend can`` refuses a bus another console already drives (two masters would fight
over SYNC and the controlwords)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from hardware.description import workpartner_description
from hardware.elmo import open_can_sim, other_master_heard
from server.cli import main


def test_identify_refuses_a_bus_with_another_master(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    channel = f"busy{os.getpid()}"
    arm = open_can_sim(workpartner_description(), channel=channel)  # a console: it heartbeats as 0x77F
    try:
        assert other_master_heard("virtual", channel)
        args = ["--backend", "can", "--can-interface", "virtual", "--can-channel", channel, "--no-progress"]
        code = main(["calibrate", "identify", *args, "--out", str(tmp_path / "cal")])
    finally:
        arm.close()
    assert code == 2
    assert "another console drives this bus" in capsys.readouterr().err
    assert not (tmp_path / "cal").exists()  # nothing moved, nothing written


def test_a_quiet_bus_has_no_other_master() -> None:
    assert not other_master_heard("virtual", f"quiet{os.getpid()}", listen_s=0.2)
