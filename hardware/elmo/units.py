"""Drive units <-> joint units for one Elmo drive.

Position: ``counts = zero_offset + direction * q_rad * counts_per_rad`` with
``counts_per_rad = encoder_counts_per_motor_rev * gear_ratio / (2 pi)`` (the encoder sits on the motor).
Velocity: 0x606C in counts/s, the same scale and sign without the offset.
Current: 0x6078 is per-mille of the motor rated current 0x6075 (mA, Elmo), signed like the motor torque;
the joint-side sign is ``direction`` times the drive's sign, so ``current_a`` is signed like the joint torque.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hardware.description import JointSpec

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
INT16_MIN, INT16_MAX = -(2**15), 2**15 - 1


@dataclass(frozen=True)
class JointUnits:
    """Conversion for one joint. counts_per_rad > 0; direction +1 or -1; zero_offset_counts: the
    count reading at q = 0 rad; rated_current_ma: the drive's 0x6075 [mA]."""

    name: str
    counts_per_rad: float
    direction: int
    zero_offset_counts: int
    rated_current_ma: int

    def __post_init__(self) -> None:
        if self.direction not in (1, -1):
            raise ValueError(f"{self.name}: direction must be +1 or -1, got {self.direction!r}")
        if not (math.isfinite(self.counts_per_rad) and self.counts_per_rad > 0):
            raise ValueError(f"{self.name}: counts_per_rad must be positive, got {self.counts_per_rad!r}")
        if self.rated_current_ma <= 0:
            raise ValueError(f"{self.name}: rated_current_ma must be positive, got {self.rated_current_ma!r}")

    @classmethod
    def from_joint(cls, joint: JointSpec, rated_current_ma: int | None = None) -> JointUnits:
        """Units of ``joint``; ``rated_current_ma`` as read from 0x6075 (default: the spec's rating)."""
        ma = round(joint.rated_current_a * 1000.0) if rated_current_ma is None else int(rated_current_ma)
        return cls(joint.name, joint.counts_per_rad, joint.direction, joint.zero_offset_counts, ma)

    def rad_to_counts(self, q_rad: float) -> int:
        """Joint angle [rad] -> encoder counts (INT32, saturated)."""
        c = round(self.zero_offset_counts + self.direction * q_rad * self.counts_per_rad)
        return max(INT32_MIN, min(INT32_MAX, c))

    def counts_to_rad(self, counts: int) -> float:
        """Encoder counts -> joint angle [rad]."""
        return (counts - self.zero_offset_counts) * self.direction / self.counts_per_rad

    def counts_s_to_rad_s(self, counts_s: int) -> float:
        """0x606C velocity actual [counts/s] -> joint velocity [rad/s]."""
        return counts_s * self.direction / self.counts_per_rad

    def rad_s_to_counts_s(self, dq_rad_s: float) -> int:
        """Joint velocity [rad/s] -> 0x606C [counts/s] (INT32, saturated)."""
        c = round(self.direction * dq_rad_s * self.counts_per_rad)
        return max(INT32_MIN, min(INT32_MAX, c))

    def permille_to_a(self, raw: int) -> float:
        """0x6078 (per-mille of 0x6075) -> joint-signed motor current [A]."""
        return self.direction * raw * self.rated_current_ma / 1e6

    def a_to_permille(self, current_a: float) -> int:
        """Joint-signed motor current [A] -> 0x6078 per-mille (INT16, saturated)."""
        raw = round(self.direction * current_a * 1e6 / self.rated_current_ma)
        return max(INT16_MIN, min(INT16_MAX, raw))
