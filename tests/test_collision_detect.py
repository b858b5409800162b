"""Whole-arm contact detection on the simulated arm (issue 23): a push on a link while follow moves the hand is a
``collision`` fault naming the link, within the README's latencies; the reflexes; the switches and thresholds.

Every run is the served loop (``collision_rig.Rig``: default settings, 1 kHz, sim time). The hand is led by a
spring toward a point 6 cm to the side (a person dragging it) so that follow moves it when the link is pushed."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from collision_rig import Rig, collision_fault, push_link

from controller.collision_values import CollisionSetting
from controller.commands import ArmCommand
from hardware.world import ExternalForce, Obstacle

#: The forearm (link3: from the elbow, its frame's origin, 0.3 m along its x to the wrist): 0.2 m out, pushed down.
FOREARM = ("link3", (0.2, 0.0, 0.0), (0.0, 0.0, -40.0))
#: The upper arm (link2) 2 cm short of the elbow, pushed at right angles to it in the arm's plane (home pose: the
#: upper arm 0.5 rad below horizontal).
UPPER_ARM = ("link2", (0.28, 0.0, 0.0), (-19.18, 0.0, -35.10))
#: The wrist's link (link5) 0.1 m out along its x: from currents this loads the wrist joints no hand force can.
WRIST = ("link5", (0.1, 0.0, 0.0), (0.0, 40.0, 0.0))


@pytest.fixture
def sensor() -> Iterator[Rig]:
    rig = Rig("sensor")
    yield rig
    rig.close()


@pytest.fixture
def current() -> Iterator[Rig]:
    rig = Rig("current")
    yield rig
    rig.close()


def detect(rig: Rig, contact: tuple[str, tuple[float, float, float], tuple[float, float, float]]) -> tuple[float, str]:
    """Follow moving the hand, then the push on a link: (seconds from its start to the stopped arm, fault message)."""
    rig.enable_follow()
    rig.move_hand((0.0, 0.06, 0.0))
    rig.run(0.3)
    moving = np.linalg.norm(rig.snap.arm.dq_rad_s)
    assert moving > 0.02, f"follow should be moving the hand (|dq| {moving:.3f} rad/s)"
    start = push_link(rig, *contact)
    snap = rig.run(0.2, until=lambda s: collision_fault(s) is not None)
    message = collision_fault(snap)
    assert message is not None, f"no collision within 0.2 s; residual {snap.step.collision}"
    assert snap.stopped and not snap.enabled  # the loop stopped the arm on the fault
    return snap.t_s - start, message


@pytest.mark.parametrize(
    "contact", [FOREARM, ("link3", (0.25, 0.0, 0.0), (28.3, 0.0, -28.3))], ids=["down", "forward-down"]
)
def test_a_forearm_push_while_following_stops_the_arm_within_20_ms_with_the_sensor(sensor: Rig, contact) -> None:
    latency, message = detect(sensor, contact)
    print(f"forearm {contact}: stopped {latency * 1e3:.0f} ms after contact: {message}")
    assert latency <= 0.020
    assert "collision on link3" in message and "N m" in message
    assert sensor.snap.step.collision is not None and sensor.snap.step.collision.link == "link3"


def test_an_upper_arm_push_near_the_elbow_stops_the_arm_within_50_ms_with_the_sensor(sensor: Rig) -> None:
    latency, message = detect(sensor, UPPER_ARM)
    print(f"upper arm: stopped {latency * 1e3:.0f} ms after contact: {message}")
    assert latency <= 0.050
    assert "collision on link2" in message and "shoulder_pitch" in message


def test_a_wrist_push_is_detected_from_currents_within_50_ms(current: Rig) -> None:
    latency, message = detect(current, WRIST)
    print(f"wrist from currents: stopped {latency * 1e3:.0f} ms after contact: {message}")
    assert latency <= 0.050
    assert "collision on link" in message and ("wrist_roll" in message or "wrist_pitch" in message)


def test_from_currents_a_forearm_push_reads_as_a_hand_force_and_is_not_a_collision(current: Rig) -> None:
    """The WorkPartner's hand is the wrist centre: every torque on joints 1-3 is some hand force's (README)."""
    current.enable_follow()
    push_link(current, *FOREARM)
    snap = current.run(0.3)
    assert collision_fault(snap) is None
    col = snap.step.collision
    assert col is not None and col.armed
    assert max(abs(r) / t for r, t in zip(col.residual_nm, col.threshold_nm, strict=True)) < 0.5
    assert 10.0 < np.linalg.norm(snap.step.force_n) < 40.0  # the push's apparent hand force (0.5 x 40 N here)


def test_with_detection_off_the_same_push_stops_nothing(sensor: Rig) -> None:
    sensor.send(CollisionSetting(enabled=False))
    sensor.enable_follow()
    push_link(sensor, *FOREARM)
    snap = sensor.run(0.2)
    assert collision_fault(snap) is None and snap.enabled
    assert snap.step.collision is not None and not snap.step.collision.armed and not snap.step.collision.enabled


def test_thresholds_from_the_settings_replace_the_friction_bands() -> None:
    rig = Rig("sensor", collision_threshold_nm=(40.0, 40.0, 40.0, 40.0, 40.0))
    try:
        rig.enable_follow()
        assert rig.snap.step.collision is not None and rig.snap.step.collision.threshold_nm == (40.0,) * 5
        push_link(rig, *FOREARM)
        assert collision_fault(rig.run(0.2)) is None
    finally:
        rig.close()


def test_a_lower_sensitivity_misses_the_push_a_higher_one_catches(sensor: Rig) -> None:
    sensor.send(CollisionSetting(sensitivity=0.5))
    sensor.enable_follow()
    assert sensor.snap.step.collision is not None and sensor.snap.step.collision.margin == pytest.approx(7.0)
    push_link(sensor, *FOREARM)
    assert collision_fault(sensor.run(0.2)) is None
    sensor.send(CollisionSetting(sensitivity=1.0))
    assert collision_fault(sensor.run(0.1, until=lambda s: collision_fault(s) is not None)) is not None


def test_a_hand_force_over_the_hand_threshold_is_a_collision_at_the_hand(sensor: Rig) -> None:
    sensor.enable_follow()
    sensor.send(ExternalForce((0.0, 0.0, -120.0), start_s=sensor.now_s()))
    snap = sensor.run(0.1, until=lambda s: collision_fault(s) is not None)
    message = collision_fault(snap)
    assert message is not None and "collision at the hand" in message and "hand threshold 100 N" in message
    assert not any(f.code == "force_limit" for f in snap.faults)  # 120 N is under the 150 N force limit


def test_reset_clears_the_link_and_a_contact_still_there_stops_the_arm_again(sensor: Rig) -> None:
    sensor.enable_follow()
    push_link(sensor, *FOREARM)
    sensor.run(0.1, until=lambda s: collision_fault(s) is not None)
    sensor.send(ArmCommand("reset"))
    assert sensor.snap.step.collision is not None and sensor.snap.step.collision.link is None
    assert not sensor.snap.faults
    sensor.send(ArmCommand("enable"))
    snap = sensor.run(1.0, until=lambda s: collision_fault(s) is not None)
    assert collision_fault(snap) is not None  # the push is still on: nothing re-enables into it


def test_retract_backs_the_forearm_out_of_the_obstacle_and_holds(sensor: Rig) -> None:
    """The hand is led down; the forearm runs into a sphere under it; retract backs the set-point off 10 mm along
    the residual, the forearm leaves the sphere, then the fault latches and the arm holds."""
    sensor.send(CollisionSetting(reaction="retract"))
    sensor.enable_follow()
    # a stiff sphere (a fixture's edge) 2 mm under the forearm's middle (the link's capsule: 3.5 cm radius)
    mid, down = _forearm_point(sensor, 0.15)
    centre = mid + down * (0.035 + 0.05 + 0.002)
    sensor.send(Obstacle(True, "sphere", tuple(centre.tolist()), 0.05, stiffness_n_per_m=2e4))  # type: ignore[arg-type]
    assert not sensor.arm.link_contacts() and not collision_fault(sensor.run(0.1))
    sensor.move_hand((0.0, 0.0, -0.03))
    snap = sensor.run(2.0, until=lambda s: s.step.collision is not None and s.step.collision.retracting)
    assert snap.step.collision is not None and snap.step.collision.retracting, "the forearm never met the sphere"
    touched = {c.link for c in sensor.arm.link_contacts()}
    assert "link3" in touched
    start_m = np.asarray(snap.step.setpoint_m)
    snap = sensor.run(1.5, until=lambda s: collision_fault(s) is not None)
    message = collision_fault(snap)
    assert message is not None and "retracted 10.0 mm" in message and "link3" in message
    moved = np.linalg.norm(np.asarray(snap.step.setpoint_m) - start_m)
    assert 0.009 <= moved <= 0.0105
    assert snap.stopped
    sensor.run(0.3)
    assert not [c for c in sensor.arm.link_contacts() if c.link == "link3"], "the forearm is still in the sphere"


def _forearm_point(rig: Rig, along_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The point ``along_m`` out from the elbow on the forearm's axis [m] and the unit normal to the forearm that
    points down in the arm's plane, base axes, at the present pose."""
    import pinocchio as pin

    from hardware.model import build_pinocchio_arm

    arm = build_pinocchio_arm(rig.arm.description)
    data = arm.model.createData()
    pin.forwardKinematics(arm.model, data, np.asarray(rig.snap.arm.q_rad))
    elbow = data.oMi[3]
    axis, z = elbow.rotation[:, 0], elbow.rotation[:, 2]  # the forearm's axis, the elbow joint's axis
    down = np.cross(z, axis)
    down = down if down[2] < 0.0 else -down
    return np.asarray(elbow.act(np.array([along_m, 0.0, 0.0]))), down / np.linalg.norm(down)


def test_without_the_cross_check_the_sensor_still_has_the_observer_it_needs() -> None:
    """The detector runs the current observer itself when the cross-check (which runs it too) is off."""
    rig = Rig("sensor", cross_check=False)
    try:
        latency, message = detect(rig, FOREARM)
        assert latency <= 0.020 and "collision on link3" in message
        assert rig.snap.step.force_current_n is None  # no cross-check: its fields stay empty
    finally:
        rig.close()
