"""The page's update thread: the loop's newest snapshot into the 3D scene, the plots and every panel.

Each pass (at MIRROR_HZ, or ``scene_hz`` when faster) shows the loop's answers to the browsers that sent
commands, reads ``latest()`` and either mirrors mode and gains into every panel (cheap: only changed values are
sent) or, at ``scene_hz``, draws a frame: the scene moved in one ``server.atomic()`` block when what it shows
changed (a still arm is not re-sent), the plot window every ``plot_every`` frames (not to a browser that is
behind, ``web.delivery``, until it has caught up), and the status pass (web/status_pass.py) and the teach panel
when due. A pass that raises shows the error in the status strip instead of ending the thread. No lock is held
while a GUI value is assigned or the port is called.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from html import escape

import viser

from controller.types import Snapshot
from web.feedback import Feedback, PageStats
from web.layout import STRIP_ID
from web.plots import PlotHistory
from web.port import ConsolePort
from web.scene import ArmScene
from web.session import Session, Sessions
from web.status import scene_key
from web.status_pass import StatusPass
from web.teach_panel import TeachPanel
from web.world_shown import WorldShown

#: The panels mirror the loop's mode and gains at least this often [Hz] (REST -> page within 100 ms).
MIRROR_HZ = 50.0


class FrameLoop:
    """The update thread of one started page. ``start()`` runs it; ``stop()`` joins it (idempotent)."""

    def __init__(
        self,
        port: ConsolePort,
        server: viser.ViserServer,
        sessions: Sessions,
        feedback: Feedback,
        world: WorldShown,
        *,
        scene_hz: float,
        plot_every: int,
        teach: TeachPanel | None,
        behind: Callable[[int, float], bool] = lambda client_id, now: False,
    ) -> None:
        self.port = port
        #: Whether a browser is behind (``web.delivery.DeliveryWatch.behind``): it gets no plot data meanwhile.
        self.behind = behind
        self.server = server
        self.sessions = sessions
        self.feedback = feedback
        self.stats: PageStats = feedback.stats
        self.scene_hz = scene_hz
        self.plot_every = plot_every
        self.teach = teach
        self.scene = ArmScene(server, port.arm, port.force_limit_n)
        self.world = world
        self.status = StatusPass(port, server, self.world)
        self.history = PlotHistory()
        self._last_scene_key = b""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="console-page", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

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
            self.feedback.show_answers(now)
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
                self._show_error(e)
            self.stats.busy_s += time.thread_time() - c0

    def _mirror(self, snap: Snapshot) -> None:
        sessions = self.sessions.all()
        now = time.monotonic()
        for s in sessions:
            s.panel.show_snapshot(snap, now)

    def _frame(self, snap: Snapshot, frame: int, new: bool) -> None:
        sessions = self.sessions.all()
        if new:
            self.history.add(snap)
        self._move_scene(sessions, snap)
        now = time.monotonic()
        for s in sessions:
            s.panel.show_snapshot(snap, now)
        if frame % self.plot_every == 0 and len(self.history) >= 2:
            self._push_plots(sessions, snap.t_s)
        if self.status.due(now):
            self.status.run(sessions, snap)
            with self.server.atomic():
                self.scene.hit.show(snap)  # the contact detector's hit link, red until reset (web.link_highlight)
            if self.teach is not None:
                self.teach.update(snap)

    def _move_scene(self, sessions: list[Session], snap: Snapshot) -> None:
        """Move the scene to ``snap`` (and redraw the world when it changed); a still scene is not re-sent
        (nor re-rendered). The gizmo of a holder who is not dragging follows the hand."""
        drag = next((s.drag_target_m for s in sessions if s.drag_target_m is not None), None)
        key = scene_key(snap, drag)
        if key == self._last_scene_key and not self.world.dirty:
            return
        self._last_scene_key = key
        with self.server.atomic():
            self.scene.update(snap, drag)
            if self.world.take_change():
                self.scene.show_world(self.world.wall, self.world.payload)
                self.world.show_obstacle(self.server.scene)
            for s in sessions:
                if s.gizmo is not None and s.drag_target_m is None:
                    s.gizmo.position = self.scene.ee.position
        self.stats.scene_frames += 1

    def _push_plots(self, sessions: list[Session], t_now_s: float) -> None:
        """The window into every panel but those of browsers that are behind (they get the current one once they
        have caught up, instead of a queue of old ones)."""
        data = self.history.data(t_now_s)
        now = time.monotonic()
        for s in sessions:
            if self.behind(s.client.client_id, now):
                self.stats.plots_held += 1
            else:
                s.panel.plots.show(data)
        self.stats.plot_frames += 1

    def _show_error(self, e: Exception) -> None:
        text = f'<div id="{STRIP_ID}"><b>Page error:</b> <code>{escape(f"{type(e).__name__}: {e}")}</code></div>'
        for s in self.sessions.all():
            s.panel.status.content = text
