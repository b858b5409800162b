"""The Controls tab of one browser's panel: mode, axis, push target; stiffness, damping, mass; the mode's own
gains; contact detection (``web.collision_panel``); enable and disable; recording. Its handles are the panel's
(``web.panel.ClientPanel`` keeps them).

Numbers are entered raw (no min/max in the browser, which would clamp -5 to 0 or drop 500000 silently): the
page checks each against the bounds the API uses and refuses a bad one with a message naming them, changing
nothing (``web.actions``). Stiffness has a log slider per axis whose labels are in N/m, its left end named 0,
beside the exact entry in N/m. A mode change loads that mode's gains in the loop; "Restore ... gains" reloads
them after edits (there are no separately named presets, so a label never disagrees with the mode).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol

import viser

from controller.types import AXES, MODES
from web.collision_panel import CollisionActions, CollisionControls

#: The stiffness slider spans 10^LOG_K_MIN .. 10^LOG_K_MAX N/m; below LOG_K_ZERO_BELOW it means K = 0.
LOG_K_MIN, LOG_K_ZERO_BELOW, LOG_K_MAX = 0.4, 1.0, 5.0
#: The slider's labels: N/m at decades, its left end named 0.
K_MARKS = ((LOG_K_MIN, "0"), (1.0, "10"), (2.0, "100"), (3.0, "1k"), (4.0, "10k"), (5.0, "100k"))
PUSH_NOTE = (
    "_push_: the hand moves along the axis (+ for a positive target) at F/D (10 N with D = 200 N s/m: 5 cm/s) until"
    " a contact pushes back with the target force; in free space it keeps going to the reach limit, so the page"
    " warns when no contact is met within a second."
)


def k_from_slider(x: float) -> float:
    """Stiffness [N/m] for a log10 slider position; below LOG_K_ZERO_BELOW it is 0."""
    return 0.0 if x < LOG_K_ZERO_BELOW else round(10.0**x, 1)


def slider_from_k(k_n_per_m: float) -> float:
    """The log10 slider position of a stiffness [N/m] (0 -> the slider's left end)."""
    if k_n_per_m < 10.0**LOG_K_ZERO_BELOW:
        return LOG_K_MIN
    return round(min(LOG_K_MAX, math.log10(k_n_per_m)), 2)


class TabActions(CollisionActions, Protocol):
    """What the tab asks of the page (``web.panel.Actions`` has all of it)."""

    def set_mode(self, client_id: int, mode: str, axis: str, target_force_n: float) -> None: ...
    def set_gains(self, client_id: int, name: str, value: tuple[float, float, float]) -> None: ...
    def set_stiffness(self, client_id: int, axis: int, k_n_per_m: float) -> None: ...
    def restore_gains(self, client_id: int) -> None: ...
    def arm_action(self, client_id: int, action: str) -> None: ...
    def recording(self, client_id: int, start: bool) -> None: ...


class ControlsTab:
    """Built inside the tab's context. ``on`` wraps a callback (browser events only); ``keep`` registers an input
    that only the control holder may use."""

    def __init__(
        self,
        gui: viser.GuiApi,
        cid: int,
        actions: TabActions,
        on: Callable[[Any], Any],
        keep: Callable[[Any], Any],
        recording_hint: str,
    ) -> None:
        a = actions
        self.mode = keep(gui.add_dropdown("Mode", MODES, initial_value="hold"))
        self.axis = keep(gui.add_dropdown("Axis (adapt, push)", AXES, initial_value="x"))
        self.target = keep(gui.add_number("Target force [N]", 0.0, step=0.5, hint="push only: +-100 N"))
        gui.add_markdown(PUSH_NOTE)

        def send_mode(_: Any) -> None:
            a.set_mode(cid, self.mode.value, self.axis.value, float(self.target.value))

        for h in (self.mode, self.axis, self.target):
            h.on_update(on(send_mode))
        self.k_slider: list[Any] = []
        self.k_number: list[Any] = []
        with gui.add_folder("Stiffness K [N/m]"):
            for i, ax in enumerate(AXES):
                s = keep(
                    gui.add_slider(
                        f"K{ax} (log, N/m)", min=LOG_K_MIN, max=LOG_K_MAX, step=0.01, initial_value=LOG_K_MIN,
                        marks=K_MARKS, hint="10 .. 100000 N/m on a log scale; the left end is 0 (free)",
                    )
                )  # fmt: skip
                n = keep(gui.add_number(f"K{ax} [N/m]", 0.0, step=1.0, hint="0 .. 100000 N/m"))
                s.on_update(on(lambda e, i=i: a.set_stiffness(cid, i, k_from_slider(float(e.target.value)))))
                n.on_update(on(lambda e, i=i: a.set_stiffness(cid, i, float(e.target.value))))
                self.k_slider.append(s)
                self.k_number.append(n)
        self.damping = keep(gui.add_vector3("Damping D [N s/m]", (0.0,) * 3, hint="0 .. 10000 N s/m per axis"))
        self.mass = keep(gui.add_vector3("Virtual mass M [kg]", (1.0,) * 3, hint="0.1 .. 100 kg per axis"))
        self.damping.on_update(on(lambda e: a.set_gains(cid, "damping_ns_per_m", tuple(e.target.value))))
        self.mass.on_update(on(lambda e: a.set_gains(cid, "mass_kg", tuple(e.target.value))))
        self.restore = keep(gui.add_button("Restore the gains of hold", icon=viser.Icon.ARROW_BACK_UP))
        self.restore.on_click(on(lambda e: a.restore_gains(cid)))
        self.collision = CollisionControls(gui, cid, a, on, keep)
        with gui.add_folder("Arm"):
            self.enable = keep(gui.add_button("Enable", color="green", icon=viser.Icon.PLAYER_PLAY))
            self.disable = keep(gui.add_button("Disable", icon=viser.Icon.PLAYER_PAUSE))
        self.enable.on_click(on(lambda e: a.arm_action(cid, "enable")))
        self.disable.on_click(on(lambda e: a.arm_action(cid, "disable")))
        with gui.add_folder("Recording"):
            self.rec_start = keep(gui.add_button("Start recording", icon=viser.Icon.PLAYER_RECORD))
            self.rec_stop = keep(gui.add_button("Stop recording", icon=viser.Icon.PLAYER_STOP))
            self.rec_info = gui.add_markdown(recording_hint)
        self.rec_start.on_click(on(lambda e: a.recording(cid, True)))
        self.rec_stop.on_click(on(lambda e: a.recording(cid, False)))
