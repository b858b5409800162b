"""Physics steps of the simulated arm on Python floats: ``DynamicsPeriod`` (the model: ``hardware.sim.dynamics``).

``RigidArm.begin()`` takes the joint state out of its one numpy array as lists of floats; friction, hard
stops and the integration run on those, pinocchio's ABA on the arm's own ``q``/``v`` arrays (written back
after every step, so they are always current), and ``store()`` writes the rest back. Each step computes,
bit for bit, what the numpy expression in its comment computes (same operations, same order; ``math.exp``
is the C library's, as numpy's float64 ``exp`` on this platform; ``abs`` is written out so that it is no
call: the per-tick work guard, tests/test_tick_work.py, counts calls).
"""

from __future__ import annotations

import math
import struct
from typing import Any, Protocol

import numpy as np

import hardware.sim._kernel as _kernel

#: The joint state, one row of nq floats each, in this order in ``RigidArm.state``.
STATE_ROWS = ("q", "v", "z", "friction_nm", "stop_nm")
#: exp(-x) is exactly 0.0 for x above this (the C library underflows at x > 745.14).
EXP_ZERO_ABOVE = 746.0


class JointArrays(Protocol):
    """What a period needs of its ``RigidArm`` (declared here: the arm imports this module)."""

    nq: int
    #: ABA as a call: (function, its five arguments; the last the torques ``tau_buffer``) -> the accelerations.
    aba_call: tuple[Any, ...]
    q: np.ndarray
    v: np.ndarray
    state: np.ndarray
    state_buffer: memoryview
    tau_buffer: np.ndarray
    tau_view: memoryview
    qv_packer: struct.Struct
    rest_packer: struct.Struct
    tau_packer: struct.Struct
    constants: list[tuple[float, ...]]
    constants_packed: bytes
    friction_enabled: bool
    stops_enabled: bool
    relax_at: tuple[list[float], list[float] | None]


