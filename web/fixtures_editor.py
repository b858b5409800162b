"""The Fixtures tab: the virtual fixtures listed and edited on the page (the 3D view draws them:
``web.fixtures_panel``).

``FixturesEditor`` is one browser's tab: the list (names, points, normals, the box), a keep-out plane to add
(name, point, normal into the allowed side; "Use the hand's position" fills the point), a plane to remove, and
the keep-in box to set or remove. ``web.fixture_edits`` carries the edits out through the port.
"""

from __future__ import annotations

from collections.abc import Callable
from html import escape
from typing import Any, Protocol

import numpy as np
import viser

from controller.commands import FixturesConfig
from hardware.values import Vec3

NONE = "(no plane)"


class FixtureActions(Protocol):
    def add_plane(self, client_id: int, name: str, point_m: Vec3, normal: Vec3) -> None: ...
    def remove_plane(self, client_id: int, name: str) -> None: ...
    def set_box(self, client_id: int, box: tuple[Vec3, Vec3] | None) -> None: ...


def _vec(v: Any) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def fixtures_markdown(config: FixturesConfig, names: tuple[str, ...]) -> str:
    """The fixtures in force as a table (names escaped: they may come from any front end)."""
    rows = [
        f"| {escape(n)} | {', '.join(f'{c:.3f}' for c in p.point_m)} | {', '.join(f'{c:.2f}' for c in p.normal)} |"
        for n, p in zip(names, config.planes, strict=True)
    ]
    planes = "No keep-out planes." if not rows else "| plane | point [m] | normal |\n|---|---|---|\n" + "\n".join(rows)
    b = config.box
    box = "No keep-in box." if b is None else f"Keep-in box: min {b.min_m} m, max {b.max_m} m."
    return f"{planes}\n\n{box}"


class FixturesEditor:
    """Built inside the tab's context; ``on`` wraps callbacks (browser events only), ``keep`` registers inputs
    only the control holder may use."""

    def __init__(
        self,
        gui: viser.GuiApi,
        cid: int,
        actions: FixtureActions,
        on: Callable[[Any], Any],
        keep: Callable[[Any], Any],
    ) -> None:
        a = actions
        self.listing = gui.add_markdown("No keep-out planes.\n\nNo keep-in box.")
        self._shown: tuple[FixturesConfig, tuple[str, ...]] | None = None
        self.hand_m: Vec3 = (0.0, 0.0, 0.0)
        with gui.add_folder("Add a keep-out plane"):
            self.name = keep(gui.add_text("Plane name", "table", hint="1-32 characters, unique"))
            self.point = keep(gui.add_vector3("Point [m]", (0.5, 0.0, 0.0), step=0.001))
            self.normal = keep(gui.add_vector3("Normal (into the allowed side)", (0.0, 0.0, 1.0), step=0.1))
            self.at_hand = keep(gui.add_button("Use the hand's position", icon=viser.Icon.HAND_FINGER))
            self.add = keep(gui.add_button("Add plane", icon=viser.Icon.PLUS))
        with gui.add_folder("Remove a keep-out plane"):
            self.which = keep(gui.add_dropdown("Plane to remove", (NONE,)))
            self.remove = keep(gui.add_button("Remove plane", icon=viser.Icon.TRASH))
        with gui.add_folder("Keep-in box"):
            self.box_min = keep(gui.add_vector3("Box min [m]", (0.2, -0.4, -0.2), step=0.001))
            self.box_max = keep(gui.add_vector3("Box max [m]", (0.8, 0.4, 0.5), step=0.001))
            self.set = keep(gui.add_button("Set box", icon=viser.Icon.BOX))
            self.clear = keep(gui.add_button("Remove box", icon=viser.Icon.TRASH))
        self.at_hand.on_click(on(lambda e: self._point_at_hand()))
        self.add.on_click(on(lambda e: self._add(a, cid)))
        self.remove.on_click(on(lambda e: a.remove_plane(cid, self.which.value)))
        self.set.on_click(on(lambda e: a.set_box(cid, (_vec(self.box_min.value), _vec(self.box_max.value)))))
        self.clear.on_click(on(lambda e: a.set_box(cid, None)))

    def _add(self, a: FixtureActions, cid: int) -> None:
        a.add_plane(cid, self.name.value, _vec(self.point.value), _vec(self.normal.value))

    def _point_at_hand(self) -> None:
        self.point.value = tuple(round(c, 3) for c in self.hand_m)  # type: ignore[misc,assignment]

    def show(self, config: FixturesConfig, names: tuple[str, ...], hand_m: np.ndarray) -> None:
        """The fixtures in force into the list and the remove dropdown (when they changed); the hand's position."""
        self.hand_m = _vec(hand_m)
        if self._shown == (config, names):
            return
        self._shown = (config, names)
        self.listing.content = fixtures_markdown(config, names)
        self.which.options = names or (NONE,)
