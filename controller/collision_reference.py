"""The contact detector's residual in Python (``residual_reference``): ``controller._chain.collision_residual``'s
arithmetic operation for operation, the compiled call's reference (tests/test_collision_kernel.py compares them bit
for bit; ``controller.collision`` runs the compiled one each tick)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from controller.cofactors import cofactors


def residual_reference(
    J: np.ndarray,
    tau: Sequence[float],
    blind: Sequence[float],
    f: Sequence[float] | None,
    lam2: float,
    margin: float,
    floor_nm: float,
    override: Sequence[float] | None,
    filt: list[float],
    alpha: float,
) -> tuple[tuple[float, ...], tuple[float, ...], int] | None:
    """``controller._chain.collision_residual`` in Python, operation for operation (its doc)."""
    n = J.shape[1]
    Jr = J[:3].tolist()
    res, thr = [0.0] * n, [0.0] * n
    if f is not None:
        for i in range(n):
            res[i] = tau[i] - ((Jr[0][i] * f[0] + Jr[1][i] * f[1]) + Jr[2][i] * f[2])
            b = margin * blind[i]
            thr[i] = b if b > floor_nm else floor_nm
    else:
        A = [[0.0] * 3 for _ in range(3)]
        for r in range(3):
            for c in range(3):
                t = 0.0
                for k in range(n):
                    t += Jr[r][k] * Jr[c][k]
                A[r][c] = t + (lam2 if r == c else 0.0)
        co_array, det = cofactors(np.array(A))
        if det == 0.0:
            return None
        co = co_array.tolist()
        G = [
            [((co[r][0] * Jr[0][k] + co[r][1] * Jr[1][k]) + co[r][2] * Jr[2][k]) / det for k in range(n)]
            for r in range(3)
        ]
        for i in range(n):
            x = b = 0.0
            for j in range(n):
                h = (Jr[0][i] * G[0][j] + Jr[1][i] * G[1][j]) + Jr[2][i] * G[2][j]
                p = (1.0 if i == j else 0.0) - h
                x += h * tau[j]
                b += (p if p >= 0.0 else -p) * blind[j]
            res[i] = tau[i] - x
            thr[i] = margin * b if margin * b > floor_nm else floor_nm
    hit = -1
    for i in range(n):
        res[i] = filt[i] = filt[i] + alpha * (res[i] - filt[i])
        if override is not None:
            thr[i] = override[i]
        if abs(res[i]) > thr[i]:
            hit = i
    return tuple(res), tuple(thr), hit
