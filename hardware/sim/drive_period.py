"""One control period of the simulated drives on Python floats: ``DrivePeriod`` (the law: ``hardware.sim.drive``).

``DriveBank.begin()`` takes the drives' state out of its one numpy array as lists of floats, the period's
set-point and loop updates run on those (a 5-joint loop update is ~50 float operations; as numpy calls on
5-element arrays it cost ~40 calls of ~0.4 us each), and ``store()`` writes the state back in one
assignment. Each step computes, bit for bit, what the numpy expression in its comment computes (same
operations, same order; ``np.minimum``/``np.maximum`` and ``abs`` are written so that a NaN operand still
gives NaN and a zero keeps numpy's sign). The loops call no functions: the per-tick work guard
(tests/test_tick_work.py) counts calls.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

import hardware.sim._kernel as _kernel
from hardware.sim.scalar import RINT_MAX, RINT_SHIFT, rint

#: The drives' state, one row of nq floats each, in this order in ``DriveBank.state``.
STATE_ROWS = ("ref", "ref_start", "dref", "v_ff", "tau_ff", "ff_a", "integ", "i2t", "limit_a", "current_a", "error")


class JointsForKernel(Protocol):
    """What ``run_period`` needs of the joints' period (``hardware.sim.dynamics_period.DynamicsPeriod``)."""

    def kernel_state(self, stops: bool) -> tuple[object, ...]: ...
    def kernel_result(self, out: tuple[list[float] | None, list[float] | None, list[float] | None]) -> None: ...


class DriveArrays(Protocol):
    """What a period needs of its ``DriveBank`` (declared here: the bank imports this module)."""

    nq: int
    state: np.ndarray
    folded: np.ndarray
    packer: struct.Struct
    state_buffer: memoryview
    loop_constants: list[tuple[float, ...]]
    loop_constants_packed: bytes
    setpoint_constants: list[tuple[float, ...]]
    setpoint_constants_packed: bytes


