"""The actions behind the panel (``web.panel.Actions``): each names the client and is checked against its lease.

Every action re-checks here that the client holds the control lock through this page, and the port checks
token and lease again, so a forged callback from a viewer changes nothing. A refusal is shown to that browser
(``Feedback.refuse``); a command the port accepted is watched until the loop answers (``Feedback.expect``).
STOP is the exception: on every page, and without a lease the port decides (it may accept it with the token).
On a simulated backend the holder gets a gizmo at the hand: dragging it pulls the hand through a spring.
"""

from __future__ import annotations

import contextlib
import time

import numpy as np
import viser

from controller.commands import ArmCommand, Command
from controller.kinematics import ArmModel
from controller.modes import PRESETS
from controller.types import AXES, ControlRequest, Gains, ModeCommand
from hardware.world import HandSpring, Payload, Wall
from web.feedback import Feedback, notify
from web.panel import WorldValue
from web.port import ConsolePort, LeaseRefused, RequestRefused
from web.session import Session, Sessions
from web.world_shown import WorldShown

#: A gains change builds on what this client sent last if that is younger than this [s].
PENDING_GAINS_S = 0.3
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


class PanelActions:
    """The panel's actions over ``port``. ``api_url``: the REST API's base URL for recording links, if known."""

    def __init__(
        self, port: ConsolePort, sessions: Sessions, feedback: Feedback, world: WorldShown, api_url: str | None
    ) -> None:
        self.port = port
        self.sessions = sessions
        self.feedback = feedback
        self.world_shown = world
        self.api_url = api_url
        self.presets: dict[str, Gains] = {str(k): v for k, v in PRESETS.items()}
        self._kin = ArmModel(port.arm.pin_arm)  # this thread's own pin.Data (the gizmo's start position)

    def _refuse(self, client_id: int, s: Session | None, reason: str) -> None:
        self.feedback.refuse(client_id, s, reason)

    # --- the control lock -------------------------------------------------------------------------
    def take_control(self, client_id: int, token: str) -> None:
        s = self.sessions.get(client_id)
        if s is None:
            return
        try:
            lease = self.port.acquire(token or None, s.owner)
        except RequestRefused as e:
            self._refuse(client_id, s, f"Take control: {e}")
            return
        s.token, s.lease = token or None, lease
        s.panel.clear_token()
        s.panel.set_owned(True)
        if self.port.simulated:
            self._add_gizmo(s)
        notify(s, "In control", "Inputs enabled. Release control when done.", color="green")

    def release_control(self, client_id: int) -> None:
        s = self.sessions.get(client_id)
        if s is None or s.lease is None:
            self._refuse(client_id, s, "You do not hold the control lock")
            return
        self.release(s)
        s.lose_control()

    def release(self, s: Session) -> None:
        """Give back the lease of ``s`` (and let go of the hand) if it holds one; refusals are ignored."""
        lease, s.lease = s.lease, None
        if lease is None:
            return
        if s.drag_target_m is not None:
            s.drag_target_m = None
            with contextlib.suppress(RequestRefused):
                self.port.send(s.token, lease, HandSpring(None))
        with contextlib.suppress(RequestRefused):
            self.port.release(s.token, lease)

    # --- commands ---------------------------------------------------------------------------------
    def send(self, client_id: int, command: Command, what: str) -> bool:
        """Send ``command`` for ``client_id`` with its lease; refuse (and notify) without one."""
        s = self.sessions.get(client_id)
        if s is None or s.lease is None:
            self._refuse(client_id, s, f"{what}: take control first")
            return False
        try:
            fut = self.port.send(s.token, s.lease, command)
        except LeaseRefused as e:
            s.lose_control()
            self._refuse(client_id, s, f"{what}: {e}")
            return False
        except RequestRefused as e:
            self._refuse(client_id, s, f"{what}: {e}")
            return False
        self.feedback.expect(client_id, what, fut)
        return True

    def set_mode(self, client_id: int, mode: str, axis: str, target_force_n: float) -> None:
        try:
            cmd = ModeCommand(mode, axis, target_force_n)  # type: ignore[arg-type]
        except ValueError as e:
            self._refuse(client_id, self.sessions.get(client_id), str(e))
            return
        self.send(client_id, ControlRequest(mode=cmd), "Mode")

    def _base_gains(self, s: Session | None) -> Gains | None:
        if s is not None and s.pending_gains is not None and time.monotonic() - s.pending_gains[0] < PENDING_GAINS_S:
            return s.pending_gains[1]
        snap = self.port.latest()
        return None if snap is None else snap.step.gains

    def set_gains(self, client_id: int, name: str, value: tuple[float, float, float]) -> None:
        s = self.sessions.get(client_id)
        base = self._base_gains(s)
        if base is None:
            self._refuse(client_id, s, "Gains: no snapshot from the loop yet")
            return
        try:
            gains = base.with_changes(**{name: value})
        except ValueError as e:
            self._refuse(client_id, s, str(e))
            return
        if self.send(client_id, ControlRequest(gains=gains), "Gains") and s is not None:
            s.pending_gains = (time.monotonic(), gains)

    def set_stiffness(self, client_id: int, axis: int, k_n_per_m: float) -> None:
        base = self._base_gains(self.sessions.get(client_id))
        if base is None:
            self._refuse(client_id, self.sessions.get(client_id), "Stiffness: no snapshot from the loop yet")
            return
        k = [float(v) for v in base.stiffness_n_per_m]
        if not 0 <= axis < len(AXES):
            raise ValueError(f"axis must be 0..2, got {axis!r}")
        k[axis] = k_n_per_m
        self.set_gains(client_id, "stiffness_n_per_m", (k[0], k[1], k[2]))

    def apply_preset(self, client_id: int, mode: str) -> None:
        gains = self.presets.get(mode)
        if gains is None:
            self._refuse(client_id, self.sessions.get(client_id), f"No preset {mode!r}")
            return
        self.send(client_id, ControlRequest(gains=gains), "Preset")

    def arm_action(self, client_id: int, action: str) -> None:
        s = self.sessions.get(client_id)
        if action == "stop" and (s is None or s.lease is None):
            # STOP is on every page: without a lease the port decides (it may accept a stop with the token).
            token = s.panel.token.value if s is not None else None
            try:
                fut = self.port.send(token or None, None, ArmCommand("stop"))
                self.feedback.expect(client_id, "STOP", fut)
            except RequestRefused as e:
                self._refuse(client_id, s, f"STOP: {e}. Take control, or use the REST API / hardware stop.")
            return
        self.send(client_id, ArmCommand(action), action.capitalize())  # type: ignore[arg-type]

    # --- recording ----------------------------------------------------------------------------------
    def recording(self, client_id: int, start: bool) -> None:
        """Start/stop an MCAP recording through the port (lease checked there); on stop the file is sent
        to this browser."""
        s = self.sessions.get(client_id)
        if s is None or s.lease is None:
            self._refuse(client_id, s, "Recording: take control first")
            return
        if start and s.recording_id is not None:
            self._refuse(client_id, s, f"Recording {s.recording_id} is already running")
            return
        if not start and s.recording_id is None:
            self._refuse(client_id, s, "No recording running from this page")
            return
        try:
            if start:
                s.recording_id = self.port.start_recording(s.token, s.lease, "console")
                s.panel.rec_info.content = f"Recording `{s.recording_id}` ..."
                return
            rec_id = s.recording_id
            assert rec_id is not None
            path = self.port.stop_recording(s.token, s.lease, rec_id)
        except RequestRefused as e:
            self._refuse(client_id, s, f"Recording: {e}")
            return
        s.recording_id = None
        url = f"{self.api_url or ''}/api/recordings/{rec_id}.mcap"
        s.panel.rec_info.content = f"Stopped `{rec_id}`; download: [{rec_id}.mcap]({url})"
        if path is not None:
            s.client.send_file_download(f"{rec_id}.mcap", path.read_bytes(), save_immediately=True)

    # --- the simulated world and hand guiding -----------------------------------------------------
    def world(self, client_id: int, what: str, value: WorldValue) -> None:
        if not self.port.simulated:
            self._refuse(client_id, self.sessions.get(client_id), "Simulated world only")
            return
        try:
            cmd = world_command(what, value)
        except (ValueError, TypeError) as e:
            self._refuse(client_id, self.sessions.get(client_id), str(e))
            return
        if self.send(client_id, cmd, what.capitalize()):
            self.world_shown.sent(cmd)

    def _add_gizmo(self, s: Session) -> None:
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
            self._refuse(client_id, s, "Hand guiding needs the simulated arm")
            return False
        k = float(s.panel.spring_k.value) if s is not None and s.panel.has_world else DEFAULT_SPRING_N_PER_M
        try:
            cmd = HandSpring(target_m, stiffness_n_per_m=k)
        except ValueError as e:
            self._refuse(client_id, s, str(e))
            return False
        ok = self.send(client_id, cmd, "Hand guiding")
        if ok and s is not None:
            s.drag_target_m = None if target_m is None else np.asarray(target_m, dtype=float)
        return ok
