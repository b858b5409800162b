"""The loop's last line of defence on what reaches the drives (``server.control.loop.ControlLoop`` calls it each tick).

``finite_state`` names the first non-finite field of an ``ArmState``; ``SetpointGuard.check`` refuses a joint
set-point that is non-finite or ill-shaped, outside the joint limits (widened by ``LIMIT_TOL_RAD``) or, while
the arm is enabled, faster than ``SPEED_MARGIN`` times a joint's speed limit from the last accepted set-point;
``hold_step`` is the Step published in place of a refused one. The loop latches the refusal as a fault.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from controller.types import Gains, ModeCommand, Step
from hardware.base import ArmState, frozen_array
from hardware.description import ArmDescription

#: The guard allows commanded joint speed up to this factor over each joint's limit.
SPEED_MARGIN = 1.5
#: Tolerance on joint limits for the guard [rad].
LIMIT_TOL_RAD = 1e-3
#: The note of a Step that holds the arm in place of the controller's.
HOLD_NOTES = ("hold: controller output unusable",)


#: Read-only zero vectors by length, for ``all_finite`` (no allocation per call up to 32 elements).
_ZEROS = tuple(frozen_array(np.zeros(n)) for n in range(33))


def all_finite(values: np.ndarray) -> bool:
    """Whether every element of ``values`` is finite: its dot product with zeros is 0.0 for finite values (however
    large: x * 0 == 0) and NaN as soon as one is NaN or infinite. One call instead of ``isfinite`` + ``all``."""
    n = values.shape[0]
    return values.dot(_ZEROS[n] if n <= 32 else np.zeros(n)) == 0.0


def finite_state(state: ArmState) -> str | None:
    """Name of the first non-finite ArmState field, or None when all are finite.

    First one sum of every value: finite, every value is (a NaN or an infinity makes it NaN or infinite); not finite
    (also when finite values overflow it), the fields are checked one by one."""
    w = state.wrench
    total = sum(state.q_rad.tolist()) + sum(state.dq_rad_s.tolist()) + sum(state.current_a.tolist()) + state.t_s
    if math.isfinite(total if w is None else total + sum(w.tolist())):
        return None
    if not all_finite(state.q_rad):
        return "q_rad"
    if not all_finite(state.dq_rad_s):
        return "dq_rad_s"
    if not all_finite(state.current_a):
        return "current_a"
    if state.wrench is not None and not all_finite(state.wrench):
        return "wrench"
    if not math.isfinite(state.t_s):
        return "t_s"
    return None


class SetpointGuard:
    """Bounds from ``description``: q_min_rad, q_max_rad (nq,) [rad], dq_max_rad_s (nq,) [rad/s]; period_s [s].

    ``check`` compares plain floats joint by joint (five joints: cheaper than numpy's temporaries), in the order
    and with the arithmetic of the vector form: non-finite or ill-shaped first, then the first joint outside its
    limits, then the joint whose speed exceeds its limit the most."""

    def __init__(self, description: ArmDescription, period_s: float) -> None:
        self.q_min_rad = np.array([j.q_min_rad for j in description.joints]) - LIMIT_TOL_RAD
        self.q_max_rad = np.array([j.q_max_rad for j in description.joints]) + LIMIT_TOL_RAD
        self.dq_max_rad_s = np.array([j.max_speed_rad_s for j in description.joints]) * SPEED_MARGIN
        self.period_s = period_s
        self._names = [j.name for j in description.joints]
        self._q_min = self.q_min_rad.tolist()
        self._q_max = self.q_max_rad.tolist()
        self._dq_max = self.dq_max_rad_s.tolist()
        self._shape = self.q_min_rad.shape
        self._nonfinite = ("guard_nonfinite", "controller produced a non-finite or ill-shaped set-point")

    def check(self, state: ArmState, q: np.ndarray, last_cmd: np.ndarray | None) -> tuple[str, str] | None:
        """(fault code, message) when ``q`` must not reach the drives, None when it may. last_cmd: the last
        set-point accepted while enabled (None: the speed is measured from the measured pose).

        One pass over the joints (no calls but the two ``tolist``): a set-point inside every joint's range is
        finite (NaN and infinities fail the range test), so the finiteness check runs only when a joint is out
        of range, and then first, as in the vector form."""
        if q.shape != self._shape:
            return self._nonfinite
        qs = q.tolist()
        q_min, q_max = self._q_min, self._q_max
        for j in range(len(qs)):
            x = qs[j]
            if not q_min[j] <= x <= q_max[j]:
                return self._out_of_range(qs)
        if state.enabled and not state.stopped:
            ref = (last_cmd if last_cmd is not None else state.q_rad).tolist()
            worst = -1  # the joint np.argmax(speed - dq_max) names: the largest excess, first on a tie
            worst_excess = -math.inf
            dq_max, period = self._dq_max, self.period_s
            for j in range(len(qs)):
                d = qs[j] - ref[j]
                speed = (d if d >= 0.0 else -d) / period  # abs(d): |d| for a finite d, inline (no call)
                excess = speed - dq_max[j]
                if speed > dq_max[j] + 1e-9 and excess > worst_excess:
                    worst, worst_excess = j, excess
            if worst >= 0:
                d = qs[worst] - ref[worst]
                speed = (d if d >= 0.0 else -d) / period
                return "guard_speed", f"set-point of {self._names[worst]} moves at {speed:.3f} rad/s"
        return None

    def _out_of_range(self, qs: list[float]) -> tuple[str, str]:
        """The refusal of a set-point with a joint out of range: non-finite first, else the first joint outside."""
        if not math.isfinite(sum(x * 0.0 for x in qs)):  # x * 0.0 is 0.0 for any finite x, NaN otherwise
            return self._nonfinite
        for j, x in enumerate(qs):
            if x < self._q_min[j] or x > self._q_max[j]:
                return "guard_joint_limit", f"set-point of {self._names[j]} outside its limits: {x:.4f} rad"
        raise AssertionError("a set-point out of range has a joint outside its limits")  # pragma: no cover


def hold_step(base: Step | None, q_rad: np.ndarray, mode: ModeCommand, gains: Gains) -> Step:
    """A Step that holds the arm at ``q_rad``: ``base`` (the refused step, or the last good one) with that
    set-point and ``HOLD_NOTES``; before any step, zeros that are not detectable with ``mode`` and ``gains``."""
    if base is not None:
        return dataclasses.replace(base, q_cmd_rad=frozen_array(q_rad), notes=HOLD_NOTES)
    zeros = frozen_array(np.zeros(3))
    return Step(
        q_cmd_rad=frozen_array(q_rad),
        setpoint_m=zeros,
        anchor_m=zeros,
        ee_position_m=zeros,
        force_n=zeros,
        force_detectable=False,
        mode=mode,
        gains=gains,
        notes=HOLD_NOTES,
    )
