"""The simulated WorkPartner / SimPartner arm: pinocchio dynamics behind ``hardware.Arm``.

``SimArm`` (``hardware.sim.arm``) is the arm; ``hardware.world`` holds the world values it takes.
"""

from hardware.sim.arm import SimArm

__all__ = ["SimArm"]
