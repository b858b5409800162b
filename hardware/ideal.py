"""An ideal arm: the joints reach the command each tick. A real in-process ``hardware.Arm`` backend.

No simulated dynamics: ``command(q)`` (the tick's sync point) advances time by one control period and, while
enabled, sets q = clip(q_cmd, limits) and dq = (q - q_prev) / period. An external force on the hand
(base axes) and a payload at the end-effector origin can be set from any thread (atomic swaps of
frozen values). What it reports:

- wrench (EE axes, when ``ft_sensor``): R^T (F_ext + (m_payload + m_tool) g), torques 0 (the force
  acts at the EE origin; the tool's moment is not modelled);
- current_a: the motor currents of an infinitely stiff drive making that motion, through the gear
  model: the inverse dynamics tau = M(q) ddq + C(q, dq) dq + g(q) + J^T F_hold with the reflected rotor
  inertias in M, ddq = (dq - dq_prev) / period and F_hold = -(F_ext + m_payload g), plus, for a moving
  joint, the description's Coulomb + viscous friction c sign(dq) + b dq; I = tau / torque_per_amp. At
  rest the joint keeps the Coulomb friction of its last motion, c sign(last dq) (rest hysteresis, as in
  ``hardware.sim.dynamics``; 0 before it moved): the hold current is the statics plus that.

Starts disabled at ``q0_rad`` (default the home pose). enable/disable/stop/reset as the Arm docstring;
``command`` raises ValueError (and changes nothing) for a wrong shape or a non-finite value.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hardware.base import ArmError, ArmState, Fault, frozen_array
from hardware.description import ArmDescription
from hardware.model import build_pinocchio_arm
from hardware.values import check_float, check_vec3
from hardware.world import MAX_EXTERNAL_FORCE_N


class IdealArm:
    """The ideal position-controlled arm (module doc). control_period_s [s]: time per command()."""

    def __init__(
        self,
        desc: ArmDescription,
        *,
        control_period_s: float = 0.001,
        ft_sensor: bool = True,
        q0_rad: np.ndarray | None = None,
    ) -> None:
        self._desc = desc
        self.control_period_s = check_float("control_period_s", control_period_s, 1e-5, 1.0)
        self.ft_sensor = bool(ft_sensor)
        self._pin = build_pinocchio_arm(desc)
        self._data = self._pin.model.createData()
        self._lo = np.array([j.q_min_rad for j in desc.joints])
        self._hi = np.array([j.q_max_rad for j in desc.joints])
        self._k = np.array([j.torque_per_amp_nm for j in desc.joints])
        self._coulomb = np.array([j.coulomb_friction_nm for j in desc.joints])
        self._viscous = np.array([j.viscous_friction_nm_s_per_rad for j in desc.joints])
        self._g = np.asarray(desc.gravity_m_s2, dtype=float)
        q0 = np.array(desc.home_q_rad if q0_rad is None else q0_rad, dtype=float)
        if q0.shape != (desc.nq,) or not np.all(np.isfinite(q0)):
            raise ValueError(f"q0_rad must be {desc.nq} finite numbers")
        self._q = np.clip(q0, self._lo, self._hi)
        self._dq = np.zeros(desc.nq)
        self._last_sign = np.zeros(desc.nq)  # direction of each joint's last motion (rest hysteresis)
        self._ddq = np.zeros(desc.nq)
        self._armature = np.array([j.reflected_inertia_kg_m2 for j in desc.joints])
        self._t = 0.0
        self._force = frozen_array((0.0, 0.0, 0.0))
        self._payload_kg = 0.0
        self._enabled = False
        self._stopped = False
        self._closed = False
        self._faults: tuple[Fault, ...] = ()

    @property
    def description(self) -> ArmDescription:
        return self._desc

    # --- world ------------------------------------------------------------------------------------
    def set_external_force(self, force_n: object) -> None:
        """The push on the hand, base axes [N], (3,); |F_i| <= MAX_EXTERNAL_FORCE_N."""
        self._force = frozen_array(check_vec3("force_n", force_n, -MAX_EXTERNAL_FORCE_N, MAX_EXTERNAL_FORCE_N))

    def set_payload(self, mass_kg: float) -> None:
        """A point mass held at the end-effector origin [kg], 0..20."""
        self._payload_kg = check_float("mass_kg", mass_kg, 0.0, 20.0)

    def inject_fault(self, fault: Fault) -> None:
        """Latch a fault (as a drive would report one): the arm disables and holds."""
        self._faults = (*self._faults, fault)
        self._enabled = False

    # --- Arm --------------------------------------------------------------------------------------
    def read(self) -> ArmState:
        model, data, fid = self._pin.model, self._data, self._pin.ee_frame_id
        q = self._q
        J = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        pin.updateFramePlacement(model, data, fid)
        R = data.oMf[fid].rotation
        f_on_hand = self._force + self._payload_kg * self._g
        tau = pin.rnea(model, data, q, self._dq, self._ddq) + self._armature * self._ddq - J[:3].T @ f_on_hand
        # the drives overcome joint friction while moving; at rest it keeps the last motion's Coulomb level
        tau = tau + self._coulomb * self._last_sign + self._viscous * self._dq
        wrench = None
        if self.ft_sensor:
            f_sensor = R.T @ (f_on_hand + self._desc.tool.mass_kg * self._g)
            wrench = frozen_array(np.concatenate([f_sensor, np.zeros(3)]))
        return ArmState(
            t_s=self._t,
            q_rad=frozen_array(q),
            dq_rad_s=frozen_array(self._dq),
            current_a=frozen_array(tau / self._k),
            wrench=wrench,
            enabled=self._enabled,
            stopped=self._stopped,
            faults=self._faults,
        )

    def command(self, q_rad: np.ndarray) -> None:
        q_cmd = np.asarray(q_rad, dtype=float)
        if q_cmd.shape != (self._desc.nq,):
            raise ValueError(f"q_rad must have shape ({self._desc.nq},), got {q_cmd.shape}")
        if not np.all(np.isfinite(q_cmd)):
            raise ValueError(f"q_rad must be finite, got {q_cmd}")
        self._t += self.control_period_s
        if not self._enabled or self._stopped or self._faults:
            self._dq = np.zeros(self._desc.nq)
            self._ddq = np.zeros(self._desc.nq)
            return
        q_new = np.clip(q_cmd, self._lo, self._hi)
        dq = (q_new - self._q) / self.control_period_s
        self._ddq = (dq - self._dq) / self.control_period_s
        self._dq = dq
        self._q = q_new
        moving = np.abs(dq) > 1e-9
        if moving.any():
            self._last_sign = np.where(moving, np.sign(dq), self._last_sign)

    def enable(self) -> None:
        if self._closed:
            raise ArmError("arm is closed")
        if self._stopped:
            raise ArmError("enable refused: stop latched (reset first)")
        if self._faults:
            raise ArmError(f"enable refused: faulted ({self._faults[0].code})")
        self._enabled = True

    def disable(self) -> None:
        self._enabled = False
        self._dq = np.zeros(self._desc.nq)
        self._ddq = np.zeros(self._desc.nq)

    def stop(self) -> None:
        self._stopped = True
        self._enabled = False
        self._dq = np.zeros(self._desc.nq)
        self._ddq = np.zeros(self._desc.nq)

    def reset(self) -> None:
        self._stopped = False
        self._faults = ()

    def close(self) -> None:
        self._enabled = False
        self._closed = True
