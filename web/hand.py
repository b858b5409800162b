"""Hand guiding and the simulated world from the page: the gizmo at the hand and the Sim world tab's values.

On a simulated backend the holder gets a gizmo at the hand: dragging it pulls the hand through a spring (the
Sim world tab's stiffness). The tab's payload and wall become world commands. Every command goes out with the
browser's lease (``send``: ``web.actions.PanelActions.send``); a bad value is refused with its message.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import viser

from controller.commands import Command
from controller.kinematics import ArmModel
from hardware.world import HandSpring, Payload, Wall
from web.feedback import Feedback
from web.panel import WorldValue
from web.port import ConsolePort
from web.session import Session, Sessions
from web.world_shown import WorldShown

#: The hand spring's stiffness when the panel has no spring input [N/m].
DEFAULT_SPRING_N_PER_M = HandSpring().stiffness_n_per_m


def world_command(what: str, value: WorldValue) -> Payload | Wall:
    """The world command of a Sim world input; ValueError / TypeError for a bad value."""
    if what == "payload":
        if isinstance(value, tuple):
            raise TypeError(f"payload: a mass [kg], got {value!r}")
        return Payload(float(value))
    if not isinstance(value, tuple):
        raise TypeError(f"wall: (enabled, x [m]), got {value!r}")
    return Wall(enabled=bool(value[0]), point_m=(float(value[1]), 0.0, 0.0), normal=(1.0, 0.0, 0.0))


class HandGuide:
    """The world commands and the gizmo of the page's browsers."""

    def __init__(
        self,
        port: ConsolePort,
        sessions: Sessions,
        feedback: Feedback,
        world: WorldShown,
        send: Callable[[int, Command, str], bool],
    ) -> None:
        self.port = port
        self.sessions = sessions
        self.feedback = feedback
        self.world_shown = world
        self.send = send
        self._kin = ArmModel(port.arm.pin_arm)  # this thread's own pin.Data (the gizmo's start position)

    def world(self, client_id: int, what: str, value: WorldValue) -> None:
        if not self.port.simulated:
            self.feedback.refuse(client_id, self.sessions.get(client_id), "Simulated world only")
            return
        try:
            cmd = world_command(what, value)
        except (ValueError, TypeError) as e:
            self.feedback.refuse(client_id, self.sessions.get(client_id), f"{what.capitalize()}: {e}")
            return
        if self.send(client_id, cmd, what.capitalize()):
            self.world_shown.sent(cmd)

    def add_gizmo(self, s: Session) -> None:
        snap = self.port.latest()
        pos = self._kin.position(np.asarray(snap.arm.q_rad)) if snap is not None else np.zeros(3)
        gizmo = s.client.scene.add_transform_controls(
            "/hand_gizmo", scale=0.25, disable_rotations=True, depth_test=False, position=pos
        )

        def on_drag(event: viser.TransformControlsEvent) -> None:
            if event.client_id is None:
                return
            if event.phase == "end":
                self.hand_drag(event.client_id, None)
            else:
                p = event.target.position
                self.hand_drag(event.client_id, (float(p[0]), float(p[1]), float(p[2])))

        gizmo.on_update(on_drag)
        s.gizmo = gizmo

    def hand_drag(self, client_id: int, target_m: tuple[float, float, float] | None) -> bool:
        """The gizmo's path: pull the hand toward ``target_m`` [m] with the panel's spring, None = let go."""
        s = self.sessions.get(client_id)
        if not self.port.simulated:
            self.feedback.refuse(client_id, s, "Hand guiding needs the simulated arm")
            return False
        k = float(s.panel.spring_k.value) if s is not None and s.panel.has_world else DEFAULT_SPRING_N_PER_M
        try:
            cmd = HandSpring(target_m, stiffness_n_per_m=k)
        except ValueError as e:
            self.feedback.refuse(client_id, s, f"Hand spring: {e}")
            return False
        ok = self.send(client_id, cmd, "Hand guiding")
        if ok and s is not None:
            s.drag_target_m = None if target_m is None else np.asarray(target_m, dtype=float)
        return ok
