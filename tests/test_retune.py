"""``wpconsole retune``: a real recording (the simulated arm under the real loop, written by the real recorder)
replayed through the controller's own admittance law. With the recorded gains it reproduces the recorded
set-point (a hold with a push, a gain change during the recording, follow with the joint-speed limit acting);
at twice the stiffness the displacement of the hold under the constant push halves. Bad input: exit 2,
nothing written."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer

from controller.config import ControllerConfig
from controller.modes import PRESETS
from controller.types import ControlRequest, ControlStatus, GainsChange
from hardware.world import ExternalForce
from server.cli import main
from server.recorder.recordings import Recordings
from server.tools.experiments.rig import Rig
from server.tools.retune.replay import load_recording, replay, rms_m
from server.tools.retune.report import CSV_HEADER, SELF_CHECK_BOUND_M, motion

PUSH_N = 30.0


@dataclass(frozen=True)
class Recorded:
    path: Path
    push_start_s: float
    push_end_s: float


def _push(rig: Rig, force_n: tuple[float, float, float], seconds: float) -> None:
    rig.set_world(ExternalForce(force_n, start_s=rig.sim_time_s))
    rig.run(seconds)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Recorded:
    """Hold (preset K) under a constant 30 N push along x, release; K halved mid-recording and a push in y, z;
    follow under a 10 N push (the joint-speed limit acts); 2.2 s at 1 kHz."""
    tmp = tmp_path_factory.mktemp("retune")
    with Rig("workpartner", "sim", progress=False) as rig:
        recs = Recordings(tmp, rig.loop, lambda: ControlStatus(held=False))
        info = recs.start("retune")
        rig.enable()
        rig.mode("hold")
        rig.run(0.2)
        start = rig.sim_time_s
        _push(rig, (PUSH_N, 0.0, 0.0), 0.6)
        end = rig.sim_time_s
        _push(rig, (0.0, 0.0, 0.0), 0.3)
        rig.send(ControlRequest(gains_change=GainsChange(stiffness_n_per_m=(15000.0,) * 3)))
        _push(rig, (0.0, -20.0, 10.0), 0.4)
        _push(rig, (0.0, 0.0, 0.0), 0.2)
        rig.mode("follow")
        _push(rig, (10.0, 5.0, 0.0), 0.3)
        _push(rig, (0.0, 0.0, 0.0), 0.2)
        recs.stop(info.id)
    return Recorded(tmp / f"{info.id}.mcap", start, end)


def _csv(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open() as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


def test_the_recorded_gains_reproduce_the_recorded_setpoint(recorded: Recorded, tmp_path: Path) -> None:
    out = tmp_path / "same"
    assert main(["retune", str(recorded.path), "--out", str(out)]) == 0
    header, data = _csv(out / "retune.csv")
    assert tuple(header) == CSV_HEADER
    rec = load_recording(recorded.path)
    assert len(data) == len(rec.t_s) > 2000 and rec.active.sum() > 2000
    assert {g.stiffness_n_per_m for g in rec.gains} >= {PRESETS["hold"].stiffness_n_per_m, (15000.0,) * 3}
    assert any(n.startswith("joint speed limited") for ns in rec.notes for n in ns)  # the follow part
    err = np.linalg.norm(data[:, 1:4] - data[:, 4:7], axis=1)
    rms = float(np.sqrt(np.mean(err**2)))
    travel = float(np.ptp(data[:, 1:4], axis=0).max())
    print(f"self-check: set-point RMS {rms * 1e3:.5f} mm, max {err.max() * 1e3:.5f} mm over {travel * 1e3:.1f} mm")
    assert rms < SELF_CHECK_BOUND_M and travel > 0.02  # the follow part moved the set-point by > 2 cm
    md = (out / "retune.md").read_text()
    assert "passed" in md and "max_speed_m_s = 0.25" in md and "force_limit_n = 150" in md
    assert (out / "retune.png").stat().st_size > 10_000


def test_the_joint_speed_refusals_are_what_makes_the_self_check_exact(recorded: Recorded) -> None:
    """Without replaying the recorded joint-speed scaling, follow's set-point runs ahead of the recorded one."""
    rec = load_recording(recorded.path)
    unscaled = replace(rec, notes=tuple(() for _ in rec.notes))
    exact = rms_m(replay(rec).setpoint_m, rec.setpoint_m, rec.active)
    naive = rms_m(replay(unscaled).setpoint_m, rec.setpoint_m, rec.active)
    print(f"self-check RMS {exact * 1e3:.5f} mm; without the recorded refusals {naive * 1e3:.5f} mm")
    assert exact < naive / 10


