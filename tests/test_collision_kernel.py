"""The contact detector's compiled residual (``controller._chain.collision_residual``) is its Python reference
(``controller.collision.residual_reference``) bit for bit, and refuses what it cannot read."""

from __future__ import annotations

import numpy as np
import pytest

import controller._chain as _chain
from controller.collision_reference import residual_reference


@pytest.mark.parametrize("sensor", [True, False], ids=["sensor", "currents"])
def test_the_compiled_residual_is_the_reference_bit_for_bit(sensor: bool) -> None:
    rng = np.random.default_rng(23)
    hits = set()
    for case in range(1500):
        n = 2 + case % 4
        J = rng.normal(size=(6, n))
        tau, band = rng.normal(scale=5.0, size=n).tolist(), rng.uniform(0.0, 3.0, n).tolist()
        f = rng.normal(scale=20.0, size=3).tolist() if sensor else None
        over = rng.uniform(0.1, 5.0, n).tolist() if case % 3 == 0 else None
        filt_c, alpha = rng.normal(size=n).tolist(), float(rng.uniform(0.05, 1.0))
        filt_py = list(filt_c)
        got = _chain.collision_residual(J, tau, band, f, 4e-4, 3.5, 0.3, over, filt_c, alpha)
        want = residual_reference(J, tau, band, f, 4e-4, 3.5, 0.3, over, filt_py, alpha)
        assert got == want and filt_c == filt_py, f"case {case}"
        assert got is not None
        hits.add(got[2])
    assert -1 in hits and len(hits) > 2  # both no contact and contacts on several joints were exercised


def test_the_currents_residual_is_the_part_no_hand_force_explains() -> None:
    rng = np.random.default_rng(5)
    J = rng.normal(size=(6, 5))
    hand = (J[:3].T @ np.array([10.0, -4.0, 7.0])).tolist()  # a hand force's torques: nothing left over
    res, _, hit = _chain.collision_residual(J, hand, [1.0] * 5, None, 0.0, 1.0, 0.3, None, [0.0] * 5, 1.0)  # type: ignore[misc]
    assert max(abs(r) for r in res) < 1e-9 and hit == -1
    extra = [0.0, 0.0, 0.0, 0.0, 3.0]  # one joint's torque no hand force gives (J has full rank 3 < 5)
    tau = [a + b for a, b in zip(hand, extra, strict=True)]
    res, thr, hit = _chain.collision_residual(J, tau, [0.1] * 5, None, 0.0, 1.0, 0.3, None, [0.0] * 5, 1.0)  # type: ignore[misc]
    P = np.eye(5) - J[:3].T @ np.linalg.solve(J[:3] @ J[:3].T, J[:3])
    assert np.allclose(res, P @ np.array(extra), atol=1e-12)
    assert np.allclose(thr, np.maximum(np.abs(P) @ np.full(5, 0.1), 0.3), atol=1e-12)


def test_the_sensor_residual_subtracts_the_hand_force_and_overrides_replace_thresholds() -> None:
    J = np.zeros((6, 3))
    J[0] = [1.0, 0.5, 0.0]
    J[1] = [0.0, 1.0, 0.2]
    J[2] = [0.0, 0.0, 1.0]
    out = _chain.collision_residual(
        J, [5.0, 5.0, 5.0], [1.0, 2.0, 0.01], [5.0, 0.0, 0.0], 0.0, 2.0, 0.3, None, [0.0] * 3, 1.0
    )
    assert out == ((0.0, 2.5, 5.0), (2.0, 4.0, 0.3), 2)
    out = _chain.collision_residual(
        J, [5.0, 5.0, 5.0], [1.0, 2.0, 0.01], [5.0, 0.0, 0.0], 0.0, 2.0, 0.3, [9.0] * 3, [0.0] * 3, 1.0
    )
    assert out is not None and out[1] == (9.0, 9.0, 9.0) and out[2] == -1


@pytest.mark.parametrize(
    "args, match",
    [
        ((np.zeros((5, 3)), [0.0] * 3, [0.0] * 3, None, 0.0, 1.0, 0.3, None, [0.0] * 3, 1.0), "shape"),
        ((np.zeros((6, 3)), [0.0] * 2, [0.0] * 3, None, 0.0, 1.0, 0.3, None, [0.0] * 3, 1.0), "tau"),
        ((np.zeros((6, 3)), [0.0] * 3, [0.0] * 3, [1.0], 0.0, 1.0, 0.3, None, [0.0] * 3, 1.0), "f"),
        ((np.zeros((6, 3)), [0.0] * 3, [0.0] * 3, None, 0.0, 1.0, 0.3, None, (0.0,) * 3, 1.0), "filt"),
    ],
)
def test_bad_arguments_are_refused_with_their_name(args: tuple[object, ...], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        _chain.collision_residual(*args)


def test_a_singular_hand_jacobian_gives_none_and_leaves_the_filter() -> None:
    filt = [1.0, 2.0, 3.0]
    assert (
        _chain.collision_residual(np.zeros((6, 3)), [1.0] * 3, [1.0] * 3, None, 0.0, 1.0, 0.3, None, filt, 0.5) is None
    )
    assert filt == [1.0, 2.0, 3.0]
