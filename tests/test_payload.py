"""What the hand holds: payload mass from the wrist sensor at several poses, tool gravity that stays out of
the force estimate when the wrist turns (issue 11)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.force import SensorForce
from controller.kinematics import ArmModel
from controller.payload import identify_tool, measured_payload_kg
from hardware.calibration import Calibration, ToolCalibration, apply_calibration, load_calibration
from hardware.description import workpartner_description
from hardware.sim import SimArm
from hardware.sim.arm import FT_BIAS_N
from hardware.world import Payload
from server.cli import main
from server.tools.calibrate.payload import POSES, measure_poses


def test_cli_identifies_a_1_5_kg_payload_within_10_percent(tmp_path: Path) -> None:
    argv = ["calibrate", "payload", "--sim-payload-kg", "1.5", "--out", str(tmp_path)]
    assert main(argv) == 0
    cal = load_calibration(tmp_path / "calibration.toml")
    assert cal.tool is not None and abs(cal.tool.mass_kg - 1.5) <= 0.15, cal.tool
    assert "mass [kg]" in (tmp_path / "payload.md").read_text()
    # the loaded calibration puts the tool into the controller's model (both force estimates take it out)
    desc = apply_calibration(workpartner_description(), cal)
    assert desc.tool.mass_kg == cal.tool.mass_kg and desc.joints == workpartner_description().joints


def _wrist_tour(arm: SimArm, model: ArmModel, est: SensorForce) -> float:
    """Largest |force| [N] the estimate reads while the wrist is turned through the poses (hand free)."""
    home = model.home_q_rad.copy()
    q = arm.read().q_rad.copy()
    worst = 0.0
    for d in POSES[::-1]:
        target = home.copy()
        target[-2:] += d
        for k in range(1, 1501):
            cmd = q + (target - q) * (k / 1500)
            arm.command(cmd)
            s = arm.read()
            f = est.update(model.rotation(s.q_rad), s.wrench, 0.001)  # type: ignore[arg-type]
            if not est.taring:
                worst = max(worst, float(np.linalg.norm(f)))
        q = target
    return worst


def test_after_tool_identification_turning_a_1_kg_tool_does_not_read_as_a_push() -> None:
    desc = workpartner_description()
    arm = SimArm(desc, seed=7)
    arm.set_world(Payload(1.0))  # the tool
    nominal = ArmModel.from_description(desc)
    R, W = measure_poses(arm, nominal, 0.001)
    tool = identify_tool(R, W, desc.gravity_m_s2)
    assert abs(tool.mass_kg - 1.0) < 0.05
    assert np.all(np.abs(tool.bias_force_n) <= FT_BIAS_N + 0.05)
    identified = ArmModel.from_description(
        apply_calibration(desc, Calibration(arm=desc.name, tool=ToolCalibration(mass_kg=tool.mass_kg)))
    )
    with_tool = _wrist_tour(arm, identified, SensorForce(identified))
    one_tare = _wrist_tour(arm, nominal, SensorForce(nominal))  # one tare at one pose: the weight reads as a push
    assert with_tool < 1.0, with_tool
    assert one_tare > 5.0, one_tare


def test_one_orientation_cannot_tell_the_mass_from_the_bias() -> None:
    R = [np.eye(3)] * 4
    W = [np.array([0.1, 0.0, -9.9, 0.0, 0.0, 0.0])] * 4
    with pytest.raises(ValueError, match="mass and bias"):
        identify_tool(R, W, (0.0, 0.0, -9.81))


@pytest.mark.parametrize(
    "argv",
    [
        ["calibrate", "payload", "--sim-payload-kg", "99", "--out", "/tmp/x"],
        ["calibrate", "identify", "--backend", "can", "--out", "/tmp/x"],
        ["calibrate", "identify", "--sim-perturb", "-3", "--out", "/tmp/x"],
    ],
)
def test_calibrate_bad_input_exits_2(argv: list[str]) -> None:
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "server.cli", *argv], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "error" in proc.stdout + proc.stderr


def test_a_changed_payload_reads_at_once_without_the_filters_lag() -> None:
    """The enable check reads the filtered sensor force just after ``PUT /api/payload``: the change must not
    pass through the 30 Hz low-pass (over IPC the three commands land within ~10 ms, two corner periods)."""
    desc = workpartner_description()
    arm = SimArm(desc, seed=3)
    model = ArmModel.from_description(desc)
    est = SensorForce(model)
    arm.command(model.home_q_rad)

    def settle(n: int) -> np.ndarray:
        for _ in range(n):
            arm.command(model.home_q_rad)
            s = arm.read()
            est.update(model.rotation(s.q_rad), s.wrench, 0.001)  # type: ignore[arg-type]
        return est.force_n.copy()

    settle(200)  # tared hand free
    arm.set_world(Payload(1.5))
    settle(500)
    est.set_payload(1.5)
    f = settle(1)  # one tick after the change
    assert np.linalg.norm(f) < 0.3, f  # the weight out at once
    est.set_payload(3.0)
    f = settle(1)
    assert measured_payload_kg(3.0, f, desc.gravity_m_s2) == pytest.approx(1.5, abs=0.05)  # in the first tick
