"""The four behaviour modes and their preset gains (thesis section 4.2, figures 4.1-4.3).

- follow: K = 0, D moderate (100 N s/m: a 20 N push moves the hand at 0.2 m/s), M = 1 kg (time constant
  M/D = 10 ms: released, the set-point coasts v M/D, under 1 mm from 0.08 m/s). The hand moves with
  the push and stays where it is released.
- hold: K = 30000 N/m (>= 20000), D = 800 N s/m (about critical with M = 5 kg), so a 30 N push offsets
  the hand by F/K = 1 mm and it springs back.
- adapt(axis): the free axis as follow (M = 1 kg), the other two as hold (figure 4.3: K small on the free axis,
  high on the others).
- push(axis, target force): K = 0 and D = 200 N s/m on the force axis, the others as hold. The law's
  input on that axis is the force error F_ext + F_target (F_ext is the reaction of the contact, -F_target
  at equilibrium), so the set-point integrates the error: in free space the hand approaches at
  F_target/D (10 N -> 5 cm/s) and stops where the contact pushes back with the target force.

Axes the arm cannot move along (``ArmModel.task_axes`` False, e.g. z of the planar SimPartner) always
hold: the controller zeroes their input and offset.
"""

from __future__ import annotations

from typing import TypeVar

from controller.types import Floats, Gains, Mode, ModeCommand, MutableFloats, axis_index

_Out = TypeVar("_Out", bound=MutableFloats)

_M = 5.0
_FOLLOW_M = 1.0
_FOLLOW_D = 100.0
_HOLD_K = 30000.0
_HOLD_D = 800.0
_PUSH_D = 200.0


def _axis_gains(free: int | None, free_d: float, free_m: float = _M) -> Gains:
    m = [_M] * 3
    k = [_HOLD_K] * 3
    d = [_HOLD_D] * 3
    if free is not None:
        m[free] = free_m
        k[free] = 0.0
        d[free] = free_d
    return Gains((m[0], m[1], m[2]), (d[0], d[1], d[2]), (k[0], k[1], k[2]))


#: Preset gains per mode. adapt and push presets are for axis x; use ``preset_gains`` for another axis.
PRESETS: dict[Mode, Gains] = {
    "follow": Gains((_FOLLOW_M,) * 3, (_FOLLOW_D,) * 3, (0.0, 0.0, 0.0)),
    "hold": _axis_gains(None, _HOLD_D),
    "adapt": _axis_gains(0, _FOLLOW_D, _FOLLOW_M),
    "push": _axis_gains(0, _PUSH_D),
}
DEFAULT_MODE = ModeCommand("hold")


def preset_gains(mode: ModeCommand) -> Gains:
    """The preset gains of ``mode`` with its free/force axis applied (adapt, push)."""
    if mode.mode == "adapt":
        return _axis_gains(axis_index(mode.axis), _FOLLOW_D, _FOLLOW_M)
    if mode.mode == "push":
        return _axis_gains(axis_index(mode.axis), _PUSH_D)
    return PRESETS[mode.mode]


def law_input(mode: ModeCommand, force_n: Floats, out: _Out) -> _Out:
    """The admittance input (3,) [N] for ``mode`` from the external force (3,), written into ``out``.

    push adds the target force on its axis (force-error integration); the other modes pass F through.
    """
    out[:] = force_n
    if mode.mode == "push":
        out[axis_index(mode.axis)] += mode.target_force_n
    return out
