"""CiA 402 drive state machine: statusword decoding and the controlword that moves toward a goal.

Our own, because ``canopen.BaseNode402.reset_from_fault()`` re-enables the power stage by itself.
Rules here: a fault is only reset by an explicit request (``fault_reset=True``, which the driver turns
into a rising edge of bit 7 over two cycles); nothing walks out of FAULT or QUICK STOP ACTIVE toward
OPERATION ENABLED on its own.
"""

from __future__ import annotations

import enum

# Controlword commands (bits 0-3, 7).
CW_DISABLE_VOLTAGE = 0x00
CW_QUICK_STOP = 0x02
CW_SHUTDOWN = 0x06
CW_SWITCH_ON = 0x07
CW_ENABLE_OPERATION = 0x0F
CW_FAULT_RESET = 0x80
#: Controlword bits the device-control commands are made of (CiA 402 table: bit 1 enable voltage, bit 2
#: quick stop, active low, bit 3 enable operation).
CW_BIT_SWITCH_ON = 0x01
CW_BIT_ENABLE_VOLTAGE = 0x02
CW_BIT_QUICK_STOP = 0x04
CW_BIT_ENABLE_OPERATION = 0x08
#: Mode-specific bit 4: IP mode "enable interpolation", PP mode "new set-point".
CW_BIT4 = 0x10
#: PP mode bit 5: change set immediately.
CW_CHANGE_IMMEDIATELY = 0x20

#: Statusword bit 9: remote (the drive follows the controlword from the bus).
SW_REMOTE = 0x0200
SW_TARGET_REACHED = 0x0400
#: Mode-specific bit 12: IP mode "IP active", PP mode "set-point acknowledge".
SW_BIT12 = 0x1000

MODE_PROFILE_POSITION = 1
MODE_INTERPOLATED_POSITION = 7


class State(enum.Enum):
    NOT_READY = "not ready to switch on"
    SWITCH_ON_DISABLED = "switch on disabled"
    READY = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION = "fault reaction active"
    FAULT = "fault"


_DECODE = (
    (0x4F, 0x00, State.NOT_READY),
    (0x4F, 0x40, State.SWITCH_ON_DISABLED),
    (0x6F, 0x21, State.READY),
    (0x6F, 0x23, State.SWITCHED_ON),
    (0x6F, 0x27, State.OPERATION_ENABLED),
    (0x6F, 0x07, State.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, State.FAULT_REACTION),
    (0x4F, 0x08, State.FAULT),
)

#: Statusword low bits a drive reports in each state (bit 4 voltage enabled, bit 5 quick stop off).
STATUSWORD_OF = {
    State.NOT_READY: 0x0000,
    State.SWITCH_ON_DISABLED: 0x0040,
    State.READY: 0x0031,
    State.SWITCHED_ON: 0x0033,
    State.OPERATION_ENABLED: 0x0037,
    State.QUICK_STOP_ACTIVE: 0x0017,
    State.FAULT_REACTION: 0x001F,
    State.FAULT: 0x0008,
}


def decode(statusword: int) -> State:
    """The 402 state a statusword reports."""
    for mask, value, state in _DECODE:
        if statusword & mask == value:
            return state
    return State.NOT_READY


class Command(enum.Enum):
    """A device-control command, as a drive reads it from a controlword."""

    FAULT_RESET = "fault reset"  # bit 7 (it acts on the rising edge)
    DISABLE_VOLTAGE = "disable voltage"
    QUICK_STOP = "quick stop"
    SHUTDOWN = "shutdown"
    SWITCH_ON = "switch on"  # also "disable operation" from operation enabled
    ENABLE_OPERATION = "enable operation"


def command_of(controlword: int) -> Command:
    """The command a controlword carries (CiA 402 device-control table; bits 0-3 and 7)."""
    if controlword & CW_FAULT_RESET:
        return Command.FAULT_RESET
    if not controlword & CW_BIT_ENABLE_VOLTAGE:
        return Command.DISABLE_VOLTAGE
    if not controlword & CW_BIT_QUICK_STOP:
        return Command.QUICK_STOP
    if not controlword & CW_BIT_SWITCH_ON:
        return Command.SHUTDOWN
    if not controlword & CW_BIT_ENABLE_OPERATION:
        return Command.SWITCH_ON
    return Command.ENABLE_OPERATION


class Goal(enum.Enum):
    """What the master wants from a drive."""

    ENABLED = "enabled"  # operation enabled, following set-points
    DISABLED = "disabled"  # switched on, drive function off (brakes / self-locking gear hold)
    QUICK_STOP = "quick stop"  # quick stop active and stay there


def next_controlword(state: State, goal: Goal) -> int:
    """The controlword (bits 0-3) that moves a drive in ``state`` one step toward ``goal``.

    Never leaves FAULT (that needs an explicit fault reset) and never walks from QUICK STOP ACTIVE
    toward operation: from there it only disables voltage (to SWITCH ON DISABLED).
    """
    if state in (State.FAULT, State.FAULT_REACTION, State.NOT_READY):
        return CW_DISABLE_VOLTAGE
    if goal is Goal.QUICK_STOP:
        if state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE):
            return CW_QUICK_STOP
        # Quick stop from ready/switched on goes to switch on disabled (no motion to stop).
        return CW_QUICK_STOP if state is not State.SWITCH_ON_DISABLED else CW_DISABLE_VOLTAGE
    if state is State.QUICK_STOP_ACTIVE:
        return CW_DISABLE_VOLTAGE
    if state is State.SWITCH_ON_DISABLED:
        return CW_SHUTDOWN
    if state is State.READY:
        return CW_SWITCH_ON
    if goal is Goal.DISABLED:
        return CW_SWITCH_ON  # from switched on: stay; from operation enabled: disable operation
    return CW_ENABLE_OPERATION
