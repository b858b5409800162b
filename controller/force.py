"""External force on the hand, base axes [N], from the wrist F/T sensor or from the joint motor currents.

Sign: ``force_n`` is the force the environment (a person, a contact) applies to the hand.

Wrist sensor (``SensorForce``): the reading f_ee (EE axes) = R^T (F_ext + m_tool g) + bias. The bias
is tared as the mean of the first ``tare_samples`` readings after construction or ``tare()`` (the hand
must be free then; the estimate is 0 while taring), with the tool weight taken out at each sample's
pose; then F_ext = R (f_ee - bias) - m_tool g. Low-pass filtered.

Motor currents (``CurrentForce``, thesis section 4.4): joint torque tau_m = k I with k = N eta k_t per
joint (``JointSpec.torque_per_amp_nm``, or fitted by ``calibrate_current``; optionally a different k
for negative currents). The joints are position controlled, so most of the current that moves them is
the drives' own tracking effort (the reflected rotor inertia, N^2 J_rotor ~ 17 kg m^2 on the shoulder,
dominates): taken as external force it feeds the set-point's motion back into the admittance as a
stiff spring, which a low-pass only destabilises. The external joint torque is therefore estimated
with a generalised-momentum observer (De Luca and Mattone 2003; Haddadin et al. 2017): with p = M(q) dq
(M with the rotor inertias),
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
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controller.kinematics import ArmModel
from hardware.base import frozen_array
from hardware.values import check_float


def lowpass_alpha(cutoff_hz: float, dt_s: float) -> float:
    """Gain of the exact first-order low-pass y += alpha (u - y) for one period dt_s."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)


class SensorForce:
    """Force from the six-axis wrist sensor. cutoff_hz: low-pass corner; tare_samples: bias average."""

    def __init__(self, arm: ArmModel, *, cutoff_hz: float = 30.0, tare_samples: int = 50) -> None:
        self.cutoff_hz = check_float("cutoff_hz", cutoff_hz, 0.1, 1000.0)
        if not isinstance(tare_samples, int) or not 1 <= tare_samples <= 100000:
            raise ValueError(f"tare_samples must be an int in [1, 100000], got {tare_samples!r}")
        self.tare_samples = tare_samples
        self.arm_tool_kg = float(arm.description.tool.mass_kg)
        self._gravity = np.asarray(arm.description.gravity_m_s2, dtype=float)
        self._tool_weight_n = arm.description.tool.mass_kg * self._gravity
        self.payload_kg = 0.0
        self.bias_n = np.zeros(3)
        self.force_n = np.zeros(3)
        self.detectable = True
        self._sum = np.zeros(3)
        self._count = 0
        self._alpha_dt = -1.0
        self._alpha = 1.0

    @property
    def taring(self) -> bool:
        return self._count < self.tare_samples

    def set_payload(self, mass_kg: float) -> None:
        """A point mass held at the end-effector [kg]: its weight is taken out beside the tool's (and at a tare).
        The filtered estimate moves by the weight's change at once: the low-pass is linear, so shifting its input
        by a constant shifts its state by the same (no 30 Hz lag for the enable check to read half-settled)."""
        weight_n = (self.arm_tool_kg + float(mass_kg)) * self._gravity
        if not self.taring:
            self.force_n -= weight_n - self._tool_weight_n
        self.payload_kg = float(mass_kg)
        self._tool_weight_n = weight_n

    def tare(self) -> None:
        """Restart the bias average (hand free, or holding just the configured payload) and zero the estimate."""
        self._sum[:] = 0.0
        self._count = 0
        self.force_n[:] = 0.0

    def update(self, R_base_ee: np.ndarray, wrench: np.ndarray, dt_s: float) -> np.ndarray:
        """New filtered estimate (3,) [N] from R_base_ee (3, 3) and the wrench (6,) in EE axes."""
        f_ee = wrench[:3]
        if self._count < self.tare_samples:
            self._sum += f_ee - R_base_ee.T @ self._tool_weight_n
            self._count += 1
            self.bias_n[:] = self._sum / self._count
            return self.force_n
        raw = R_base_ee @ (f_ee - self.bias_n) - self._tool_weight_n
        if dt_s != self._alpha_dt:
            self._alpha, self._alpha_dt = lowpass_alpha(self.cutoff_hz, dt_s), dt_s
        self.force_n += self._alpha * (raw - self.force_n)
        return self.force_n


