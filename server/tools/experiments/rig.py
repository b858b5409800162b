"""A headless rig: a simulated backend, the controller and the control loop, run unpaced.

The same ``ControlLoop`` that the server runs paced is ticked here as fast as the machine allows, so
a demo or experiment exercises exactly the served data path (read -> step -> guard -> command).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from controller import Controller, ControllerConfig
from controller.commands import ArmCommand
from controller.kinematics import ArmModel
from controller.types import ControlRequest, Gains, ModeCommand, Snapshot
from hardware.backends import DEFAULT_RATE_HZ, open_backend, sim_world
from hardware.calibration import Calibration, calibrated_description
from hardware.world import WorldCommand
from server.control.loop import ControlLoop


class RigError(RuntimeError):
    """The rig could not do what a scenario asked (a refused command, no simulated world)."""


@dataclass(frozen=True)
class Trace:
    """Per-tick samples of a run, arrays of shape (n,) or (n, 3)."""

    t_s: np.ndarray
    ee_position_m: np.ndarray
    setpoint_m: np.ndarray
    force_n: np.ndarray
    applied_force_n: np.ndarray
    contact_force_n: np.ndarray
    current_a: np.ndarray


class Rig:
    """One simulated arm under control, driven tick by tick. Close it (or use ``with``)."""

    def __init__(
        self,
        arm: str = "workpartner",
        backend: str = "sim",
        force_source: str = "sensor",
        rate_hz: float | None = None,
        seed: int = 0,
        progress: bool = True,
        sim_perturb: int | None = None,
        calibration: Calibration | None = None,
        force_limit_n: float | None = None,
    ) -> None:
        self.rate_hz = DEFAULT_RATE_HZ[backend] if rate_hz is None else rate_hz
        self.arm = open_backend(backend, arm, self.rate_hz, seed, sim_perturb=sim_perturb)
        world = sim_world(self.arm)
        if world is None:
            self.arm.close()
            raise RigError(f"backend {backend!r} has no simulated world")
        self.world = world
        # the controller's model: the description, with a calibration's values in place of the assumed ones
        self.model = ArmModel.from_description(calibrated_description(self.arm.description, calibration))
        limit = {} if force_limit_n is None else {"force_limit_n": force_limit_n}
        config = ControllerConfig(force_source=force_source, **limit)  # type: ignore[arg-type]
        self.controller = Controller(self.model, config)
        self.loop = ControlLoop(
            self.arm, self.controller, rate_hz=self.rate_hz, backend=backend, paced=False, world=world
        )
        self.progress = progress
        self.last: Snapshot = self.loop.tick()

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.arm.close()

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    def send(self, command: ControlRequest | ArmCommand) -> None:
        """Queue a command, run the tick that applies it, and raise RigError if it was refused."""
        future = self.loop.submit(command)
        self.last = self.loop.tick()
        try:
            future.result(timeout=0)
        except Exception as exc:  # the loop's refusal, with its reason
            raise RigError(f"{command} refused: {exc}") from exc

    def mode(self, mode: str, axis: str = "x", target_force_n: float = 0.0, gains: Gains | None = None) -> None:
        self.send(ControlRequest(mode=ModeCommand(mode, axis, target_force_n), gains=gains))  # type: ignore[arg-type]

    def set_world(self, cmd: WorldCommand) -> None:
        self.world.set_world(cmd)

    @property
    def sim_time_s(self) -> float:
        return float(self.last.arm.t_s)

    def run(self, seconds: float, label: str = "", on_tick: Callable[[Snapshot], None] | None = None) -> Trace:
        """Tick for ``seconds`` of arm time; returns the trace. Raises RigError when the loop faults."""
        n = max(1, round(seconds * self.rate_hz))
        t = np.empty(n)
        ee, sp, f, fa, fc = (np.empty((n, 3)) for _ in range(5))
        cur = np.empty((n, self.model.nq))
        applied = getattr(self.world, "applied_force_n", None)
        contact = getattr(self.world, "contact_force_n", None)
        bar = tqdm(total=n, desc=label or "run", file=sys.stderr, disable=not self.progress, leave=False)
        for i in range(n):
            snap = self.loop.tick()
            self.last = snap
            t[i] = snap.arm.t_s
            ee[i] = snap.step.ee_position_m
            sp[i] = snap.step.setpoint_m
            f[i] = snap.step.force_n
            fa[i] = applied() if applied else np.nan
            fc[i] = contact() if contact else np.nan
            cur[i] = snap.arm.current_a
            if on_tick is not None:
                on_tick(snap)
            if snap.faults:
                bar.close()
                reasons = "; ".join(f"{x.code}: {x.message}" for x in snap.faults)
                raise RigError(f"the loop faulted at t = {snap.t_s:.3f} s: {reasons}")
            if i % 200 == 0:
                bar.update(min(200, n - i))
        bar.close()
        return Trace(t, ee, sp, f, fa, fc, cur)

    def enable(self) -> None:
        """Enable and tick until the arm shows it (a CAN arm walks its drives one step per SYNC)."""
        self.send(ArmCommand("enable"))
        for _ in range(round(1.2 * self.rate_hz)):
            if self.last.enabled:
                return
            self.last = self.loop.tick()
        raise RigError(f"the arm did not enable within 1.2 s: {self.last.faults}")
