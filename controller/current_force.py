"""External force on the hand, base axes [N], from the joint motor currents (thesis section 4.4).

Sign: ``force_n`` is the force the environment (a person, a contact) applies to the hand.

Joint torque tau_m = k I with k = N eta k_t per joint (``JointSpec.torque_per_amp_nm``, or fitted by
``controller.current_calibration``; optionally a different k for negative currents). The joints are position
controlled, so most of the current that moves them is the drives' own tracking effort (the reflected rotor
inertia, N^2 J_rotor ~ 17 kg m^2 on the shoulder, dominates): taken as external force it feeds the
set-point's motion back into the admittance as a stiff spring, which a low-pass only destabilises. The
external joint torque is therefore estimated with a generalised-momentum observer (De Luca and Mattone 2003;
Haddadin et al. 2017): with p = M(q) dq (M with the rotor inertias),
    r = K_O (p - p(0) - int(tau_m - tau_f - g(q) + C^T(q, dq) dq + r) dt),
so that dr/dt = K_O (tau_ext - r): a first-order lag of the true external torque, free of acceleration
(no differentiated encoder) and of the tracking torque. Friction tau_f, as a harmonic-drive joint shows it
(stiction, rest hysteresis; ``hardware.sim.dynamics``): moving (|dq| above a threshold) the Coulomb +
viscous model c sign(dq) + b dq; at rest the joint keeps the friction it had when it stopped, so the
estimate takes c times the direction of its last motion (a play operator on q of ``play_counts`` encoder
counts remembers it, also for motions too slow for the velocity readout). What it cannot see: at rest the
true static friction can be anywhere in [-c_s, c_s] (breakaway c_s), a change of the external torque
inside the band moves nothing and changes no current. So r is passed through a dead zone (soft: r - w
sign(r) outside, 0 inside) of width w = c_s before the joint has moved (nothing known) and w =
``memory_band_nm`` (default c_s - c: how far the rest friction can sit from its sliding value) after;
``blind_band_nm`` is that width per joint and ``detectable`` is False when every joint's residual is
inside it: a small force there is unobservable, not zero (the thesis saw loads under about 1 kg vanish in
the current). F = (J J^T + lambda^2 I)^-1 J r on the task rows, then low-pass.

Per tick, for a compiled chain with the task rows x, y, z, the whole update is one call
(``controller._chain.current_force``): the observer's dynamics terms, the joint-wise law
(``controller.observer.observer_joints`` on plain floats, compiled from controller/_observer.h: the same operations
in the same order), the damped pseudo-inverse with the band's force beside it and the low-pass, bit for bit the
step-by-step ``_update`` (tests/test_tick_kernel_controller.py); other arms take ``_update``'s steps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

import controller._chain as _chain
import controller._kernel as _kernel
from controller.cofactors import cofactors
from controller.force import lowpass_alpha
from controller.kinematics import ArmModel
from hardware.base import frozen3, frozen_array
from hardware.values import check_float

#: Corner of the low-pass on the velocity readout that tells sliding from rest [Hz].
VELOCITY_CUTOFF_HZ = 20.0
#: The momentum observer's gain per control period is capped at this (K_O dt <= 0.25): at 250 Hz over CAN
#: the full 150 /s let the sampled data's errors through (follow drifted 4.5 mm after release, 1.5 mm capped).
OBSERVER_GAIN_PER_PERIOD = 0.25
_ZERO3 = frozen_array((0.0, 0.0, 0.0))


class CurrentForce:
    """Force from motor currents (module doc). observer_gain_per_s: K_O [1/s], the momentum observer's bandwidth
    (at most ``OBSERVER_GAIN_PER_PERIOD / dt``); cutoff_hz: the low-pass after it; torque_per_amp_nm (nq,)
    [N m/A]: default from the description; torque_per_amp_neg_nm: for negative currents (default the same);
    friction_band_nm (nq,): the breakaway band c_s (default the description's ``static_friction_nm``);
    memory_band_nm (nq,): the dead zone once a joint has moved (default c_s - c); damping_m: lambda of
    the damped pseudo-inverse [m]; moving_rad_s: |dq| above which a joint counts as moving; play_counts:
    width of the play operator that remembers the direction of the last motion [encoder counts]."""

    def __init__(
        self,
        arm: ArmModel,
        *,
        observer_gain_per_s: float = 150.0,
        cutoff_hz: float = 10.0,
        torque_per_amp_nm: Sequence[float] | np.ndarray | None = None,
        torque_per_amp_neg_nm: Sequence[float] | np.ndarray | None = None,
        friction_band_nm: Sequence[float] | np.ndarray | None = None,
        memory_band_nm: Sequence[float] | np.ndarray | None = None,
        damping_m: float = 0.02,
        moving_rad_s: float = 0.01,
        play_counts: float = 15.0,
    ) -> None:
        joints = arm.description.joints
        self.arm = arm
        self.observer_gain_per_s = check_float("observer_gain_per_s", observer_gain_per_s, 0.1, 1000.0)
        self.cutoff_hz = check_float("cutoff_hz", cutoff_hz, 0.1, 1000.0)
        self.k_pos = self._per_joint("torque_per_amp_nm", torque_per_amp_nm, [j.torque_per_amp_nm for j in joints])
        self.k_neg = self._per_joint("torque_per_amp_neg_nm", torque_per_amp_neg_nm, self.k_pos)
        if np.any(self.k_pos <= 0.0) or np.any(self.k_neg <= 0.0):
            raise ValueError("torque_per_amp_nm must be > 0 for every joint")
        self.coulomb_nm = np.array([j.coulomb_friction_nm for j in joints])
        self.band_nm = self._per_joint("friction_band_nm", friction_band_nm, [j.static_friction_nm for j in joints])
        if np.any(self.band_nm < 0.0):
            raise ValueError("friction_band_nm must be >= 0 for every joint")
        default_memory = np.maximum(self.band_nm - self.coulomb_nm, 0.0)
        self.memory_band_nm = self._per_joint("memory_band_nm", memory_band_nm, default_memory)
        if np.any(self.memory_band_nm < 0.0):
            raise ValueError("memory_band_nm must be >= 0 for every joint")
        self._same_k = bool(np.array_equal(self.k_pos, self.k_neg))
        #: Offset of each drive's current readout [A] (``JointSpec.current_offset_a``), taken out first.
        self.current_offset_a = np.array([j.current_offset_a for j in joints])
        self._offset = bool(np.any(self.current_offset_a))
        self.viscous = np.array([j.viscous_friction_nm_s_per_rad for j in joints])
        self.lam2 = check_float("damping_m", damping_m, 0.0, 1.0) ** 2
        self.moving_rad_s = check_float("moving_rad_s", moving_rad_s, 0.0, 10.0)
        counts = check_float("play_counts", play_counts, 0.0, 1e6)
        self.play_rad = np.array([counts / max(j.counts_per_rad, 1e-9) for j in joints])
        self.rows = np.flatnonzero(arm.task_axes)
        self.force_n = _ZERO3
        self.detectable = False
        # the per-tick state and parameters as plain floats (nq,)
        n = arm.nq
        self._k_pos, self._k_neg = self.k_pos.tolist(), self.k_neg.tolist()
        self._coulomb, self._viscous = self.coulomb_nm.tolist(), self.viscous.tolist()
        self._band, self._memory = self.band_nm.tolist(), self.memory_band_nm.tolist()
        self._play, self._offset_a = self.play_rad.tolist(), self.current_offset_a.tolist()
        self._refl = arm.reflected_inertia_kg_m2.tolist()
        self._tau = [0.0] * n  # the observer's estimate of the external joint torque, before the dead zone [N m]
        self._residual = [0.0] * n
        self._blind = list(self._band)  # what the estimate cannot see at rest: the dead zone's width now [N m]
        #: ``_tau`` itself (updated in place by each update): the contact detector reads it.
        self.tau_live = self._tau
        self._dir = [0.0] * n  # direction of each joint's last motion (+1, -1; 0 before it moved)
        self._anchor_q = [0.0] * n  # the play operator's anchor (set at the first update)
        self._v_f, self._p0, self._integral, self._zeros = [0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n
        self._v_alpha, self._inv_moving = 1.0, 1.0 / max(self.moving_rad_s, 1e-9)
        #: ``controller._chain.current_force``'s lists (the parameters, then the state lists it updates in place).
        self._lists = (
            self._k_pos, None if self._same_k else self._k_neg, self._offset_a if self._offset else None,
            self._refl, self._coulomb, self._viscous, self._band, self._memory, self._play,
            self._dir, self._anchor_q, self._blind, self._tau, self._integral, self._p0, self._residual, self._v_f,
        )  # fmt: skip
        self._started, self._gain, self._alpha_dt, self._alpha = False, self.observer_gain_per_s, -1.0, 1.0
        self.gain_per_tick = 0.0
        self._lam2_eye = self.lam2 * np.eye(len(self.rows))
        self._task_rows, self._all_rows = arm.task_rows, arm.task_rows == (0, 1, 2)
        self._task_sel: slice | np.ndarray = slice(0, 3) if self._all_rows else self.rows
        self._solved: tuple[np.ndarray, np.ndarray, np.ndarray, float] | None = None  # (J, Jt, cofactors, det)
        #: (J, blind_force_n at J) from the last compiled ``update``: the band's force solved beside the residual's.
        self._blind_at: tuple[np.ndarray, float] | None = None
        self._gravity = np.asarray(arm.description.gravity_m_s2, dtype=float)
        #: Weight of the configured payload at the end-effector [N] (base axes), taken out with g(q).
        self.payload_weight_n = np.zeros(3)
        self._payload = False

    @property
    def tau_ext_nm(self) -> np.ndarray:
        """The observer's estimate of the external joint torque, before the dead zone [N m] (nq,)."""
        return frozen_array(self._tau)

    @property
    def blind_band_nm(self) -> np.ndarray:
        """What the estimate cannot see at rest: the dead zone's width per joint now [N m] (nq,)."""
        return frozen_array(self._blind)

    def set_payload(self, mass_kg: float) -> None:
        """A point mass held at the end-effector [kg]: its gravity torque -J_v^T m g joins g(q)."""
        self.payload_weight_n[:] = float(mass_kg) * self._gravity
        self._payload = mass_kg > 0.0

    def _per_joint(self, name: str, value: object, default: object) -> np.ndarray:
        a = np.array(default if value is None else value, dtype=float)
        if a.shape != (self.arm.nq,) or not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be {self.arm.nq} finite numbers, got {value!r}")
        return a

    def tare(self) -> None:
        """Zero the estimate and restart the observer at the next update (the current model needs no bias)."""
        self.force_n = _ZERO3
        self._tau[:] = [0.0] * self.arm.nq
        self._started = False

    def blind_force_n(self, J: np.ndarray) -> float:
        """How large a force at the hand [N] the dead zone hides now: the blind band mapped like the residual.
        J (6, nq): the Jacobian at the present q (the last ``update``'s, unchanged: its solve, or its factorisation)."""
        at = self._blind_at
        if at is not None and at[0] is J:
            return at[1]
        x = self._solve(J, self._blind, reuse=True)
        total = x[0] * x[0]
        for i in range(1, len(x)):
            total += x[i] * x[i]
        return math.sqrt(total)

    def update(self, q: np.ndarray, dq: np.ndarray, current_a: np.ndarray, J: np.ndarray, dt_s: float) -> np.ndarray:
        """New filtered estimate (3,) [N] (read-only) from q, dq, currents (nq,) and J (6, nq) at q."""
        if not self._all_rows or self.arm.chain is None:
            return self._update(q, dq, current_a, J, dt_s)
        if dt_s != self._alpha_dt:  # the whole update in one compiled call (_update's steps)
            self._period(dt_s)
        started, self._started = self._started, True
        w = self.payload_weight_n.tolist() if self._payload else None
        detectable, solved = _chain.current_force(
            self.arm.chain, q, dq, current_a, J, self._lists, w, self._v_alpha, self._inv_moving, self._gain,
            dt_s, self.moving_rad_s, started, self.lam2, self._alpha, self.force_n,
        )  # fmt: skip
        self.detectable = detectable
        if solved is not None:
            self._blind_at = (J, solved[3])
            force = self.force_n = frozen3(solved[0], solved[1], solved[2])
            return force
        self._blind_at = None
        return self._filtered(self._solve(J, self._residual, reuse=False))

    def _update(self, q: np.ndarray, dq: np.ndarray, current_a: np.ndarray, J: np.ndarray, dt_s: float) -> np.ndarray:
        """``update`` step by step: the observer's terms, its joints, the damped force and the low-pass (the path of
        an arm that is not a compiled chain or whose task rows are not x, y, z, and the reference of the one call)."""
        self._period(dt_s)
        ql, dql, cur = q.tolist(), dq.tolist(), current_a.tolist()
        if self._offset:
            cur = [c - o for c, o in zip(cur, self._offset_a, strict=True)]
        k = self._k_pos
        if not self._same_k:
            k = [a if c >= 0.0 else b for a, b, c in zip(k, self._k_neg, cur, strict=True)]
        if self.arm.chain is not None:  # compiled (controller._chain.observer_terms: pinocchio's to rounding)
            g, p, ct = _chain.observer_terms(self.arm.chain, q, dq)
        else:
            model, data = self.arm.model, self.arm.data
            g = pin.computeGeneralizedGravity(model, data, q).tolist()
            # p = M dq, rotor inertias included: RNEA with zero velocity and dq as acceleration is M dq + g
            p = pin.rnea(model, data, q, self.arm.zero_nq, dq).tolist()
            # dp/dt without the external torque: tau_m - tau_f - g + C^T dq (below)
            ct = (pin.computeCoriolisMatrix(model, data, q, dq).T @ dq).tolist()
        w: tuple[float, float, float] | None = None
        Jx = Jy = Jz = self._zeros
        if self._payload:  # the payload's gravity torque joins the arm's (not its momentum: a point mass)
            w0, w1, w2 = self.payload_weight_n.tolist()
            w = (w0, w1, w2)
            Jx, Jy, Jz = J[:3].tolist()
        started, self._started = self._started, True
        # the joints' law: controller.observer.observer_joints, compiled (controller/_kernel.c, bit for bit)
        detectable = _kernel.observer_joints(
            ql, dql, cur, k, g, p, ct, Jx, Jy, Jz, w, self._refl, self._coulomb, self._viscous, self._band,
            self._memory, self._play, self._dir, self._anchor_q, self._blind, self._tau, self._integral, self._p0,
            self._residual, self._v_f, self._v_alpha, self._inv_moving, self._gain, dt_s, self.moving_rad_s, started,
        )  # fmt: skip
        r = self._residual
        self.detectable = detectable
        if self._all_rows:  # the residual's force and the band's in one compiled solve (None: singular)
            both = _chain.damped_force3(J, r, self.lam2, self._blind)
            if both is not None:
                self._blind_at = (J, both[3])
                return self._filtered(both)
        self._blind_at = None
        return self._filtered(self._solve(J, r, reuse=False))

    def _period(self, dt_s: float) -> None:
        """The low-passes' and the observer's gains for the period dt_s [s]; a new period restarts the observer."""
        if dt_s != self._alpha_dt:
            self._alpha, self._alpha_dt = lowpass_alpha(self.cutoff_hz, dt_s), dt_s
            self._v_alpha = lowpass_alpha(VELOCITY_CUTOFF_HZ, dt_s)
            self._gain = min(self.observer_gain_per_s, OBSERVER_GAIN_PER_PERIOD / dt_s)
            self.gain_per_tick = self._gain * dt_s  # the observer's step toward the external torque per tick
            self._started = False

    def _filtered(self, x: list[float]) -> np.ndarray:
        """The low-passed force (3,) [N] from the task rows' raw force x (its first three items)."""
        if self._all_rows:
            r0, r1, r2 = x[0], x[1], x[2]
        else:
            raw = [0.0, 0.0, 0.0]
            for i, row in enumerate(self._task_rows):
                raw[row] = x[i]
            r0, r1, r2 = raw
        a = self._alpha
        f0, f1, f2 = self.force_n.tolist()
        force = self.force_n = frozen3(f0 + a * (r0 - f0), f1 + a * (r1 - f1), f2 + a * (r2 - f2))
        return force

    def _solve(self, J: np.ndarray, torque_nm: list[float], reuse: bool) -> list[float]:
        """(J J^T + lambda^2 I)^-1 J tau on the task rows (compiled for x, y, z: ``controller._chain``); with
        ``reuse`` the last factorisation when it was of J."""
        if self._all_rows:
            compiled = _chain.damped_force3(J, torque_nm, self.lam2)
            if compiled is not None:
                return compiled
        solved = self._solved
        if not reuse or solved is None or solved[0] is not J:
            Jt = J[self._task_sel]
            A = Jt @ Jt.T + self._lam2_eye
            co, det = cofactors(A)
            solved = self._solved = (J, Jt, co, det)
        _, Jt, co, det = solved
        b = Jt @ np.array(torque_nm)
        if det == 0.0:
            x: list[float] = np.linalg.solve(Jt @ Jt.T + self._lam2_eye, b).tolist()
            return x
        y = (co @ b).tolist()
        for i in range(len(y)):
            y[i] /= det
        return y
