"""Whole-arm contact detection on the operator page (``controller.collision``): its settings in the Controls tab
(on or off, the reflex, the sensitivity: the control holder's inputs, as the mode's), its state in the status
details (off, armed, retracting, the hit link until reset) and the residual per joint against its threshold as bars
(one HTML block per panel, in the Plots tab). The status pass redraws the bars at its rate (``STATUS_PERIOD_S``),
and only when what they show changed at their resolution (``BAR_STEPS``): never per tick. The hit link is also
marked red on the 3D arm (``web.link_highlight``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from html import escape
from typing import Any, Protocol

import viser

from controller.collision_values import COLLISION_REACTIONS, SENSITIVITY_BOUNDS, CollisionStatus
from controller.types import Snapshot

#: A bar's resolution: its length in steps of 1/BAR_STEPS of the threshold (finer changes are not re-sent).
BAR_STEPS = 50
#: Bar colours by residual / threshold: below WARN_RATIO green, below 1 orange, at or over it red.
WARN_RATIO = 0.6
GREEN, ORANGE, RED = "#2e9e4f", "#e08a1e", "#d62828"
BARS_ID = "wp-collision-bars"
NO_DETECTOR = f'<div id="{BARS_ID}"><small>Contact detection: no state from the controller.</small></div>'


class CollisionActions(Protocol):
    """What the panel asks of the page (``web.actions.PanelActions.set_collision``)."""

    def set_collision(self, client_id: int, enabled: bool, reaction: str, sensitivity: float) -> None: ...


class CollisionControls:
    """The settings' inputs, built inside the Controls tab; ``keep`` registers an input only the holder may use."""

    def __init__(
        self,
        gui: viser.GuiApi,
        cid: int,
        actions: CollisionActions,
        on: Callable[[Any], Any],
        keep: Callable[[Any], Any],
    ) -> None:
        lo, hi = SENSITIVITY_BOUNDS
        with gui.add_folder("Contact detection"):
            self.enabled = keep(gui.add_checkbox("Detect contacts", True, hint="Whole-arm contact detection"))
            self.reaction = keep(
                gui.add_dropdown(
                    "Reaction", COLLISION_REACTIONS, initial_value="stop",
                    hint="stop: latch the fault; retract: back off 10 mm first, then latch",
                )
            )  # fmt: skip
            self.sensitivity = keep(
                gui.add_slider(
                    "Sensitivity", min=lo, max=hi, step=0.05, initial_value=1.0,
                    hint=f"{lo:g} .. {hi:g}; higher: lower thresholds (1: the default margin)",
                )
            )  # fmt: skip

        def send(_: Any) -> None:
            actions.set_collision(
                cid, bool(self.enabled.value), str(self.reaction.value), float(self.sensitivity.value)
            )

        for h in (self.enabled, self.reaction, self.sensitivity):
            h.on_update(on(send))

    def show(self, c: CollisionStatus | None, assign: Callable[[Any, Any], None]) -> None:
        """Mirror the setting in force into the inputs (``assign`` leaves an input the browser just changed)."""
        if c is None:
            return
        assign(self.enabled, c.enabled)
        assign(self.reaction, c.reaction)
        assign(self.sensitivity, round(c.sensitivity, 2))


def collision_line(snap: Snapshot) -> str:
    """The detector's state for the status details (markdown)."""
    c = snap.step.collision
    if c is None:
        return "contact detection: no state"
    if c.retracting:
        return f"contact detection **RETRACTING** from a contact on {escape(c.link or '?')}"
    if c.link is not None:
        return f"contact detection: **CONTACT on {escape(c.link)}** (Reset faults to clear)"
    if not c.enabled:
        return "contact detection **off**"
    state = "armed" if c.armed else "on, not armed (drives disabled or settling)"
    return f"contact detection {state} · {c.reaction} · sensitivity x{c.sensitivity:.2f}"


def _ratio(value: float, threshold: float) -> float | None:
    """|value| / threshold in steps of 1/BAR_STEPS, capped at 1; None when there is no threshold to compare with."""
    if not (math.isfinite(value) and math.isfinite(threshold)) or threshold <= 0.0:
        return None
    return min(1.0, round(abs(value) / threshold * BAR_STEPS) / BAR_STEPS)


def _bar(label: str, ratio: float | None, hit: bool) -> str:
    if ratio is None:
        fill, colour = 0.0, GREEN
    else:
        fill, colour = ratio, RED if ratio >= 1.0 or hit else ORANGE if ratio >= WARN_RATIO else GREEN
    text = "-" if ratio is None else f"{ratio:.0%}"
    return (
        f'<div style="display:flex;align-items:center;gap:4px;font-size:11px;margin:1px 0">'
        f'<span style="width:3.2em">{label}</span>'
        f'<span style="flex:1;height:8px;background:#e4e4e4;border-right:2px solid #555;position:relative">'
        f'<span data-ratio="{text}" style="position:absolute;left:0;top:0;bottom:0;width:{100 * fill:.0f}%;'
        f'background:{colour}"></span></span><span style="width:3em;text-align:right">{text}</span></div>'
    )


def bars_html(c: CollisionStatus | None) -> str:
    """The residual of each joint and the hand force, each as a fraction of its threshold (the bar's right end)."""
    if c is None:
        return NO_DETECTOR
    hit = c.link is not None
    rows = [
        _bar(f"j{i + 1}", _ratio(float(r), float(t)), hit)
        for i, (r, t) in enumerate(zip(c.residual_nm, c.threshold_nm, strict=False))
    ]
    rows.append(_bar("hand", _ratio(float(c.hand_n), float(c.hand_threshold_n)), hit and c.link == "hand"))
    head = "Contact residual / threshold" + ("" if c.armed else " (not armed)")
    return f'<div id="{BARS_ID}"><small><b>{head}</b></small>{"".join(rows)}</div>'
