"""The admittance law per translational axis: M x'' + D x' + K x = F (eq. 3.17 / 3.21), in discrete time.

x [m] is the offset of the set-point from its anchor x_0 (set-point x_d = x_0 + x), F [N] the external
force on the hand (after deadband), both in base axes, shape (3,). A push moves the hand with the push:
the static offset is x = F/K (eq. 3.21 writes the reaction force, hence its minus sign).

Discretisation: exact zero-order hold. Over one period the force is held constant and the state
s = (x, v) advances by s' = Ad s + Bd F with [Ad Bd; 0 1] = expm([A B; 0 0] dt), A = [[0, 1], [-K/M, -D/M]],
B = [0, 1/M]. The sampled state is the continuous solution itself, so the law is stable and
energy-consistent at any dt (0.2 ms .. 20 ms tested) over the whole gain box, including K = 0 or D = 0.
The matrix exponential is computed once per (gains, dt) by scaling and squaring; a step is a few
multiply-adds per axis.

``law="stiffness"`` is the thesis' stiffness-only form (eq. 3.24, section 4.2.3 "admittance control
without damping constant"): x = F/K directly, each tick; an axis with K = 0 has no finite static
answer and holds (x = 0).

Saturation (applied after the law, only removes energy): |x_i| <= max_offset_m per axis (the velocity
component pushing further out is zeroed), |v| <= max_speed_m_s and |x_k+1 - x_k| <= max_speed_m_s dt.
Gain changes are bumpless: (x, v) are kept, only the transition matrices change.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np

from controller.types import Floats, Gains
from hardware.base import frozen_array
from hardware.values import check_float

Law = Literal["admittance", "stiffness"]
LAWS: tuple[Law, ...] = ("admittance", "stiffness")
#: Shortest and longest control period the law is specified for [s].
DT_MIN_S = 1.0e-4
DT_MAX_S = 0.05


def expm_batch(A: np.ndarray) -> np.ndarray:
    """Matrix exponential of a stack of small square matrices, shape (..., n, n).

    Scaling and squaring with a degree-16 Taylor polynomial on ||A/2^s||_1 <= 0.5 (truncation < 1e-19).
    """
    norm = float(np.max(np.sum(np.abs(A), axis=-2))) if A.size else 0.0
    s = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    X = A / (2.0**s)
    n = A.shape[-1]
    eye = np.broadcast_to(np.eye(n), A.shape)
    E = eye.copy()
    term = eye.copy()
    for k in range(1, 17):
        term = term @ X / k
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


def zoh_matrices(gains: Gains, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(Ad (3, 2, 2), Bd (3, 2)): exact ZOH transition of (x, v) per axis for one period dt_s."""
    M = np.asarray(gains.mass_kg)
    D = np.asarray(gains.damping_ns_per_m)
    K = np.asarray(gains.stiffness_n_per_m)
    aug = np.zeros((3, 3, 3))
    aug[:, 0, 1] = 1.0
    aug[:, 1, 0] = -K / M
    aug[:, 1, 1] = -D / M
    aug[:, 1, 2] = 1.0 / M
    E = expm_batch(aug * dt_s)
    return E[:, :2, :2].copy(), E[:, :2, 2].copy()


def stiffness_offset(force_n: np.ndarray, stiffness_n_per_m: np.ndarray) -> np.ndarray:
    """Eq. 3.24's static offset x = F/K [m], shape (3,); 0 on axes with K = 0 (no finite answer)."""
    K = np.asarray(stiffness_n_per_m, dtype=float)
    out = np.zeros(3)
    np.divide(force_n, K, out=out, where=K > 0.0)
    return out


def energy_j(gains: Gains, offset_m: np.ndarray, velocity_m_s: np.ndarray) -> np.ndarray:
    """Stored energy per axis, 1/2 M v^2 + 1/2 K x^2 [J], shape (3,)."""
    M = np.asarray(gains.mass_kg)
    K = np.asarray(gains.stiffness_n_per_m)
    return 0.5 * M * velocity_m_s**2 + 0.5 * K * offset_m**2


