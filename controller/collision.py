"""Whole-arm contact detection (issue 23): the external joint torque no hand force explains, against per-joint
thresholds, and the Cartesian hand threshold; the reflex (stop or retract) is the controller's
(``controller.controller``, ``controller.retract``).

The residual, per joint [N m], from the momentum observer's external torque tau (``CurrentForce``, before its dead
zone), low-passed at ``RESIDUAL_CUTOFF_HZ``:
- with the wrist sensor, r = tau - Jv^T F_m, F_m the sensor's force through the observer's own lag: the raw reading
  taken back out of the sensor's low-pass, then a first-order step of gain K_O dt per tick (``check``), so that a
  hand push leaves little transient in r (a payload change moves the sensor's estimate at once: ``shift``);
- from currents alone, r = (I - Jv^T (Jv Jv^T + lambda^2 I)^-1 Jv) tau, the part of tau outside the range of Jv^T:
  what no force at the hand can cause. On the WorkPartner the hand is the wrist centre, on the axes of joints 4
  and 5, so that range is every torque on joints 1-3: a contact on links 1-3 reads exactly as some hand force
  (which then meets the hand threshold); only contacts that load the wrist joints show as off the hand (README,
  "Whole-arm contact").
Thresholds: ``margin`` = ``BASE_MARGIN / sensitivity`` times each joint's breakaway friction band (the widest
``blind_band_nm`` the estimator reports, the one before a joint has moved; the narrower rest-memory band it reports
after a motion is not a bound on tau: measured 7 N m on the shoulder as a joint starts, over its 0.75 N m), through
the same projection for the currents' residual (|P| band: the band's worst case on each joint), at least
``FLOOR_NM``; or the settings' ``collision_threshold_nm``. What sets the margin is the observer's noise (p = M dq:
the reflected rotor inertia times the velocity readout's quantum, +-4 N m per tick on the shoulder) and the
sensor-observer mismatch under hand jabs: the quiet runs' worst residual was 0.9 of these thresholds
(tests/collision_quiet.py). A residual over its threshold for ``CONFIRM_TICKS`` consecutive ticks is a
contact; the link named is the one the most distal joint moves whose residual is over ``NAMING_FRACTION`` of its
threshold (``link{i + 1}``), ``hand`` for the hand threshold. One compiled call per tick
(``controller._chain.collision_residual``; ``controller.collision_reference.residual_reference`` is its arithmetic
in Python, compared bit for bit in tests/test_collision_kernel.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

import controller._chain as _chain
from controller.collision_values import CollisionSetting, CollisionStatus
from controller.config import ControllerConfig
from controller.force import lowpass_alpha

#: The friction band's multiplier at sensitivity 1 (the thresholds' margin over what friction can hide).

BASE_MARGIN = 3.5
#: No joint's threshold is lower than this [N m] (a joint whose model has no friction band).
FLOOR_NM = 0.3
#: Corner of the low-pass on the residual [Hz]: the observer's torque carries the velocity readout's quantisation
#: (p = M dq, the reflected rotor inertia times a count per tick: single-tick spikes of ~5 N m on the elbow).
RESIDUAL_CUTOFF_HZ = 30.0
#: After the observer (re)starts, the detector watches this long before it may stop the arm [s] (7 of the observer's
#: time constants at K_O = 150 /s: its first estimate is a one-sample torque balance, 31 N m off on the shoulder
#: with a push on).
WARMUP_S = 0.05
#: Ticks a residual must stay over its threshold to count (one noisy sample does not stop the arm).
CONFIRM_TICKS = 2
#: The link named is the one the most distal joint moves whose residual is over this fraction of its threshold when
#: the contact is confirmed (the joints nearer the base often cross first: they carry the longer lever).
NAMING_FRACTION = 0.5
#: The hit value ``check`` returns for the hand threshold (joints are 0 .. nq - 1).
HAND = -2
_new = object.__new__


class CollisionDetector:
    """The contact detector of one controller (module doc). ``check`` once per tick; ``status`` after it."""

    def __init__(self, nq: int, config: ControllerConfig, lam2: float, band_nm: Sequence[float]) -> None:
        self.nq = nq
        self._band = [float(b) for b in band_nm]
        if len(self._band) != nq:
            raise ValueError(f"band_nm must be {nq} friction bands [N m], got {len(self._band)}")
        self._filt = [0.0] * nq  # the low-passed residual [N m]
        self._alpha, self._alpha_dt = 1.0, -1.0
        self.links = tuple(f"link{i + 1}" for i in range(nq))
        over = config.collision_threshold_nm
        if over is not None and len(over) != nq:
            raise ValueError(f"collision_threshold_nm must be {nq} thresholds [N m], got {len(over)}")
        self._override = None if over is None else list(over)
        self.hand_threshold_n = config.collision_hand_n
        self.from_sensor = config.force_source == "sensor"
        self._lam2 = lam2
        self._fm = [0.0, 0.0, 0.0]  # the sensor's force through the observer's lag [N]
        self._y = [0.0, 0.0, 0.0]  # the sensor's filtered force of the last tick [N]
        self._over = 0
        self._base: list[float] | None = None  # the residual taken as zero since a re-bias under a push [N m]
        self._rebase = False
        self._warm_s = WARMUP_S
        self.link: str | None = None
        self.residual_nm: tuple[float, ...] = (0.0,) * nq
        self.set(CollisionSetting(config.collision, config.collision_reaction, config.collision_sensitivity))

    def set(self, setting: CollisionSetting) -> None:
        """The operator's setting (``CollisionSetting``): on or off, the reflex, the sensitivity."""
        self.setting = setting
        self.enabled = setting.enabled
        self.margin = BASE_MARGIN / setting.sensitivity
        self._restart()
        self.status = self._idle()

    def reset(self) -> None:
        """After the operator's reset: no link hit, the count restarted."""
        self.link = None
        self._restart()
        self.status = self._idle()

    def _restart(self) -> None:
        self._over = 0
        self._started = False
        self._filt[:] = [0.0] * self.nq
        self._warm_s = WARMUP_S

    def rebase(self) -> None:
        """The wrist sensor was re-tared where the hand may be pushed (``SensorRebias``): the tare takes the push as
        its zero, the observer still sees it. Once watching again (past ``WARMUP_S``), the residual then is taken as
        this arm's zero too (``_base``), as the tare assumes the hand free of anything but that push."""
        self._rebase = True
        self._restart()

    def unbase(self) -> None:
        """A tare with the hand free: no residual is taken as zero any more."""
        self._base = None
        self._rebase = False
        self._restart()

    def _idle(self) -> CollisionStatus:
        zeros = (0.0,) * self.nq
        thr = zeros if self._override is None else tuple(self._override)
        s = self.setting
        return CollisionStatus(s.enabled, False, s.reaction, s.sensitivity, self.margin, zeros, thr, 0.0,
                               self.hand_threshold_n, self.link)  # fmt: skip

    def shift(self, delta_n: Sequence[float]) -> None:
        """The sensor's filtered force was moved by delta_n [N] at once (a payload change): its last value moves with
        it, so the raw reading taken back out of the low-pass does not jump; the lagged copy follows at the
        observer's pace, as the observer's estimate follows the payload's torque."""
        y = self._y
        y[0], y[1], y[2] = y[0] + delta_n[0], y[1] + delta_n[1], y[2] + delta_n[2]

    def idle(self) -> None:
        """A tick the detector does not watch (the observer did not run): the count restarts."""
        if self._started:
            self._restart()
            self.status = self._idle()

    def check(
        self, J: np.ndarray, tau: list[float], force: list[float], f_mag: float, alpha: float, g: float, dt_s: float
    ) -> int:
        """One watched tick: J (6, nq) at q; tau: the observer's external torque [N m]; force: the hand's estimate
        [N] (the sensor's, low-passed by alpha per tick, or the currents'); f_mag: its length; g: the observer's
        gain per tick (K_O dt); dt_s: the period [s]. The joint (0 .. nq - 1) or ``HAND`` confirmed over its
        threshold, or -1."""
        if dt_s != self._alpha_dt:
            self._alpha, self._alpha_dt = lowpass_alpha(RESIDUAL_CUTOFF_HZ, dt_s), dt_s
        f: list[float] | None = None
        if self.from_sensor:
            y, fm = self._y, self._fm
            if not self._started:
                fm[0], fm[1], fm[2] = force
            else:  # the raw reading back out of the low-pass, then the observer's lag on it
                for a in range(3):
                    x = y[a] + (force[a] - y[a]) / alpha
                    fm[a] += g * (x - fm[a])
            y[0], y[1], y[2] = force
            f = fm
        self._started = True
        base = self._base
        if base is not None:
            tau = [t - b for t, b in zip(tau, base, strict=True)]
        out = _chain.collision_residual(
            J, tau, self._band, f, self._lam2, self.margin, FLOOR_NM, self._override, self._filt, self._alpha
        )
        if out is None:  # a singular hand Jacobian: nothing to tell a hand force from
            self._over = 0
            return -1
        res, thr, hit = out
        self.residual_nm = res
        if f_mag > self.hand_threshold_n:
            hit = HAND
        warm = self._warm_s > 0.0
        if warm:  # the observer (re)started: its first estimate is a one-sample balance, not yet a lag
            self._warm_s -= dt_s
            hit = -1
            if self._warm_s <= 0.0 and self._rebase:
                self._take_base()
        self._over = self._over + 1 if hit != -1 else 0
        s = self.setting
        status = _new(CollisionStatus)
        status.__dict__.update(
            {"enabled": True, "armed": not warm, "reaction": s.reaction, "sensitivity": s.sensitivity,
             "margin": self.margin, "residual_nm": res, "threshold_nm": thr, "hand_n": f_mag,
             "hand_threshold_n": self.hand_threshold_n, "link": self.link, "retracting": False}
        )  # fmt: skip
        self.status = status
        return hit if self._over >= CONFIRM_TICKS else -1

    def _take_base(self) -> None:
        """The filtered residual now becomes the zero (``rebase``): added to the base, the filter shifted by it."""
        base = self._base if self._base is not None else [0.0] * self.nq
        filt = self._filt
        self._base = [b + r for b, r in zip(base, filt, strict=True)]
        filt[:] = [0.0] * self.nq
        self._rebase = False

    def describe(self, hit: int, joint_names: Sequence[str], force_n: float) -> str:
        """The fault's message for a confirmed ``hit`` (and the link it names, kept in ``link``)."""
        st = self.status
        if hit >= 0:  # the most distal joint over half its threshold now (a contact loads its joints together)
            ratio = [abs(st.residual_nm[i]) / st.threshold_nm[i] for i in range(self.nq)]
            hit = max(i for i in range(self.nq) if ratio[i] >= NAMING_FRACTION)
        if hit == HAND:
            self.link = "hand"
            self.status = replace(st, link="hand")
            return (
                f"collision at the hand (or a link the joint torques cannot tell from it): {force_n:.1f} N over the "
                f"hand threshold {self.hand_threshold_n:g} N"
            )
        self.link = self.links[hit]
        self.status = replace(st, link=self.link)
        over = [
            f"{joint_names[i]} {st.residual_nm[i]:+.1f} N m (threshold {st.threshold_nm[i]:.1f})"
            for i in range(self.nq)
            if abs(st.residual_nm[i]) > st.threshold_nm[i]
        ]
        return f"collision on {self.link} (estimated): residual {', '.join(over)}"

    def direction(self, J: np.ndarray, hit: int, tau: list[float], force: list[float]) -> list[float] | None:
        """The unit direction [base axes] the hand's set-point backs off along for ``retract``: where the external
        torque would move the hand (Jv tau_c; tau_c the residual with the sensor, the observer's whole tau from
        currents, whose residual has no hand component), the hand force's for a hand hit; None when it has none."""
        if hit == HAND:
            d = list(force)
        else:
            tc = self.residual_nm if self.from_sensor else tau
            d = (J[:3] @ np.asarray(tc)).tolist()
        norm = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        if not norm > 1e-9:
            return None
        return [d[0] / norm, d[1] / norm, d[2] / norm]
