"""Least-squares identification of the joint model the force from currents rests on.

Data: slow constant-velocity sweeps of each joint (the others held), with and without a known payload at the
hand. While a joint slides at constant speed its drive's current is

    I = I0 + (J a + g_j(q; pi) + tau_pay_j(q) + F_c sign(v) + b v) / k

with I0 the current readout's offset [A], k the torque per ampere [N m/A], F_c Coulomb [N m] and b viscous
[N m s/rad] friction, g_j the gravity torque, linear in the links' mass moments pi (pinocchio's
``computeJointTorqueRegressor`` at v = a = 0, the m and m c columns), and tau_pay_j the known payload's
torque, J the joint's inertia (reflected rotor N^2 J_rotor + links, taken constant over the sweep; the
reference acceleration a of the speed ramps excites it). Per joint this is linear in
theta = (I0, F_c / k, b / k, J / k, 1 / k, basis of g_j / k): ordinary least
squares, standard errors from the residual variance (delta method for the ratios).

Identifiability, said rather than guessed:
- k is seen only through the known payload: on a joint the payload's weight does not load (a vertical axis,
  a roll axis), 1/k cannot be told apart from the rest; k stays the description's value, and F_c, b are
  reported converted with it (``k_identified`` False).
- gravity enters through the combinations of mass moments the sweeps excite (the regressor's column space,
  rank by SVD); the mass moments are then solved over all joints at once as the smallest change from the
  description that fits (directions the data does not see keep the description's values).
- the current offset I0 is seen only where the gravity torque over the sweep has no constant part; else it
  is taken as 0 (``offset_identified`` False) and the constant goes into gravity.
- breakaway friction is not excited by sliding: the calibrated breakaway keeps the description's ratio.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from hardware.description import ArmDescription
from hardware.model import build_pinocchio_arm

#: Relative size (to the largest singular value) under which a regressor direction counts as unexcited.
RANK_TOL = 1e-4
#: The payload column must keep this share of its norm outside the other columns for k to be identified.
PAYLOAD_SHARE_MIN = 0.02


@dataclass(frozen=True)
class Samples:
    """Identification data, arrays (n, nq): q [rad], reference velocity v [rad/s] and acceleration a [rad/s^2]
    of the sweep, current [A];
    joint (n,): the swept joint (-1 for none); payload_kg (n,): the known payload at the hand [kg]."""

    q_rad: np.ndarray
    v_rad_s: np.ndarray
    a_rad_s2: np.ndarray
    current_a: np.ndarray
    joint: np.ndarray
    payload_kg: np.ndarray


@dataclass(frozen=True)
class JointFit:
    """One joint's identified values and their standard errors (``*_se``); rms residual [A] on the fit data."""

    name: str
    k_identified: bool
    offset_identified: bool
    torque_per_amp_nm: float
    torque_per_amp_se: float
    coulomb_nm: float
    coulomb_se: float
    viscous_nm_s_per_rad: float
    viscous_se: float
    current_offset_a: float
    current_offset_se: float
    inertia_kg_m2: float
    inertia_se: float
    rms_residual_a: float
    n_samples: int
    gravity_rank: int


