"""The page's teach-and-replay part (issue 12): per browser a "Teach and replay" folder (name, teach start /
stop, the taught paths, replay with a speed, stop replay, progress), and one polyline in the 3D scene: the
path selected last, drawn where it was taught.

Everything goes through ``web.teach_port.TeachPort`` with the browser's own token and lease (``lease_of``:
the console page's sessions); a refusal is shown to that browser as a notification. A replay the arm cannot
start is refused here with the reason the snapshot gives (its faults, the STOP latch, not enabled), and a
replay that a fault ended says so. The console page calls ``connect`` / ``disconnect`` per browser (``connect``
returns the inputs only the control holder may use) and ``update`` from its status pass (progress, the list).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from controller.commands import REPLAY_SPEED_BOUNDS
from controller.types import Snapshot
from web.layout import dom_id, hidden_number_boxes_css
from web.port import RequestRefused
from web.status import arm_not_ready
from web.teach_port import PathInfo, TeachPort

NONE = "(no taught path)"
#: How often the path list is re-read (paths taught or deleted through REST show up) [s].
LIST_PERIOD_S = 1.0
PATH_COLOR = (220, 40, 220)
#: The replay speed slider's labels (its number box is hidden: ``web.layout.hidden_number_boxes_css``).
SPEED_MARKS = ((0.1, "0.1"), (0.5, "0.5"), (1.0, "1 (as taught)"), (1.5, "1.5"), (2.0, "2"))


@dataclass
class _Panel:
    client: viser.ClientHandle
    name: Any
    paths: Any
    speed: Any
    progress: Any
    status: Any
    info: Any
    labels: dict[str, str]  # dropdown label -> path id


def _label(p: PathInfo) -> str:
    return f"{p.name} ({p.id}, {p.duration_s:.1f} s)"


class TeachPanel:
    """The teach folder of every browser and the path polyline. lease_of(client id) -> (token, lease) of a
    browser holding the control lock through the page, else None; latest: the loop's newest snapshot."""

    def __init__(
        self,
        teach: TeachPort,
        lease_of: Callable[[int], tuple[str | None, str] | None],
        latest: Callable[[], Snapshot | None],
    ) -> None:
        self.teach = teach
        self.lease_of = lease_of
        self.latest = latest
        self._interrupted: str | None = None  # why the last replay ended early
        self._panels: dict[int, _Panel] = {}
        self._mutex = threading.Lock()
        self._server: viser.ViserServer | None = None
        self._line: Any = None
        self._shown: str | None = None
        self._paths: list[PathInfo] = []
        self._next_list_t = 0.0

    def start(self, server: viser.ViserServer) -> None:
        self._server = server
        self._paths = self.teach.paths()

    def connect(self, client: viser.ClientHandle) -> list[Any]:
        """Build the folder of ``client``; its inputs that only the control holder may use."""
        gui = client.gui
        with gui.add_folder("Teach and replay", order=4):
            name = gui.add_text("Path name", "taught", hint="1-64 of A-Z a-z 0-9 space _ . -")
            start = gui.add_button("Teach start", icon=viser.Icon.PLAYER_RECORD)
            stop = gui.add_button("Teach stop", icon=viser.Icon.PLAYER_STOP)
            paths = gui.add_dropdown("Taught path", (NONE,))
            lo, hi = REPLAY_SPEED_BOUNDS
            speed = gui.add_slider("Replay speed", min=lo, max=hi, step=0.05, initial_value=1.0, marks=SPEED_MARKS)
            gui.add_html(hidden_number_boxes_css([dom_id(speed)]))
            replay = gui.add_button("Replay", icon=viser.Icon.PLAYER_PLAY)
            stop_replay = gui.add_button("Stop replay", icon=viser.Icon.PLAYER_PAUSE)
            progress = gui.add_progress_bar(0.0)
            status = gui.add_markdown("No replay.")
            info = gui.add_markdown("")
        panel = _Panel(client, name, paths, speed, progress, status, info, {})
        cid = client.client_id
        with self._mutex:
            self._panels[cid] = panel
        self._show_list(panel, self._paths)
        start.on_click(lambda _: self._act(cid, "Teach start", lambda t, le: self._start(panel, t, le)))
        stop.on_click(lambda _: self._act(cid, "Teach stop", lambda t, le: self._stop(panel, t, le)))
        replay.on_click(lambda _: self._act(cid, "Replay", lambda t, le: self._replay(panel, t, le)))
        stop_replay.on_click(lambda _: self._act(cid, "Stop replay", self.teach.stop_replay))
        paths.on_update(lambda _: self._draw(panel.labels.get(paths.value)))
        return [name, start, stop, paths, speed, replay, stop_replay]

    def disconnect(self, client_id: int) -> None:
        with self._mutex:
            self._panels.pop(client_id, None)

    # --- actions ---------------------------------------------------------------------------------
    def _act(self, client_id: int, what: str, call: Callable[[str | None, str], object]) -> None:
        with self._mutex:
            panel = self._panels.get(client_id)
        if panel is None:
            return
        creds = self.lease_of(client_id)
        try:
            if creds is None:
                raise RequestRefused("take control first")
            call(*creds)
        except RequestRefused as e:
            panel.client.add_notification(f"{what} refused", str(e), color="red", auto_close_seconds=5.0)

    def _start(self, panel: _Panel, token: str | None, lease: str) -> None:
        path_id = self.teach.start_teach(token, lease, str(panel.name.value))
        panel.info.content = f"Teaching `{path_id}`: guide the hand, then **Teach stop**."

    def _stop(self, panel: _Panel, token: str | None, lease: str) -> None:
        info = self.teach.stop_teach(token, lease)
        self._refresh()
        panel.paths.value = _label(info)
        panel.info.content = f"Taught `{info.id}`: {info.samples} samples, {info.duration_s:.1f} s."

    def _replay(self, panel: _Panel, token: str | None, lease: str) -> None:
        path_id = panel.labels.get(panel.paths.value)
        if path_id is None:
            raise RequestRefused("choose a taught path first")
        why = arm_not_ready(self.latest())
        if why is not None:
            raise RequestRefused(f"replay refused: {why}")
        self._draw(path_id)
        self._interrupted = None
        speed = float(panel.speed.value)
        self.teach.replay(token, lease, path_id, speed)
        panel.info.content = f"Replaying `{path_id}` at speed {speed:g}."

    # --- scene and status ------------------------------------------------------------------------
    def _draw(self, path_id: str | None) -> None:
        """The polyline of ``path_id`` in the scene (None: removed)."""
        if self._server is None or path_id == self._shown:
            return
        if self._line is not None:
            self._line.remove()
            self._line = None
        self._shown = path_id
        pts = None if path_id is None else self.teach.positions(path_id)
        if pts is None or len(pts) < 2:
            return
        segments = np.stack([pts[:-1], pts[1:]], axis=1).astype(np.float32)
        self._line = self._server.scene.add_line_segments("/teach/path", segments, PATH_COLOR, thickness=0.004)

    def _show_list(self, panel: _Panel, paths: list[PathInfo]) -> None:
        labels = {_label(p): p.id for p in paths}
        if labels == panel.labels:
            return
        panel.labels = labels
        current = panel.paths.value
        panel.paths.options = (NONE, *labels) if not labels else tuple(labels)
        if current in labels:
            panel.paths.value = current

    def _refresh(self) -> None:
        self._paths = self.teach.paths()
        with self._mutex:
            panels = list(self._panels.values())
        for p in panels:
            self._show_list(p, self._paths)

    def update(self, snap: Snapshot) -> None:
        """Progress of the running replay into every folder; the path list re-read every LIST_PERIOD_S."""
        now = time.monotonic()
        if now >= self._next_list_t:
            self._next_list_t = now + LIST_PERIOD_S
            self._refresh()
        r = snap.step.replay
        if r is not None and snap.faults:
            self._interrupted = f"ended by {snap.faults[0].code}: {snap.faults[0].message}"
        if r is None:
            text, value = "No replay." if self.teach.teaching is None else "Teaching...", 0.0
            if self._interrupted is not None:
                text = f"The last replay {self._interrupted}."
        else:
            text, value = f"Replay `{r.key:08x}`: {r.phase}, {100 * r.progress:.0f} %", 100.0 * r.progress
            if snap.faults:
                text += f" (stopped: {self._interrupted})"
            else:
                self._interrupted = None
        with self._mutex:
            panels = list(self._panels.values())
        for p in panels:
            if p.status.content != text:
                p.status.content = text
            if p.progress.value != value:
                p.progress.value = value
