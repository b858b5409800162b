"""A headless served loop for the whole-arm contact tests (issue 23): ``server.control.build.build_loop`` over the
default settings and the simulated 5-joint arm at 1 kHz, unpaced (ticked one ``tick()`` at a time: sim time, not
wall time), so detection latencies are in ticks of sim time and the 10-minute runs go faster than real time."""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from typing import Any

import numpy as np

from controller.commands import ArmCommand, Command
from controller.types import ControlRequest, ModeCommand, Snapshot
from hardware.description import workpartner_description
from hardware.sim import SimArm
from hardware.world import ExternalForce, HandSpring
from server.control.build import build_loop
from server.settings import load_settings

RATE_HZ = 1000.0
PERIOD_S = 1.0 / RATE_HZ


class Rig:
    """The loop over a simulated arm with ``settings`` (``load_settings`` keywords) on top of the defaults."""

    def __init__(self, source: str, **settings: Any) -> None:
        self._tmp = tempfile.TemporaryDirectory()
        self.arm = SimArm(workpartner_description(), control_period_s=PERIOD_S, seed=0)
        s = load_settings(
            None, realtime=False, backend="sim", arm="workpartner", rate_hz=RATE_HZ, seed=0, force_source=source,
            recordings_dir=self._tmp.name, settings_dir=self._tmp.name, **settings,
        )  # fmt: skip
        self.loop = build_loop(s, self.arm)
        self.loop.paced = False
        self.snap: Snapshot = self.loop.tick()

    def close(self) -> None:
        self._tmp.cleanup()

    def send(self, *commands: Command) -> Snapshot:
        """Submit ``commands``, run the tick that applies them; a refusal raises."""
        futures = [self.loop.submit(c) for c in commands]
        self.snap = self.loop.tick()
        for f in futures:
            f.result(timeout=0)
        return self.snap

    def run(self, seconds: float, until: Callable[[Snapshot], bool] | None = None) -> Snapshot:
        """Tick for ``seconds`` of sim time, or until ``until(snapshot)``."""
        for _ in range(round(seconds * RATE_HZ)):
            self.snap = self.loop.tick()
            if until is not None and until(self.snap):
                break
        return self.snap

    def now_s(self) -> float:
        return float(self.arm.read().t_s)

    def enable_follow(self, mode: ModeCommand | None = None) -> None:
        """Enable, the mode (follow by default), and the drives' settling (the observer armed)."""
        self.send(ArmCommand("enable"))
        self.send(ControlRequest(mode=mode or ModeCommand("follow")))
        self.run(0.6)
        col = self.snap.step.collision
        assert col is not None and col.armed == col.enabled  # watching once the drives have settled

    def move_hand(self, offset_m: tuple[float, float, float]) -> None:
        """A person leads the hand toward home + offset (the drag gizmo's spring): follow moves it."""
        home = np.asarray(self.snap.step.ee_position_m)
        self.send(HandSpring(tuple(float(v) for v in home + np.asarray(offset_m))))  # type: ignore[arg-type]


def collision_fault(snap: Snapshot) -> str | None:
    """The message of the snapshot's ``collision`` fault, or None."""
    for f in snap.faults:
        if f.code == "collision":
            return f.message
    return None


def push_link(rig: Rig, link: str, point_m: tuple[float, float, float], force_n: tuple[float, float, float]) -> float:
    """A push on ``link`` from the next tick on; returns its start [s] (sim time)."""
    start = rig.now_s()
    rig.send(ExternalForce(force_n, start_s=start, link=link, point_m=point_m))  # type: ignore[arg-type]
    return start
