"""What the simulated arm's sensors report, one ``ArmState`` per tick: ``Readout``.

- ``q_rad``: the encoder position (quantised to one count, ``DriveBank.encoder``);
- ``dq_rad_s``: the drive's velocity estimate (given: ``SimArm`` takes the encoder difference);
- ``current_a``: the active current averaged over the period plus noise ``CURRENT_NOISE_A``, quantised to
  per-mille of the rated current (Elmo 0x6078);
- ``wrench`` (``ft_sensor``): the force on the hand in end-effector axes plus a constant bias (drawn once,
  up to ``FT_BIAS_N`` per force axis) and noise ``FT_NOISE_N``; torques are zero plus noise ``FT_NOISE_NM``.

``n + 6`` standard normals per sample (currents, then the sensor's six axes; drawn also without a sensor), from
the arm's generator, drawn ``NOISE_ROWS`` samples at a time. The sample's arrays are read-only views of one fresh
array per tick (one immutable buffer per tick: they cannot be made writeable).
"""

from __future__ import annotations

import struct

import numpy as np

import hardware.sim._kernel as _kernel
from hardware.base import ArmState, Fault
from hardware.sim.drive import CURRENT_NOISE_A, DriveBank
from hardware.sim.scalar import RINT_MAX, RINT_SHIFT, rint

_new = object.__new__

#: Samples whose noise is drawn at once: one generator call per NOISE_ROWS samples, the same numbers in the same
#: order as one draw of n + 6 per sample (the generator fills an array element by element).
NOISE_ROWS = 256
#: F/T sensor: noise (standard deviation) [N], [N m]; largest constant bias per force axis [N].
FT_NOISE_N = 0.1
FT_NOISE_NM = 0.005
FT_BIAS_N = 0.15


class Readout:
    """The sensors of one simulated arm. Draws the F/T bias from ``rng`` at construction (before any sample)."""

    def __init__(self, drives: DriveBank, rng: np.random.Generator, ft_sensor: bool) -> None:
        self._nq = drives.nq
        self._rng = rng
        self.ft_sensor = ft_sensor
        self._ft_bias: list[float] = rng.uniform(-FT_BIAS_N, FT_BIAS_N, 3).tolist() + [0.0] * 3
        self._ft_noise = [FT_NOISE_N] * 3 + [FT_NOISE_NM] * 3
        self._lsb: list[float] = (drives.rated_a * 1e-3).tolist()
        self._packers = (struct.Struct(f"@{3 * self._nq}d"), struct.Struct(f"@{3 * self._nq + 6}d"))  # +wrench
        self._block = np.empty((NOISE_ROWS, self._nq + 6))
        self._cursor = [NOISE_ROWS]  # the block's next row; every row used: refill first
        self._kernel_args = (
            self._refill, self._block, self._cursor, self._lsb, CURRENT_NOISE_A, self._ft_noise, self._ft_bias,
        )  # fmt: skip

    def kernel_args(self) -> tuple[object, ...]:
        """What a following period needs to sample these sensors itself (``period_outputs`` in hardware/sim/_kernel.c:
        ``next_noise``'s refill, block and cursor, then ``readout``'s constants); its sample goes to ``state``."""
        return self._kernel_args

    def _refill(self) -> None:
        self._rng.standard_normal(out=self._block)

    def next_noise(self) -> np.ndarray:
        """The next sample's n + 6 standard normals (a view of the block, valid until the block is refilled)."""
        row = self._cursor[0]
        if row >= NOISE_ROWS:
            self._refill()
            row = 0
        self._cursor[0] = row + 1
        return self._block[row]

    def drift_bias(self, force_n: object) -> None:
        """Add ``force_n`` [N] (sensor axes, 3) to the F/T sensor's bias."""
        self._ft_bias[:3] = (np.asarray(self._ft_bias[:3]) + np.asarray(force_n, dtype=float)).tolist()

    def sample(
        self,
        t_s: float,
        q_enc_rad: list[float],
        dq_rad_s: list[float],
        mean_current_a: list[float],
        force_ee_n: list[float] | None,
        flags: tuple[bool, bool, tuple[Fault, ...]],
    ) -> ArmState:
        """The state at t: encoder positions, velocity estimate, mean active currents (true, as floats), the
        force on the hand in end-effector axes (3; None: no sensor), (enabled, stopped, faults)."""
        noise = self.next_noise()
        # One immutable buffer: its arrays are read-only and cannot be made writeable (the floats packed by the C
        # kernel, hardware/sim/_kernel.c; readout_reference is the same in Python)
        buf = np.frombuffer(
            _kernel.readout(
                q_enc_rad, dq_rad_s, mean_current_a, noise, self._lsb, CURRENT_NOISE_A, self._ft_noise, self._ft_bias,
                force_ee_n,
            )
        )  # fmt: skip
        return self.state(t_s, buf, force_ee_n is not None, flags)

    def state(
        self, t_s: float, sample: np.ndarray | bytes, wrench: bool, flags: tuple[bool, bool, tuple[Fault, ...]]
    ) -> ArmState:
        """The ArmState of a sample's packed floats (``sample``'s own, or a following period's ``ArmPhysics.sampled``).

        ArmState's fields set as its frozen dataclass __init__ sets them (it validates nothing), without the eight
        object.__setattr__ calls: half the cost."""
        buf = sample if isinstance(sample, np.ndarray) else np.frombuffer(sample)
        n = self._nq
        state = _new(ArmState)
        fields = state.__dict__
        fields["t_s"] = t_s
        fields["q_rad"] = buf[:n]
        fields["dq_rad_s"] = buf[n : 2 * n]
        fields["current_a"] = buf[2 * n : 3 * n]
        fields["wrench"] = buf[3 * n :] if wrench else None
        fields["enabled"], fields["stopped"], fields["faults"] = flags
        return state


def readout_reference(
    q_enc_rad: list[float], dq_rad_s: list[float], mean_current_a: list[float], noise_arr: np.ndarray,
    lsb_a: list[float], current_noise_a: float, ft_noise: list[float], ft_bias: list[float],
    force_ee_n: list[float] | None,
) -> bytes:  # fmt: skip
    """The sample's floats packed (q, dq, currents, and the wrench with a sensor): the currents
    np.rint((mean + current_noise_a * noise[:n]) / lsb) * lsb, the wrench noise[n:] * ft_noise + bias plus the
    force on the first three; ``Readout.sample`` runs it compiled (``hardware.sim._kernel.readout``)."""
    n = len(q_enc_rad)
    noise = noise_arr.tolist()
    current, big, shift = [0.0] * n, RINT_MAX, RINT_SHIFT
    for i, lsb in enumerate(lsb_a):
        x = (mean_current_a[i] + current_noise_a * noise[i]) / lsb
        if -big < x < big:
            r = (x + shift) - shift
            current[i] = (r if r != 0.0 else 0.0 * x) * lsb  # 0.0 * x: numpy's signed zero
        else:
            current[i] = rint(x) * lsb
    wrench: list[float] = []
    if force_ee_n is not None:
        wrench = [0.0] * 6
        for j, s in enumerate(ft_noise):
            wrench[j] = noise[n + j] * s + ft_bias[j]
        for j in range(3):
            wrench[j] += force_ee_n[j]
    return struct.pack(f"@{3 * n + len(wrench)}d", *q_enc_rad, *dq_rad_s, *current, *wrench)
