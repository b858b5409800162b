"""Admittance law: static equilibrium F/K, step response vs analytic 2nd order, gain-box property test."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.admittance import Admittance, energy_j, stiffness_offset, zoh_matrices
from controller.types import Gains


def _free(gains: Gains, law: str = "admittance") -> Admittance:
    return Admittance(gains, max_offset_m=10.0, max_speed_m_s=10.0, law=law)  # type: ignore[arg-type]


@pytest.mark.parametrize("K", [10.0, 100.0, 1e3, 1e4, 1e5])
def test_static_equilibrium_is_f_over_k(K: float) -> None:
    M = 1.0
    g = Gains((M,) * 3, (2 * math.sqrt(K * M),) * 3, (K,) * 3)
    Ad, Bd = zoh_matrices(g, 0.001)
    # fixed point of s' = Ad s + Bd F for F = (5, -3, 1) N
    F = np.array([5.0, -3.0, 1.0])
    for i in range(3):
        x_star = np.linalg.solve(np.eye(2) - Ad[i], Bd[i] * F[i])
        assert abs(x_star[0] - F[i] / K) / abs(F[i] / K) < 1e-6
    adm = _free(g)
    for _ in range(int(40 * math.sqrt(M / K) / 0.001) + 2000):
        adm.step(F, 0.001)
    np.testing.assert_allclose(adm.offset_m, F / K, rtol=1e-6)


@pytest.mark.parametrize("dt", [0.0002, 0.001, 0.01, 0.02])
@pytest.mark.parametrize("zeta", [0.1, 0.3, 0.6])
def test_step_response_matches_analytic_second_order(dt: float, zeta: float) -> None:
    M, K = 2.0, 800.0
    wn = math.sqrt(K / M)
    D = 2 * zeta * math.sqrt(K * M)
    adm = _free(Gains((M,) * 3, (D,) * 3, (K,) * 3))
    F = np.array([10.0, 0.0, 0.0])
    n = int(3.0 / dt)
    x = np.empty(n)
    for k in range(n):
        x[k] = adm.step(F, dt)[0]
    t = dt * np.arange(1, n + 1)
    wd = wn * math.sqrt(1 - zeta**2)
    exact = F[0] / K * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t)))
    np.testing.assert_allclose(x, exact, atol=1e-9)
    overshoot = x.max() / (F[0] / K) - 1
    assert abs(overshoot - math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))) < 0.02 * math.exp(
        -zeta * math.pi / math.sqrt(1 - zeta**2)
    ) + (1e-3 if dt >= 0.01 else 0)
    # natural frequency from the first two peaks (damped period)
    peaks = [k for k in range(1, n - 1) if x[k] > x[k - 1] and x[k] >= x[k + 1]]
    if dt <= 0.001 and len(peaks) >= 2:
        wd_meas = 2 * math.pi / (t[peaks[1]] - t[peaks[0]])
        assert abs(wd_meas / math.sqrt(1 - zeta**2) - wn) / wn < 0.02


gain_box = st.tuples(st.floats(0.1, 100.0), st.floats(0.0, 1e4), st.floats(0.0, 1e5))


@settings(max_examples=60, deadline=None)
@given(mdk=gain_box, dt=st.sampled_from([0.001, 0.01]), f=st.floats(-100.0, 100.0))
def test_property_bounded_and_energy_consistent(mdk: tuple[float, float, float], dt: float, f: float) -> None:
    M, D, K = mdk
    g = Gains((M,) * 3, (D,) * 3, (K,) * 3)
    adm = _free(g)
    F = np.array([f, 0.0, 0.0])
    E = 0.0
    for k in range(400):
        force = F if k < 200 else np.zeros(3)  # push, then release
        x0 = adm.offset_m[0]
        adm.step(force, dt)
        E_new = float(energy_j(g, adm.offset_m, adm.velocity_m_s)[0])
        work = force[0] * (adm.offset_m[0] - x0)  # exact for a force held over the period
        assert E_new <= E + work + 1e-9 * (1 + abs(E))  # passive: no energy created
        E = E_new
        assert np.all(np.isfinite(adm.offset_m))
        if K > 0:
            assert abs(adm.offset_m[0]) <= 2 * abs(f) / K + 1e-9  # never beyond twice the static offset


def test_stiffness_only_variant_eq_3_24() -> None:
    g = Gains((1.0,) * 3, (0.0,) * 3, (1000.0, 0.0, 500.0))
    adm = _free(g, "stiffness")
    x = adm.step(np.array([10.0, 10.0, -5.0]), 0.01)
    np.testing.assert_allclose(x, [0.01, 0.0, -0.01])
    np.testing.assert_allclose(stiffness_offset(np.array([1.0, 1.0, 1.0]), np.array([10.0, 0.0, 1.0])), [0.1, 0, 1])


def test_gain_change_is_bumpless() -> None:
    adm = _free(Gains((5.0,) * 3, (100.0,) * 3, (0.0,) * 3))
    F = np.array([20.0, 0.0, 0.0])
    for _ in range(100):
        adm.step(F, 0.001)
    x, v = adm.offset_m.copy(), adm.velocity_m_s.copy()
    adm.set_gains(Gains((1.0,) * 3, (800.0,) * 3, (30000.0,) * 3))
    np.testing.assert_array_equal(adm.offset_m, x)
    x1 = adm.step(F, 0.001).copy()
    assert np.linalg.norm(x1 - x) < np.linalg.norm(v) * 0.001 * 1.01  # continuous: at most one tick of motion


def test_saturation_offset_and_speed() -> None:
    adm = Admittance(Gains((0.1,) * 3, (0.0,) * 3, (0.0,) * 3), max_offset_m=0.05, max_speed_m_s=0.25)
    prev = adm.offset_m.copy()
    for _ in range(2000):
        x = adm.step(np.array([100.0, 0.0, 0.0]), 0.001)
        assert np.linalg.norm(x - prev) <= 0.25 * 0.001 + 1e-12
        assert np.linalg.norm(adm.velocity_m_s) <= 0.25 + 1e-12
        prev = x.copy()
    assert adm.offset_m[0] == pytest.approx(0.05)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [({"max_offset_m": -1.0}, "max_offset_m"), ({"max_speed_m_s": math.nan}, "max_speed_m_s"), ({"law": "x"}, "law")],
)
def test_bad_parameters_raise(kwargs, name) -> None:
    args = {"max_offset_m": 0.1, "max_speed_m_s": 0.25} | kwargs
    with pytest.raises(ValueError, match=name):
        Admittance(Gains((1.0,) * 3, (1.0,) * 3, (1.0,) * 3), **args)


def test_bad_gains_and_dt_raise() -> None:
    with pytest.raises(ValueError, match="mass_kg"):
        Gains((0.0, 1.0, 1.0), (1.0,) * 3, (1.0,) * 3)
    with pytest.raises(ValueError, match="stiffness_n_per_m"):
        Gains((1.0,) * 3, (1.0,) * 3, (1.0, math.inf, 1.0))
    adm = _free(Gains((1.0,) * 3, (1.0,) * 3, (1.0,) * 3))
    with pytest.raises(ValueError, match="dt_s"):
        adm.step(np.zeros(3), 0.5)