#: Corner of the low-pass on the velocity readout that tells sliding from rest [Hz].
VELOCITY_CUTOFF_HZ = 20.0
#: The momentum observer's gain per control period is capped at this (K_O dt <= 0.25): at 250 Hz over CAN
#: the full 150 /s let the sampled data's errors through (follow drifted 4.5 mm after release, 1.5 mm capped).
OBSERVER_GAIN_PER_PERIOD = 0.25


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
        self.force_n = np.zeros(3)
        #: The observer's estimate of the external joint torque, before the dead zone [N m] (nq,).
        self.tau_ext_nm = np.zeros(arm.nq)
        self.residual_nm = np.zeros(arm.nq)
        #: What the estimate cannot see at rest: the dead zone's width per joint now [N m] (nq,).
        self.blind_band_nm = self.band_nm.copy()
        #: Direction of each joint's last motion (+1, -1; 0 before it moved) (nq,).
        self.last_direction = np.zeros(arm.nq)
        self.detectable = False
        self._anchor_q = np.full(arm.nq, np.nan)
        self._v_f = np.zeros(arm.nq)
        self._v_alpha = 1.0
        self._inv_moving = 1.0 / max(self.moving_rad_s, 1e-9)
        self._p0 = np.zeros(arm.nq)
        self._integral = np.zeros(arm.nq)
        self._started = False
        self._gain = self.observer_gain_per_s
        self._alpha_dt = -1.0
        self._alpha = 1.0
        self._eye = np.eye(len(self.rows))
        self._raw = np.zeros(3)
        self._gravity = np.asarray(arm.description.gravity_m_s2, dtype=float)
        #: Weight of the configured payload at the end-effector [N] (base axes), taken out with g(q).
        self.payload_weight_n = np.zeros(3)
        self._payload = False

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
        self.force_n[:] = 0.0
        self.tau_ext_nm[:] = 0.0
        self._started = False

    def blind_force_n(self, J: np.ndarray) -> float:
        """How large a force at the hand [N] the dead zone hides now: the blind band mapped like the residual."""
        Jt = J[self.rows]
        return float(np.linalg.norm(_solve_spd(Jt @ Jt.T + self.lam2 * self._eye, Jt @ self.blind_band_nm)))

    def joint_torque_nm(self, current_a: np.ndarray) -> np.ndarray:
        """Motor torque at the joints (nq,) [N m] from the signed currents (nq,) [A]."""
        return np.where(current_a >= 0.0, self.k_pos, self.k_neg) * current_a

    def _remember_motion(self, q: np.ndarray, dq: np.ndarray) -> None:
        """The direction of each joint's last motion: the velocity's sign while |dq| is above ``moving_rad_s``,
        else a play operator on q (width ``play_rad``), which also sees motions too slow for the readout."""
        anchor = self._anchor_q
        if not self._started or np.isnan(anchor[0]):
            anchor[:] = q
        over = q - anchor
        up = (over > self.play_rad) | (dq > self.moving_rad_s)
        down = (over < -self.play_rad) | (dq < -self.moving_rad_s)
        if up.any() or down.any():
            d = self.last_direction
            d[up] = 1.0
            d[down] = -1.0
            np.clip(anchor, q - self.play_rad, q + self.play_rad, out=anchor)
            self.blind_band_nm = np.where(d == 0.0, self.band_nm, self.memory_band_nm)

    def update(self, q: np.ndarray, dq: np.ndarray, current_a: np.ndarray, J: np.ndarray, dt_s: float) -> np.ndarray:
        """New filtered estimate (3,) [N] from q, dq, currents (nq,) and J (6, nq) at q."""
        arm = self.arm
        if self._offset:
            current_a = current_a - self.current_offset_a
        k = self.k_pos if self._same_k else np.where(current_a >= 0.0, self.k_pos, self.k_neg)
        g = arm.gravity_torque(q)
        p = arm.momentum(q, dq, g)
        if self._payload:  # the payload's gravity torque joins the arm's (not its momentum: a point mass)
            g -= J[:3].T @ self.payload_weight_n
        if dt_s != self._alpha_dt:
            self._alpha, self._alpha_dt = lowpass_alpha(self.cutoff_hz, dt_s), dt_s
            self._v_alpha = lowpass_alpha(VELOCITY_CUTOFF_HZ, dt_s)
            self._gain = min(self.observer_gain_per_s, OBSERVER_GAIN_PER_PERIOD / dt_s)
            self._started = False
        # how much each joint is at rest (1) or sliding (0), from the low-passed velocity readout: a
        # continuous blend, since a switch on the noisy readout flips the dead zone on and off (a relay)
        v_f = self._v_f
        v_f += self._v_alpha * (dq - v_f)
        rest = np.maximum(1.0 - np.abs(v_f) * self._inv_moving, 0.0)
        moving = rest == 0.0
        self._remember_motion(q, dq)
        # dp/dt without the external torque: tau_m - tau_f - g + C^T dq; tau_f: sliding model, or at rest
        # the sliding friction of the last motion
        dp_known = k * current_a - g + arm.coriolis_transpose_velocity(q, dq)
        # a joint turning (slow, against its last direction) already slides the other way
        turning = dq * self.last_direction < 0.0
        dp_known -= self.coulomb_nm * np.where(turning, np.sign(dq), self.last_direction)
        dp_known -= self.viscous * dq
        if not self._started:  # start where the statics put it: r = g - tau_m (+ friction), no transient
            self._started = True
            self.tau_ext_nm[:] = -dp_known
            self._p0[:] = p
            self._integral[:] = -self.tau_ext_nm / self._gain
        else:
            self._integral += (dp_known + self.tau_ext_nm) * dt_s
            self.tau_ext_nm[:] = self._gain * (p - self._p0 - self._integral)
        r = self.tau_ext_nm.copy()
        # static joints: dead zone of the blind band (soft); moving joints: as is
        band = self.blind_band_nm
        mag = np.abs(r)
        shrink = np.minimum(mag, band) * rest
        self.detectable = bool(np.any(moving | (mag > band)))
        r -= np.sign(r) * shrink
        self.residual_nm[:] = r
        Jt = J[self.rows]
        self._raw[self.rows] = _solve_spd(Jt @ Jt.T + self.lam2 * self._eye, Jt @ r)
        self.force_n += self._alpha * (self._raw - self.force_n)
        return self.force_n


