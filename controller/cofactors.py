"""The inverse of a 3 x 3 system by its cofactors: the force solve's numpy path (``controller.current_force``)."""

from __future__ import annotations

import numpy as np


def cofactors(A: np.ndarray) -> tuple[np.ndarray, float]:
    """(cofactor matrix, det) of a 3x3 ``A`` for A^-1 = co / det; det 0 when A is not 3x3 or singular (numpy's
    solve costs ~10 us on tiny systems, the cofactors a few float operations)."""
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
            return co, float(det)
    return np.zeros((0, 0)), 0.0