class DrivePeriod:
    """The drives' state (lists of nq floats, named as ``DriveBank``'s arrays) for one control period (or the next
    ones after ``store()``, as long as nothing else writes the bank's arrays).

    ``encoder_rad``: the encoder positions the last ``update`` read [rad].
    """

    __slots__ = (*STATE_ROWS, "_bank", "folded", "encoder_rad", "_folds")

    def __init__(self, bank: DriveArrays) -> None:
        self._bank = bank
        s, n = bank.state.tolist(), bank.nq
        (
            self.ref, self.ref_start, self.dref, self.v_ff, self.tau_ff, self.ff_a, self.integ, self.i2t,
            self.limit_a, self.current_a, self.error,
        ) = [s[k : k + n] for k in range(0, len(s), n)]  # fmt: skip
        self.folded: list[bool] = bank.folded.tolist()
        self.encoder_rad: list[float] = []
        self._folds = False

    def new_setpoint(self, q_cmd: list[float], period_s: float) -> None:
        """Take a set-point for the coming period: clamped to the limits, speed-limited, and (only while the
        speed limit is active, i.e. for a far set-point) ramped up within the acceleration limit."""
        ref0, vff0 = self.ref, self.v_ff
        n = self._bank.nq
        v = [0.0] * n
        limited = False
        for i, c in enumerate(self._bank.setpoint_constants):
            x = q_cmd[i]
            x = c[0] if x < c[0] else x  # np.minimum(np.maximum(q_cmd, q_min), q_max)
            x = c[1] if x > c[1] else x
            vi = v[i] = (x - ref0[i]) / period_s
            if (vi if vi > 0.0 else 0.0 - vi) >= c[2]:  # |v| >= max_speed
                limited = True
        if limited:
            self._limit_speed(v, period_s)
        ref, dref, tau_ff, ff_a = [0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n
        for i, c in enumerate(self._bank.setpoint_constants):
            vi = v[i]
            step = vi * period_s
            ref[i] = ref0[i] + step
            dref[i] = step
            tf = tau_ff[i] = c[4] * ((vi - vff0[i]) / period_s)  # inertia * ((v - v_ff) / period)
            ff_a[i] = (c[5] * vi + tf) * c[6]  # (kd * v_ff + tau_ff) * amp_per_nm
        self.ref_start, self.ref, self.dref, self.v_ff, self.tau_ff, self.ff_a = ref0, ref, dref, v, tau_ff, ff_a

    def _limit_speed(self, v: list[float], period_s: float) -> None:
        """v (in place) within +-max_speed, and where it was at the limit, within the acceleration limit of the
        last period's v_ff: np.where(limited, np.minimum(np.maximum(v, v_ff - dv), v_ff + dv), v)."""
        for i, c in enumerate(self._bank.setpoint_constants):
            ms, dv, vi = c[2], c[3] * period_s, v[i]
            limited = (vi if vi > 0.0 else 0.0 - vi) >= ms
            vi = -ms if vi < -ms else vi  # np.minimum(np.maximum(v, -max_speed), max_speed)
            vi = ms if vi > ms else vi
            if limited:
                lo, hi = self.v_ff[i] - dv, self.v_ff[i] + dv
                vi = lo if vi < lo else vi
                vi = hi if vi > hi else vi
            v[i] = vi

    def update(self, q_rad: list[float], v_rad_s: list[float], frac: float, dt_s: float) -> list[float]:
        """One loop update at fraction ``frac`` (0..1] of the period; returns the motor joint torque [N m].
        ``update_reference``'s law, computed by the C kernel (``hardware/sim/_kernel.c``: the same operations in
        the same order, bit for bit; tests/test_tick_kernel_sim.py compares them)."""
        tau, self.current_a, self.error, self.encoder_rad, folds = _kernel.drive_update(*self.kernel_state(), q_rad,
                                                                                       v_rad_s, frac, dt_s)  # fmt: skip
        if folds:
            self._folds = True
        tau_nm: list[float] = tau
        return tau_nm

    def kernel_state(self) -> tuple[object, ...]:
        """The C kernel's drive arguments (``drives_in`` in hardware/sim/_kernel.c): the constants, the state lists
        (updated in place)."""
        return (self._bank.loop_constants_packed, self.ref_start, self.dref, self.ff_a, self.integ, self.i2t,
                self.folded, self.limit_a)  # fmt: skip

    def run_period(
        self, joints: JointsForKernel, substeps: int, dt_s: float, t_s: float, stops: bool,
        contact: Callable[[list[float], float, list[float]], None] | None,
    ) -> tuple[list[float], list[float], list[float]]:  # fmt: skip
        """A control period's ``substeps`` sub-steps of ``dt_s`` from sim time t_s in one kernel call (``period`` in
        hardware/sim/_kernel.c): each an ``update`` at its fraction of the period, ``contact(tau, t, q)`` (adds the
        world's contact torques to tau in place; None: nothing acts), a physics step of ``joints``. Returns (the
        active current averaged over the sub-steps [A], the velocity estimate: the encoder difference over the last
        sub-step [rad/s], the encoder positions at the end [rad])."""
        out = _kernel.period(*self.kernel_state(), *joints.kernel_state(stops), substeps, dt_s, t_s, contact)
        joints.kernel_result(out[0])
        self.current_a, self.error, self.encoder_rad, folds, mean, velocity, now = out[1:]
        if folds:
            self._folds = True
        return mean, velocity, now

    def follow(
        self, q_cmd: list[float], period_s: float, joints: JointsForKernel, substeps: int, dt_s: float, t_s: float,
        stop_margin_rad: float, following_rad: float, contact: object, outputs: object,
    ) -> tuple[list[float], list[float], list[float], bool, Any]:  # fmt: skip
        """``new_setpoint(q_cmd, period_s)``, then ``run_period`` (the hard stops checked when a joint is within
        ``2 period max|v| + stop_margin_rad`` of a limit, ``ArmPhysics._integrate``'s test), then ``store()`` and the
        joints' ``store()`` (their state rows; not ``relax_at``: a later ``begin()`` recomputes the same rate), all
        in one kernel call (``follow`` in hardware/sim/_kernel.c). ``contact``: None, ``run_period``'s callable, or
        a push alone as the kernel takes it (``ArmPhysics._push``). Returns what ``run_period`` returns, then whether
        the period surely ended without a fault (``ArmPhysics._fault``'s tests, against ``following_rad``) and, when
        it did and ``outputs`` (``ArmPhysics._outputs_spec``) is given, the period end's outputs as the kernel gives
        them (None else)."""
        b = self._bank
        out = _kernel.follow(
            *self.kernel_state(), self.ref, self.v_ff, self.tau_ff, b.setpoint_constants_packed, q_cmd, period_s,
            *joints.kernel_state(True), substeps, dt_s, t_s, stop_margin_rad, contact, b.state, b.folded,
            following_rad, outputs,
        )  # fmt: skip
        joints.kernel_result(out[0])
        self.current_a, self.error, self.encoder_rad, _, mean, velocity, now, ok, ends = out[1:]
        return mean, velocity, now, ok, ends

    def update_reference(self, q_rad: list[float], v_rad_s: list[float], frac: float, dt_s: float) -> list[float]:
        """``update`` in Python, the law as written (and the kernel's reference in the tests).

        Computed in amperes: I = (Kp e + Ki int(e) + Kd (v_ff - v) + tau_ff) / (N eta k_t), gains pre-scaled;
        clipped to the current limit (faded out near the speed limit), I^2t, integrator anti-windup.
        """
        integ, i2t, folded, limit = self.integ, self.i2t, self.folded, self.limit_a
        rs, dr, ff = self.ref_start, self.dref, self.ff_a
        n = self._bank.nq
        tau, current, error, enc = [0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n
        big, shift = RINT_MAX, RINT_SHIFT  # locals: read once, not per joint
        for i, c in enumerate(self._bank.loop_constants):
            cpr, rpc, db, kp, ki, kd, ls, icb, tpa, r2, budget, half, rated, peak, free = c
            vi = v_rad_s[i]
            x = q_rad[i] * cpr  # the encoder: np.rint(q * counts_per_rad) * rad_per_count
            if -big < x < big:
                r = (x + shift) - shift
                q_enc = enc[i] = (r if r != 0.0 else 0.0 * x) * rpc
            else:
                q_enc = enc[i] = rint(x) * rpc
            e = rs[i] + dr[i] * frac
            e -= q_enc
            m = -db if e < -db else e  # e - np.minimum(np.maximum(e, -deadband), deadband)
            m = db if m > db else m
            ig = integ[i] + (e - m) * dt_s
            cur = kp * e
            cur += ki * ig
            cur -= kd * vi
            cur += ff[i]
            lim = limit[i]
            speed = vi if vi > 0.0 else 0.0 - vi
            if speed < free:  # the velocity cap is exactly 1
                hi, lo = lim, -lim
            else:  # the current that would speed the joint up fades out near max_speed_rad_s
                cap = (ls - speed) * icb  # np.minimum(np.maximum(., 0.0), 1.0)
                cap = 0.0 if cap < 0.0 else cap
                cap = 1.0 if cap > 1.0 else cap
                hi = lim * cap if vi > 0.0 else lim  # np.where(v > 0, limit * cap, limit)
                lo = -lim * cap if vi < 0.0 else -lim  # np.where(v < 0, -limit * cap, -limit)
            cl = lo if cur < lo else cur  # np.minimum(np.maximum(current, lo), hi)
            cl = hi if cl > hi else cl
            heat = i2t[i] + (cl * cl - r2) * dt_s  # I^2t, never below 0
            heat = i2t[i] = 0.0 if heat < 0.0 else heat
            fold = heat > half if folded[i] else heat >= budget  # fold back at the budget, restore under half
            if fold is not folded[i]:
                folded[i] = fold
                limit[i] = rated if fold else peak
                self._folds = True
            if cl == cur:  # anti-windup: the integrator only moves on joints whose current is not saturated
                integ[i] = ig
            tau[i] = tpa * cl
            current[i] = cl
            error[i] = e
        self.current_a, self.error, self.encoder_rad = current, error, enc
        return tau

    def store(self) -> None:
        """Write the period's state back into the bank's arrays."""
        b = self._bank
        b.packer.pack_into(
            b.state_buffer, 0, *self.ref, *self.ref_start, *self.dref, *self.v_ff, *self.tau_ff, *self.ff_a,
            *self.integ, *self.i2t, *self.limit_a, *self.current_a, *self.error,
        )  # fmt: skip
        if self._folds:
            b.folded[:] = self.folded
            self._folds = False
