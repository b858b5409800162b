"""Commands for the loop as fixed-layout samples: a kind index and the value's numbers (server.ipc.codec)."""

from __future__ import annotations

from typing import Any

from controller.collision_values import CollisionSetting
from controller.commands import (
    ArmCommand,
    Command,
    FixturesConfig,
    PayloadConfig,
    ReplayChunk,
    ReplayStart,
    ReplayStop,
    SensorRebias,
    StabilitySetting,
)
from controller.types import ControlRequest
from hardware.world import DriveFault, ExternalForce, HandSpring, Obstacle, Payload, Wall
from server.ipc import codec
from server.ipc.bus import COMMAND_NUMBERS, CommandSample

#: Every command type that crosses to the control process; a sample's ``kind`` is an index here.
COMMAND_TYPES: tuple[type, ...] = (
    ControlRequest,
    ArmCommand,
    Payload,
    ExternalForce,
    HandSpring,
    Wall,
    PayloadConfig,
    SensorRebias,
    ReplayChunk,
    ReplayStart,
    ReplayStop,
    FixturesConfig,
    StabilitySetting,
    DriveFault,
    CollisionSetting,
    Obstacle,
)


def encode_command(command: Command) -> CommandSample:
    """The sample of ``command`` (TypeError for a type that does not cross)."""
    kind = type(command)
    if kind not in COMMAND_TYPES:
        raise TypeError(f"{kind.__name__} is not a command the control process takes")
    numbers = codec.encode(command)
    if len(numbers) > COMMAND_NUMBERS:
        raise ValueError(f"{kind.__name__} needs {len(numbers)} numbers, a sample holds {COMMAND_NUMBERS}")
    sample = CommandSample()
    sample.kind = COMMAND_TYPES.index(kind)
    sample.n = len(numbers)
    sample.numbers[: len(numbers)] = numbers
    return sample


def decode_command(sample: Any) -> Command:
    """The command in ``sample``; ValueError naming what is wrong (a bad kind, a value out of bounds)."""
    kind, n = int(sample.kind), int(sample.n)
    if not 0 <= kind < len(COMMAND_TYPES):
        raise ValueError(f"unknown command kind {kind}")
    if not 0 <= n <= COMMAND_NUMBERS:
        raise ValueError(f"bad command length {n}")
    value: Command = codec.decode(COMMAND_TYPES[kind], sample.numbers[:n])
    return value
