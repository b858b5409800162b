"""Push mode's free-space warning: in free space a push runs the hand on until the reach limit.

push integrates the force error (``controller.modes``): with no contact to push back, the hand keeps moving
along the axis at F/D. ``PushWatch.update`` says so when the arm has been pushing (enabled, mode push, a
non-zero target) for ``NO_CONTACT_S`` of loop time without a contact, a contact being a force along the axis
that opposes the target by at least ``CONTACT_SHARE`` of it.
"""

from __future__ import annotations

from controller.types import Snapshot, axis_index

#: Loop time without a contact after which push mode warns [s].
NO_CONTACT_S = 1.0
#: A contact: the force along the push axis opposes the target by at least this share of it.
CONTACT_SHARE = 0.5


class PushWatch:
    """Fed every status pass by the page (one thread)."""

    def __init__(self) -> None:
        self._key: tuple[str, float] | None = None
        self._contact_t_s = 0.0
        self._warned = False

    def update(self, snap: Snapshot) -> tuple[str | None, bool]:
        """(the warning for ``snap``, None when there is none; whether it is new since the last contact)."""
        m = snap.step.mode
        if m.mode != "push" or m.target_force_n == 0.0 or not snap.enabled or snap.step.replay is not None:
            self._key = None
            return None, False
        i = axis_index(m.axis)
        if self._key != (m.axis, m.target_force_n):
            self._key, self._contact_t_s, self._warned = (m.axis, m.target_force_n), snap.t_s, False
        sign = 1.0 if m.target_force_n > 0 else -1.0
        if float(snap.step.force_n[i]) * sign <= -CONTACT_SHARE * abs(m.target_force_n):
            self._contact_t_s, self._warned = snap.t_s, False
            return None, False
        alone_s = snap.t_s - self._contact_t_s
        if alone_s < NO_CONTACT_S:
            return None, False
        d = float(snap.step.gains.damping_ns_per_m[i])
        speed = f" at about {100.0 * abs(m.target_force_n) / d:.0f} cm/s" if d > 0 else ""
        text = (
            f"push {'+' if sign > 0 else '-'}{m.axis} {abs(m.target_force_n):g} N: no contact for {alone_s:.1f} s. The"
            f" hand keeps moving along {'+' if sign > 0 else '-'}{m.axis}{speed} toward the reach limit; press STOP or"
            " change the mode."
        )
        new, self._warned = not self._warned, True
        return text, new
