"""Calibration of the current model (thesis figure 4.14): effective torque constants and the friction band from the
mean hold current at one pose with several payload masses (``calibrate_current``; the offline experiment in
``server.tools.experiments.current`` measures them). ``controller.current_force.CurrentForce`` takes the fit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controller.kinematics import ArmModel
from hardware.base import frozen_array
from hardware.values import check_float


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
