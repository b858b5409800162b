"""Plain-float helpers for the simulator's per-tick arithmetic on a few joints.

The simulator's hot path works on Python floats (a numpy call on a 5-element array costs ~0.4 us, a float
operation ~0.03 us). Every helper here returns, bit for bit, what the numpy expression it replaces returns
(the simulator's numbers must not change): IEEE float arithmetic is the same in Python and numpy; only
functions need care.
"""

from __future__ import annotations

import math

import numpy as np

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
