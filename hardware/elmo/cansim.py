"""The ``can-sim`` backend: the whole CAN path (driver, python-can, canopen, emulated drives) over a
python-can ``virtual`` bus, with ONE simulated arm behind the emulated drives."""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable
from typing import Any

import numpy as np

from hardware.base import Arm
from hardware.description import ArmDescription
from hardware.elmo.connect import open_elmo_arm
from hardware.elmo.driver import ElmoArm
from hardware.elmo.emulator import DriveEmulator
from hardware.world import DriveFault, SimWorld, WorldCommand

_channels = itertools.count()


class CanSimWorld:
    """The world of a can-sim arm (``hardware.backends.WorldTarget``): world values go to the simulated arm behind
    the drives, a ``DriveFault`` to the emulated drive it names (``DriveEmulator.inject``)."""

    def __init__(self, emulator: DriveEmulator, sim: Any) -> None:
        self.emulator = emulator
        self.sim = sim

    def set_world(self, cmd: WorldCommand) -> None:
        if isinstance(cmd, DriveFault):
            self.emulator.inject(cmd)
        else:
            self.sim.set_world(cmd)

    @property
    def world(self) -> SimWorld:
        return self.sim.world  # type: ignore[no-any-return]

    @property
    def true_description(self) -> ArmDescription:
        return self.sim.true_description  # type: ignore[no-any-return]

    def applied_force_n(self) -> np.ndarray:
        """The force the world applies to the hand now [N] (the simulated arm's; the experiments' rig reads it)."""
        return self.sim.applied_force_n()  # type: ignore[no-any-return]

    def contact_force_n(self) -> np.ndarray:
        """The wall's part of it [N]."""
        return self.sim.contact_force_n()  # type: ignore[no-any-return]


def new_channel_name() -> str:
    """A virtual-bus channel name no other bus in this process uses."""
    return f"wp-can-sim-{os.getpid()}-{next(_channels)}"


def open_can_sim(
    desc: ArmDescription,
    *,
    sync_rate_hz: float = 250.0,
    seed: int = 0,
    ft_sensor: bool = True,
    profile_position_only: bool = False,
    sim: Arm | None = None,
    channel: str | None = None,
    log_path: str | None = None,
    setup: Callable[[DriveEmulator], None] | None = None,
    node_ids: tuple[int, ...] | None = None,
) -> ElmoArm:
    """An ``ElmoArm`` on a fresh virtual channel with one emulated drive per joint of ``desc``.

    The drives are backed by ``sim`` (default: ``SimArm(desc, control_period_s=1/sync_rate_hz, seed,
    ft_sensor)``). ``arm.emulator`` is the ``DriveEmulator`` (fault injection; ``arm.emulator.sim`` the
    simulated world). The F/T sensor is not on CAN: its simulated wrench reaches ``ArmState.wrench``
    through a side channel (``None`` with ``ft_sensor=False``). Closing the arm closes the emulator.
    ``log_path``: the driver's CAN log (BLF/ASC by suffix); ``setup(emulator)`` runs before the driver opens
    (fault injection that start-up must already see, e.g. ``reverse_direction``); ``node_ids``: default 1..nq.
    """
    if sim is None:
        from hardware.sim import SimArm

        sim = SimArm(desc, control_period_s=1.0 / sync_rate_hz, seed=seed, ft_sensor=ft_sensor)
    chan = channel or new_channel_name()
    node_ids = tuple(range(1, desc.nq + 1)) if node_ids is None else tuple(node_ids)
    emulator = DriveEmulator(desc, sim, chan, node_ids=node_ids, profile_position_only=profile_position_only)
    try:
        if setup is not None:
            setup(emulator)
        arm = open_elmo_arm(
            "virtual",
            chan,
            node_ids=node_ids,
            sync_rate_hz=sync_rate_hz,
            log_path=log_path,
            description=desc,
            wrench_source=lambda: emulator.last_wrench,
            on_close=emulator.close,
        )
    except BaseException:
        emulator.close()
        raise
    arm.emulator = emulator  # type: ignore[attr-defined]
    if hasattr(sim, "set_world"):  # the world commands' target (hardware.backends.sim_world)
        arm.world_target = CanSimWorld(emulator, sim)  # type: ignore[attr-defined]
    return arm
