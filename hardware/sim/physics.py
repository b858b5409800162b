"""The simulated arm's physical side, one control period at a time: ``ArmPhysics`` (used by ``SimArm``).

A period: the drives take the set-point (or decelerate in a quick stop), then ``substeps`` physics sub-steps
of ``dt = period / substeps``, each a drive loop update at its fraction of the period
(``hardware.sim.drive``), the world's contact forces on the hand as J^T f (``hardware.sim.forces``; on the links:
``hardware.sim.link_contact``; evaluated only when something but the payload may act), and a rigid-body
step (``hardware.sim.dynamics``; the hard stops only when a joint could reach a limit within the period:
closer than ``STOP_MARGIN_RAD`` plus twice the period's travel at the fastest joint's speed). After it: the
drives' active current averaged over the sub-steps, their velocity estimate (the encoder difference over
the last sub-step), and the fault checks (``FOLLOWING_ERROR_RAD``, a non-finite state).

The arithmetic runs on Python floats (``DrivePeriod``, ``DynamicsPeriod``), kept from one period to the
next while only the periods write the drives' and the arm's arrays (anything else that writes them:
``hold``, ``brake``, a quick stop, a divergence reset, drops them). The hand's Jacobian of the end of a
period serves the next period's first sub-step (the same joint positions).
"""

from __future__ import annotations

import math
import struct

import numpy as np

from hardware.base import frozen_array
from hardware.description import ArmDescription
from hardware.sim.drive import DriveBank
from hardware.sim.drive_period import DrivePeriod
from hardware.sim.dynamics import RigidArm
from hardware.sim.dynamics_period import DynamicsPeriod
from hardware.sim.forces import WorldForces
from hardware.sim.link_contact import LinkContacts
from hardware.sim.scalar import max_abs, rt_times_matches_numpy
from hardware.world import SimWorld

#: Joints closer than this to a limit [rad] (plus twice a period's travel) get the hard-stop check.
STOP_MARGIN_RAD = 0.01
#: Following-error window of the drives [rad] (Elmo 0x6065): beyond it the drive faults.
FOLLOWING_ERROR_RAD = 0.1

_ZERO3 = frozen_array(np.zeros(3))
_PUSH = struct.Struct("@5d")
_WEIGHT = struct.Struct("@3d")
#: The kernel computes the hand force's R^T f itself (else through numpy's matmul): where it matches numpy bit for bit.
RT_IN_C = rt_times_matches_numpy()

Truth = tuple[list[float], "list[float] | np.ndarray", "tuple[float, float, float] | np.ndarray"]


