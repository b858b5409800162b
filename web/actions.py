"""The actions behind the panel (``web.panel.Actions``): each names the client and is checked against its lease.

Every action re-checks here that the client holds the control lock through this page, and the port checks
token and lease again, so a forged callback from a viewer changes nothing. A refusal is shown to that browser
(``Feedback.refuse``); a command the port accepted is watched until the loop answers (``Feedback.expect``).
A number out of its bounds is refused here with the bounds the API's 422 names, and nothing is sent.
STOP is the exception: on every page, and without a lease the port decides with the token the browser typed
(taking control is not needed to stop the arm). Hand guiding and the simulated world: ``web.hand``; the
fixtures: ``web.fixtures_editor``.
"""

from __future__ import annotations

import contextlib
import re
import time

from controller.collision_values import CollisionSetting
from controller.commands import ArmCommand, Command, SensorRebias
from controller.modes import preset_gains
from controller.types import AXES, ControlRequest, Gains, ModeCommand
from hardware.world import HandSpring
from web.feedback import Feedback, notify
from web.fixture_edits import FixtureEdits
from web.hand import HandGuide
from web.port import ConsolePort, LeaseRefused, RequestRefused
from web.session import Session, Sessions
from web.world_shown import WorldShown

#: A gains change builds on what this client sent last if that is younger than this [s].
PENDING_GAINS_S = 0.3
#: An operator's name: what the page accepts (it is shown to everyone and written to /events).
NAME_RE = re.compile(r"[A-Za-z0-9 _.\-]{1,64}")
UNCHANGED = "; nothing was changed"


class PanelActions:
    """The panel's actions over ``port``. ``api_url``: the REST API's base URL for recording links, if known."""

    def __init__(
        self, port: ConsolePort, sessions: Sessions, feedback: Feedback, world: WorldShown, api_url: str | None
    ) -> None:
        self.port = port
        self.sessions = sessions
        self.feedback = feedback
        self.api_url = api_url
        self.hand = HandGuide(port, sessions, feedback, world, self.send)
        self.fixtures = FixtureEdits(port, sessions, feedback)
        self.world, self.hand_drag = self.hand.world, self.hand.hand_drag
        self.add_plane, self.remove_plane = self.fixtures.add_plane, self.fixtures.remove_plane
        self.set_box = self.fixtures.set_box

    def _refuse(self, client_id: int, s: Session | None, reason: str) -> None:
        self.feedback.refuse(client_id, s, reason)

    # --- the control lock -------------------------------------------------------------------------
    def take_control(self, client_id: int, token: str, name: str = "") -> None:
        """Take the lock under the typed ``name`` (empty: the session's own ``browser-<n>``)."""
        s = self.sessions.get(client_id)
        if s is None:
            return
        name = name.strip()
        if name and not NAME_RE.fullmatch(name):
            self._refuse(client_id, s, "Take control: a name is 1-64 of A-Z a-z 0-9 space _ . -")
            return
        owner = name or s.owner
        try:
            lease = self.port.acquire(token or None, owner)
        except RequestRefused as e:
            self._refuse(client_id, s, f"Take control: {e}")
            return
        s.token, s.lease, s.owner = token or None, lease, owner
        s.panel.clear_token()
        s.panel.set_owned(True)
        if self.port.simulated:
            self.hand.add_gizmo(s)
        notify(s, "In control", f"as {owner}: inputs enabled. Release control when done.", color="green")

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
            self._refuse(client_id, self.sessions.get(client_id), f"Mode: {e}{UNCHANGED}")
            return
        self.send(client_id, ControlRequest(mode=cmd), "Mode")

    def _base_gains(self, s: Session | None) -> Gains | None:
        if s is not None and s.pending_gains is not None and time.monotonic() - s.pending_gains[0] < PENDING_GAINS_S:
            return s.pending_gains[1]
        snap = self.port.latest()
        return None if snap is None else snap.step.gains

    def set_gains(self, client_id: int, name: str, value: tuple[float, float, float], what: str = "Gains") -> None:
        s = self.sessions.get(client_id)
        base = self._base_gains(s)
        if base is None:
            self._refuse(client_id, s, f"{what}: no snapshot from the loop yet")
            return
        try:
            gains = base.with_changes(**{name: value})
        except ValueError as e:
            self._refuse(client_id, s, f"{what}: {e}{UNCHANGED}")
            return
        if self.send(client_id, ControlRequest(gains=gains), what) and s is not None:
            s.pending_gains = (time.monotonic(), gains)

    def set_stiffness(self, client_id: int, axis: int, k_n_per_m: float) -> None:
        if not 0 <= axis < len(AXES):
            raise ValueError(f"axis must be 0..2, got {axis!r}")
        base = self._base_gains(self.sessions.get(client_id))
        if base is None:
            self._refuse(client_id, self.sessions.get(client_id), "Stiffness: no snapshot from the loop yet")
            return
        k: list[float] = [float(v) for v in base.stiffness_n_per_m]
        k[axis] = k_n_per_m
        self.set_gains(client_id, "stiffness_n_per_m", (k[0], k[1], k[2]), f"K{AXES[axis]}")

    def restore_gains(self, client_id: int) -> None:
        """The gains of the mode in force (what a mode change loads), after edits."""
        snap = self.port.latest()
        if snap is None:
            self._refuse(client_id, self.sessions.get(client_id), "Restore gains: no snapshot from the loop yet")
            return
        self.send(client_id, ControlRequest(gains=preset_gains(snap.step.mode)), "Restore gains")

    def set_collision(self, client_id: int, enabled: bool, reaction: str, sensitivity: float) -> None:
        """Whole-arm contact detection's setting (``PUT /api/collision``'s command)."""
        try:
            cmd = CollisionSetting(enabled, reaction, sensitivity)  # type: ignore[arg-type]
        except ValueError as e:
            self._refuse(client_id, self.sessions.get(client_id), f"Contact detection: {e}{UNCHANGED}")
            return
        self.send(client_id, cmd, "Contact detection")

    def arm_action(self, client_id: int, action: str) -> None:
        s = self.sessions.get(client_id)
        if action == "stop" and (s is None or s.lease is None):
            self._stop_without_lease(client_id, s)
            return
        self.send(client_id, ArmCommand(action), "Reset faults" if action == "reset" else action.capitalize())  # type: ignore[arg-type]

    def _stop_without_lease(self, client_id: int, s: Session | None) -> None:
        """STOP from a page that does not hold control: the token typed in it arms STOP."""
        token = s.panel.token.value if s is not None else None
        if not token:
            self._refuse(client_id, s, "STOP: type the operator token to arm STOP (taking control is not needed)")
            return
        try:
            fut = self.port.send(token, None, ArmCommand("stop"))
        except RequestRefused as e:
            self._refuse(client_id, s, f"STOP: {e}: type the operator token to arm STOP")
            return
        self.feedback.expect(client_id, "STOP", fut)

    def rebias(self, client_id: int) -> None:
        """Re-tare the wrist sensor at the present pose (``POST /api/ft/rebias``'s command)."""
        snap = self.port.latest()
        if snap is None or snap.arm.wrench is None:
            self._refuse(client_id, self.sessions.get(client_id), "Re-bias: no wrist force/torque sensor on this arm")
            return
        self.send(client_id, SensorRebias(), "Re-bias")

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
                s.panel.rec_info.content = f"Recording `{s.recording_id}` ... (REC in the status strip)"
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
