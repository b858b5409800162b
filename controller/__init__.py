"""The control core: kinematics, IK, admittance law, modes, force estimation and the ``Controller`` tick.

Pure computation (numpy + pinocchio): no threads, sockets, clocks or CAN.
"""

from controller.config import ControllerConfig
from controller.controller import Controller

__all__ = ["Controller", "ControllerConfig"]