class ArmPhysics:
    """Drives, rigid body and world of one simulated arm (module doc). One owner thread.

    After each ``period()`` (and ``brake()``): ``mean_current_a``, ``velocity_rad_s`` (floats per joint).
    """

    def __init__(self, desc: ArmDescription, q0_rad: np.ndarray, *, friction: bool, period_s: float, substeps: int):
        self.dyn, self.desc = RigidArm(desc, friction=friction), desc
        n = self.nq = desc.nq
        if q0_rad.shape != (n,) or not np.all(np.isfinite(q0_rad)):
            raise ValueError(f"q0_rad must be {n} finite joint positions [rad], got {q0_rad!r}")
        if np.any(q0_rad < self.dyn.q_min) or np.any(q0_rad > self.dyn.q_max):
            raise ValueError("q0_rad must be within the joint limits")
        self.dyn.set_state(q0_rad)
        self.drives = DriveBank(desc, self.dyn.inertia_diag)
        self.period_s, self.substeps, self.dt_s = period_s, substeps, period_s / substeps
        self.gravity = np.array(desc.gravity_m_s2, dtype=float)
        self.forces = WorldForces(SimWorld(), self.gravity)
        self.links = LinkContacts(self.dyn.model, self.dyn.ee_frame_id, SimWorld())  # the push on a link, the obstacle
        # the active current averaged over the last period [A], the drives' velocity estimate [rad/s]
        self.mean_current_a, self.velocity_rad_s = [0.0] * n, [0.0] * n
        self._drive_period: DrivePeriod | None = None
        self._dyn_period: DynamicsPeriod | None = None
        # the hand (q it was computed at, position, linear Jacobian) at the end of the last period
        self._hand_at: tuple[list[float], list[float], np.ndarray] = ([], [], np.zeros((3, n)))
        self._enc_at: tuple[list[float], list[float]] = ([], [])  # (q, its encoder reading) at that end
        self._f_buf = np.zeros(3)  # a force handed to numpy's J^T f and R^T f
        self._fixed_of: tuple[object, ...] = (None,) * 4  # (forces, data, sensor, readout) of _fixed_args
        #: The sensors' noise and constants (``Readout.kernel_args``): given, a following period also samples them.
        self.readout_args: tuple[object, ...] | None = None
        #: The packed sample of the period that ``outputs`` returned the end of (``Readout.state``), or None.
        self.sampled: bytes | None = None
        self._fixed_args: tuple[tuple[object, ...], tuple[object, ...]] = ((), ())
        #: Whether ``outputs`` gives the force on the hand (the arm's F/T sensor): the kernel computes it with a period.
        self.ft_sensor = True
        self._no_fault = False  # the last _follow's kernel found no fault
        self._ends: tuple[float, list[float], list[float] | None, Truth, bytes | None] | None = None  # at t, from it

    def set_world(self, world: SimWorld) -> None:
        """Take the world value (its forces, its payload in the dynamics) if it is a new one."""
        if world is not self.forces.world:
            self._ends = None
            self.links = LinkContacts(self.dyn.model, self.dyn.ee_frame_id, world)
            self.forces = WorldForces(world, self.gravity)
            self.dyn.set_payload(world.payload.mass_kg)

    def hold(self, keep_integrator: bool) -> None:
        """The drives hold the present pose (``DriveBank.hold``)."""
        self.drives.hold(self.dyn.q, keep_integrator=keep_integrator)
        self._drive_period = None
        self._ends = None

    def brake(self) -> None:
        """Brakes on, power stage off: the joints locked, no current, no velocity."""
        self.dyn.lock()
        self.drives.current_a[:] = 0.0
        self._drive_period = self._dyn_period = self._ends = None
        self.mean_current_a, self.velocity_rad_s = [0.0] * self.nq, [0.0] * self.nq

    def period(self, q_cmd: list[float] | None, t_s: float, decel_rad_s2: np.ndarray) -> tuple[bool, str, str]:
        """One control period from sim time t: following ``q_cmd``, or (None) the quick stop's deceleration.

        Returns (driven, fault code, message): driven False when the quick stop had already brought the
        references to rest (nothing ran: brake now); a code ('' for none) when the period ended in a fault.
        """
        if q_cmd is not None:
            drives = self._drive_period or self.drives.begin()
            phys = self._follow(drives, q_cmd, t_s)
            if self._no_fault:
                self._drive_period, self._dyn_period = drives, phys
                return True, "", ""
        else:
            self._drive_period = None
            if self.drives.quick_stop(decel_rad_s2, self.period_s):
                return False, "", ""
            drives = self.drives.begin()
            phys = self._integrate(drives, t_s)
            drives.store()
        self._drive_period, self._dyn_period = drives, phys
        return (True, *self._fault(drives, phys))

    def _follow(self, drives: DrivePeriod, q_cmd: list[float], t_s: float) -> DynamicsPeriod:
        """A period following ``q_cmd``: the set-point, ``_integrate``'s sub-steps, both stores, ``_fault``'s tests
        and (without a spring or a wall) ``outputs`` at its end in one C kernel call (``DrivePeriod.follow``;
        ``_follow_reference`` is the same in Python); a push alone acts in the kernel, a spring or a wall through
        ``_add_contact`` (and ``outputs`` computes the end then)."""
        phys = self._dyn_period or self.dyn.begin()
        forces = self.forces
        t_end = t_s + self.period_s
        self._ends = None
        if forces.needs_motion:
            contact: object = self._add_contact
            spec = None
        else:
            contact = (self._fixed()[0], self._hand_at) if forces.any_contact else None  # push_in: the push, the hand
            spec = (t_end, contact, self._fixed()[1])  # outputs at the end (period_outputs in hardware/sim/_kernel.c)
        out = drives.follow(
            q_cmd, self.period_s, phys, self.substeps, self.dt_s, t_s, STOP_MARGIN_RAD, FOLLOWING_ERROR_RAD, contact,
            spec,
        )  # fmt: skip
        self.mean_current_a, self.velocity_rad_s, now, self._no_fault, ends = out
        self._enc_at = (phys.q[:], now)
        if ends is not None:
            p, total, force_ee, J, sample = ends
            if total is None:
                truth: Truth = (p, forces.weight_frozen_n, _ZERO3)
            else:
                self._hand_at = (phys.q[:], p, J)
                truth = (p, total, (0.0, 0.0, 0.0))
            self._ends = (t_end, now, force_ee, truth, sample)
        return phys

    def _follow_reference(self, drives: DrivePeriod, q_cmd: list[float], t_s: float) -> DynamicsPeriod:
        """``_follow`` in Python (the kernel's reference in the tests)."""
        drives.new_setpoint(q_cmd, self.period_s)
        phys = self._integrate_reference(drives, t_s)
        drives.store()
        self._no_fault = False  # _fault tests
        return phys

    def _fixed(self) -> tuple[tuple[object, ...], tuple[object, ...]]:
        """The kernel's arguments that change only with the world, the payload (the dynamics' data) or the sensors: the
        push's ((fx, fy, fz, start, end) packed, the Jacobian's call), the outputs'; made anew when one changed."""
        forces, dyn = self.forces, self.dyn
        key, sensor, readout = self._fixed_of, self.ft_sensor, self.readout_args
        if key[0] is not forces or key[1] is not dyn.data or key[2] is not sensor or key[3] is not readout:
            f, (position, rotation_t) = forces.push_n, dyn.ee_views
            push = (_PUSH.pack(*f, forces.push_start_s, forces.push_end_s), *dyn.jacobian_call)
            weight = _WEIGHT.pack(*forces.weight_vec_n)
            ends = (position, rotation_t, self._f_buf, weight, forces.weight_n, sensor, *dyn.fk_call, readout, RT_IN_C)
            self._fixed_of, self._fixed_args = (forces, dyn.data, sensor, readout), (push, ends)
        return self._fixed_args

    def _integrate(self, drives: DrivePeriod, t_s: float) -> DynamicsPeriod:
        """The period's sub-steps, in one C kernel call (``DrivePeriod.run_period``; ``_integrate_reference`` is the
        same in Python); the joint state it ends in."""
        phys = self._dyn_period or self.dyn.begin()
        stops = phys.near_limits(2.0 * self.period_s * max_abs(phys.v) + STOP_MARGIN_RAD)
        contact = self._add_contact if self.forces.any_contact else None
        mean, velocity, now = drives.run_period(phys, self.substeps, self.dt_s, t_s, stops, contact)
        phys.store()
        self.mean_current_a, self.velocity_rad_s = mean, velocity
        self._enc_at = (phys.q[:], now)
        return phys

    def _integrate_reference(self, drives: DrivePeriod, t_s: float) -> DynamicsPeriod:
        """``_integrate`` in Python, sub-step by sub-step (the kernel's reference in the tests)."""
        n, nq, dt = self.substeps, self.nq, self.dt_s
        phys = self._dyn_period or self.dyn.begin()
        q, v = phys.q, phys.v  # updated in place by phys.step
        stops = phys.near_limits(2.0 * self.period_s * max_abs(v) + STOP_MARGIN_RAD)
        contact = self.forces.any_contact
        mean = [0.0] * nq
        before = drives.encoder_rad
        for k in range(n):
            tau = drives.update_reference(q, v, (k + 1) / n, dt)
            current = drives.current_a
            for i in range(nq):
                mean[i] += current[i]
            if contact:
                self._add_contact(tau, t_s + k * dt, q)
            before = drives.encoder_rad
            phys.step_reference(tau, dt, stops)
        phys.store()
        now = self.drives.encoder_floats(q)
        velocity = [0.0] * nq
        for i in range(nq):
            mean[i] /= n
            velocity[i] = (now[i] - before[i]) / dt
        self.mean_current_a, self.velocity_rad_s = mean, velocity
        self._enc_at = (q[:], now)
        return phys

    def _add_contact(self, tau: list[float], t_s: float, q: list[float]) -> None:
        """Add (in place) J^T f of the world's contact forces on the hand (and the links) at the joint state to tau."""
        forces = self.forces
        if forces.has_links:
            self.links.add_torques(tau, t_s, self.dyn.q, self.dyn.v.tolist())
            if not forces.on_hand:
                return
        J: np.ndarray | None = None
        if forces.needs_motion:
            p, J = self._hand(q)
            f, _ = forces.contact(t_s, p, (J @ self.dyn.v).tolist())
        else:  # a push alone: the world's forces read the hand's position and velocity only for a spring, a wall
            f, _ = forces.contact(t_s, (), ())
        if f == (0.0, 0.0, 0.0):  # nothing acts (e.g. a push outside its time): J^T 0 adds nothing to tau
            return
        if J is None:
            J = self._hand(q)[1]
        buf = self._f_buf
        buf[:] = f
        jtf = (J.T @ buf).tolist()
        for i in range(self.nq):
            tau[i] += jtf[i]

    def _hand(self, q: list[float]) -> tuple[list[float], np.ndarray]:
        """Hand position [m] and linear Jacobian at the joint positions q (the arm's): the last period end's
        when q has not moved since (the first sub-step), else computed."""
        at = self._hand_at
        if at[0] == q:
            return at[1], at[2]
        p, J = self.dyn.hand()
        return p.tolist(), J

    def _fault(self, drives: DrivePeriod, phys: DynamicsPeriod) -> tuple[str, str]:
        """(code, message) of the fault the period ended in, or ('', ''); a diverged arm is placed at its
        reference."""
        dyn = self.dyn
        if not math.isfinite(sum(phys.q) + sum(phys.v)):
            dyn.set_state(np.clip(self.drives.ref, dyn.q_min, dyn.q_max))
            self._dyn_period = None
            return "sim_diverged", "physics state became non-finite; arm placed at its reference"
        err = drives.error
        if max_abs(err) > FOLLOWING_ERROR_RAD:
            size = [abs(e) for e in err]
            worst = size.index(max(size))
            name = self.desc.joints[worst].name
            return "following_error", f"{name}: following error {err[worst]:+.3f} rad over the window"
        return "", ""

    def outputs(self, t_s: float, ft_sensor: bool) -> tuple[list[float], list[float] | None, Truth]:
        """At the end of a period (or now): (encoder positions [rad], the force on the hand in end-effector
        axes [N] (None without a sensor), ground truth (hand position, applied force, contact force; base
        axes)). Right after a period that computed them (``_follow``), those (and ``sampled``, the sample it drew)."""
        ends = self._ends
        self.sampled = None
        if ends is not None:
            self._ends = None
            if ends[0] == t_s and ft_sensor == self.ft_sensor:
                self.sampled = ends[4]
                return ends[1], ends[2], ends[3]
        dyn, forces = self.dyn, self.forces
        q = self._dyn_period.q if self._dyn_period is not None else dyn.q.tolist()
        applied: np.ndarray = forces.weight_n
        truth: Truth
        if forces.any_contact:
            p_arr, J = dyn.hand()
            p = p_arr.tolist()
            self._hand_at = (q[:], p, J)  # a copy: the period's list moves on
            contact, wall = forces.contact(t_s, p, (J @ dyn.v).tolist() if forces.needs_motion else ())
            w = forces.weight_vec_n
            total = [contact[0] + w[0], contact[1] + w[1], contact[2] + w[2]]
            truth = (p, total, wall)
            applied = self._f_buf
            applied[:] = total
        else:
            truth = (dyn.hand_position().tolist(), forces.weight_frozen_n, _ZERO3)
        force_ee = (dyn.ee_rotation().T @ applied).tolist() if ft_sensor else None
        enc_q, enc = self._enc_at
        return (enc if enc_q == q else self.drives.encoder_floats(q)), force_ee, truth
