"""The force estimate of one tick: from the wrist sensor or from the motor currents (``ControllerConfig.force_source``),
and with ``cross_check`` the currents' estimate beside the sensor's and the drift alarm.

The currents carry no information on the external force while the drives are disabled or stopped, or for
``current_settle_s`` after they were enabled (brakes, a drive still winding up: the current then mostly
balances gravity, which would read as a large push): the estimate from them is held at zero (and tared)
until then. Per tick: one sensor update, or one observer update, or both and the comparison; with the sensor and
``watch_currents`` (whole-arm contact detection on, ``controller.collision``) the observer runs beside it even
without the cross-check.
"""

from __future__ import annotations

import math

import numpy as np

from controller.config import ControllerConfig
from controller.crosscheck import ForceCrossCheck
from controller.current_force import CurrentForce
from controller.force import SensorForce
from controller.kinematics import ArmModel
from controller.payload import measured_payload_kg
from hardware.base import ArmState, frozen_array

_ZERO3 = frozen_array((0.0, 0.0, 0.0))


class ForcePipeline:
    """Both estimates of one controller and their cross-check (module doc). Not thread-safe."""

    def __init__(self, arm: ArmModel, config: ControllerConfig) -> None:
        cfg = config
        self.arm = arm
        self.sensor = SensorForce(arm, cutoff_hz=cfg.force_cutoff_hz, tare_samples=cfg.tare_samples)
        self.current = CurrentForce(
            arm, observer_gain_per_s=cfg.current_observer_per_s, cutoff_hz=cfg.current_cutoff_hz
        )
        self.from_sensor = cfg.force_source == "sensor"
        both = cfg.cross_check and self.from_sensor
        #: The drift alarm, None without ``cross_check`` (or without a sensor as the source).
        self.cross = ForceCrossCheck(cfg.cross_check_n, cfg.cross_check_s) if both else None
        self._settle_s = cfg.current_settle_s
        self._enabled_at_s = math.nan
        #: With the sensor as the source, run the current observer even without the cross-check (the whole-arm
        #: contact detector reads its external joint torque).
        self.watch_currents = False
        #: The current observer ran in the last ``estimate`` (its ``tau_live`` is this tick's), the sensor not taring.
        self.observed = False

    @property
    def payload_kg(self) -> float:
        return self.sensor.payload_kg

    def set_payload(self, mass_kg: float) -> None:
        """The mass the hand holds [kg]: both estimates take its weight out."""
        self.sensor.set_payload(mass_kg)
        self.current.set_payload(mass_kg)

    def tare(self) -> None:
        """Restart the sensor's bias average and the current observer."""
        self.sensor.tare()
        self.current.tare()

    def payload_problem(self, tolerance_kg: float) -> str | None:
        """Why enable must be refused: a payload is configured and the wrist sensor measures a mass more than
        tolerance_kg [kg] from it; None when it matches, none is configured or nothing measures."""
        sensor = self.sensor
        configured = sensor.payload_kg
        if configured <= 0.0 or not self.from_sensor or sensor.taring:
            return None
        measured = measured_payload_kg(configured, sensor.force_n, self.arm.description.gravity_m_s2)
        if abs(measured - configured) <= tolerance_kg:
            return None
        return (
            f"enable refused: payload configured {configured:.2f} kg but the wrist sensor measures {measured:.2f} kg"
            f" (more than {tolerance_kg:g} kg apart); identify or set the payload first"
        )

    def estimate(self, state: ArmState, J: np.ndarray, dt_s: float, notes: list[str]) -> tuple[np.ndarray, bool]:
        """(force (3,) [N], read-only; detectable) at the measured state, whose kinematics (J (6, nq), the hand's
        orientation in ``arm.ee_rotation``) were just computed; the drift alarm's note joins ``notes``."""
        if self.from_sensor:
            assert state.wrench is not None  # checked by safety.state_problem
            sensor = self.sensor
            force = sensor.update(self.arm.ee_rotation, state.wrench, dt_s)
            detectable = not sensor.taring
            if self.cross is not None or self.watch_currents:
                self._beside(state, force, J, dt_s, notes)
        elif self._drives_settled(state):
            force = self.current.update(state.q_rad, state.dq_rad_s, state.current_a, J, dt_s)
            detectable = self.current.detectable
            self.observed = True
        else:
            self.current.tare()
            force, detectable = _ZERO3, False
            self.observed = False
        return force, detectable

    def _beside(self, state: ArmState, sensor_n: np.ndarray, J: np.ndarray, dt_s: float, notes: list[str]) -> None:
        """The force from currents alongside the sensor's (tared while the drives settle), for the contact detector
        (``observed``) and, with ``cross_check``, the drift alarm (``controller.crosscheck``)."""
        cross, cur = self.cross, self.current
        settled = self._drives_settled(state)
        self.observed = settled and not self.sensor.taring
        if not settled:
            cur.tare()
            if cross is not None:
                cross.reset()
            return
        f = cur.update(state.q_rad, state.dq_rad_s, state.current_a, J, dt_s)
        if cross is None:
            return
        blind = cur.blind_force_n(J)  # what the friction band can hide at rest
        if cross.update(sensor_n, f, blind, dt_s):
            d0, d1, d2 = cross.difference_n.tolist()
            notes.append(
                f"force estimates disagree: |sensor - current| = {math.sqrt(d0 * d0 + d1 * d1 + d2 * d2):.1f} N"
            )

    def _drives_settled(self, state: ArmState) -> bool:
        """True once the drives have held for ``current_settle_s`` since they were last enabled."""
        if not state.enabled or state.stopped:
            self._enabled_at_s = math.nan
            return False
        if math.isnan(self._enabled_at_s):
            self._enabled_at_s = state.t_s
        return state.t_s - self._enabled_at_s >= self._settle_s
