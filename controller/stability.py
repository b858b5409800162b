"""The stability guard: detects a sustained oscillation of the interaction force and adds damping until it stops.

Method (docs/stability.md says why): a swing detector on each axis of the force estimate (a Schmitt peak
detector: a swing is the force turning back by more than ``SWING_N``; ``SWING_CURRENT_N`` with the noisier
force from motor currents). ``SWINGS`` swings in a row, each
within ``HALF_PERIOD_MAX_S`` of the previous one, are an oscillation (>= 5 Hz: faster than a person pushes,
the band where admittance control against a stiff contact goes unstable). A push, a release or a single
bump is at most two swings and is left alone.

While it oscillates the damping scale s grows (``RAMP_PER_S``, up to ``MAX_DAMPING_SCALE``) and the stiffness
scale is 1/s (down to ``MIN_STIFFNESS_SCALE``); ``QUIET_S`` after the last swing it relaxes exponentially
(``RELAX_TAU_S``): to 1 once the contact is gone (|F| < ``CONTACT_N``), else only to the scale at which the
oscillation stopped, so a stiff contact that needs it keeps its damping. The scales enter the law as an
extra force on the admittance input, ``-(s - 1) D v + (1 - k) K x`` (per axis, the extra damping capped so the
explicit term stays stable), so a changing scale never steps the set-point (no sudden motion on gain changes).
Per tick: a few scalar multiply-adds, no allocation (the state value is rebuilt only when it changes).
"""

from __future__ import annotations

import math

import numpy as np

from controller.types import Floats, Gains, MutableFloats, StabilityState

#: Bounds of the scales (one source: the API, the docs and the tests read them here).
MAX_DAMPING_SCALE = 10.0
MIN_STIFFNESS_SCALE = 0.2
#: A swing: the force turns back by more than this [N] (force from the wrist sensor).
SWING_N = 1.0
#: The same with the force from motor currents, whose estimate wanders by +-5 N at rest and rings after a push
#: (12 and 16 N raised the damping in a plain follow push on seeds 0-2; 20 N did not).
SWING_CURRENT_N = 20.0
#: Swings closer than this in time belong to one oscillation [s] (a half period: >= 5 Hz).
HALF_PERIOD_MAX_S = 0.1
#: The detector sees the force through a one-pole low-pass at this corner [Hz] (tick-to-tick noise is no swing).
DETECT_CUTOFF_HZ = 40.0
#: Consecutive swings that make an oscillation.
SWINGS = 4
#: A swing smaller than this fraction of the previous one: the oscillation is dying out, the scale stops growing.
DECAY_RATIO = 0.8
#: While oscillating, the damping scale grows as exp(RAMP_PER_S t).
RAMP_PER_S = 5.0
#: No swing for this long: stable again, the scale relaxes [s].
QUIET_S = 0.5
#: Time constant of the relaxation [s].
RELAX_TAU_S = 3.0
#: Above this force [N] the contact is still there: relax only to the scale that stopped the oscillation.
CONTACT_N = 5.0
#: The extra damping stays within (s - 1) D dt / M <= STEP_DAMPING (explicit term, any gains).
STEP_DAMPING = 0.5
#: The scale counts as back at 1 below 1 + this.
RELAXED_EPS = 1e-3


