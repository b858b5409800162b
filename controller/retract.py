"""The ``retract`` reflex's state (issue 23): after a contact, the hand's set-point backs off along the residual's
direction by ``RETRACT_DISTANCE_M`` at ``RETRACT_SPEED_M_S``, then the controller latches the ``collision`` fault
(``controller.controller``). Nothing here moves the arm: the controller takes each step's distance and sends the
set-point through the same workspace guard, IK and joint speed limit as the admittance's."""

from __future__ import annotations

from controller.collision_values import RETRACT_DISTANCE_M, RETRACT_SPEED_M_S


class Retract:
    """One retraction: direction (3,) unit vector [base axes], the fault's message, the contact's time [s]."""

    def __init__(self, direction: list[float], message: str, t_s: float) -> None:
        self.direction = direction
        self.message = message
        self.t_s = t_s
        self.moved_m = 0.0

    def next_m(self, dt_s: float) -> float:
        """How far the set-point may move this tick [m] (0 when the retraction is complete)."""
        return min(RETRACT_SPEED_M_S * dt_s, RETRACT_DISTANCE_M - self.moved_m)

    def done_message(self) -> str:
        """The fault's message once the retraction has ended, with how far it went."""
        return f"{self.message}; retracted {self.moved_m * 1e3:.1f} mm, holding"
