"""The ``/events`` a recording derives from the state stream itself (they travel in the state, like the faults):
the stability guard's ``stability_active`` / ``stability_relaxed`` when it starts or stops acting, and the contact
detector's ``collision`` when it reports a hit link (naming it, with the residual and the thresholds per joint [N m]
and the hand force [N] of that tick) and ``collision_cleared`` when the link clears (a reset)."""

from __future__ import annotations

from typing import Any

from controller.types import Snapshot


class StateEvents:
    """Remembers what the last snapshot showed; ``of`` returns the events the next one starts."""

    def __init__(self) -> None:
        self._stability_active = False
        self._link: str | None = None

    def of(self, snap: Snapshot) -> list[dict[str, Any]]:
        """The events ``snap`` starts (usually none)."""
        out: list[dict[str, Any]] = []
        stab, c = snap.step.stability, snap.step.collision
        at = {"t_s": snap.t_s, "tick": snap.tick}
        if stab.active != self._stability_active:
            self._stability_active = stab.active
            event = "stability_active" if stab.active else "stability_relaxed"
            out.append({"event": event, **at, "damping_scale": stab.damping_scale})
        link = None if c is None else c.link
        if link != self._link:
            self._link = link
            if c is None or link is None:
                out.append({"event": "collision_cleared", **at})
            else:
                residual = [float(x) for x in c.residual_nm]
                threshold = [float(x) for x in c.threshold_nm]
                hit = {"link": link, "residual_nm": residual, "threshold_nm": threshold, "hand_n": float(c.hand_n)}
                out.append({"event": "collision", **at, **hit})
        return out
