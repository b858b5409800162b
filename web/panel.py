"""One browser's control panel: its own GUI handles (``client.gui``), built per client on connect.

Every client gets the same panel; only the control holder's inputs are enabled. The panel never
talks to the port: each user action becomes a call on ``Actions`` (the page), which checks that
client's lease on the server side. Values pushed from snapshots are assigned with ``client_id``
None in the resulting events, which the callbacks ignore: that is the guard against a REST -> page
-> REST feedback loop.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Protocol

import viser

from controller.types import AXES, GAIN_BOUNDS, MAX_TARGET_FORCE_N, MODES, Gains, Snapshot
from hardware.world import SPRING_STIFFNESS_BOUNDS
from web.plots import PlotsView

#: Slider positions below this log10 value mean K = 0 (the slider spans 10^0.8 .. 10^5 N/m).
LOG_K_MIN, LOG_K_ZERO_BELOW, LOG_K_MAX = 0.8, 1.0, 5.0
#: After a user edits an input, snapshots do not overwrite it for this long [s].
EDIT_HOLD_S = 0.4
#: What the Sim world tab sends: a payload's mass [kg], or the wall's (enabled, x [m]).
WorldValue = float | tuple[bool, float]


def k_from_slider(x: float) -> float:
    """Stiffness [N/m] for a log10 slider position; below LOG_K_ZERO_BELOW it is 0."""
    return 0.0 if x < LOG_K_ZERO_BELOW else round(10.0**x, 1)


def slider_from_k(k_n_per_m: float) -> float:
    """The log10 slider position of a stiffness [N/m] (0 -> the slider's left end)."""
    if k_n_per_m < 10.0**LOG_K_ZERO_BELOW:
        return LOG_K_MIN
    return round(min(LOG_K_MAX, math.log10(k_n_per_m)), 2)


class Actions(Protocol):
    """What a panel asks of the page; every call names the client and is checked against its lease."""

    def take_control(self, client_id: int, token: str) -> None: ...
    def release_control(self, client_id: int) -> None: ...
    def set_mode(self, client_id: int, mode: str, axis: str, target_force_n: float) -> None: ...
    def set_gains(self, client_id: int, name: str, value: tuple[float, float, float]) -> None: ...
    def set_stiffness(self, client_id: int, axis: int, k_n_per_m: float) -> None: ...
    def apply_preset(self, client_id: int, mode: str) -> None: ...
    def arm_action(self, client_id: int, action: str) -> None: ...
    def recording(self, client_id: int, start: bool) -> None: ...
    def world(self, client_id: int, what: str, value: WorldValue) -> None: ...


@dataclass(frozen=True)
class PanelInfo:
    backend: str
    simulated: bool
    preset_names: tuple[str, ...]
    nq: int
    recording_hint: str


class ClientPanel:
    """The GUI of one client. Methods are called by the page's update thread or by callbacks."""

    def __init__(self, client: viser.ClientHandle, actions: Actions, info: PanelInfo) -> None:
        self.client = client
        self.cid = client.client_id
        self.actions = actions
        self._written: dict[int, float] = {}
        self.inputs: list[Any] = []
        #: Whether the panel has the Sim world tab (its hand spring input ``spring_k`` among them).
        self.has_world = info.simulated
        gui = client.gui
        self.stop = gui.add_button("STOP", color="red", icon=viser.Icon.HAND_STOP, order=0)
        self.stop.on_click(self._on(lambda e: actions.arm_action(self.cid, "stop")))
        self.status = gui.add_markdown("**Connecting to the loop...**", order=1)
        with gui.add_folder("Control lock", order=2):
            self.owner = gui.add_markdown("Control: free")
            self.token = gui.add_text("Operator token", "", hint="The operator token of this console")
            self.take = gui.add_button("Take control", icon=viser.Icon.LOCK_OPEN)
            self.release = gui.add_button("Release control", icon=viser.Icon.LOCK, visible=False)
        self.take.on_click(self._on(lambda e: actions.take_control(self.cid, self.token.value)))
        self.release.on_click(self._on(lambda e: actions.release_control(self.cid)))
        tabs = gui.add_tab_group(order=3)
        with tabs.add_tab("Controls", viser.Icon.ADJUSTMENTS):
            self._build_controls(info)
        with tabs.add_tab("Plots", viser.Icon.CHART_LINE):
            self.plots = PlotsView(gui, info.nq)
        with tabs.add_tab("Faults", viser.Icon.ALERT_TRIANGLE):
            self.faults = gui.add_markdown("No faults.")
        if info.simulated:
            with tabs.add_tab("Sim world", viser.Icon.WORLD):
                self._build_world()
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

    def _build_controls(self, info: PanelInfo) -> None:
        gui, a, cid = self.client.gui, self.actions, self.cid
        self.mode = self._input(gui.add_dropdown("Mode", MODES, initial_value="hold"))
        self.axis = self._input(gui.add_dropdown("Axis (adapt, push)", AXES, initial_value="x"))
        lim = MAX_TARGET_FORCE_N
        self.target = self._input(gui.add_number("Target force [N]", 0.0, min=-lim, max=lim, step=0.5))

        def send_mode(_: Any) -> None:
            a.set_mode(cid, self.mode.value, self.axis.value, float(self.target.value))

        for h in (self.mode, self.axis, self.target):
            h.on_update(self._on(send_mode))
        self._build_gains(info.preset_names)
        self._build_arm(info.recording_hint)

    def _build_gains(self, preset_names: tuple[str, ...]) -> None:
        gui, a, cid = self.client.gui, self.actions, self.cid
        k_lo, k_hi = GAIN_BOUNDS["stiffness_n_per_m"]
        self.k_slider: list[Any] = []
        self.k_number: list[Any] = []
        with gui.add_folder("Stiffness K [N/m]"):
            for i, ax in enumerate(AXES):
                s = self._input(
                    gui.add_slider(
                        f"log10 K{ax}", min=LOG_K_MIN, max=LOG_K_MAX, step=0.01, initial_value=LOG_K_MIN,
                        hint="10 .. 100000 N/m on a log scale; the left end is 0",
                    )
                )  # fmt: skip
                n = self._input(gui.add_number(f"K{ax} [N/m]", 0.0, min=k_lo, max=k_hi, step=1.0))
                s.on_update(self._on(lambda e, i=i: self._send_k(i, k_from_slider(float(e.target.value)))))
                n.on_update(self._on(lambda e, i=i: self._send_k(i, float(e.target.value))))
                self.k_slider.append(s)
                self.k_number.append(n)
        d_lo, d_hi = GAIN_BOUNDS["damping_ns_per_m"]
        m_lo, m_hi = GAIN_BOUNDS["mass_kg"]
        self.damping = self._input(gui.add_vector3("Damping D [N s/m]", (0.0,) * 3, min=(d_lo,) * 3, max=(d_hi,) * 3))
        self.mass = self._input(gui.add_vector3("Virtual mass M [kg]", (1.0,) * 3, min=(m_lo,) * 3, max=(m_hi,) * 3))
        self.damping.on_update(self._on(lambda e: a.set_gains(cid, "damping_ns_per_m", tuple(e.target.value))))
        self.mass.on_update(self._on(lambda e: a.set_gains(cid, "mass_kg", tuple(e.target.value))))
        names = preset_names or ("(none)",)
        self.preset = self._input(gui.add_dropdown("Preset", names, initial_value=names[0]))
        self.apply = self._input(gui.add_button("Apply preset gains"))
        self.apply.on_click(self._on(lambda e: a.apply_preset(cid, self.preset.value)))

    def _build_arm(self, recording_hint: str) -> None:
        """Enable, disable, reset; recording start and stop."""
        gui, a, cid = self.client.gui, self.actions, self.cid
        with gui.add_folder("Arm"):
            self.enable = self._input(gui.add_button("Enable", color="green", icon=viser.Icon.PLAYER_PLAY))
            self.disable = self._input(gui.add_button("Disable", icon=viser.Icon.PLAYER_PAUSE))
            self.reset = self._input(gui.add_button("Reset faults", icon=viser.Icon.REFRESH))
        for h, act in ((self.enable, "enable"), (self.disable, "disable"), (self.reset, "reset")):
            h.on_click(self._on(lambda e, act=act: a.arm_action(cid, act)))
        with gui.add_folder("Recording"):
            self.rec_start = self._input(gui.add_button("Start recording", icon=viser.Icon.PLAYER_RECORD))
            self.rec_stop = self._input(gui.add_button("Stop recording", icon=viser.Icon.PLAYER_STOP))
            self.rec_info = gui.add_markdown(recording_hint)
        self.rec_start.on_click(self._on(lambda e: a.recording(cid, True)))
        self.rec_stop.on_click(self._on(lambda e: a.recording(cid, False)))

    def _send_k(self, i: int, k: float) -> None:
        self.actions.set_stiffness(self.cid, i, k)

    def _build_world(self) -> None:
        gui, a, cid = self.client.gui, self.actions, self.cid
        self.spring_k = self._input(
            gui.add_number(
                "Hand spring [N/m]",
                200.0,
                min=0.0,
                max=SPRING_STIFFNESS_BOUNDS[1],
                step=10.0,
                hint="Drag the gizmo at the hand",
            )
        )
        self.payload_kg = self._input(gui.add_number("Payload [kg]", 0.0, min=0.0, max=20.0, step=0.1))
        self.wall_on = self._input(gui.add_checkbox("Wall", False))
        self.wall_x = self._input(gui.add_number("Wall at x [m]", 0.6, min=-2.0, max=2.0, step=0.01))
        self.payload_kg.on_update(self._on(lambda e: a.world(cid, "payload", float(e.target.value))))
        wall = self._on(lambda e: a.world(cid, "wall", (bool(self.wall_on.value), float(self.wall_x.value))))
        self.wall_on.on_update(wall)
        self.wall_x.on_update(wall)

    # --- updates from the page --------------------------------------------------------------------
    def set_owned(self, owned: bool) -> None:
        """Enable the inputs for the control holder, disable them for a viewer."""
        for h in self.inputs:
            h.disabled = not owned
        self.take.visible = not owned
        self.token.visible = not owned
        self.release.visible = owned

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
