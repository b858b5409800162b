"""Test support: the in-process control loop over the ideal backend, with the real controller."""

from __future__ import annotations

from controller import Controller
from controller.kinematics import ArmModel
from hardware.backends import open_backend
from server.control.loop import ControlLoop


def ideal_loop(arm: str = "workpartner") -> tuple[ControlLoop, Controller]:
    """A 1 kHz loop over the ideal ``arm`` (joints follow their set-points exactly), unpaced: it ticks when a
    test calls ``run_ticks``. Returns the loop and its controller (``controller.arm`` is the arm's model)."""
    backend = open_backend("ideal", arm, 1000.0)
    ctrl = Controller(ArmModel.from_description(backend.description))
    return ControlLoop(backend, ctrl, rate_hz=1000.0, backend="ideal", paced=False), ctrl
