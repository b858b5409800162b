"""Bring-up stage 3: jog one joint at a time and check it against the arm's description.

For each joint, alone (the other drives stay disabled, their brakes / gears hold): enable it, hold, move
``JOG_DEG`` (+2 degrees, -2 near the upper limit) and back at ``JOG_SPEED_DEG_S`` (<= 5 deg/s), disable. Checks:
- ``motion``: the encoder shows the commanded move, sign and scale within 5 % (the drive follows in the
  description's counts per radian and direction);
- ``direction``: the holding current has the sign of the gravity torque the description predicts where gravity
  loads the joint (|predicted| >= ``GRAVITY_MIN_A``): a reversed axis reads its own encoder consistently but pushes
  the wrong way, so this is where a wrong sign shows (``skip`` where gravity does not load the joint: watch it);
- ``returned`` to the start pose, and ``others still``: no other joint moved.
The first failing check ends the jog stage (the caller stops).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from controller.kinematics import ArmModel
from hardware.base import ArmState
from hardware.elmo import ElmoArm
from server.tools.bringup.report import Check, Report

JOG_DEG = 2.0
JOG_SPEED_DEG_S = 4.0
SCALE_TOL = 0.05
GRAVITY_MIN_A = 0.1
#: The holding current must reach this fraction of the predicted one (the rest is static friction).
GRAVITY_MIN_FRACTION = 0.3
RETURN_TOL_DEG = 0.1
STILL_TOL_DEG = 0.05
HOLD_S = 0.3
ENABLE_WAIT_S = 1.2


class _JogFault(Exception):
    """The arm faulted (or did not enable) during a jog."""


class _Jogger:
    """Ticks the arm (read, then command) at its own rate: the driver paces SYNC on a real bus."""

    def __init__(self, arm: ElmoArm, i: int, on_midway: Callable[[], None] | None) -> None:
        self.arm = arm
        self.i = i
        self.period_s = arm.period_s
        self.on_midway = on_midway
        self.start = arm.read().q_rad.copy()
        self.others_dev = 0.0
        self.q = self.start.copy()

    def tick(self, target_rad: float) -> ArmState:
        q = self.q.copy()
        q[self.i] = target_rad
        self.arm.command(q)
        s = self.arm.read()
        if s.faults:
            raise _JogFault("; ".join(f"{f.code}: {f.message}" for f in s.faults))
        others = np.delete(np.abs(s.q_rad - self.start), self.i)
        self.others_dev = max(self.others_dev, float(others.max()) if others.size else 0.0)
        return s

    def hold(self, target_rad: float, seconds: float) -> tuple[ArmState, float, float]:
        """Hold; (last state, mean joint position [rad] and current [A] over the last 2/3 of the hold)."""
        n = max(3, round(seconds / self.period_s))
        qs, cs = [], []
        for k in range(n):
            s = self.tick(target_rad)
            if k >= n // 3:
                qs.append(s.q_rad[self.i])
                cs.append(s.current_a[self.i])
        return s, float(np.mean(qs)), float(np.mean(cs))

    def ramp(self, q_from: float, q_to: float) -> None:
        n = max(1, math.ceil(abs(math.degrees(q_to - q_from)) / JOG_SPEED_DEG_S / self.period_s))
        for k in range(1, n + 1):
            if k == n // 2 and self.on_midway is not None:
                self.on_midway()
            self.tick(q_from + (q_to - q_from) * k / n)

    def enable(self) -> None:
        self.arm.enable_joint(self.i)
        for _ in range(math.ceil(ENABLE_WAIT_S / self.period_s)):
            if self.tick(self.start[self.i]).enabled:
                return
        raise _JogFault(f"not enabled within {ENABLE_WAIT_S} s")


def jog_joint(arm: ElmoArm, model: ArmModel, i: int, report: Report, on_midway: Callable[[], None] | None) -> bool:
    """Jog joint ``i`` as the module docstring says; add its checks; True when they all passed or skipped."""
    nid, joint = arm.node_ids[i], arm.description.joints[i]
    jog = _Jogger(arm, i, on_midway)
    try:
        jog.enable()
        q_a = jog.start[i]
        _s, q_a_meas, cur_a = jog.hold(q_a, HOLD_S)
        step = math.radians(JOG_DEG) * (1.0 if q_a + math.radians(JOG_DEG) < joint.q_max_rad - 0.01 else -1.0)
        jog.ramp(q_a, q_a + step)
        _s, q_b_meas, cur_b = jog.hold(q_a + step, HOLD_S)
        jog.ramp(q_a + step, q_a)
        _s, q_c_meas, _cur = jog.hold(q_a, HOLD_S)
    except _JogFault as exc:
        report.add(Check("jog", nid, "jog", "fail", f"{joint.name}: {exc}"))
        return False
    finally:
        arm.disable()
        for _ in range(5):
            arm.command(arm.read().q_rad)
    checks = [
        _motion(nid, step, q_b_meas - q_a_meas, arm.units[i].counts_per_rad * arm.units[i].direction),
        _direction(nid, model, arm, i, jog.start, 0.5 * (cur_a + cur_b)),
        _returned(nid, q_c_meas - q_a_meas),
        _still(nid, jog.others_dev),
    ]
    for c in checks:
        report.add(c)
    ok = all(c.status != "fail" for c in checks)
    if ok:
        report.jogged.append(nid)
    return ok


def _motion(nid: int, step_rad: float, moved_rad: float, counts_per_rad: float) -> Check:
    ratio = moved_rad / step_rad
    ok = abs(ratio - 1.0) <= SCALE_TOL
    values = {
        "commanded_deg": math.degrees(step_rad),
        "measured_deg": math.degrees(moved_rad),
        "ratio": ratio,
        "counts_expected": round(step_rad * counts_per_rad),
        "counts_measured": round(moved_rad * counts_per_rad),
    }
    msg = "encoder follows the set-point: sign and scale within 5 %" if ok else "sign or scale differs by > 5 %"
    return Check("jog", nid, "motion", "pass" if ok else "fail", msg, values)


def _direction(nid: int, model: ArmModel, arm: ElmoArm, i: int, q: np.ndarray, current_a: float) -> Check:
    joint = arm.description.joints[i]
    predicted_a = float(model.gravity_torque(q)[i]) / joint.torque_per_amp_nm
    values = {"current_a": current_a, "gravity_predicted_a": predicted_a}
    if abs(predicted_a) < GRAVITY_MIN_A:
        msg = f"gravity does not load {joint.name} here: watch it move (+ as the description's axis)"
        return Check("jog", nid, "direction", "skip", msg, values)
    agrees = current_a * predicted_a > 0 and abs(current_a) >= GRAVITY_MIN_FRACTION * abs(predicted_a)
    if agrees:
        return Check("jog", nid, "direction", "pass", "holding current has the sign of gravity", values)
    msg = (
        f"{joint.name}: holding current {current_a:+.3f} A against a predicted {predicted_a:+.3f} A from gravity: "
        "direction (sign) reversed against the description?"
    )
    return Check("jog", nid, "direction", "fail", msg, values)


def _returned(nid: int, error_rad: float) -> Check:
    ok = abs(math.degrees(error_rad)) <= RETURN_TOL_DEG
    msg = "back at the start pose" if ok else "did not come back to the start pose"
    return Check("jog", nid, "returned", "pass" if ok else "fail", msg, {"error_deg": math.degrees(error_rad)})


def _still(nid: int, others_dev_rad: float) -> Check:
    ok = math.degrees(others_dev_rad) <= STILL_TOL_DEG
    msg = "no other joint moved" if ok else "another joint moved during this jog"
    values = {"max_dev_deg": math.degrees(others_dev_rad)}
    return Check("jog", nid, "others still", "pass" if ok else "fail", msg, values)