class Regressors:
    """Gravity and payload torques of the described arm as regressors (pinocchio model of the description)."""

    def __init__(self, desc: ArmDescription) -> None:
        self.desc = desc
        self.pa = build_pinocchio_arm(desc)
        self.data = self.pa.model.createData()
        self.nq = desc.nq
        self.gravity = np.array(self.pa.model.gravity.linear)
        self.params = np.concatenate(
            [self.pa.model.inertias[i].toDynamicParameters() for i in range(1, self.pa.model.njoints)]
        )

    def gravity_rows(self, q: np.ndarray) -> np.ndarray:
        """Y (nq, 4 nq): gravity torques = Y pi_m, pi_m = (m, m c_x, m c_y, m c_z) per link."""
        z = np.zeros(self.nq)
        Y = pin.computeJointTorqueRegressor(self.pa.model, self.data, q, z, z)
        cols = np.concatenate([np.arange(10 * i, 10 * i + 4) for i in range(self.nq)])
        return np.asarray(Y[:, cols])

    def payload_torque(self, q: np.ndarray, mass_kg: float) -> np.ndarray:
        """Joint torques holding a point mass at the end-effector origin [N m] (nq,)."""
        pin.computeJointJacobians(self.pa.model, self.data, q)
        pin.updateFramePlacements(self.pa.model, self.data)
        J = pin.getFrameJacobian(self.pa.model, self.data, self.pa.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
        return np.asarray(-J.T @ (mass_kg * self.gravity))

    def mass_moments(self) -> np.ndarray:
        """pi_m of the description (4 nq,)."""
        return np.concatenate([self.params[10 * i : 10 * i + 4] for i in range(self.nq)])


def _basis(Y: np.ndarray) -> tuple[np.ndarray, int]:
    """An orthonormal basis of Y's column space (n, r) and its rank r."""
    if Y.size == 0 or not np.any(Y):
        return np.zeros((Y.shape[0], 0)), 0
    U, s, _ = np.linalg.svd(Y, full_matrices=False)
    r = int(np.sum(s > RANK_TOL * s[0]))
    return U[:, :r], r


def _share(col: np.ndarray, others: np.ndarray) -> float:
    """The share of ``col``'s norm that the columns ``others`` cannot explain (0..1)."""
    norm = float(np.linalg.norm(col))
    if norm == 0.0:
        return 0.0
    rest = col - others @ np.linalg.lstsq(others, col, rcond=None)[0]
    return float(np.linalg.norm(rest)) / norm


def fit_joint(reg: Regressors, samples: Samples, j: int) -> JointFit:
    """Least squares for joint j on the samples where it was swept (module doc)."""
    sel = samples.joint == j
    q, v, cur, pay = samples.q_rad[sel], samples.v_rad_s[sel, j], samples.current_a[sel, j], samples.payload_kg[sel]
    acc = samples.a_rad_s2[sel, j]
    n = len(cur)
    spec = reg.desc.joints[j]
    if n < 20:
        raise ValueError(f"{spec.name}: {n} samples, at least 20 needed")
    G = np.array([reg.gravity_rows(qi)[j] for qi in q])
    tp = np.array([reg.payload_torque(qi, m)[j] for qi, m in zip(q, pay, strict=True)])
    B, rank = _basis(G)
    ones = np.ones(n)
    # the offset is seen only where gravity has no constant part over the sweep (else: assumed 0)
    offset_ok = _share(ones, np.column_stack([np.sign(v), v, acc, B])) > PAYLOAD_SHARE_MIN
    base = np.column_stack([ones if offset_ok else np.zeros(n), np.sign(v), v, acc])
    others = np.column_stack([base, B])
    # k is identified when the payload column keeps a share of its norm outside the other columns
    k_ok = bool(np.linalg.norm(tp) > 1e-9 and _share(tp, others) > PAYLOAD_SHARE_MIN)
    A = np.column_stack([base, tp, B]) if k_ok else others
    theta, *_ = np.linalg.lstsq(A, cur, rcond=None)
    res = cur - A @ theta
    dof = max(n - A.shape[1], 1)
    cov = float(res @ res) / dof * np.linalg.pinv(A.T @ A)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    if not offset_ok:
        se[0] = float("nan")
    if k_ok:
        inv_k = float(theta[4])
        k = 1.0 / inv_k
        k_se = float(se[4]) / inv_k**2

        def ratio(i: int) -> tuple[float, float]:  # x = theta_i / theta_4, delta method
            x = float(theta[i]) * k
            grad = np.zeros(len(theta))
            grad[i], grad[4] = k, -float(theta[i]) * k * k
            return x, float(np.sqrt(max(float(grad @ cov @ grad), 0.0)))

        (fc, fc_se), (b, b_se), (jj, jj_se) = ratio(1), ratio(2), ratio(3)
    else:
        k, k_se = spec.torque_per_amp_nm, float("nan")
        fc, fc_se = float(theta[1]) * k, float(se[1]) * k
        b, b_se = float(theta[2]) * k, float(se[2]) * k
        jj, jj_se = float(theta[3]) * k, float(se[3]) * k
    return JointFit(
        spec.name, k_ok, bool(offset_ok), k, k_se, fc, fc_se, b, b_se, float(theta[0]), float(se[0]), jj, jj_se,
        float(np.sqrt(np.mean(res**2))), n, rank,
    )  # fmt: skip


def fit_mass_moments(reg: Regressors, samples: Samples, fits: list[JointFit]) -> np.ndarray:
    """pi_m over all joints: the smallest change from the description that fits the gravity torques the
    sweeps imply, tau_g = k (I - I0) - F_c sign(v) - b v - tau_pay."""
    rows, rhs = [], []
    for j, f in enumerate(fits):
        sel = np.flatnonzero(samples.joint == j)
        for i in sel[:: max(1, len(sel) // 400)]:
            q, v = samples.q_rad[i], samples.v_rad_s[i, j]
            tau = f.torque_per_amp_nm * (samples.current_a[i, j] - f.current_offset_a)
            tau -= f.coulomb_nm * np.sign(v) + f.viscous_nm_s_per_rad * v + f.inertia_kg_m2 * samples.a_rad_s2[i, j]
            tau -= reg.payload_torque(q, float(samples.payload_kg[i]))[j]
            rows.append(reg.gravity_rows(q)[j])
            rhs.append(tau)
    Y, t = np.array(rows), np.array(rhs)
    prior = reg.mass_moments()
    delta, *_ = np.linalg.lstsq(Y, t - Y @ prior, rcond=RANK_TOL)
    return np.asarray(prior + delta)


def predict_current(reg: Regressors, fit: JointFit, mass_moments: np.ndarray, q: np.ndarray, v: float, a: float,
                    payload_kg: float, j: int) -> float:  # fmt: skip
    """The model's current for joint j sliding at v, accelerating at a, through q with the payload [A]."""
    tau = float(reg.gravity_rows(q)[j] @ mass_moments) + float(reg.payload_torque(q, payload_kg)[j])
    tau += fit.inertia_kg_m2 * a
    tau += fit.coulomb_nm * np.sign(v) + fit.viscous_nm_s_per_rad * v
    return fit.current_offset_a + tau / fit.torque_per_amp_nm
