"""Plain-float helpers for the simulator's per-tick arithmetic on a few joints.

The simulator's hot path works on Python floats (a numpy call on a 5-element array costs ~0.4 us, a float
operation ~0.03 us). Every helper here returns, bit for bit, what the numpy expression it replaces returns
(the simulator's numbers must not change): IEEE float arithmetic is the same in Python and numpy; only
functions need care.
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Callable

import numpy as np

import hardware.sim._kernel as _kernel

#: 1.5 * 2**52: for |x| < 2**51, (x + RINT_SHIFT) - RINT_SHIFT is x rounded to an integer, ties to even.
RINT_SHIFT = 6755399441055744.0
RINT_MAX = 2.0**51


def rint(x: float) -> float:
    """``np.rint`` of one float, bit for bit: ties to even, the sign of a zero result kept, inf and NaN passed."""
    if -RINT_MAX < x < RINT_MAX:
        r = (x + RINT_SHIFT) - RINT_SHIFT
        return r if r != 0.0 else 0.0 * x  # 0.0 * x: the sign of x
    return float(np.rint(x))


def max_abs(values: list[float]) -> float:
    """``float(np.abs(values).max())`` of a non-empty list: NaN when any value is NaN."""
    top = 0.0
    for x in values:
        a = x if x > 0.0 else 0.0 - x
        if a > top:
            top = a
        elif a != a:
            return math.nan
    return top


@functools.cache
def rt_times_matches_numpy(rt_times: Callable[[np.ndarray, np.ndarray], list[float]] = _kernel.rt_times) -> bool:
    """Whether ``rt_times(RT, f)`` (the kernel's R^T f of the hand's force, ``period_outputs`` in
    hardware/sim/_kernel.c) gives numpy's ``RT @ f`` bit for bit, signed zeros included, in the layout the period
    uses (RT the transpose of a Fortran-ordered 3x3, as ``RigidArm.ee_views``): numpy's matmul runs the platform's
    BLAS, whose order of operations this machine's kernel reproduces and another's may not. Checked on 400 seeded
    cases (random matrices and rotations, forces with zero and signed-zero components or none, magnitudes 1e-3 to
    1e3);
    where it does not hold the period calls numpy's matmul instead."""
    rng = np.random.default_rng(20)
    for k in range(400):
        if k % 2:
            R = np.linalg.qr(rng.standard_normal((3, 3)))[0]  # a rotation (or a reflection): entries in [-1, 1]
        else:
            R = rng.standard_normal((3, 3)) * 10.0 ** rng.uniform(-3, 3)
        if k % 5 == 0:
            R[rng.integers(3), rng.integers(3)] = 0.0 if k % 10 else -0.0
        f = rng.standard_normal(3) * 10.0 ** rng.uniform(-3, 3)
        if k % 3 == 0:
            f[rng.integers(3)] = 0.0 if k % 6 else -0.0
        if k % 7 == 0:  # no force: the result's zeros carry the signs of the order of operations
            f = rng.choice([0.0, -0.0], 3)
        RT = np.asfortranarray(R).T
        ours, numpys = rt_times(RT, f), (RT @ f).tolist()
        if struct.pack("@3d", *ours) != struct.pack("@3d", *numpys):
            return False
    return True
