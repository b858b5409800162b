"""``wpconsole calibrate payload``: what the hand holds, from the wrist sensor at several wrist poses.

The arm (any ``hardware.Arm`` with a wrist sensor) is enabled where it stands and moved through ``POSES``:
the home pose with the last two joints turned by the listed angles (the wrist's pitch and roll on
WorkPartner), each reached at half the joints' speed limits (at least ``MOVE_S``), held ``SETTLE_S``, its
wrench averaged over ``MEASURE_S``. ``controller.payload.identify_tool`` then gives the mass, the centre
of mass where the poses allow and the sensor's bias. Writes ``DIR/calibration.toml`` (the ``--config``
calibration, if given, plus the tool: with it loaded, both force estimates take the tool's weight out at
every pose) and ``DIR/payload.md``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controller.kinematics import ArmModel
from controller.payload import ToolEstimate, identify_tool
from hardware.base import Arm
from hardware.calibration import Calibration, ToolCalibration, dump_calibration
from server.tools.calibrate.excite import ExcitationError
from server.tools.report import markdown_table, write_markdown

#: Offsets of the last two joints from home [rad] per pose.
POSES = ((0.0, 0.0), (0.6, 0.0), (-0.6, 0.0), (0.0, 1.2), (0.6, -1.2), (-0.6, 1.2))
MOVE_S = 0.5
SETTLE_S = 0.3
MEASURE_S = 0.2


def measure_poses(arm: Arm, model: ArmModel, period_s: float) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(R_base_ee per pose, mean wrench per pose) over ``POSES`` (module doc)."""
    home = model.home_q_rad.copy()
    q = np.asarray(arm.read().q_rad, dtype=float).copy()
    arm.enable()
    rotations, wrenches = [], []
    for d in POSES:
        target = home.copy()
        target[-2:] += d
        target = model.clip_to_limits(target)
        # at half of each joint's speed limit, and at least MOVE_S
        move_s = max(MOVE_S, float(np.max(np.abs(target - q) / (0.5 * model.max_speed_rad_s))))
        n = max(1, round(move_s / period_s))
        for k in range(1, n + 1):
            _command(arm, q + (target - q) * (k / n))
        q = target
        for _ in range(round(SETTLE_S / period_s)):
            _command(arm, q)
        total = np.zeros(6)
        m = max(1, round(MEASURE_S / period_s))
        for _ in range(m):
            state = _command(arm, q)
            if state.wrench is None:
                raise ExcitationError("calibrate payload needs a wrist force/torque sensor")
            total += state.wrench
        rotations.append(model.rotation(np.asarray(arm.read().q_rad)))
        wrenches.append(total / m)
    return rotations, wrenches


def _command(arm: Arm, q: np.ndarray):  # type: ignore[no-untyped-def]
    arm.command(q)
    state = arm.read()
    if state.faults or not state.enabled:
        why = f"{state.faults[0].code}: {state.faults[0].message}" if state.faults else "the arm is not enabled"
        raise ExcitationError(f"payload poses stopped: {why}")
    return state


def run_payload(arm: Arm, model: ArmModel, out: Path, period_s: float, base: Calibration | None) -> ToolEstimate:
    """Measure, identify and write (module doc)."""
    R, W = measure_poses(arm, model, period_s)
    est = identify_tool(R, W, model.description.gravity_m_s2)
    tool = ToolCalibration(mass_kg=max(est.mass_kg, 0.0), com_m=est.com_m or (0.0, 0.0, 0.0))
    cal = (base or Calibration(arm=model.description.name, joints=())).model_copy(update={"tool": tool})
    out.mkdir(parents=True, exist_ok=True)
    (out / "calibration.toml").write_text(dump_calibration(cal, "wpconsole calibrate payload"))
    com = "not identifiable from these poses" if est.com_m is None else ", ".join(f"{c:.4f}" for c in est.com_m)
    write_markdown(
        out / "payload.md",
        markdown_table(
            "Payload at the hand, from the wrist sensor at several poses", ("quantity", "value"),
            [("mass [kg]", est.mass_kg), ("centre of mass [m] (EE axes)", com),
             ("force bias [N] (EE axes)", ", ".join(f"{b:.3f}" for b in est.bias_force_n)),
             ("force residual rms [N]", est.rms_force_n), ("poses", est.n_poses)],
        ),
    )  # fmt: skip
    return est