def test_twice_the_stiffness_halves_the_hold_displacement(recorded: Recorded, tmp_path: Path) -> None:
    k = 2.0 * PRESETS["hold"].stiffness_n_per_m[0]
    out = tmp_path / "stiff"
    assert main(["retune", str(recorded.path), "--stiffness", f"{k:g},{k:g},{k:g}", "--out", str(out)]) == 0
    _, data = _csv(out / "retune.csv")
    t = data[:, 0]
    before = np.searchsorted(t, recorded.push_start_s) - 1
    end = np.searchsorted(t, recorded.push_end_s) - 1
    recorded_dx = data[end, 1] - data[before, 1]
    predicted_dx = data[end, 4] - data[before, 4]
    ratio = predicted_dx / recorded_dx
    print(f"hold under {PUSH_N:g} N: recorded {recorded_dx * 1e3:.4f} mm, at 2K {predicted_dx * 1e3:.4f} mm, "
          f"ratio {ratio:.4f}")  # fmt: skip
    assert recorded_dx == pytest.approx((PUSH_N - 0.5) / (k / 2), rel=0.03)  # F/K, after the 0.5 N deadband
    assert ratio == pytest.approx(0.5, abs=0.01)


def _no_state_mcap(path: Path) -> Path:
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        ch = w.register_channel("/events", "json", sid)
        w.add_message(ch, log_time=0, data=json.dumps({"event": "x"}).encode(), publish_time=0)
        w.finish()
    return path


