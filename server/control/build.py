"""The control side of a console, built from settings: the backend arm, the controller and the loop over them.

One builder for both ways a console runs: in the control process of ``wpconsole serve`` and in-process
(headless tests, ``create_app(settings=...)``).
"""

from __future__ import annotations

from controller.controller import ControllerConfig
from controller.kinematics import ArmModel
from hardware.backends import DEFAULT_RATE_HZ, open_backend, sim_world
from hardware.base import Arm
from hardware.calibration import calibrated_description
from hardware.description import ArmDescription
from server.control.loop import ControlLoop
from server.formats import fixtures as fixtures_store
from server.settings import Settings

#: Controller settings that ``Settings`` may override (None there = the controller's default).
CONTROLLER_OVERRIDES = ("deadband_n", "force_limit_n", "current_observer_per_s", "current_cutoff_hz")


def control_rate_hz(settings: Settings) -> float:
    """The loop's rate: the setting, or the backend's default."""
    return settings.rate_hz or DEFAULT_RATE_HZ[settings.backend]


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


def controller_config(settings: Settings) -> ControllerConfig:
    """The controller's configuration: its defaults, with what ``settings`` override."""
    overrides = {k: getattr(settings, k) for k in CONTROLLER_OVERRIDES if getattr(settings, k) is not None}
    cross = settings.cross_check if settings.cross_check is not None else settings.force_source == "sensor"
    return ControllerConfig(
        force_source=settings.force_source,
        cross_check=cross,
        payload_tolerance_kg=settings.payload_tolerance_kg,
        **overrides,
    )


def controller_model(settings: Settings, description: ArmDescription) -> ArmModel:
    """The model the controller (and the page) believe: the description, with the calibration's measured
    values where ``settings`` carry one (``calibrate identify``)."""
    return ArmModel.from_description(calibrated_description(description, settings.calibration))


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
