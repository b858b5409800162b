"""The one seam between the control software and an arm: ``Arm``, ``ArmState``, ``Fault``.

Every backend (the simulated arm, Elmo drives on a CAN bus, Elmo drives emulated on a virtual bus)
implements ``Arm``; everything above it is shared. ``tests/test_arm_contract.py`` runs one contract
suite against each backend.

Time model: ``command()`` is the tick's synchronisation point. A simulated arm advances its physics
by one control period there; a drive backend sends its set-points and the SYNC frame there. A loop
therefore calls ``read()`` then ``command()`` once per tick, also while disabled or stopped (the
set-point is then ignored and the arm holds).

Safe state: a disabled or stopped arm holds its pose (drive position hold and/or brakes) and ignores
set-points. ``stop()`` latches: only ``reset()`` clears it, and ``reset()`` never enables.

State changes never block: ``enable()``, ``disable()``, ``stop()`` and ``reset()`` are requests that
return at once (<= 1 ms; nothing waits on a bus, a drive or a socket); their progress shows in later
``read()`` results while the loop keeps ticking (on CAN the drives are walked one CiA 402 step per SYNC):
``enabled`` turns True once every joint follows set-points, within 1 s, else the arm latches an
``enable_timeout`` fault naming what did not get there and disables all; ``stopped`` shows at once after
``stop()``; after ``reset()`` ``stopped`` turns False within 1 s when the causes are gone, else a fault
says what is still wrong.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from hardware.description import ArmDescription


@dataclass(frozen=True)
class Fault:
    """A latched fault. code: short machine-readable id (``force_limit``, ``heartbeat_lost``, ...);
    message: what happened, for the operator (names the node/object/joint); t_s: when [s];
    source: ``arm``, ``controller``, ``loop`` or ``server``."""

    code: str
    message: str
    t_s: float
    source: str = "arm"


#: Packers of n float64s for the read-only arrays below (n up to 16: the tick's vectors).
_PACKERS = {n: struct.Struct(f"{n}d").pack for n in range(1, 17)}
_PACK3 = _PACKERS[3]
_F64 = np.dtype(np.float64)


def frozen_array(values: object) -> np.ndarray:
    """A float64 copy of ``values`` that cannot be written to (for frozen values across threads).

    A flat list or tuple of up to 16 numbers, or a 1-D float64 array, becomes an array over an immutable bytes
    object (``frozen3``'s way: numpy's ``setflags(write=False)`` alone costs ~0.6 us, more than the copy); anything
    else, or what ``struct`` refuses, goes through ``np.array``, whose errors it raises."""
    kind = values.__class__
    if kind is np.ndarray:
        if values.ndim == 1 and values.dtype is _F64:  # type: ignore[attr-defined]
            return np.frombuffer(values.tobytes())  # type: ignore[attr-defined]
    elif kind is list or kind is tuple:
        pack = _PACKERS.get(len(values))  # type: ignore[arg-type]
        if pack is not None:
            try:
                return np.frombuffer(pack(*values))  # type: ignore[misc]
            except struct.error:
                pass
    a = np.array(values, dtype=float)
    a.setflags(write=False)
    return a


def frozen3(x: float, y: float, z: float) -> np.ndarray:
    """The read-only float64 array (x, y, z): three floats of the tick (a force, a position) without a list."""
    return np.frombuffer(_PACK3(x, y, z))


@dataclass(frozen=True)
class ArmState:
    """What an arm reports at one instant. Arrays are read-only, shape (nq,) unless stated.

    t_s: arm time [s] (sim time, or monotonic time of the drive sample); q_rad: joint positions;
    dq_rad_s: joint velocities; current_a: motor active current per joint [A], signed like the
    joint torque it produces; wrench: wrist six-axis F/T reading (fx, fy, fz [N], tx, ty, tz [N m]) in
    the end-effector frame's axes, or None when the arm has no sensor; enabled: power stage on and
    following set-points; stopped: stop latch set (cleared only by reset); faults: latched faults
    of the arm (empty when healthy).
    """

    t_s: float
    q_rad: np.ndarray
    dq_rad_s: np.ndarray
    current_a: np.ndarray
    wrench: np.ndarray | None
    enabled: bool
    stopped: bool
    faults: tuple[Fault, ...] = ()


class ArmError(RuntimeError):
    """An arm could not do what was asked (start-up failed, enable refused while faulted, ...)."""


@runtime_checkable
class Arm(Protocol):
    """A position-controlled arm.

    Implementers must:
    - ``read()``: return the latest state without blocking longer than one control period; never
      raise for a drive fault: report it in ``faults``.
    - ``command(q_rad)``: take joint set-points [rad], shape (nq,); ignore them (and hold) while
      disabled, stopped or faulted; this is the tick's synchronisation point (see module doc).
    - ``enable()``: request power on, holding the current pose; return at once (``read().enabled`` turns
      True within 1 s, else an ``enable_timeout`` fault and all disabled); raise ``ArmError`` at once when
      stopped or faulted.
    - ``disable()``: hold the pose (brakes/position hold) and stop following set-points; return at once.
    - ``stop()``: quick stop and latch, shown in the next ``read()``; the arm holds and stays disabled until
      a ``reset()`` completes.
    - ``reset()``: request clearing faults and the stop latch if their cause is gone; return at once;
      ``read().stopped`` turns False within 1 s (else a fault says why not); never enables.
    - ``close()``: disable and release resources; idempotent.
    """

    @property
    def description(self) -> ArmDescription: ...

    def read(self) -> ArmState: ...

    def command(self, q_rad: np.ndarray) -> None: ...

    def enable(self) -> None: ...

    def disable(self) -> None: ...

    def stop(self) -> None: ...

    def reset(self) -> None: ...

    def close(self) -> None: ...
