"""Both force estimates side by side: the wrist sensor's and the one from motor currents, and a drift alarm.

Where a wrist sensor exists the current-based estimate is computed alongside it (``Controller`` with
``ControllerConfig.cross_check``); ``ForceCrossCheck`` takes both each tick and gives their difference
(sensor - current, base axes [N]) and ``drifting``: True once the difference's magnitude has stayed above
``threshold_n`` for ``hold_s`` of control time, False again as soon as it falls back under it. While the
joints rest, the current-based estimate is blind to (and biased by up to) its friction band: the difference
is measured beyond that band's size at the hand (``CurrentForce.blind_force_n``), so what the currents
cannot see is no disagreement.
"""

from __future__ import annotations

import math

import numpy as np

from hardware.base import frozen3, frozen_array
from hardware.values import check_float

_ZERO3 = frozen_array((0.0, 0.0, 0.0))


class ForceCrossCheck:
    """Difference of the two estimates and the drift alarm (module doc). threshold_n [N], hold_s [s].
    ``difference_n`` (3,) is read-only, a new array at each update."""

    def __init__(self, threshold_n: float = 10.0, hold_s: float = 1.0) -> None:
        self.threshold_n = check_float("threshold_n", threshold_n, 0.0, 1000.0)
        self.hold_s = check_float("hold_s", hold_s, 0.0, 3600.0)
        self.difference_n = _ZERO3
        self.drifting = False
        self._above_s = 0.0

    def reset(self) -> None:
        self.difference_n = _ZERO3
        self.drifting = False
        self._above_s = 0.0

    def update(self, sensor_n: np.ndarray, current_n: np.ndarray, current_blind_n: float, dt_s: float) -> bool:
        """One tick: ``current_blind_n`` [N] is how large a force the current estimate cannot see now.
        Returns ``drifting``."""
        s0, s1, s2 = sensor_n.tolist()
        c0, c1, c2 = current_n.tolist()
        d0, d1, d2 = s0 - c0, s1 - c1, s2 - c2
        self.difference_n = frozen3(d0, d1, d2)
        mag = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if mag - current_blind_n > self.threshold_n:
            self._above_s += dt_s
        else:
            self._above_s = 0.0
        self.drifting = self._above_s >= self.hold_s and self._above_s > 0.0
        return self.drifting