def _solve_spd(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A x = b for a small (2x2 or 3x3) matrix by cofactors (numpy's solve costs ~10 us on tiny systems)."""
    if A.shape == (3, 3):
        (a, b_, c), (d, e, f), (g, h, i) = A.tolist()
        co = np.array(
            [
                [e * i - f * h, c * h - b_ * i, b_ * f - c * e],
                [f * g - d * i, a * i - c * g, c * d - a * f],
                [d * h - e * g, b_ * g - a * h, a * e - b_ * d],
            ]
        )
        det = a * co[0, 0] + b_ * co[1, 0] + c * co[2, 0]
        if abs(det) > 1e-300:
            out: np.ndarray = co @ b / det
            return out
    return np.linalg.solve(A, b)


@dataclass(frozen=True)
class CurrentCalibration:
    """Fit of mean hold current against payload mass per joint (thesis figure 4.14): I = a + b m.

    Arrays (nq,). torque_per_amp_nm: fitted k = p / b where p [N m/kg] is the payload torque per kg at
    the calibration pose (the nominal value where the joint does not feel the payload, ``fitted``
    False); intercept_a, slope_a_per_kg: the line; friction_offset_nm: a k - g(q), the static friction
    the line implies; friction_band_nm: max(|offset|, k max|residual|); min_detectable_mass_kg: band / |p|;
    r_squared, rms_residual_a: fit quality; n_samples.
    """

    torque_per_amp_nm: np.ndarray
    fitted: np.ndarray
    intercept_a: np.ndarray
    slope_a_per_kg: np.ndarray
    friction_offset_nm: np.ndarray
    friction_band_nm: np.ndarray
    min_detectable_mass_kg: np.ndarray
    r_squared: np.ndarray
    rms_residual_a: np.ndarray
    n_samples: int


def calibrate_current(
    arm: ArmModel, q_rad: Sequence[float] | np.ndarray, samples: Sequence[tuple[float, Sequence[float] | np.ndarray]]
) -> CurrentCalibration:
    """Fit effective torque constants and the friction band from (payload mass [kg], mean current (nq,) [A])
    pairs measured holding the pose q_rad (nq,). At least two distinct masses."""
    q = np.asarray(q_rad, dtype=float)
    if q.shape != (arm.nq,) or not np.all(np.isfinite(q)):
        raise ValueError(f"q_rad must be {arm.nq} finite numbers")
    if len(samples) < 2:
        raise ValueError("samples: need at least two (mass_kg, current_a) pairs")
    m = np.array([check_float("samples mass_kg", s[0], 0.0, 100.0) for s in samples])
    cur = np.array([np.asarray(s[1], dtype=float) for s in samples])
    if cur.shape != (len(samples), arm.nq) or not np.all(np.isfinite(cur)):
        raise ValueError(f"samples current_a: each must be {arm.nq} finite numbers")
    if np.ptp(m) <= 0.0:
        raise ValueError("samples: masses must not all be equal")
    A = np.column_stack([np.ones_like(m), m])
    coef, *_ = np.linalg.lstsq(A, cur, rcond=None)
    a, b = coef[0], coef[1]
    resid = cur - A @ coef
    ss_tot = np.sum((cur - cur.mean(axis=0)) ** 2, axis=0)
    r2 = np.where(ss_tot > 0.0, 1.0 - np.sum(resid**2, axis=0) / np.where(ss_tot > 0.0, ss_tot, 1.0), 0.0)
    p = arm.payload_gravity_torque(q, 1.0)
    g = arm.gravity_torque(q)
    nominal = np.array([j.torque_per_amp_nm for j in arm.description.joints])
    fitted = (np.abs(p) > 1e-3) & (np.abs(b) > 1e-12) & (np.sign(p) == np.sign(b))
    k = np.where(fitted, p / np.where(fitted, b, 1.0), nominal)
    offset = a * k - g
    band = np.maximum(np.abs(offset), k * np.max(np.abs(resid), axis=0))
    min_mass = np.where(np.abs(p) > 1e-3, band / np.maximum(np.abs(p), 1e-3), np.inf)
    return CurrentCalibration(
        torque_per_amp_nm=frozen_array(k),
        fitted=np.array(fitted, dtype=bool),
        intercept_a=frozen_array(a),
        slope_a_per_kg=frozen_array(b),
        friction_offset_nm=frozen_array(offset),
        friction_band_nm=frozen_array(band),
        min_detectable_mass_kg=frozen_array(min_mass),
        r_squared=frozen_array(r2),
        rms_residual_a=frozen_array(np.sqrt(np.mean(resid**2, axis=0))),
        n_samples=len(samples),
    )