class DynamicsPeriod:
    """The joint state (q, v, bristles z; friction and stop torques of the last step) as lists of floats."""

    __slots__ = (*STATE_ROWS, "_arm", "_relax")

    def __init__(self, arm: JointArrays) -> None:
        self._arm = arm
        s, n = arm.state.tolist(), arm.nq
        self.q, self.v, self.z, self.friction_nm, self.stop_nm = [s[k : k + n] for k in range(0, len(s), n)]
        # the bristles' relaxation rate at v (module doc of hardware.sim.dynamics), once known
        self._relax: list[float] | None = arm.relax_at[1] if arm.relax_at[0] == self.v else None

    def near_limits(self, margin_rad: float) -> bool:
        """True when some joint is within ``margin_rad`` of (or beyond) one of its limits."""
        for i, c in enumerate(self._arm.constants):  # (np.abs(q - q_mid) > q_half - margin).any()
            d = self.q[i] - c[10]
            if (d if d > 0.0 else 0.0 - d) > c[11] - margin_rad:
                return True
        return False

    def _relaxation(self, v: list[float]) -> list[float]:
        """np.abs(v) * sigma0 / (coulomb + stribeck * np.exp(-w * w)), w = v * inv_vs."""
        out = [0.0] * self._arm.nq
        for i, c in enumerate(self._arm.constants):
            vi = v[i]
            w = vi * c[0]
            ww = w * w
            decay = math.exp(-ww) if ww < EXP_ZERO_ABOVE else 0.0
            out[i] = (vi if vi > 0.0 else 0.0 - vi) * c[1] / (c[2] + c[3] * decay)
        return out

    def step(self, tau_nm: list[float], dt_s: float, stops: bool = True) -> None:
        """Advance by dt under applied joint torques tau (``RigidArm.step``): ``step_reference``'s law, computed by
        the C kernel (``hardware/sim/_kernel.c``, bit for bit; tests/test_tick_kernel_sim.py compares them)."""
        self.kernel_result(_kernel.dynamics_step(*self.kernel_state(stops), tau_nm, dt_s))

    def kernel_state(self, stops: bool) -> tuple[object, ...]:
        """The C kernel's joint arguments (``joints_in`` in hardware/sim/_kernel.c): the constants, the state lists
        (updated in place), friction and stops on or off, ABA and its arguments, the arm's state array."""
        arm = self._arm
        return (
            arm.constants_packed, self.q, self.v, self.z, self.stop_nm, self._relax, arm.friction_enabled,
            stops and arm.stops_enabled, *arm.aba_call, arm.state,
        )  # fmt: skip

    def kernel_result(self, out: tuple[list[float] | None, list[float] | None, list[float] | None]) -> None:
        """Take the kernel's (friction torques, stop torques where they changed, relaxation rate) of its last step."""
        friction, stop, self._relax = out
        if friction is not None:
            self.friction_nm = friction
        if stop is not None:
            self.stop_nm = stop

    def step_reference(self, tau_nm: list[float], dt_s: float, stops: bool = True) -> None:
        """``step`` in Python, the law as written (and the kernel's reference in the tests)."""
        arm = self._arm
        q, v = self.q, self.v
        n = arm.nq
        tau = tau_nm
        if arm.friction_enabled:
            relax = self._relax if self._relax is not None else self._relaxation(v)
            z, fr, tau = self.z, [0.0] * n, [0.0] * n
            for i, c in enumerate(arm.constants):
                f = c[1] * z[i]  # F = s0 z + (s1 + b) v - (s1 relax) z
                f += c[4] * v[i]
                f -= c[5] * relax[i] * z[i]
                fr[i] = f
                tau[i] = tau_nm[i] - f
            self.friction_nm = fr
        if stops and arm.stops_enabled:
            tau = self._stops(tau)
        arm.tau_packer.pack_into(arm.tau_view, 0, *tau)
        aba, *args = arm.aba_call
        a = aba(*args).tolist()
        for i in range(n):  # v += a dt, then q += v dt
            vi = v[i] = v[i] + a[i] * dt_s
            q[i] += vi * dt_s
        arm.qv_packer.pack_into(arm.state_buffer, 0, *q, *v)
        if arm.friction_enabled:
            # Implicit update of the bristle state: z' = (z + v dt) / (1 + dt |v| / z_max(v)).
            relax = self._relax = self._relaxation(v)
            z = self.z
            for i in range(n):
                z[i] = (z[i] + v[i] * dt_s) / (1.0 + dt_s * relax[i])
        else:
            self._relax = None

    def _stops(self, tau: list[float]) -> list[float]:
        """tau plus the hard-stop torques of joints beyond their limits (``RigidArm.step``)."""
        consts = self._arm.constants
        n = self._arm.nq
        over, beyond = [0.0] * n, False
        for i, c in enumerate(consts):  # np.minimum(q - q_min, 0.0) + np.maximum(q - q_max, 0.0)
            lo, hi = self.q[i] - c[6], self.q[i] - c[7]
            o = 0.0 if lo > 0.0 else lo
            o += 0.0 if hi < 0.0 else hi
            over[i] = o
            if o:
                beyond = True
        if not beyond:
            if self.stop_nm != [0.0] * n:  # stop_nm.any()
                self.stop_nm = [0.0] * n
            return tau
        stop, out = [0.0] * n, [0.0] * n
        for i, c in enumerate(consts):
            o = over[i]
            push = -c[8] * o - c[9] * self.v[i] * (1.0 if o != 0.0 else 0.0)  # -k o - c v (o != 0)
            # A stop only pushes out of the limit, never pulls the joint in.
            if o < 0.0:
                s = stop[i] = 0.0 if push < 0.0 else push
            else:
                s = stop[i] = 0.0 if push > 0.0 else push
            out[i] = tau[i] + s
        self.stop_nm = stop
        return out

    def store(self) -> None:
        """Write the state back into the arm's array (q and v are already there)."""
        arm = self._arm
        arm.rest_packer.pack_into(arm.state_buffer, arm.qv_packer.size, *self.z, *self.friction_nm, *self.stop_nm)
        if self._relax is not None:
            arm.relax_at = (self.v[:], self._relax)
