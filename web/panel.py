"""One browser's control panel: its own GUI handles (``client.gui``), built per client on connect.

The head (STOP, Reset faults, the status strip: ``web.layout`` pins it) stays in view at every scroll
position; under it the re-bias button (while the force estimates disagree), the status details, the control
lock (name, token, take / release) and the tabs: Controls (``web.controls_tab``), Plots, Faults, Fixtures
(``web.fixtures_editor``) and, on a simulated arm, Sim world.

Every client gets the same panel; only the control holder's inputs are enabled (``set_owned``; STOP and the token
field stay usable: the token alone arms STOP). A page that does not hold control says so ("Viewing"). The token
field is a password field: what is typed shows as dots (``web.layout.masked_css``: viser 1.1 has no password input),
is kept server-side once control is taken and emptied (``clear_token``); it never goes into a URL. The panel never
talks to the port: each user action becomes a call on ``Actions`` (the page), which checks that client's lease on
the server side. Values pushed from snapshots are assigned with ``client_id`` None in the resulting events, which
the callbacks ignore: that is the guard against a REST -> page -> REST feedback loop.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Protocol

import viser

from controller.types import Gains, Snapshot
from web.collision_panel import NO_DETECTOR
from web.controls_tab import ControlsTab, TabActions, slider_from_k
from web.fixtures_editor import FixtureActions, FixturesEditor
from web.layout import STRIP_ID, dom_id, masked_css, page_css
from web.plots import PlotsView
from web.status import mode_text

#: After a user edits an input, snapshots do not overwrite it for this long [s].
EDIT_HOLD_S = 0.4
#: What the Sim world tab sends: a payload's mass [kg], or the wall's (enabled, x [m]).
WorldValue = float | tuple[bool, float]
STOP_HINT_EMPTY = "Type the operator token to arm **STOP** (taking control is not needed to stop the arm)."
STOP_HINT_ARMED = "**STOP is armed** with the token you typed (checked when you press it)."
STOP_HINT_OWNED = "**STOP is armed**: you hold control."
VIEWING_TEXT = "**Viewing**: everything is shown, every input is disabled; type the operator token to take control."


class Actions(TabActions, FixtureActions, Protocol):
    """What a panel asks of the page; every call names the client and is checked against its lease."""

    def take_control(self, client_id: int, token: str, name: str) -> None: ...
    def release_control(self, client_id: int) -> None: ...
    def rebias(self, client_id: int) -> None: ...
    def world(self, client_id: int, what: str, value: WorldValue) -> None: ...


@dataclass(frozen=True)
class PanelInfo:
    backend: str
    simulated: bool
    nq: int
    recording_hint: str


class ClientPanel:
    """The GUI of one client. Methods are called by the page's update thread or by callbacks."""

    def __init__(self, client: viser.ClientHandle, actions: Actions, info: PanelInfo) -> None:
        self.client = client
        self.cid = cid = client.client_id
        self.actions = a = actions
        self._written: dict[int, float] = {}
        self.inputs: list[Any] = []
        self.owned = False
        #: Whether the panel has the Sim world tab (its hand spring input ``spring_k`` among them).
        self.has_world = info.simulated
        gui = client.gui
        self.stop = gui.add_button("STOP", color="red", icon=viser.Icon.HAND_STOP, order=0)
        self.stop.on_click(self._on(lambda e: a.arm_action(cid, "stop")))
        self.reset = self._input(gui.add_button("Reset faults", color="orange", icon=viser.Icon.REFRESH, order=0.1))
        self.reset.on_click(self._on(lambda e: a.arm_action(cid, "reset")))
        #: The status strip (``web.strip``), pinned under STOP.
        self.status = gui.add_html(f'<div id="{STRIP_ID}">Connecting to the loop...</div>', order=1)
        rebias = gui.add_button("Re-bias the wrist sensor", color="orange", icon=viser.Icon.SCALE, order=1.5)
        self.rebias = self._input(rebias)
        self.rebias.visible = False
        self.rebias.on_click(self._on(lambda e: a.rebias(cid)))
        self.details = gui.add_markdown("", order=2)
        self._build_lock(gui)
        tabs = gui.add_tab_group(order=4)
        with tabs.add_tab("Controls", viser.Icon.ADJUSTMENTS):
            self.controls = c = ControlsTab(gui, cid, a, self._on, self._input, info.recording_hint)
        self.mode, self.axis, self.target, self.damping, self.mass = c.mode, c.axis, c.target, c.damping, c.mass
        self.k_slider, self.k_number, self.enable, self.disable = c.k_slider, c.k_number, c.enable, c.disable
        self.rec_info = c.rec_info
        with tabs.add_tab("Plots", viser.Icon.CHART_LINE):
            #: The contact detector's residuals against their thresholds (``web.collision_panel``, the status pass).
            self.collision_bars = gui.add_html(NO_DETECTOR)
            self.plots = PlotsView(gui, info.nq)
        with tabs.add_tab("Faults", viser.Icon.ALERT_TRIANGLE):
            self.faults = gui.add_markdown("No faults.")
        with tabs.add_tab("Fixtures", viser.Icon.BORDER_OUTER):
            self.fixtures = FixturesEditor(gui, cid, a, self._on, self._input)
        if info.simulated:
            with tabs.add_tab("Sim world", viser.Icon.WORLD):
                self._build_world()
        # The sliders' companion number boxes are hidden (viser 1.1 leaves them enabled on a disabled slider).
        hidden = [dom_id(s) for s in (*self.k_slider, c.collision.sensitivity)]
        gui.add_html(page_css(dom_id(self.stop), dom_id(self.reset), hidden), order=-1)
        self.set_owned(False)

    # --- building -------------------------------------------------------------------------------
    def _on(self, fn: Any) -> Any:
        """Wrap a callback: ignore server-side assignments (client_id None): no feedback loop."""

        def cb(event: Any) -> None:
            if event.client_id is None:
                return
            fn(event)

        return cb

    def _input(self, handle: Any) -> Any:
        self.inputs.append(handle)
        return handle

    def add_inputs(self, handles: list[Any]) -> None:
        """More inputs only the control holder may use (the teach panel's), disabled or enabled as the panel's."""
        self.inputs.extend(handles)
        for h in handles:
            h.disabled = not self.owned

    def _build_lock(self, gui: viser.GuiApi) -> None:
        a, cid = self.actions, self.cid
        with gui.add_folder("Control lock", order=3):
            self.viewing = gui.add_markdown(VIEWING_TEXT)
            self.owner = gui.add_markdown("Control: free")
            self.name = gui.add_text("Your name", "", hint="1-64 of A-Z a-z 0-9 space _ . - ; empty: browser-<n>")
            self.token = gui.add_text("Operator token", "", hint="The operator token of this console")
            gui.add_html(masked_css(dom_id(self.token)))
            self.stop_hint = gui.add_markdown(STOP_HINT_EMPTY)
            self.take = gui.add_button("Take control", icon=viser.Icon.LOCK_OPEN)
            self.release = gui.add_button("Release control", icon=viser.Icon.LOCK, visible=False)
        self.token.on_update(lambda e: self._show_stop_hint())
        self.take.on_click(self._on(lambda e: a.take_control(cid, self.token.value, self.name.value)))
        self.release.on_click(self._on(lambda e: a.release_control(cid)))

    def _build_world(self) -> None:
        gui, a, cid = self.client.gui, self.actions, self.cid
        self.spring_k = self._input(gui.add_number("Hand spring [N/m]", 200.0, step=10.0, hint="Drag the gizmo"))
        self.payload_kg = self._input(gui.add_number("Payload [kg]", 0.0, step=0.1))
        self.wall_on = self._input(gui.add_checkbox("Wall", False))
        self.wall_x = self._input(gui.add_number("Wall at x [m]", 0.6, step=0.01))
        self.payload_kg.on_update(self._on(lambda e: a.world(cid, "payload", float(e.target.value))))
        wall = self._on(lambda e: a.world(cid, "wall", (bool(self.wall_on.value), float(self.wall_x.value))))
        self.wall_on.on_update(wall)
        self.wall_x.on_update(wall)

    # --- updates from the page --------------------------------------------------------------------
    def set_owned(self, owned: bool) -> None:
        """Enable the inputs for the control holder, disable them for a viewer."""
        self.owned = owned
        for h in self.inputs:
            h.disabled = not owned
        self.take.visible = not owned
        self.viewing.visible = not owned
        self.token.visible = not owned
        self.name.visible = not owned
        self.release.visible = owned
        self._show_stop_hint()

    def _show_stop_hint(self) -> None:
        text = STOP_HINT_OWNED if self.owned else STOP_HINT_ARMED if self.token.value else STOP_HINT_EMPTY
        if self.stop_hint.content != text:
            self.stop_hint.content = text

    def clear_token(self) -> None:
        """Empty the token field: the token is kept server-side for the session only, not left in the page."""
        self.token.value = ""  # type: ignore[misc]  # viser's typed value setter reads as read-only to mypy

    def _assign(self, handle: Any, value: Any, now: float) -> None:
        """Mirror ``value`` into ``handle`` unless the browser changed it within EDIT_HOLD_S.

        viser stores a browser's new value before it runs the callback in its pool; overwriting it in
        that gap would make the callback send the old value back. A change we did not write ourselves
        (``update_timestamp`` newer than our last write) is the browser's: leave it alone for a moment.
        """
        if handle.value == value:
            return
        changed_t = handle.update_timestamp
        if changed_t > self._written.get(id(handle), 0.0) and time.time() - changed_t < EDIT_HOLD_S:
            return
        handle.value = value
        self._written[id(handle)] = handle.update_timestamp

    def show_snapshot(self, snap: Snapshot, now: float) -> None:
        """Mirror mode and gains of the loop into the inputs (callbacks ignore these assignments)."""
        m = snap.step.mode
        self._assign(self.mode, m.mode, now)
        self._assign(self.axis, m.axis, now)
        self._assign(self.target, round(m.target_force_n, 3), now)
        g: Gains = snap.step.gains
        for i in range(3):
            k = float(g.stiffness_n_per_m[i])
            self._assign(self.k_number[i], round(k, 1), now)
            self._assign(self.k_slider[i], slider_from_k(k), now)
        self._assign(self.damping, tuple(round(float(v), 3) for v in g.damping_ns_per_m), now)
        self._assign(self.mass, tuple(round(float(v), 3) for v in g.mass_kg), now)
        label = f"Restore the gains of {mode_text(snap)}"
        if self.controls.restore.label != label:
            self.controls.restore.label = label
        self.controls.collision.show(snap.step.collision, lambda h, v: self._assign(h, v, now))
        if self.rebias.visible != snap.step.force_drift:
            self.rebias.visible = snap.step.force_drift
