"""Reaching a candidate set-point (thesis 4.2.5): the workspace guard, the DLS IK from the previous command within
the joint limits less their margin, and the joint speed limit. A refusal says why; ``Controller`` then keeps
the previous set-point (module doc of ``controller.controller``).
"""

from __future__ import annotations

import numpy as np

import controller._chain as _chain
from controller import safety
from controller.config import ControllerConfig
from controller.dls import dls_settings, failure_reason, solve_prepared
from controller.kinematics import ArmModel
from hardware.base import frozen_array


class Reach:
    """The joints for a set-point, for one arm and configuration (not thread-safe: it caches per dt)."""

    def __init__(self, arm: ArmModel, config: ControllerConfig) -> None:
        cfg = config
        self.arm = arm
        self._ik = dls_settings(tol_m=cfg.ik_tol_m, max_iterations=cfg.ik_max_iterations)
        self._max_joint_speed = (arm.max_speed_rad_s * cfg.joint_speed_fraction).tolist()
        self._max_step_dt = -1.0
        self._max_step: list[float] = []
        self._q_min, self._q_max = arm.q_min_rad.tolist(), arm.q_max_rad.tolist()
        self._shoulder = (0.0, 0.0, 0.0)
        self._reach_m = float(arm.description.max_reach_m)
        self._margin_m, self._min_radius_m = cfg.workspace_margin_m, cfg.min_radius_m
        self._joint_margin_rad = cfg.joint_limit_margin_rad
        #: The 3-row task of a compiled chain runs in one call (``controller._chain.reach3``).
        self._compiled = arm.chain is not None and arm.task_rows == (0, 1, 2)

    def joints(
        self, target_m: list[float], q_cmd: np.ndarray, start: tuple[np.ndarray, np.ndarray] | None, dt_s: float
    ) -> tuple[np.ndarray | None, float, str, np.ndarray | None]:
        """(q (nq,) read-only, scale, why, reached_m) for the set-point target_m (3,) [m] from the previous command
        q_cmd: q None when refused (why: the reason); scale < 1 when the joint speed limit scaled the step down, and
        then reached_m (3,) [m] (read-only) is the hand's position at q (else None). start: (position, J) already
        computed at q_cmd."""
        why = safety.workspace_problem(target_m, self._shoulder, self._reach_m, self._margin_m, self._min_radius_m)
        if why is not None:
            return None, 0.0, why + ": kept the previous set-point", None
        if dt_s != self._max_step_dt:
            self._max_step = [v * dt_s for v in self._max_joint_speed]
            self._max_step_dt = dt_s
        q_prev = q_cmd.tolist()
        if self._compiled:
            sp, sJ = (None, None) if start is None else start
            q, status, res, _, scale, p = _chain.reach3(
                self.arm.chain, target_m, q_prev, self._q_min, self._q_max, self._joint_margin_rad, self._ik.packed,
                sp, sJ, self._max_step,
            )  # fmt: skip
            if status != 0:
                return None, 0.0, f"IK failed ({failure_reason(status, res)}): kept the previous set-point", None
            return frozen_array(q), scale, "", None if scale == 1.0 else frozen_array(p)
        lo, hi = safety.ik_limits(q_prev, self._q_min, self._q_max, self._joint_margin_rad)
        r = solve_prepared(self.arm, target_m, q_cmd, self._ik, lo, hi, start)
        if not r.converged:
            return None, 0.0, f"IK failed ({r.reason}): kept the previous set-point", None
        q_new, scale = safety.limit_joint_step(q_prev, r.q.tolist(), self._max_step)
        if scale == 1.0:
            return r.q, scale, "", None
        q_lim = frozen_array(q_new)
        return q_lim, scale, "", frozen_array(self.arm.position_and_jacobian(q_lim)[0])
