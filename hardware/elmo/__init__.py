"""Elmo CANopen drive backend: ``open_elmo_arm`` (a real or virtual bus) and ``open_can_sim``
(emulated drives backed by the simulated arm, the ``can-sim`` backend)."""

from hardware.elmo.cansim import open_can_sim
from hardware.elmo.connect import open_elmo_arm, other_master_heard
from hardware.elmo.driver import ElmoArm
from hardware.elmo.startup import DriveInfo

__all__ = ["DriveInfo", "ElmoArm", "open_can_sim", "open_elmo_arm", "other_master_heard"]