@pytest.mark.parametrize(
    ("case", "args", "message"),
    [
        ("missing", ["retune", "{tmp}/nope.mcap"], "no such file"),
        ("not mcap", ["retune", "{tmp}/text.mcap"], "not a readable MCAP"),
        ("no /state", ["retune", "{tmp}/events.mcap"], "no /state"),
        ("count", ["retune", "{rec}", "--stiffness", "1000,2000"], "--stiffness: three"),
        ("nan", ["retune", "{rec}", "--damping", "nan,1,1"], "--damping: three finite"),
        ("negative", ["retune", "{rec}", "--stiffness=-1,1,1"], "within [0, 100000]"),
        ("absurd", ["retune", "{rec}", "--mass", "1e9,1,1"], "--mass: three finite"),
        ("text", ["retune", "{rec}", "--mass", "a,b,c"], "comma-separated numbers"),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(
    case: str, args: list[str], message: str, recorded: Recorded, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "text.mcap").write_text("not an mcap file at all")
    _no_state_mcap(tmp_path / "events.mcap")
    out = tmp_path / "out"
    argv = [a.format(tmp=tmp_path, rec=recorded.path) for a in args] + ["--out", str(out)]
    assert main(argv) == 2, case
    err = capsys.readouterr().err
    assert message in err and err.startswith("wpconsole retune: error:"), err
    assert not out.exists()


def test_ticks_the_recorder_lost_are_stepped_through(recorded: Recorded) -> None:
    """A recording with 20 ticks missing in the push's transient (as after a ``gap`` event): the law steps
    through them with the force interpolated, so the set-point right after the gap is still where it was
    recorded (0.05 mm off; not stepping: 0.4 mm, holding the last force: 0.14 mm)."""
    rec = load_recording(recorded.path)
    i = int(np.searchsorted(rec.t_s, recorded.push_start_s)) + 10
    keep = np.r_[0:i, i + 20 : len(rec.t_s)]
    assert rec.anchor_m is not None
    gappy = replace(
        rec, tick=rec.tick[keep], t_s=rec.t_s[keep], force_n=rec.force_n[keep], setpoint_m=rec.setpoint_m[keep],
        anchor_m=rec.anchor_m[keep], ee_position_m=rec.ee_position_m[keep], active=rec.active[keep],
        modes=tuple(rec.modes[j] for j in keep), gains=tuple(rec.gains[j] for j in keep),
        notes=tuple(rec.notes[j] for j in keep),
    )  # fmt: skip
    assert gappy.lost_ticks == 20
    err = np.linalg.norm(replay(gappy).setpoint_m - gappy.setpoint_m, axis=1)
    jump = np.linalg.norm(gappy.setpoint_m[i] - gappy.setpoint_m[i - 1])
    print(f"20 ticks lost: the set-point moved {jump * 1e3:.3f} mm over the gap, replayed {err[i] * 1e3:.4f} mm off")
    assert jump > 0.3e-3 and err[i] < 0.1e-3
    assert rms_m(replay(gappy).setpoint_m, gappy.setpoint_m, gappy.active) < SELF_CHECK_BOUND_M / 10


def test_the_limits_loose_gains_would_hit_are_named(recorded: Recorded, tmp_path: Path) -> None:
    """D = 1 N s/m: follow's push drives the set-point at the speed limit until the workspace guard refuses it."""
    out = tmp_path / "loose"
    assert main(["retune", str(recorded.path), "--damping", "1,1,1", "--out", str(out)]) == 0
    rec = load_recording(recorded.path)
    loose = replay(rec, {"damping_ns_per_m": (1.0, 1.0, 1.0)})
    cfg = ControllerConfig()
    reach = rec.arm.max_reach_m - cfg.workspace_margin_m
    radius = float(np.linalg.norm(loose.setpoint_m, axis=1).max())
    speed = motion(rec, loose).peak_speed_m_s
    print(f"D = 1: speed limited in {loose.speed_limited} ticks (peak {speed:.4f} m/s), workspace refused "
          f"{loose.workspace_refused}, farthest set-point {radius:.4f} m (bound {reach:.3f} m)")  # fmt: skip
    assert loose.speed_limited > 100 and speed == pytest.approx(cfg.max_speed_m_s, rel=1e-6)
    assert loose.workspace_refused >= 1 and reach - 0.01 < radius <= reach
    md = (out / "retune.md").read_text()
    assert f"saturated in {loose.speed_limited} ticks" in md
    assert f"TRIPPED: {loose.workspace_refused} set-points refused" in md


def test_the_command_line_exits_2_on_bad_input(tmp_path: Path) -> None:
    """The real ``wpconsole`` process: a message on stderr, exit code 2, no output folder."""
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "server.cli", "retune", str(tmp_path / "missing.mcap"), "--out", str(out)]
    p = subprocess.run(cmd, cwd=Path(__file__).resolve().parents[1], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "no such file" in p.stderr and not out.exists(), p.stderr


def test_the_served_configuration_is_the_one_replayed(recorded: Recorded, tmp_path: Path) -> None:
    """``--config`` takes the controller's deadband and limits from ``serve``'s TOML. This recording was made
    with the defaults: replayed with a 20 N deadband the self-check fails (exit 1, the markdown says so), and a
    20 N force limit is named as tripped by the recorded 30 N push."""
    toml = tmp_path / "served.toml"
    toml.write_text("deadband_n = 20.0\nforce_limit_n = 20.0\n")
    out = tmp_path / "other"
    assert main(["retune", str(recorded.path), "--config", str(toml), "--out", str(out)]) == 1
    md = (out / "retune.md").read_text()
    rms_mm = float(md.split("set-point RMS error ")[1].split(" mm")[0])
    print(f"self-check with a 20 N deadband instead of 0.5 N: {rms_mm} mm RMS")
    assert rms_mm > 0.5 and "FAILED" in md and "`deadband_n` = 20 N" in md
    assert "force_limit_n = 20" in md and "TRIPPED (force_limit fault)" in md
    assert main(["retune", str(recorded.path), "--config", str(tmp_path / "none.toml"), "--out", str(out)]) == 2
