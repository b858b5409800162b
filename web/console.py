"""The viser operator page: 3D arm, live plots, controls, hand guiding, behind one control lock.

``ConsolePage(port)`` runs a ``viser.ViserServer`` on its own port beside the REST API. Everything it
does goes through the ``ConsolePort`` (web/port.py), exactly like a REST client: it reads snapshots
with ``latest()`` and sends commands with the lease of the browser that asked.

Threads: viser's own thread and loop; viser's callback pool (user actions); one update thread of
this page (``scene_hz``) that reads ``latest()``, moves the scene in one ``server.atomic()`` block,
and mirrors the loop's state into every client's panel. No lock of this page is held while a GUI
value is assigned or the port is called.

Control lock: every client sees everything; inputs are enabled only for the client that took
control with the operator token. Every action re-checks that client's lease here and the port checks
token and lease again, so a forged callback from a viewer changes nothing. When the holder's
browser disconnects, its lease is released (the server then holds the arm).

The page uses nothing beyond its port: ``renew`` keeps a connected holder's lease alive (the hub expires
idle leases); ``start_recording`` / ``stop_recording`` record and send the file to the browser; ``world()``
shows walls and payloads set through REST; ``force_limit_n`` scales the arrow. ``send`` returns the loop's
future: the update thread watches it and shows a refusal (e.g. enable while faulted) to the browser that
sent the command, as a notification and in the fault log.
"""

from __future__ import annotations

import contextlib
import threading
import time
import warnings
from collections import deque
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser

from controller.types import AXES, ArmCommand, Command, ControlRequest, Gains, ModeCommand, Snapshot
from hardware.base import Fault
from hardware.world import HandSpring, Payload, Wall
from web.fixtures_panel import FixturesView
from web.panel import PLOT_WINDOW_S, ClientPanel, PanelInfo
from web.port import ConsolePort, LeaseRefused, RequestRefused
from web.scene import ArmScene
from web.status import arm_state_word, fault_markdown, scene_key, status_markdown
from web.teach_panel import TeachPanel
from web.teach_port import TeachPort

__all__ = ["ConsolePage", "PageStats", "arm_state_word", "fault_markdown", "scene_key", "status_markdown"]

#: A gains change builds on what this client sent last if that is younger than this [s].
PENDING_GAINS_S = 0.3
FAULT_LOG_LEN = 50
#: A command the loop has not answered within this long is reported as unanswered [s].
ANSWER_TIMEOUT_S = 5.0
MAX_REFUSED_KEPT = 500
#: Plot samples per second of loop time (each plot update resends the whole 10 s window to every client).
PLOT_SAMPLE_HZ = 25.0
#: The current-based force where there is none (no cross-check): NaN, a gap in the plot.
_NO_FORCE = np.full(3, np.nan)
#: The panels mirror the loop's mode and gains at least this often [Hz] (REST -> page within 100 ms).
MIRROR_HZ = 50.0
#: Status strip, fault log, lock owner and lease renewal [s].
STATUS_PERIOD_S = 0.2


def _presets() -> dict[str, Gains]:
    try:
        from controller.modes import PRESETS
    except ImportError:  # the controller engineer's module is not there yet
        return {}
    return {str(k): v for k, v in PRESETS.items()}


@dataclass
class _Session:
    """One connected browser. token/lease: set while it holds the control lock."""

    client: viser.ClientHandle
    panel: ClientPanel
    owner: str
    token: str | None = None
    lease: str | None = None
    gizmo: Any = None
    drag_target_m: np.ndarray | None = None
    pending_gains: tuple[float, Gains] | None = None
    recording_id: str | None = None


@dataclass
class PageStats:
    """Counters of the update thread (for tests and the bench): frames pushed, refused actions."""

    #: Passes of the update thread that showed a snapshot (a scene frame or a mirror of the inputs).
    updates: int = 0
    scene_frames: int = 0
    plot_frames: int = 0
    #: CPU time the update thread spent on frames and mirroring [s] (thread time, not wall time).
    busy_s: float = 0.0
    refused: list[tuple[int, str]] = field(default_factory=list)


