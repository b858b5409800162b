"""FK against an independent product of eq. 3.1 matrices; Jacobian against finite differences of FK."""

from __future__ import annotations

import numpy as np

from controller.kinematics import simpartner_arm, workpartner_arm


def _dh(alpha: float, a: float, theta: float, d: float) -> np.ndarray:
    """Eq. 3.1 (Craig's modified DH): RotX(alpha) TransX(a) RotZ(theta) TransZ(d), written out."""
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array(
        [
            [ct, -st, 0.0, a],
            [st * ca, ct * ca, -sa, -sa * d],
            [st * sa, ct * sa, ca, ca * d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


TABLE_3_2 = [(0.0, 0.0), (-np.pi / 2, 0.0), (0.0, 0.3), (0.0, 0.3), (-np.pi / 2, 0.0)]  # (alpha_{i-1}, a_{i-1})


def test_workpartner_fk_equals_dh_product_at_random_q() -> None:
    arm = workpartner_arm()
    rng = np.random.default_rng(1)
    for _ in range(200):
        q = rng.uniform(arm.q_min_rad, arm.q_max_rad)
        T = np.eye(4)
        for (alpha, a), qi in zip(TABLE_3_2, q, strict=True):
            T = T @ _dh(alpha, a, qi, 0.0)
        # 1e-8: the foundation URDF writes angles with 9 significant digits (pi/2 off by ~5e-9)
        np.testing.assert_allclose(arm.fk(q), T, rtol=0, atol=1e-8)


def test_simpartner_fk_is_the_planar_two_link() -> None:
    arm = simpartner_arm(0.3, 0.25)
    rng = np.random.default_rng(2)
    for _ in range(50):
        q = rng.uniform(arm.q_min_rad, arm.q_max_rad)
        expected = [0.3 * np.cos(q[0]) + 0.25 * np.cos(q[0] + q[1]), 0.3 * np.sin(q[0]) + 0.25 * np.sin(q[0] + q[1]), 0]
        np.testing.assert_allclose(arm.position(q), expected, atol=1e-12)


def test_jacobian_equals_finite_differences_of_fk() -> None:
    rng = np.random.default_rng(3)
    for arm in (workpartner_arm(), simpartner_arm()):
        for _ in range(50):
            q = rng.uniform(arm.q_min_rad, arm.q_max_rad)
            J = arm.jacobian(q).copy()
            h = 1e-7
            for i in range(arm.nq):
                dq = np.zeros(arm.nq)
                dq[i] = h
                Tp, Tm = arm.fk(q + dq), arm.fk(q - dq)
                v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
                dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ arm.fk(q)[:3, :3].T  # skew(omega)
                w = np.array([dR[2, 1], dR[0, 2], dR[1, 0]])
                np.testing.assert_allclose(J[:3, i], v, atol=1e-6)
                np.testing.assert_allclose(J[3:, i], w, atol=1e-6)
