"""``Controller``: one whole control tick (ARCHITECTURE.md), pure and deterministic.

step(state, request, dt): apply the request (mode switch re-anchors; gain changes are bumpless) ->
check the state (non-finite -> latched ``bad_state``, q_cmd stays the last finite pose) -> one FK + J
pass at the measured q -> force estimate (sensor or currents) -> force limit (latched ``force_limit``)
-> when not active (disabled, stopped, arm faults, latched faults) track the measured pose -> else the
admittance law on the task axes (the others hold) -> workspace guard -> DLS IK from the previous
command -> joint speed limit -> Step.

Refusals (thesis 4.2.5): a set-point outside the workspace or one IK cannot reach within ik_tol_m
(singularity, joint-limit margin) is dropped: the previous set-point is kept, the admittance state
is put back there with zero velocity, and a note says why. Design choice: persistent IK failure does
not latch a fault (the arm holds safely at the last good set-point and the push is simply refused);
a measured joint beyond its hard limit latches ``joint_limit``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

import controller._chain as _chain
from controller import safety
from controller.admittance import DT_MAX_S, DT_MIN_S
from controller.collision_values import RETRACT_DISTANCE_M, CollisionStatus
from controller.core import JOINT_LIMIT_TOL_RAD, ZERO3, ControllerCore
from controller.modes import law_input, preset_gains
from controller.retract import Retract
from controller.types import ControlRequest, Gains, ModeCommand, Step, axis_index, step_of
from hardware.base import ArmState, frozen_array


class Controller(ControllerCore):
    """The admittance controller of one arm (module doc): ``step`` runs one tick over ``ControllerCore``'s state.

    The tick's vectors are read-only arrays that are replaced, never changed in place, so a ``Step`` holds
    them as they are (no copies); the law's arithmetic on three axes runs on plain floats."""

    # --- the tick ----------------------------------------------------------------------------------
    def step(self, state: ArmState, request: ControlRequest | None, dt_s: float) -> Step:
        """One tick: the joint set-points for ``state`` (see module doc). dt_s: control period [s]."""
        if not (isinstance(dt_s, (float, int)) and DT_MIN_S <= dt_s <= DT_MAX_S):  # a tuple: no union made per call
            raise ValueError(f"dt_s must be within [{DT_MIN_S:g}, {DT_MAX_S:g}] s, got {dt_s!r}")
        if request is not None and not isinstance(request, ControlRequest):
            raise ValueError(f"request must be a ControlRequest or None, got {type(request).__name__}")
        dt = float(dt_s)
        notes: list[str] = []
        if request is not None:
            self._apply_request(request)
        problem = safety.state_problem(state, self.arm.nq, self.config.force_source == "sensor")
        if problem is not None:
            self._latch("bad_state", problem, state.t_s)
            return self._bad_state_step()
        q = state.q_rad if not state.q_rad.flags.writeable else frozen_array(state.q_rad)
        self._last_good_q = q
        p, J = self.arm.position_and_jacobian(q)  # p read-only: the Step holds it as it is
        self._p, self._J, self._q_meas = p, J, q.tolist()
        force, detectable = self._force.estimate(state, J, dt, notes)
        f = force.tolist()
        f_mag = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
        if f_mag > self.config.force_limit_n:
            self._latch("force_limit", f"force {f_mag:.1f} N over the limit {self.config.force_limit_n:g} N", state.t_s)
        col = self._collision
        if col.enabled:
            fp = self._force
            if fp.observed:
                cur = fp.current
                hit = col.check(J, cur.tau_live, f, f_mag, fp.sensor.alpha, cur.gain_per_tick, dt)
                if hit != -1 and self._retract is None and col.link is None:
                    self._collide(hit, f, f_mag, state.t_s)
            else:
                col.idle()
        qm = self._q_meas
        if not _chain.within(qm, self._q_floor, self._q_ceil):
            lim = safety.joint_limit_problem(qm, self._q_min, self._q_max, JOINT_LIMIT_TOL_RAD)
            if lim is not None:
                self._latch("joint_limit", lim, state.t_s)
        active = state.enabled and not state.stopped and not state.faults and not self._faults
        self._active = active
        if not active:
            if self._retract is not None:
                self._end_retract()  # a retraction cut short latches its fault now
            self._replay.cancel()  # faults, STOP and disable end a replay
            self._track(q, p)
            self._guard.reset()
        else:
            if self._need_anchor:
                self._track(q, p)
                self._need_anchor = False
            if self._replay.active:
                anchor = self._anchor.tolist()
                going = self._replay.advance(dt, anchor)
                self._anchor = frozen_array(anchor)
                if not going:
                    self._end_replay(reanchor=False)  # the anchor stays on the last point
            if self._retract is not None:
                self._retract_step(dt, notes)
            else:
                self._guard.observe(f, dt)
                self._advance(f, dt, notes)
        return self._make_step(force, detectable, notes)

    def _collide(self, hit: int, force: list[float], f_mag: float, t_s: float) -> None:
        """A confirmed contact (``CollisionDetector.check``): latch ``collision``, or with ``retract`` start backing
        the set-point off first (``_retract_step``; the fault latches when it ends)."""
        col = self._collision
        message = col.describe(hit, self._joint_names, f_mag)
        if col.setting.reaction == "retract":
            d = col.direction(self._J, hit, self._force.current.tau_live, force)
            if d is not None:
                self._retract = Retract(d, message, t_s)
                return
            message += "; no direction to retract along"
        self._latch("collision", message, t_s)

    def _retract_step(self, dt: float, notes: list[str]) -> None:
        """One tick of the retract reflex: the set-point ``Retract.next_m`` further along its direction through the
        workspace guard, IK and joint speed limit (the admittance is not run); at the end, or when IK refuses, the
        fault latches and the arm holds."""
        r = self._retract
        assert r is not None
        step_m = r.next_m(dt)
        if step_m > 0.0:
            d, sp = r.direction, self._setpoint.tolist()
            candidate = [sp[0] + d[0] * step_m, sp[1] + d[1] * step_m, sp[2] + d[2] * step_m]
            q_new, scale, why, reached = self._reach.joints(candidate, self._q_cmd, None, dt)
            if q_new is not None:
                self._q_cmd = q_new
                self._setpoint = frozen_array(candidate) if scale == 1.0 else reached  # type: ignore[assignment]
                r.moved_m += step_m * scale
                notes.append(f"collision: retracting ({r.moved_m * 1e3:.1f} of {RETRACT_DISTANCE_M * 1e3:g} mm)")
                return
            notes.append(why)
        self._end_retract()

    def _apply_request(self, request: ControlRequest) -> None:
        """Mode switch (re-anchor, preset gains unless given) and gains (bumpless); validated types only."""
        if request.mode is not None and not isinstance(request.mode, ModeCommand):
            raise ValueError("request.mode must be a ModeCommand")
        if request.gains is not None and not isinstance(request.gains, Gains):
            raise ValueError("request.gains must be Gains")
        gains = request.gains
        if request.mode is not None:
            self._replay.cancel()  # a mode change ends a replay
        if request.mode is not None and request.mode != self._mode:
            self._mode = request.mode
            self._push_axis = axis_index(request.mode.axis)
            self._need_anchor = True
            if gains is None:
                gains = preset_gains(request.mode)
        if request.gains_change is not None:
            gains = request.gains_change.apply_to(gains if gains is not None else self._gains)
        if gains is not None:
            self._set_gains(gains)

    def _track(self, q: np.ndarray, p: np.ndarray) -> None:
        self._q_cmd = q
        self._anchor = self._setpoint = p
        self._adm.reset()
        self._settled = True

    def _advance(self, force: list[float], dt: float, notes: list[str]) -> None:
        """The admittance law on the task axes (the others hold), the fixtures and the stability guard in it, then
        the workspace guard, the IK and the joint speed limit (module doc)."""
        cfg, adm = self.config, self._adm
        f = safety.deadband(force, cfg.deadband_n, self._f_db)
        if self._mode.mode == "push":  # no deadband on the force axis: it would bias the contact force
            i = self._push_axis
            f[i] = force[i]
        u = law_input(self._mode, f, self._u)
        a0, a1, a2 = self._anchor.tolist()
        x = adm.x_m
        x_abs = [a0 + x[0], a1 + x[1], a2 + x[2]]
        self._fixtures.add_force(x_abs, adm.v_m_s, self._min_mass, dt, u)
        self._guard.add_force(x, adm.v_m_s, dt, u)
        for i in self._held:
            u[i] = 0.0
        x = adm.advance(u, dt)
        adm.hold_axes(self._hold_axes)
        candidate = [a0 + x[0], a1 + x[1], a2 + x[2]]
        self._fixtures.block(candidate, adm.v_m_s)
        if self._fixtures.gentle_exit(x_abs, candidate, adm.v_m_s, dt):
            x[:] = [candidate[0] - a0, candidate[1] - a1, candidate[2] - a2]
        setpoint = self._setpoint.tolist()
        if self._settled and candidate == setpoint:
            return
        start = (self._p, self._J) if self._q_cmd.tolist() == self._q_meas else None
        q_new, scale, why, reached = self._reach.joints(candidate, self._q_cmd, start, dt)
        if q_new is None:
            notes.append(why)
            adm.reset([setpoint[0] - a0, setpoint[1] - a1, setpoint[2] - a2])
            return
        self._q_cmd = q_new
        self._settled = scale == 1.0
        if self._settled:
            self._setpoint = frozen_array(candidate)
        else:  # the joints cannot follow this fast: the set-point goes where they can
            notes.append(f"joint speed limited (step scaled by {scale:.3f})")
            assert reached is not None  # Reach.joints gives it with every scaled step
            self._setpoint = reached
            r0, r1, r2 = reached.tolist()
            adm.set_state([r0 - a0, r1 - a1, r2 - a2], scale)

    def _retracting_status(self) -> CollisionStatus:
        return replace(self._collision.status, retracting=True)

    def _bad_state_step(self) -> Step:
        self._q_cmd = self._last_good_q
        self._adm.reset()
        self._need_anchor = True
        return self._make_step(ZERO3, False, ["state rejected: holding the last finite pose"])

    def _make_step(self, force: np.ndarray, detectable: bool, notes: list[str]) -> Step:
        cross = self._force.cross
        return step_of(
            {
                "q_cmd_rad": self._q_cmd,
                "setpoint_m": self._setpoint,
                "anchor_m": self._anchor,
                "ee_position_m": self._p,
                "force_n": force,
                "force_detectable": detectable,
                "mode": self._mode,
                "gains": self._gains,
                "faults": self._fault_tuple,
                "notes": tuple(notes),
                "force_difference_n": None if cross is None else cross.difference_n,
                "force_drift": cross is not None and cross.drifting,
                "force_current_n": None if cross is None else self._force.current.force_n,
                "payload_kg": self._force.payload_kg,
                "replay": self._replay.status() if self._replay.active else None,
                "fixture_distance_m": self._fixtures.distance_m(self._p),
                "stability": self._guard.state,
                "collision": self._collision.status if self._retract is None else self._retracting_status(),
            }
        )
