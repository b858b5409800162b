"""The control side of a console, built from settings: the backend arm, the controller and the loop over them.

One builder for both ways a console runs: in the control process of ``wpconsole serve`` and in-process
(headless tests, ``server.inprocess``, the offline tools' rigs).
"""

from __future__ import annotations

from hardware.backends import open_backend, sim_world
from hardware.base import Arm
from server.control.loop import ControlLoop
from server.formats import fixtures as fixtures_store
from server.settings import Settings, control_rate_hz, controller_config, controller_model


def open_arm(settings: Settings) -> Arm:
    """The backend arm named in ``settings`` (opened, not enabled)."""
    return open_backend(
        settings.backend,
        settings.arm,
        control_rate_hz(settings),
        settings.seed,
        can_interface=settings.can_interface,
        can_channel=settings.can_channel,
        can_bitrate=settings.can_bitrate,
        can_log=None if settings.can_log is None else str(settings.can_log),
        sim_perturb=settings.sim_perturb,
    )


def build_loop(settings: Settings, arm: Arm) -> ControlLoop:
    """The controller and the loop over ``arm`` (not started)."""
    from controller import Controller

    controller = Controller(controller_model(settings, arm.description), controller_config(settings))
    saved = fixtures_store.load(settings.settings_path())
    if saved is not None:  # before the first tick: no set-point yet to check against (docs/stability.md)
        controller.set_fixtures(saved.config, check=False)
    return ControlLoop(
        arm,
        controller,
        rate_hz=control_rate_hz(settings),
        backend=settings.backend,
        rt_priority=settings.rt_priority if settings.realtime else None,
        watchdog_s=settings.watchdog_s,
        overrun_fault_after=settings.overrun_fault_after,
        world=sim_world(arm),
    )