class ConsolePage:
    """The operator page. ``start()`` serves it; ``stop()`` (idempotent) joins its threads."""

    def __init__(
        self,
        port: ConsolePort,
        *,
        host: str = "127.0.0.1",
        port_num: int = 8080,
        scene_hz: float = 40.0,
        plot_every: int = 2,
        api_url: str | None = None,
        teach: TeachPort | None = None,
    ) -> None:
        if not 1.0 <= scene_hz <= 120.0:
            raise ValueError(f"scene_hz must be within 1..120 Hz, got {scene_hz!r}")
        if plot_every < 1:
            raise ValueError(f"plot_every must be >= 1, got {plot_every!r}")
        self.port = port
        self.host = host
        self.port_num = port_num
        self.scene_hz = scene_hz
        self.plot_every = plot_every
        self.api_url = api_url
        self.force_limit_n = port.force_limit_n
        self.presets = _presets()
        self.stats = PageStats()
        self._sessions: dict[int, _Session] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._server: viser.ViserServer | None = None
        self._scene: ArmScene | None = None
        self._wall: Wall | None = None
        self._payload: Payload | None = None
        self._world_dirty = True
        self._history: deque[tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = deque(
            maxlen=int(PLOT_WINDOW_S * PLOT_SAMPLE_HZ * 1.2) + 2
        )
        self._fault_log: deque[Fault] = deque(maxlen=FAULT_LOG_LEN)
        self._seen_faults: set[tuple[str, float]] = set()
        self._owner_text = ""
        self._next_status_t = 0.0
        self._last_scene_key: bytes = b""
        #: Commands sent and not yet answered by the loop: (client id, what, future, sent at [s, monotonic]).
        self._pending: deque[tuple[int, str, Future[None], float]] = deque()
        self.teach = None if teach is None else TeachPanel(teach, self.lease_of)  # web/teach_panel.py

    # --- lifecycle --------------------------------------------------------------------------------
    @property
    def viser_port(self) -> int:
        """The port the page is served on (the bound one when ``port_num`` was 0)."""
        if self._server is None:
            raise RuntimeError("ConsolePage not started")
        return int(self._server.get_port())

    @property
    def server(self) -> viser.ViserServer:
        if self._server is None:
            raise RuntimeError("ConsolePage not started")
        return self._server

    def start(self) -> None:
        if self._server is not None:
            return
        # A frame may still write to a browser that just left (before on_client_disconnect ran): harmless.
        warnings.filterwarnings("ignore", message="Queued a GuiUpdateMessage on a closed connection")
        server = viser.ViserServer(host=self.host, port=self.port_num, label="WorkPartner console", verbose=False)
        self._server = server
        server.gui.configure_theme(control_width="large", show_share_button=False)
        self._scene = ArmScene(server, self.port.arm, self.force_limit_n)
        self._fixtures = FixturesView(server.scene)
        reach = self.port.arm.description.max_reach_m or 1.0
        # From the front-left, the arm left of centre (the control panel covers the right of the view).
        server.initial_camera.position = (0.9 * reach, -1.7 * reach, 0.9 * reach)
        server.initial_camera.look_at = (0.8 * reach, 0.0, 0.05 * reach)
        if self.teach is not None:
            self.teach.start(server)
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        self._thread = threading.Thread(target=self._run, name="console-page", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the update thread, give back every lease, stop viser. Safe to call twice."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        with self._lock:
            sessions = list(self._sessions.values())
            self._sessions.clear()
        for s in sessions:
            self._release(s)
        server, self._server = self._server, None
        if server is not None:
            server.stop()

    # --- clients ----------------------------------------------------------------------------------
    def _on_connect(self, client: viser.ClientHandle) -> None:
        names = tuple(self.presets)
        if self.api_url:
            hint = f"Recordings: `POST {self.api_url}/api/recordings`, list and download at `GET /api/recordings`."
        else:
            hint = "Recordings are served by the REST API: `POST /api/recordings`."
        info = PanelInfo(self.port.backend, self.port.simulated, names, self.port.arm.nq, hint)
        panel = ClientPanel(client, self, info)
        with self._lock:
            self._sessions[client.client_id] = _Session(client, panel, owner=f"browser-{client.client_id}")
        panel.owner.content = self._owner_text or "Control: free"
        if self.teach is not None:
            self.teach.connect(client)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            s = self._sessions.pop(client.client_id, None)
        if self.teach is not None:
            self.teach.disconnect(client.client_id)
        if s is not None:
            self._release(s)

    def _release(self, s: _Session) -> None:
        lease, s.lease = s.lease, None
        if lease is None:
            return
        if s.drag_target_m is not None:
            s.drag_target_m = None
            with contextlib.suppress(RequestRefused):
                self.port.send(s.token, lease, HandSpring(None))
        with contextlib.suppress(RequestRefused):
            self.port.release(s.token, lease)

    def session_ids(self) -> list[int]:
        with self._lock:
            return list(self._sessions)

    def holder(self) -> int | None:
        """The client id holding the control lock through this page, if any."""
        with self._lock:
            return next((cid for cid, s in self._sessions.items() if s.lease is not None), None)

    def lease_of(self, client_id: int) -> tuple[str | None, str] | None:
        """(token, lease) of a client holding the control lock through this page, else None."""
        s = self._get(client_id)
        return None if s is None or s.lease is None else (s.token, s.lease)

    def session_gizmo(self, client_id: int) -> Any:
        """The hand gizmo of a client (only the control holder on a simulated backend has one), or None."""
        s = self._get(client_id)
        return None if s is None else s.gizmo

    def panel(self, client_id: int) -> ClientPanel | None:
        """The panel of a connected client (its GUI handles), or None."""
        s = self._get(client_id)
        return None if s is None else s.panel

    def _get(self, client_id: int) -> _Session | None:
        with self._lock:
            return self._sessions.get(client_id)

    def _notify(self, s: _Session | None, title: str, body: str, color: Any = "red") -> None:
        if s is not None:
            s.client.add_notification(title, body, color=color, auto_close_seconds=5.0)

    def _refuse(self, client_id: int, s: _Session | None, reason: str) -> None:
        refused = self.stats.refused
        refused.append((client_id, reason))
        if len(refused) > 2 * MAX_REFUSED_KEPT:
            del refused[:-MAX_REFUSED_KEPT]
        self._notify(s, "Refused", reason)

    # --- actions (the panel's Actions protocol; each one checks the client's lease) ---------------
    def take_control(self, client_id: int, token: str) -> None:
        s = self._get(client_id)
        if s is None:
            return
        try:
            lease = self.port.acquire(token or None, s.owner)
        except RequestRefused as e:
            self._refuse(client_id, s, f"Take control: {e}")
            return
        s.token, s.lease = token or None, lease
        token_field: Any = s.panel.token
        token_field.value = ""  # kept server-side for this session only; not left in the page
        s.panel.set_owned(True)
        if self.port.simulated:
            self._add_gizmo(s)
        self._notify(s, "In control", "Inputs enabled. Release control when done.", color="green")

    def release_control(self, client_id: int) -> None:
        s = self._get(client_id)
        if s is None or s.lease is None:
            self._refuse(client_id, s, "You do not hold the control lock")
            return
        self._release(s)
        self._lost_control(s)

    def _lost_control(self, s: _Session) -> None:
        s.lease = None
        s.panel.set_owned(False)
        if s.gizmo is not None:
            gizmo, s.gizmo = s.gizmo, None
            gizmo.remove()

    def send(self, client_id: int, command: Command, what: str) -> bool:
        """Send ``command`` for ``client_id`` with its lease; refuse (and notify) without one."""
        s = self._get(client_id)
        if s is None or s.lease is None:
            self._refuse(client_id, s, f"{what}: take control first")
            return False
        try:
            fut = self.port.send(s.token, s.lease, command)
        except LeaseRefused as e:
            self._lost_control(s)
            self._refuse(client_id, s, f"{what}: {e}")
            return False
        except RequestRefused as e:
            self._refuse(client_id, s, f"{what}: {e}")
            return False
        self._pending.append((client_id, what, fut, time.monotonic()))
        return True

    def set_mode(self, client_id: int, mode: str, axis: str, target_force_n: float) -> None:
        try:
            cmd = ModeCommand(mode, axis, target_force_n)  # type: ignore[arg-type]
        except ValueError as e:
            self._refuse(client_id, self._get(client_id), str(e))
            return
        self.send(client_id, ControlRequest(mode=cmd), "Mode")

    def _base_gains(self, s: _Session | None) -> Gains | None:
        if s is not None and s.pending_gains is not None and time.monotonic() - s.pending_gains[0] < PENDING_GAINS_S:
            return s.pending_gains[1]
        snap = self.port.latest()
        return None if snap is None else snap.step.gains

    def set_gains(self, client_id: int, name: str, value: tuple[float, float, float]) -> None:
        s = self._get(client_id)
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
        base = self._base_gains(self._get(client_id))
        if base is None:
            self._refuse(client_id, self._get(client_id), "Stiffness: no snapshot from the loop yet")
            return
        k = [float(v) for v in base.stiffness_n_per_m]
        if not 0 <= axis < len(AXES):
            raise ValueError(f"axis must be 0..2, got {axis!r}")
        k[axis] = k_n_per_m
        self.set_gains(client_id, "stiffness_n_per_m", (k[0], k[1], k[2]))

    def apply_preset(self, client_id: int, mode: str) -> None:
        gains = self.presets.get(mode)
        if gains is None:
            self._refuse(client_id, self._get(client_id), f"No preset {mode!r}")
            return
        self.send(client_id, ControlRequest(gains=gains), "Preset")

    def arm_action(self, client_id: int, action: str) -> None:
        s = self._get(client_id)
        if action == "stop" and (s is None or s.lease is None):
            # STOP is on every page: without a lease the port decides (it may accept a stop with the token).
            token = s.panel.token.value if s is not None else None
            try:
                fut = self.port.send(token or None, None, ArmCommand("stop"))
                self._pending.append((client_id, "STOP", fut, time.monotonic()))
            except RequestRefused as e:
                self._refuse(client_id, s, f"STOP: {e}. Take control, or use the REST API / hardware stop.")
            return
        self.send(client_id, ArmCommand(action), action.capitalize())  # type: ignore[arg-type]

    def recording(self, client_id: int, start: bool) -> None:
        """Start/stop an MCAP recording through the port (lease checked there); on stop the file is sent
        to this browser."""
        s = self._get(client_id)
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

    def world(self, client_id: int, what: str, value: Any) -> None:
        if not self.port.simulated:
            self._refuse(client_id, self._get(client_id), "Simulated world only")
            return
        try:
            cmd: Payload | Wall = (
                Payload(float(value))
                if what == "payload"
                else Wall(enabled=bool(value[0]), point_m=(float(value[1]), 0.0, 0.0), normal=(1.0, 0.0, 0.0))
            )
        except (ValueError, TypeError) as e:
            self._refuse(client_id, self._get(client_id), str(e))
            return
        if self.send(client_id, cmd, what.capitalize()):
            if isinstance(cmd, Payload):
                self._payload = cmd
            else:
                self._wall = cmd
            self._world_dirty = True

    # --- hand guiding -----------------------------------------------------------------------------
    def _add_gizmo(self, s: _Session) -> None:
        snap = self.port.latest()
        assert self._scene is not None
        pos = self._scene.ee_position(np.asarray(snap.arm.q_rad)) if snap is not None else np.zeros(3)
        gizmo = s.client.scene.add_transform_controls(
            "/hand_gizmo", scale=0.25, disable_rotations=True, depth_test=False, position=pos
        )

        def on_drag(event: Any) -> None:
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
        s = self._get(client_id)
        if not self.port.simulated:
            self._refuse(client_id, s, "Hand guiding needs the simulated arm")
            return False
        k = float(s.panel.spring_k.value) if s is not None and hasattr(s.panel, "spring_k") else 200.0
        try:
            cmd = HandSpring(target_m, stiffness_n_per_m=k)
        except ValueError as e:
            self._refuse(client_id, s, str(e))
            return False
        ok = self.send(client_id, cmd, "Hand guiding")
        if ok and s is not None:
            s.drag_target_m = None if target_m is None else np.asarray(target_m, dtype=float)
        return ok

    # --- the update thread ------------------------------------------------------------------------
    def _run(self) -> None:
        """Mirror the loop into the panels at MIRROR_HZ (cheap: only changed values are sent); move the
        scene and plots at ``scene_hz`` (what the browsers have to render)."""
        period = 1.0 / max(self.scene_hz, MIRROR_HZ)
        scene_period = 1.0 / self.scene_hz
        next_t = next_scene_t = time.monotonic()
        frame = 0
        last_tick = -1
        while not self._stop.wait(max(0.0, next_t - time.monotonic())):
            now = time.monotonic()
            next_t = max(next_t + period, now - period)
            self._answers(now)
            snap = self.port.latest()
            if snap is None:
                continue
            c0 = time.thread_time()
            try:
                if now >= next_scene_t - 0.25 * period:
                    next_scene_t = max(next_scene_t + scene_period, now - scene_period)
                    self._frame(snap, frame, new=snap.tick != last_tick)
                    last_tick = snap.tick
                    frame += 1
                else:
                    self._mirror(snap)
                self.stats.updates += 1
            except Exception as e:  # a broken frame must not end the page; show it instead
                self._status_error(e)
            self.stats.busy_s += time.thread_time() - c0

    def _answers(self, now: float) -> None:
        """Show the loop's refusals of commands sent from this page to the browser that sent them."""
        pending = self._pending
        for _ in range(len(pending)):
            client_id, what, fut, sent = pending.popleft()
            if not fut.done():
                if now - sent < ANSWER_TIMEOUT_S:
                    pending.append((client_id, what, fut, sent))
                else:
                    self._refuse(client_id, self._get(client_id), f"{what}: the control loop did not answer")
                continue
            exc = fut.exception()
            if exc is not None:
                self._refuse(client_id, self._get(client_id), f"{what}: {exc.args[0] if exc.args else exc}")

    def _mirror(self, snap: Snapshot) -> None:
        with self._lock:
            sessions = list(self._sessions.values())
        now = time.monotonic()
        for s in sessions:
            s.panel.show_snapshot(snap, now)

    def _frame(self, snap: Snapshot, frame: int, new: bool) -> None:
        assert self._scene is not None
        with self._lock:
            sessions = list(self._sessions.values())
        drag = next((s.drag_target_m for s in sessions if s.drag_target_m is not None), None)
        step = snap.step
        if new and (not self._history or snap.t_s - self._history[-1][0] >= 0.9 / PLOT_SAMPLE_HZ):
            self._history.append(
                (
                    snap.t_s,
                    np.asarray(step.force_n, dtype=float),
                    (np.asarray(step.setpoint_m) - np.asarray(step.anchor_m)) * 1000.0,
                    np.asarray(snap.arm.current_a, dtype=float),
                    _NO_FORCE if step.force_current_n is None else np.asarray(step.force_current_n, dtype=float),
                )
            )
        key = scene_key(snap, drag)
        if key != self._last_scene_key or self._world_dirty:  # a still scene is not re-sent (nor re-rendered)
            self._last_scene_key = key
            with self.server.atomic():
                self._scene.update(snap, drag)
                if self._world_dirty:
                    self._world_dirty = False
                    self._scene.show_world(self._wall, self._payload)
                for s in sessions:
                    if s.gizmo is not None and s.drag_target_m is None:
                        s.gizmo.position = self._scene.ee.position
            self.stats.scene_frames += 1
        now = time.monotonic()
        for s in sessions:
            s.panel.show_snapshot(snap, now)
        if frame % self.plot_every == 0 and len(self._history) >= 2:
            self._push_plots(sessions, snap.t_s)
        if now >= self._next_status_t:
            self._next_status_t = now + STATUS_PERIOD_S
            self._push_status(sessions, snap)
            if self.teach is not None:
                self.teach.update(snap)

    def _push_plots(self, sessions: list[_Session], t_now_s: float) -> None:
        hist = list(self._history)
        t = np.array([h[0] for h in hist]) - t_now_s
        force = np.array([h[1] for h in hist]).T
        offset = np.array([h[2] for h in hist]).T
        current = np.array([h[3] for h in hist]).T
        force_current = np.array([h[4] for h in hist]).T
        for s in sessions:
            s.panel.show_plots(t, np.vstack([force, force_current]), offset, current)
        self.stats.plot_frames += 1

    def _push_status(self, sessions: list[_Session], snap: Snapshot) -> None:
        status = self.port.control_status()
        owner_text = f"Control: **{status.owner}**" if status.held else "Control: free"
        for f in snap.faults:
            key = (f.code, f.t_s)
            if key not in self._seen_faults:
                self._seen_faults.add(key)
                self._fault_log.append(f)
        world = self.port.world()
        if world is not None and (world.wall, world.payload) != (self._wall, self._payload):
            self._wall, self._payload, self._world_dirty = world.wall, world.payload, True
        with self.server.atomic():
            self._fixtures.show(self.port.fixtures())
        event = self._fixtures.stability_event(snap)
        if event is not None:
            for s in sessions:
                self._notify(s, *event, color="orange")
        md = status_markdown(snap, self.port.backend, status.owner if status.held else None)
        faults = fault_markdown(list(self._fault_log))
        for s in sessions:
            lease = s.lease
            if lease is not None and not self._still_holds(s, lease) and s.lease == lease:
                self._lost_control(s)  # taken over or expired on the server side
                self._notify(s, "Control lost", f"The control lock is now held by {status.owner or 'nobody'}")
            s.panel.status.content = md
            s.panel.owner.content = owner_text
            s.panel.faults.content = faults
        self._owner_text = owner_text

    def _still_holds(self, s: _Session, lease: str) -> bool:
        """Whether ``lease`` still holds the lock; renews it (a connected holder keeps its lease; it ends
        when the browser disconnects)."""
        try:
            self.port.renew(s.token, lease)
            return True
        except RequestRefused:
            return False

    def _status_error(self, e: Exception) -> None:
        with self._lock:
            sessions = list(self._sessions.values())
        for s in sessions:
            s.panel.status.content = f"**Page error:** `{type(e).__name__}: {e}`"