class Admittance:
    """State (offset x [m], velocity v [m/s], per axis) of the per-axis admittance law.

    max_offset_m: saturation of |x_i|; max_speed_m_s: saturation of the set-point speed (norm). The state is
    kept as plain floats (``x_m``, ``v_m_s``: lists of three, changed in place by the law's constraints);
    ``offset_m`` and ``velocity_m_s`` read it as arrays. ``advance`` is the tick's step on plain floats,
    ``step`` the same on arrays.
    """

    def __init__(self, gains: Gains, *, max_offset_m: float, max_speed_m_s: float, law: Law = "admittance") -> None:
        self.max_offset_m = check_float("max_offset_m", max_offset_m, 1e-4, 10.0)
        self.max_speed_m_s = check_float("max_speed_m_s", max_speed_m_s, 1e-4, 10.0)
        if law not in LAWS:
            raise ValueError(f"law must be one of {LAWS}, got {law!r}")
        self.law: Law = law
        self._gains = gains
        self._dt = -1.0
        self._coef: tuple[list[float], ...] = ([0.0] * 3,) * 6
        self.x_m = [0.0, 0.0, 0.0]
        self.v_m_s = [0.0, 0.0, 0.0]

    @property
    def gains(self) -> Gains:
        return self._gains

    @property
    def offset_m(self) -> np.ndarray:
        """The offset x (3,) [m] (a read-only copy)."""
        return frozen_array(self.x_m)

    @property
    def velocity_m_s(self) -> np.ndarray:
        """Its velocity v (3,) [m/s] (a read-only copy)."""
        return frozen_array(self.v_m_s)

    def set_gains(self, gains: Gains) -> None:
        """Bumpless gain change: the offset and its velocity are kept."""
        if gains != self._gains:
            self._gains = gains
            self._dt = -1.0

    def reset(self, offset_m: Floats | None = None) -> None:
        """Zero the state (or set the offset (3,), velocity 0)."""
        self.x_m[:] = (0.0, 0.0, 0.0) if offset_m is None else _floats3(offset_m)
        self.v_m_s[:] = (0.0, 0.0, 0.0)

    def set_state(self, offset_m: Floats, velocity_scale: float) -> None:
        """Put the offset (3,) where the arm could follow and scale the velocity (speed limits)."""
        self.x_m[:] = _floats3(offset_m)
        v = self.v_m_s
        v[0], v[1], v[2] = v[0] * velocity_scale, v[1] * velocity_scale, v[2] * velocity_scale

    def hold_axes(self, mask: Sequence[bool] | np.ndarray) -> None:
        """Zero offset and velocity on the axes where mask (3,) is True."""
        x, v = self.x_m, self.v_m_s
        if mask[0]:
            x[0] = v[0] = 0.0
        if mask[1]:
            x[1] = v[1] = 0.0
        if mask[2]:
            x[2] = v[2] = 0.0

    def _update_matrices(self, dt_s: float) -> None:
        if dt_s != self._dt:
            if not (DT_MIN_S <= dt_s <= DT_MAX_S):
                raise ValueError(f"dt_s must be within [{DT_MIN_S:g}, {DT_MAX_S:g}] s, got {dt_s!r}")
            Ad, Bd = zoh_matrices(self._gains, dt_s)
            cols = (Ad[:, 0, 0], Ad[:, 0, 1], Ad[:, 1, 0], Ad[:, 1, 1], Bd[:, 0], Bd[:, 1])
            self._coef = tuple(c.tolist() for c in cols)
            self._dt = dt_s

    def step(self, force_n: Floats, dt_s: float) -> np.ndarray:
        """Advance one period with the force (3,) [N] held; returns the saturated offset (3,) [m] (read-only)."""
        return frozen_array(self.advance(_floats3(force_n), dt_s))

    def advance(self, f: list[float], dt_s: float) -> list[float]:
        """``step`` on plain floats: the new offset ``x_m`` itself (changed in place by the next step).

        Scalar arithmetic per axis (three axes): cheaper than numpy calls on 3-element arrays."""
        x0 = self.x_m[:]
        v0 = self.v_m_s
        if self.law == "admittance":
            if dt_s != self._dt:
                self._update_matrices(dt_s)
            a00, a01, a10, a11, b0, b1 = self._coef
            p0, p1, p2 = x0
            w0, w1, w2 = v0
            f0, f1, f2 = f
            x = [
                a00[0] * p0 + a01[0] * w0 + b0[0] * f0,
                a00[1] * p1 + a01[1] * w1 + b0[1] * f1,
                a00[2] * p2 + a01[2] * w2 + b0[2] * f2,
            ]
            v = [
                a10[0] * p0 + a11[0] * w0 + b1[0] * f0,
                a10[1] * p1 + a11[1] * w1 + b1[1] * f1,
                a10[2] * p2 + a11[2] * w2 + b1[2] * f2,
            ]
        else:
            if not (DT_MIN_S <= dt_s <= DT_MAX_S):
                raise ValueError(f"dt_s must be within [{DT_MIN_S:g}, {DT_MAX_S:g}] s, got {dt_s!r}")
            K = self._gains.stiffness_n_per_m
            x = [f[i] / K[i] if K[i] > 0.0 else 0.0 for i in range(3)]
            v = v0[:]
        self._saturate(x0, x, v, dt_s)
        self.x_m[:] = x
        self.v_m_s[:] = v
        return self.x_m

    def _saturate(self, x0: list[float], x: list[float], v: list[float], dt_s: float) -> None:
        lim = self.max_offset_m
        if not (-lim <= x[0] <= lim and -lim <= x[1] <= lim and -lim <= x[2] <= lim):
            for i in range(3):
                if x[i] > lim or x[i] < -lim:
                    x[i] = lim if x[i] > 0.0 else -lim
                    if v[i] * x[i] > 0.0:
                        v[i] = 0.0
        vmax = self.max_speed_m_s
        v0, v1, v2 = v
        speed = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        if speed > vmax:
            for i in range(3):
                v[i] *= vmax / speed
        d0, d1, d2 = x[0] - x0[0], x[1] - x0[1], x[2] - x0[2]
        step_m = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        max_step = vmax * dt_s
        if step_m > max_step:
            dx = (d0, d1, d2)
            for i in range(3):
                x[i] = x0[i] + dx[i] * (max_step / step_m)
        if self.law == "stiffness":
            for i in range(3):
                v[i] = (x[i] - x0[i]) / dt_s


def _floats3(v: Floats) -> list[float]:
    """Three plain floats from an array or a sequence."""
    return v.tolist() if isinstance(v, np.ndarray) else [float(v[0]), float(v[1]), float(v[2])]
