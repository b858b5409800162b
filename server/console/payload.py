"""The mass the hand holds, from ~0.5 s of the arm holding still (``POST /api/payload/identify``).

From the snapshots the hub sees (any process): the wrist sensor's estimate is the loop's sensor-based force,
which already takes out the configured payload, so what is left along gravity is the difference
(``controller.payload.measured_payload_kg``); the currents' estimate is the joints' mean hold torque beyond
the arm's own gravity, least squares against the payload's gravity torque per kg at the pose, with what the
static friction band can hide (``controller.payload.mass_from_currents``; the thesis saw about 1 kg vanish
in the current). The model is the hub's description (the controller's, calibration included), in its own
pinocchio data: the page's thread uses the hub's.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from controller.kinematics import ArmModel
from controller.payload import mass_from_currents, measured_payload_kg
from controller.types import Snapshot
from server.console.hub import Hub
from server.errors import Refused

#: How long the arm is watched holding still [s of control time].
IDENTIFY_S = 0.5
#: A joint moving faster than this is not holding still [rad/s].
STILL_RAD_S = 0.02


@dataclass(frozen=True)
class HeldMass:
    """sensor_kg: from the wrist sensor (None without one or when currents are the force source);
    current_kg, current_uncertainty_kg: from the motor currents; samples: ticks averaged; duration_s."""

    sensor_kg: float | None
    current_kg: float
    current_uncertainty_kg: float
    samples: int
    duration_s: float


def _still(snap: Snapshot | None) -> Snapshot:
    if snap is None or not snap.enabled:
        raise Refused("payload identify needs the arm enabled and holding still: enable it first")
    if float(np.max(np.abs(snap.arm.dq_rad_s))) > STILL_RAD_S:
        raise Refused(f"payload identify needs the arm holding still (a joint moves faster than {STILL_RAD_S} rad/s)")
    return snap


def watch_still(hub: Hub, duration_s: float = IDENTIFY_S) -> list[Snapshot]:
    """The snapshots of ``duration_s`` of control time while the arm holds still; ``Refused`` when it is not
    enabled, moves, or the loop does not tick."""
    first = _still(hub.latest() or hub.wait_tick(0, 2.0))
    snaps = [first]
    deadline = time.monotonic() + duration_s * 20 + 2.0
    while snaps[-1].t_s - first.t_s < duration_s:
        snap = hub.wait_tick(snaps[-1].tick, 0.5)
        if snap is None or snap.tick == snaps[-1].tick or time.monotonic() > deadline:
            raise Refused("payload identify: the control loop does not tick")
        snaps.append(_still(snap))
    return snaps


def held_mass(hub: Hub, snaps: list[Snapshot]) -> HeldMass:
    """Both estimates of the held mass from ``snaps`` (module doc)."""
    desc = hub.arm.description
    model = ArmModel.from_description(desc)
    q = np.mean([s.arm.q_rad for s in snaps], axis=0)
    current = np.mean([s.arm.current_a for s in snaps], axis=0)
    k = np.array([j.torque_per_amp_nm for j in desc.joints])
    offset = np.array([j.current_offset_a for j in desc.joints])
    band = np.array([j.static_friction_nm for j in desc.joints])
    configured = snaps[-1].step.payload_kg
    from_currents = mass_from_currents(
        model.payload_gravity_torque(q, 1.0), k * (current - offset), model.gravity_torque(q), band
    )
    sensor = None
    if hub.force_source == "sensor" and snaps[-1].arm.wrench is not None:
        force = np.mean([s.step.force_n for s in snaps], axis=0)
        sensor = measured_payload_kg(configured, force, desc.gravity_m_s2)
    return HeldMass(
        sensor, from_currents.mass_kg, from_currents.uncertainty_kg, len(snaps), snaps[-1].t_s - snaps[0].t_s
    )