class StabilityGuard:
    """The guard of one controller (module doc). ``observe`` each active tick, ``add_force`` into the law."""

    def __init__(self, gains: Gains, enabled: bool = True, swing_n: float = SWING_N) -> None:
        self.enabled = enabled
        self.swing_n = swing_n
        self._a, self._a_dt = 0.0, -1.0  # the detector's low-pass coefficient, for the period it was made for
        self.set_gains(gains)
        self.reset()

    def set_gains(self, gains: Gains) -> None:
        self._m = list(gains.mass_kg)
        self._d = list(gains.damping_ns_per_m)
        self._k = list(gains.stiffness_n_per_m)

    def set_enabled(self, enabled: bool) -> None:
        """On or off; off drops the scales to 1 (an explicit operator choice)."""
        self.enabled = enabled
        self.reset()

    def reset(self) -> None:
        """Scales back to 1, detector cleared (the arm is not under admittance control)."""
        self.damping_scale = 1.0
        self._needed = 1.0
        self._t = 0.0
        self._osc_t = -math.inf
        self._dir = [0, 0, 0]
        self._ext = [0.0, 0.0, 0.0]
        self._swing_t = [-math.inf] * 3
        self._count = [0, 0, 0]
        self._amp = [0.0, 0.0, 0.0]
        self._lp = [0.0, 0.0, 0.0]
        self._quiet_t = -math.inf
        self._state = StabilityState(self.enabled, False, 1.0, 1.0)

    @property
    def stiffness_scale(self) -> float:
        return max(MIN_STIFFNESS_SCALE, 1.0 / self.damping_scale)

    @property
    def state(self) -> StabilityState:
        """The guard's state as a frozen value (the same object while nothing changes)."""
        s = self._state
        if s.damping_scale != self.damping_scale or s.enabled != self.enabled:
            active = self.damping_scale > 1.0
            self._state = StabilityState(self.enabled, active, self.damping_scale, self.stiffness_scale)
        return self._state

    def observe(self, force_n: Floats, dt_s: float) -> None:
        """One tick of the detector on the force (3,) [N] and the scale's adaptation."""
        if not self.enabled:
            return
        self._t += dt_s
        t = self._t
        f = force_n.tolist() if isinstance(force_n, np.ndarray) else force_n
        if dt_s != self._a_dt:
            self._a, self._a_dt = dt_s / (dt_s + 1.0 / (2.0 * math.pi * DETECT_CUTOFF_HZ)), dt_s
        a, lp, ext, dirs = self._a, self._lp, self._ext, self._dir
        for i in range(3):
            y = lp[i] = lp[i] + a * (f[i] - lp[i])
            d = dirs[i]
            if d != 0 and (y - ext[i]) * d > 0.0:  # still going the same way: _swing's own first case, inline
                ext[i] = y
                continue
            self._swing(i, y, t)
        if t - self._osc_t < HALF_PERIOD_MAX_S:
            self.damping_scale = min(MAX_DAMPING_SCALE, self.damping_scale * math.exp(RAMP_PER_S * dt_s))
            self._needed = self.damping_scale
        elif self.damping_scale > 1.0 and t - self._quiet_t > QUIET_S:
            contact = f[0] * f[0] + f[1] * f[1] + f[2] * f[2] > CONTACT_N * CONTACT_N
            floor = self._needed if contact else 1.0
            if not contact:
                self._needed = 1.0
            s = floor + (self.damping_scale - floor) * math.exp(-dt_s / RELAX_TAU_S)
            self.damping_scale = 1.0 if s < 1.0 + RELAXED_EPS else s

    def _swing(self, i: int, y: float, t: float) -> None:
        """The Schmitt peak detector of axis ``i``: count swings larger than ``SWING_N``."""
        d, ext = self._dir[i], self._ext[i]
        if d == 0:
            self._dir[i], self._ext[i] = 1, y
            return
        if (y - ext) * d > 0.0:
            self._ext[i] = y
            return
        if (ext - y) * d <= self.swing_n:
            return
        amp, prev = abs(ext - y), self._amp[i]
        self._dir[i], self._ext[i], self._amp[i] = -d, y, amp
        self._count[i] = self._count[i] + 1 if t - self._swing_t[i] <= HALF_PERIOD_MAX_S else 1
        self._swing_t[i] = t
        if self._count[i] >= SWINGS:
            self._quiet_t = t  # still oscillating: no relaxing yet
            if amp >= DECAY_RATIO * prev:  # not dying out: more damping
                self._osc_t = t

    def add_force(self, x_m: Floats, v_m_s: Floats, dt_s: float, u: MutableFloats) -> None:
        """Add the scales' effect to the law input ``u`` (3,) [N]: -(s - 1) D v + (1 - k) K x, per axis;
        x_m, v_m_s: the admittance offset [m] and its velocity [m/s]."""
        s = self.damping_scale
        if s == 1.0:
            return
        k = 1.0 - self.stiffness_scale
        for i in range(3):
            extra = min((s - 1.0) * self._d[i], STEP_DAMPING * self._m[i] / dt_s)
            u[i] += k * self._k[i] * float(x_m[i]) - extra * float(v_m_s[i])
