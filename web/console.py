"""The viser operator page: 3D arm, live plots, controls, hand guiding, behind one control lock.

``ConsolePage(port)`` runs a ``viser.ViserServer`` on its own port beside the REST API. Everything it
does goes through the ``ConsolePort`` (web/port.py), exactly like a REST client: it reads snapshots
with ``latest()`` and sends commands with the lease of the browser that asked.

This module is the page's lifecycle: it builds the parts, serves them, gives a panel to each browser that
connects and every lease back when one leaves or the page stops. The parts, one concern each:
- ``web.session``: the connected browsers (their panel, token and lease, gizmo, recording);
- ``web.actions``: the actions behind the panel (``web.panel.Actions``), each checked against the lease;
- ``web.feedback``: refusals and the loop's answers shown to the browser that asked; the page's counters;
- ``web.frame_loop``: the update thread (scene, plots, mirroring into the panels, at ``scene_hz``);
- ``web.status_pass``: its slow pass (status strip, fault log, lock owner, lease renewal, fixtures);
- ``web.delivery``: whether each browser still takes the page in (one whose socket does not drain for a second
  is closed so that it reconnects, its lease given back; one whose script is behind gets no plots until it
  catches up; the port counts both: ``/api/health``);
- ``web.layout``, ``web.strip``: STOP and the status strip pinned in view, and how old what they show is;
- ``web.plots``, ``web.scene``, ``web.world_shown``, ``web.fixtures_panel``, ``web.fixtures_editor``,
  ``web.teach_panel``: what they show.

Threads: viser's own thread and loop; viser's callback pool (user actions); one update thread of
this page (``scene_hz``) that reads ``latest()``, moves the scene in one ``server.atomic()`` block,
and mirrors the loop's state into every client's panel; per browser a ping task on viser's loop and a probe
thread (``web.delivery``).
No lock of this page is held while a GUI value is assigned or the port is called.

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

import warnings

import viser

from controller.commands import Command
from hardware.values import Vec3
from web.actions import PanelActions
from web.delivery import STALL_S, DeliveryWatch, close_client
from web.feedback import Feedback, PageStats
from web.frame_loop import FrameLoop
from web.panel import ClientPanel, PanelInfo, WorldValue
from web.port import ConsolePort
from web.session import Session, Sessions
from web.status_pass import FREE_TEXT
from web.teach_panel import TeachPanel
from web.teach_port import TeachPort
from web.world_shown import WorldShown

__all__ = ["ConsolePage"]


class ConsolePage:
    """The operator page. ``start()`` serves it; ``stop()`` (idempotent) joins its threads.

    Its methods named after the panel's actions (``take_control``, ``send``, ``hand_drag``, ``world`` ...)
    act for a client id exactly as that client's panel does (scripts, tests and the bench use them)."""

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
        stall_s: float = STALL_S,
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
        self.stats = PageStats()
        self.sessions = Sessions()
        self.feedback = Feedback(self.sessions, self.stats, lambda: self.port.latest())
        self.world_shown = WorldShown()
        self.actions = PanelActions(port, self.sessions, self.feedback, self.world_shown, api_url)
        self.teach = None if teach is None else TeachPanel(teach, self.sessions.lease_of, lambda: self.port.latest())
        self.stall_s = stall_s
        self._delivery: DeliveryWatch | None = None
        self._server: viser.ViserServer | None = None
        self._frames: FrameLoop | None = None

    @property
    def api_url(self) -> str | None:
        """The REST API's base URL (recording links and hints), None when unknown; may be set before clients
        connect."""
        return self.actions.api_url

    @api_url.setter
    def api_url(self, url: str | None) -> None:
        self.actions.api_url = url

    # --- lifecycle --------------------------------------------------------------------------------
    @property
    def viser_port(self) -> int:
        """The port the page is served on (the bound one when ``port_num`` was 0)."""
        return int(self.server.get_port())

    @property
    def delivery(self) -> DeliveryWatch:
        """The pings that tell whether each browser still receives the page (``web.delivery``)."""
        if self._delivery is None:
            raise RuntimeError("ConsolePage not started")
        return self._delivery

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
        self._delivery = DeliveryWatch(server, self._stalled, self._behind, self.stall_s)
        server.gui.configure_theme(control_width="large", show_share_button=False)
        frames = FrameLoop(
            self.port,
            server,
            self.sessions,
            self.feedback,
            self.world_shown,
            scene_hz=self.scene_hz,
            plot_every=self.plot_every,
            teach=self.teach,
            behind=self._delivery.behind,
        )  # builds the scene (web/scene.py) and the fixtures (web/fixtures_panel.py)
        self._frames = frames
        reach = self.port.arm.description.max_reach_m or 1.0
        # From the front-left, the arm left of centre (the control panel covers the right of the view).
        server.initial_camera.position = (0.9 * reach, -1.7 * reach, 0.9 * reach)
        server.initial_camera.look_at = (0.8 * reach, 0.0, 0.05 * reach)
        if self.teach is not None:
            self.teach.start(server)
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        frames.start()

    def stop(self) -> None:
        """Stop the update thread, give back every lease, stop viser. Safe to call twice."""
        frames, self._frames = self._frames, None
        if frames is not None:
            frames.stop()
        if self._delivery is not None:
            self._delivery.stop()
        for s in self.sessions.take_all():
            self.actions.release(s)
        server, self._server = self._server, None
        if server is not None:
            server.stop()

    # --- clients ----------------------------------------------------------------------------------
    def _on_connect(self, client: viser.ClientHandle) -> None:
        if self.api_url:
            hint = f"Recordings: `POST {self.api_url}/api/recordings`, list and download at `GET /api/recordings`."
        else:
            hint = "Recordings are served by the REST API: `POST /api/recordings`."
        info = PanelInfo(self.port.backend, self.port.simulated, self.port.arm.nq, hint)
        panel = ClientPanel(client, self.actions, info)
        self.sessions.add(Session(client, panel, owner=f"browser-{client.client_id}"))
        frames = self._frames
        panel.owner.content = FREE_TEXT if frames is None else frames.status.owner_text
        if self.teach is not None:
            panel.add_inputs(self.teach.connect(client))
        self.delivery.watch(client)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        if self._delivery is not None:
            self._delivery.forget(client.client_id)
        s = self.sessions.pop(client.client_id)
        if self.teach is not None:
            self.teach.disconnect(client.client_id)
        if s is not None:
            self.actions.release(s)

    def _stalled(self, client_id: int, silent_s: float) -> None:
        """Nothing reached browser ``client_id`` for ``silent_s``: its lease back (a page that shows old data must
        not keep control: the arm holds), counted by the port, its connection closed so that it reconnects."""
        s = self.sessions.get(client_id)
        if s is None:
            return
        self.actions.release(s)
        self.port.page_resynced(s.owner, silent_s, closed=True)
        server = self._server
        if server is not None:
            close_client(server, client_id, f"nothing reached this page for {silent_s:.1f} s: reconnect")

    def _behind(self, client_id: int, silent_s: float) -> None:
        """The page script of ``client_id`` is ``silent_s`` behind: it gets no plots until it catches up (counted)."""
        s = self.sessions.get(client_id)
        if s is not None:
            self.port.page_resynced(s.owner, silent_s, closed=False)

    def session_ids(self) -> list[int]:
        return self.sessions.ids()

    def holder(self) -> int | None:
        """The client id holding the control lock through this page, if any."""
        return self.sessions.holder()

    def lease_of(self, client_id: int) -> tuple[str | None, str] | None:
        """(token, lease) of a client holding the control lock through this page, else None."""
        return self.sessions.lease_of(client_id)

    def session_gizmo(self, client_id: int) -> viser.TransformControlsHandle | None:
        """The hand gizmo of a client (only the control holder on a simulated backend has one), or None."""
        s = self.sessions.get(client_id)
        return None if s is None else s.gizmo

    def panel(self, client_id: int) -> ClientPanel | None:
        """The panel of a connected client (its GUI handles), or None."""
        s = self.sessions.get(client_id)
        return None if s is None else s.panel

    # --- the panel's actions for a client id (web/actions.py) --------------------------------------
    def take_control(self, client_id: int, token: str, name: str = "") -> None:
        self.actions.take_control(client_id, token, name)

    def release_control(self, client_id: int) -> None:
        self.actions.release_control(client_id)

    def send(self, client_id: int, command: Command, what: str) -> bool:
        """Send ``command`` for ``client_id`` with its lease; refuse (and notify) without one."""
        return self.actions.send(client_id, command, what)

    def set_mode(self, client_id: int, mode: str, axis: str, target_force_n: float) -> None:
        self.actions.set_mode(client_id, mode, axis, target_force_n)

    def set_gains(self, client_id: int, name: str, value: tuple[float, float, float]) -> None:
        self.actions.set_gains(client_id, name, value)

    def set_stiffness(self, client_id: int, axis: int, k_n_per_m: float) -> None:
        self.actions.set_stiffness(client_id, axis, k_n_per_m)

    def restore_gains(self, client_id: int) -> None:
        self.actions.restore_gains(client_id)

    def rebias(self, client_id: int) -> None:
        self.actions.rebias(client_id)

    def set_collision(self, client_id: int, enabled: bool, reaction: str, sensitivity: float) -> None:
        self.actions.set_collision(client_id, enabled, reaction, sensitivity)

    def add_plane(self, client_id: int, name: str, point_m: Vec3, normal: Vec3) -> None:
        self.actions.add_plane(client_id, name, point_m, normal)

    def remove_plane(self, client_id: int, name: str) -> None:
        self.actions.remove_plane(client_id, name)

    def arm_action(self, client_id: int, action: str) -> None:
        self.actions.arm_action(client_id, action)

    def recording(self, client_id: int, start: bool) -> None:
        self.actions.recording(client_id, start)

    def world(self, client_id: int, what: str, value: WorldValue) -> None:
        self.actions.world(client_id, what, value)

    def hand_drag(self, client_id: int, target_m: tuple[float, float, float] | None) -> bool:
        """The gizmo's path: pull the hand toward ``target_m`` [m] with the panel's spring, None = let go."""
        return self.actions.hand_drag(client_id, target_m)
