"""Recordings carry what made them (issue 21): a ``wpconsole serve --config served.toml`` recording holds the
effective settings, the arm's description and the calibration in force as MCAP metadata with their sha256;
the client's reader gives them back equal to the served TOML and ``GET /api/config``, and ``wpconsole retune``
replays with them by default (``--config`` still overrides).
"""

from __future__ import annotations

import subprocess
import sys
import tomllib
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest
from client_support import after_loop_s, console
from serve_process import REPO, ServeProcess
from wpconsole_client import read_recording
from wpconsole_client.data import PROVENANCE

from server.formats.provenance import METADATA, read_metadata, sha256

SERVED_TOML = """\
deadband_n = 3.0
force_limit_n = 150.0
payload_tolerance_kg = 0.4
lease_timeout_s = 7.0

[calibration]
arm = "workpartner"

[calibration.tool]
mass_kg = 0.0
com_m = [0.0, 0.0, 0.0]
"""


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServeProcess]:
    tmp = tmp_path_factory.mktemp("provenance")
    (tmp / "served.toml").write_text(SERVED_TOML)
    p = ServeProcess(tmp, "--watchdog-s", "5", "--config", str(tmp / "served.toml"), lease_timeout_s=None)
    yield p
    p.kill()


@pytest.fixture(scope="module")
def recording(served: ServeProcess, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Follow under a 10 N push along x for 0.3 s (the deadband decides how far the hand goes), then rest."""
    c = console(served)
    with c.control(owner="provenance") as arm:
        arm.reset()
        arm.enable()
        arm.mode("follow")
        with arm.record("provenance") as rec:
            after_loop_s(arm, 0.1)
            arm.sim_force((10.0, 0.0, 0.0), duration_s=0.3)
            after_loop_s(arm, 0.6)
    return rec.download(tmp_path_factory.mktemp("downloaded"))


def test_the_recording_carries_the_served_settings_arm_and_calibration(served: ServeProcess, recording: Path) -> None:
    config = console(served).config()
    tables = read_recording(recording)
    assert tuple(PROVENANCE.values()) == METADATA  # the client reads the records the console writes
    settings = tables.settings
    assert settings is not None
    served_toml = tomllib.loads(SERVED_TOML)
    for key, value in served_toml.items():
        assert settings[key] == value, key  # the served TOML, table and all
    assert "token" not in settings  # never the token
    assert (settings["backend"], settings["arm"]) == (config.backend, config.arm)
    assert settings["lease_timeout_s"] == config.lease_timeout_s == 7.0
    assert settings["read_requires_token"] == config.read_requires_token
    arm = tables.arm
    assert arm is not None and arm["name"] == config.arm and len(arm["joints"]) == len(config.joints)
    for described, served_joint in zip(arm["joints"], config.joints, strict=True):
        assert described["name"] == served_joint.name
        assert (described["q_min_rad"], described["q_max_rad"]) == (served_joint.q_min_rad, served_joint.q_max_rad)
        assert described["max_speed_rad_s"] == served_joint.max_speed_rad_s
    assert tables.calibration == served_toml["calibration"]
    records = read_metadata(recording)
    assert tuple(records) == METADATA and all(sha256(r["text"]) == r["sha256"] for r in records.values())
    ticks = tables.state["tick"].tolist()
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))  # the metadata took no tick's place
    tampered = replace(tables, metadata={**tables.metadata, PROVENANCE["settings"]: {**records[METADATA[0]]}})
    tampered.metadata[PROVENANCE["settings"]]["text"] += "deadband_n = 9.0\n"
    with pytest.raises(ValueError, match="does not match its sha256"):
        _ = tampered.settings


def _retune(recording: Path, out: Path, *args: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "server.cli", "retune", str(recording), "--out", str(out), *args]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=180)


def test_retune_replays_with_the_recordings_own_settings_unless_config_overrides(
    recording: Path, tmp_path: Path
) -> None:
    own = _retune(recording, tmp_path / "own")
    digest = read_metadata(recording)[METADATA[0]]["sha256"]
    assert own.returncode == 0, own.stdout + own.stderr  # the self-check passes: the deadband the loop had
    assert f"settings: the recording's own (sha256 {digest[:12]})" in own.stdout
    assert "`deadband_n` = 3 N" in (tmp_path / "own" / "retune.md").read_text()
    (tmp_path / "defaults.toml").write_text("")
    other = _retune(recording, tmp_path / "defaults", "--config", str(tmp_path / "defaults.toml"))
    md = (tmp_path / "defaults" / "retune.md").read_text()
    rms_mm = float(md.split("set-point RMS error ")[1].split(" mm")[0])
    print(f"self-check with the default deadband instead of the served 3 N: {rms_mm} mm RMS")
    assert other.returncode == 1 and "FAILED" in md and rms_mm > 0.5, other.stdout + other.stderr
    assert f"settings: --config {tmp_path / 'defaults.toml'}" in other.stdout
