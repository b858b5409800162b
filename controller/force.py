"""External force on the hand, base axes [N], from the wrist F/T sensor (``SensorForce``), and the low-pass both
estimates use. The estimate from the motor currents is ``controller.current_force``; ``controller.force_pipeline``
runs them in the tick.

Sign: ``force_n`` is the force the environment (a person, a contact) applies to the hand.

The reading f_ee (EE axes) = R^T (F_ext + m_tool g) + bias. The bias is tared as the mean of the first
``tare_samples`` readings after construction or ``tare()`` (the hand must be free then; the estimate is 0
while taring), with the tool weight taken out at each sample's pose; then F_ext = R (f_ee - bias) - m_tool g.
Low-pass filtered. Per tick in one compiled call (``controller._chain.sensor_force``; ``update_reference`` is the same
arithmetic on plain floats).
"""

from __future__ import annotations

import math

import numpy as np

import controller._chain as _chain
from controller.kinematics import ArmModel
from hardware.base import frozen3, frozen_array
from hardware.values import check_float

_ZERO3 = frozen_array((0.0, 0.0, 0.0))


def lowpass_alpha(cutoff_hz: float, dt_s: float) -> float:
    """Gain of the exact first-order low-pass y += alpha (u - y) for one period dt_s."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)


class SensorForce:
    """Force from the six-axis wrist sensor. cutoff_hz: low-pass corner; tare_samples: bias average.
    ``force_n`` (3,) is read-only, a new array at each update."""

    def __init__(self, arm: ArmModel, *, cutoff_hz: float = 30.0, tare_samples: int = 50) -> None:
        self.cutoff_hz = check_float("cutoff_hz", cutoff_hz, 0.1, 1000.0)
        if not isinstance(tare_samples, int) or not 1 <= tare_samples <= 100000:
            raise ValueError(f"tare_samples must be an int in [1, 100000], got {tare_samples!r}")
        self.tare_samples = tare_samples
        self.arm_tool_kg = float(arm.description.tool.mass_kg)
        self._gravity = np.asarray(arm.description.gravity_m_s2, dtype=float)
        self._tool_weight_n = arm.description.tool.mass_kg * self._gravity
        self._weight = self._tool_weight_n.tolist()
        self.payload_kg = 0.0
        self._bias = [0.0, 0.0, 0.0]
        self.force_n = _ZERO3
        self.detectable = True
        self._sum = [0.0, 0.0, 0.0]
        self._count = 0
        #: True while the bias is being averaged (the estimate reads 0 then).
        self.taring = True
        self._alpha_dt = -1.0
        self._alpha = 1.0
        #: The low-pass's gain per tick in force (past the tare).
        self.alpha = 1.0

    @property
    def bias_n(self) -> np.ndarray:
        """The tared bias of the force reading (3,) [N], EE axes."""
        return frozen_array(self._bias)

    def set_payload(self, mass_kg: float) -> None:
        """A point mass held at the end-effector [kg]: its weight is taken out beside the tool's (and at a tare).
        The filtered estimate moves by the weight's change at once: the low-pass is linear, so shifting its input
        by a constant shifts its state by the same (no 30 Hz lag for the enable check to read half-settled)."""
        weight_n = (self.arm_tool_kg + float(mass_kg)) * self._gravity
        if not self.taring:
            self.force_n = frozen_array(self.force_n - (weight_n - self._tool_weight_n))
        self.payload_kg = float(mass_kg)
        self._tool_weight_n = weight_n
        self._weight = weight_n.tolist()

    def tare(self) -> None:
        """Restart the bias average (hand free, or holding just the configured payload) and zero the estimate."""
        self._sum = [0.0, 0.0, 0.0]
        self._count = 0
        self.taring = True
        self.force_n = _ZERO3

    def update(self, R_base_ee: np.ndarray, wrench: np.ndarray, dt_s: float) -> np.ndarray:
        """New filtered estimate (3,) [N] from R_base_ee (3, 3) and the wrench (6,) in EE axes."""
        if self.taring:
            f0, f1, f2 = wrench[:3].tolist()
            w0, w1, w2 = (R_base_ee.T @ self._tool_weight_n).tolist()
            s = self._sum
            s[0], s[1], s[2] = s[0] + (f0 - w0), s[1] + (f1 - w1), s[2] + (f2 - w2)
            self._count += 1
            n = self._count
            self._bias = [s[0] / n, s[1] / n, s[2] / n]
            self.taring = n < self.tare_samples
            return self.force_n
        if dt_s != self._alpha_dt:
            self._alpha, self._alpha_dt = lowpass_alpha(self.cutoff_hz, dt_s), dt_s
            self.alpha = self._alpha
        force = self.force_n = np.frombuffer(
            _chain.sensor_force(R_base_ee, wrench, self._bias, self._weight, self.force_n, self._alpha)
        )
        return force

    def update_reference(self, R_base_ee: np.ndarray, wrench: np.ndarray, dt_s: float) -> np.ndarray:
        """``update`` in Python past the tare, the law as written: the compiled ``controller._chain.sensor_force`` is
        its arithmetic statement for statement (tests/test_tick_kernel_controller.py compares them bit for bit)."""
        f0, f1, f2 = wrench[:3].tolist()
        b0, b1, b2 = self._bias
        x0, x1, x2 = f0 - b0, f1 - b1, f2 - b2
        if dt_s != self._alpha_dt:
            self._alpha, self._alpha_dt = lowpass_alpha(self.cutoff_hz, dt_s), dt_s
        a = self._alpha
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R_base_ee.tolist()
        w0, w1, w2 = self._weight
        y0, y1, y2 = self.force_n.tolist()
        y0 += a * (((r00 * x0 + r01 * x1 + r02 * x2) - w0) - y0)
        y1 += a * (((r10 * x0 + r11 * x1 + r12 * x2) - w1) - y1)
        y2 += a * (((r20 * x0 + r21 * x1 + r22 * x2) - w2) - y2)
        force = self.force_n = frozen3(y0, y1, y2)
        return force
