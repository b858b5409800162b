"""``SimArm``: the simulated WorkPartner / SimPartner arm behind ``hardware.Arm``.

Time: ``command()`` advances the physics by one ``control_period_s`` in sub-steps of at most 0.5 ms
(``max(substeps, ceil(period / 0.5 ms))``); ``read()`` returns the state cached at the end of the last
``command()`` (cheap, no physics). Sim time starts at 0.

States (see ``hardware/base.py``):
- disabled (start, after ``disable()``, after a quick stop, on a fault): the brakes hold the joints
  (modelled as an ideal lock: velocity zero, pose kept exactly; brakes are strong enough for any world
  force), the power stage is off (current 0 + readout noise), set-points are ignored;
- enabled: the drives hold the pose they were enabled at, then follow set-points (``hardware.sim.drive``);
- stop(): the drives decelerate their reference to rest (quick-stop deceleration: full speed to rest in
  ``QUICK_STOP_S``), then the brakes engage; latched (``stopped``) until ``reset()``;
- faults (latched, brakes engage): ``following_error`` (a joint more than ``FOLLOWING_ERROR_RAD`` behind
  its reference) and ``sim_diverged`` (non-finite physics state).

World: ``set_world(cmd)`` swaps one frozen value (thread-safe); the physics picks it up at the next
``command()``. Payload: a point mass at the end-effector (in the dynamics through the last body's
inertia; see ``hardware.sim.dynamics``). F/T sensor (``ft_sensor=True``): the force the environment
applies on the hand (person + hand spring + wall + static payload weight m g), in end-effector axes, plus a
constant bias (seeded, up to ``FT_BIAS_N``) and noise ``FT_NOISE_N``; torques about the end-effector origin
are zero plus noise (all forces act at that point).

Readout: ``q_rad`` is the encoder position (quantised to one count), ``dq_rad_s`` the drive's velocity
estimate: the encoder difference over its last physics sub-step (0.5 ms at 1 kHz; one count per sub-step
is 2.8 mrad/s on the shoulder), ``current_a`` the drive's active current averaged over the
control period (the drive filters its current readout; a single loop sample would alias the loop's
sub-period activity into the force estimate), with noise and per-mille quantisation
(``hardware.sim.drive``), ``wrench`` the F/T sensor or None.

Bare dynamics (no drives, friction and stops switchable): ``hardware.sim.dynamics.RigidArm``; ``SimArm(...,
friction=False)`` runs the drives on a frictionless arm.

Ground truth for tests and the browser (base axes, state at the end of the last ``command()``):
``hand_position_m()``, ``applied_force_n()``, ``contact_force_n()``, ``t_s`` / ``sim_time_s``.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence

import numpy as np

from hardware.base import ArmError, ArmState, Fault, frozen_array
from hardware.description import ArmDescription
from hardware.sim.drive import DriveBank
from hardware.sim.drive_period import DrivePeriod
from hardware.sim.dynamics import RigidArm
from hardware.sim.dynamics_period import DynamicsPeriod
from hardware.sim.forces import WorldForces
from hardware.sim.perturb import perturb_description
from hardware.sim.readout import FT_BIAS_N as FT_BIAS_N
from hardware.sim.readout import FT_NOISE_N as FT_NOISE_N
from hardware.sim.readout import FT_NOISE_NM as FT_NOISE_NM
from hardware.sim.readout import Readout
from hardware.sim.scalar import max_abs
from hardware.world import SimWorld, WorldCommand, with_command

#: Largest physics sub-step [s].
MAX_PHYSICS_DT_S = 0.0005
#: Joints closer than this to a limit [rad] (plus twice a period's travel) get the hard-stop check.
STOP_MARGIN_RAD = 0.01
#: Quick stop: time to bring a reference moving at full speed to rest [s].
QUICK_STOP_S = 0.1
#: Following-error window of the drives [rad] (Elmo 0x6065): beyond it the drive faults.
FOLLOWING_ERROR_RAD = 0.1


class SimArm:
    """A simulated arm implementing ``hardware.Arm``. Drive it from one thread; ``set_world`` from any."""

    def __init__(
        self,
        desc: ArmDescription,
        *,
        control_period_s: float = 0.001,
        substeps: int = 2,
        seed: int = 0,
        ft_sensor: bool = True,
        q0_rad: np.ndarray | None = None,
        friction: bool = True,
        sim_perturb: int | None = None,
    ) -> None:
        if not (isinstance(control_period_s, (int, float)) and 1e-5 <= control_period_s <= 1.0):
            raise ValueError(f"control_period_s must be within [1e-5, 1] s, got {control_period_s!r}")
        if not (isinstance(substeps, int) and 1 <= substeps <= 1000):
            raise ValueError(f"substeps must be an integer in [1, 1000], got {substeps!r}")
        self._desc = desc
        # the arm simulated: the description, or one that differs from it (``hardware.sim.perturb``)
        self._true = desc if sim_perturb is None else perturb_description(desc, sim_perturb)
        self._dyn = RigidArm(self._true, friction=friction)
        n = desc.nq
        q0 = np.array(desc.home_q_rad if q0_rad is None else q0_rad, dtype=float)
        if q0.shape != (n,) or not np.all(np.isfinite(q0)):
            raise ValueError(f"q0_rad must be {n} finite joint positions [rad], got {q0_rad!r}")
        if np.any(q0 < self._dyn.q_min) or np.any(q0 > self._dyn.q_max):
            raise ValueError("q0_rad must be within the joint limits")
        self._dyn.set_state(q0)
        self._drives = DriveBank(self._true, self._dyn.inertia_diag)
        self._nq = desc.nq
        self._mean_current_a = [0.0] * desc.nq  # the active current averaged over the last period [A]
        self._velocity_rad_s = [0.0] * desc.nq  # the drive's velocity estimate [rad/s]
        self._period = float(control_period_s)
        self._nsub = max(substeps, math.ceil(self._period / MAX_PHYSICS_DT_S - 1e-9))
        self._dt = self._period / self._nsub
        self._decel = self._drives.max_speed / QUICK_STOP_S
        self._gravity = np.array(desc.gravity_m_s2, dtype=float)
        self._readout = Readout(self._drives, np.random.default_rng(seed), ft_sensor)
        # the hand (q it was computed at, position, linear Jacobian) of the last _update_outputs
        self._hand_at: tuple[list[float], list[float], np.ndarray] = ([], [], np.zeros((3, desc.nq)))
        self._enc_at: tuple[list[float], list[float]] = ([], [])  # (q, its encoder reading) of the last period
        self._f_buf = np.zeros(3)  # a force handed to numpy's J^T f and R^T f
        self._zero3 = frozen_array(np.zeros(3))
        self._world_lock = threading.Lock()
        self._world = SimWorld()
        self._forces = WorldForces(self._world, self._gravity)
        self._t = 0.0
        self._enabled = False
        self._stopping = False  # quick-stop deceleration in progress
        self._stopped = False  # stop latch
        self._faults: tuple[Fault, ...] = ()
        self._closed = False
        # the last tick's (hand position, applied force, contact force): lists, or the world's frozen arrays
        self._truth: tuple[list[float], Sequence[float] | np.ndarray, Sequence[float] | np.ndarray] = ([], [], [])
        self._truth_arrays: tuple[object, tuple[np.ndarray, np.ndarray, np.ndarray]] = (None, (self._zero3,) * 3)
        self._update_outputs()

    # --- hardware.Arm ---------------------------------------------------------------------------------

    @property
    def description(self) -> ArmDescription:
        """What the arm is believed to be (the description it was built with)."""
        return self._desc

    @property
    def true_description(self) -> ArmDescription:
        """What the simulated arm really is: the description, or its perturbation (``sim_perturb``)."""
        return self._true

    def read(self) -> ArmState:
        return self._state

    def command(self, q_rad: np.ndarray) -> None:
        """Take set-points (ignored unless enabled) and advance the physics by one control period."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (self._nq,) or not _finite(q_list := q.tolist()):
            raise ValueError(f"q_rad must be {self._nq} finite joint positions [rad], got {q_rad!r}")
        if self._closed:
            return
        world = self._world
        if world is not self._forces.world:
            self._forces = WorldForces(world, self._gravity)
            self._dyn.set_payload(world.payload.mass_kg)
        drives = None
        if self._enabled:
            drives = self._drives.begin()
            drives.new_setpoint(q_list, self._period)
        elif self._stopping:
            if self._drives.quick_stop(self._decel, self._period):
                self._stopping = False
            else:
                drives = self._drives.begin()
        q_now = None
        if drives is not None:
            phys = self._integrate(drives)
            drives.store()
            if self._check_faults(drives, phys):
                q_now = phys.q
        else:
            self._brake()
        self._t += self._period
        self._update_outputs(q_now)

    @property
    def current_limit_a(self) -> np.ndarray:
        """Each drive's present current limit [A] (nq,): the peak, or the rated current once I^2t is spent."""
        return self._drives.limit_a.copy()

    def enable(self) -> None:
        """Release the brakes and hold the current pose; ArmError when stopped, faulted or closed."""
        if self._closed:
            raise ArmError("enable refused: the simulated arm is closed")
        if self._stopped:
            raise ArmError("enable refused: stop latched (reset first)")
        if self._faults:
            raise ArmError(f"enable refused: faulted ({self._faults[0].code}: {self._faults[0].message})")
        if self._enabled:
            return
        # Hold where the joints are; a drive still decelerating from a stop keeps its integrator.
        self._drives.hold(self._dyn.q, keep_integrator=self._stopping)
        self._stopping = False
        self._enabled = True
        self._update_outputs()

    def disable(self) -> None:
        """Brakes on, power stage off: the pose is held, set-points are ignored."""
        self._enabled = False
        self._stopping = False
        self._brake()
        self._update_outputs()

    def stop(self) -> None:
        """Quick stop: decelerate to rest, then brake; latched until ``reset()``."""
        if self._enabled:
            self._stopping = True
        self._enabled = False
        self._stopped = True
        self._update_outputs()

    def reset(self) -> None:
        """Clear faults and the stop latch; never enables (a quick stop in progress still completes)."""
        self._stopped = False
        self._faults = ()
        self._update_outputs()

    def close(self) -> None:
        """Disable; further commands are ignored and enable() refuses. Idempotent."""
        if not self._closed:
            self.disable()
            self._closed = True

    # --- world and ground truth -----------------------------------------------------------------------

    def set_world(self, cmd: WorldCommand) -> None:
        """Replace one part of the world (payload, push, hand spring or wall); takes effect next command()."""
        with self._world_lock:
            self._world = with_command(self._world, cmd)

    def drift_ft_bias(self, force_n: tuple[float, float, float]) -> None:
        """Add ``force_n`` [N] (sensor axes) to the F/T sensor's bias: a strain gauge drifting (for tests)."""
        self._readout.drift_bias(force_n)

    @property
    def world(self) -> SimWorld:
        """The current world value (frozen)."""
        return self._world

    @property
    def t_s(self) -> float:
        """Sim time [s] (equals ``read().t_s``)."""
        return self._t

    @property
    def sim_time_s(self) -> float:
        """Sim time [s] (equals ``read().t_s``)."""
        return self._t

    def hand_position_m(self) -> np.ndarray:
        """True hand (end-effector origin) position [m] (3,), base axes."""
        return self._ground_truth()[0]

    def applied_force_n(self) -> np.ndarray:
        """True total external force on the hand [N] (3,), base axes: person + spring + wall + payload weight."""
        return self._ground_truth()[1]

    def contact_force_n(self) -> np.ndarray:
        """True wall contact force on the hand [N] (3,), base axes (zero without contact)."""
        return self._ground_truth()[2]

    def _ground_truth(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(hand position, applied force, contact force) of the last tick as read-only arrays, made on first
        use (no tick pays for them unless asked; cached by the tick's truth value, so any thread may ask)."""
        truth = self._truth
        made = self._truth_arrays
        if made[0] is not truth:
            p, applied, wall = truth
            if isinstance(applied, np.ndarray) and isinstance(wall, np.ndarray):
                arrays = (frozen_array(p), applied, wall)
            else:
                buf = frozen_array([*p, *applied, *wall])
                arrays = (buf[:3], buf[3:6], buf[6:])
            made = self._truth_arrays = (truth, arrays)
        return made[1]

    # --- internals ------------------------------------------------------------------------------------

    def _integrate(self, drives: DrivePeriod) -> DynamicsPeriod:
        """One control period of drives and physics in sub-steps; the joint state it ends in."""
        n, nq, dt = self._nsub, self._nq, self._dt
        phys = self._dyn.begin()
        q, v = phys.q, phys.v  # updated in place by phys.step
        # Hard stops are only evaluated when a joint could reach a limit within this period.
        stops = phys.near_limits(2.0 * self._period * max_abs(v) + STOP_MARGIN_RAD)
        contact = self._forces.any_contact
        mean = [0.0] * nq
        before = drives.encoder_rad
        for k in range(n):
            tau = drives.update(q, v, (k + 1) / n, dt)
            current = drives.current_a
            for i in range(nq):
                mean[i] += current[i]
            if contact:
                self._add_contact(tau, self._t + k * dt, q)
            before = drives.encoder_rad
            phys.step(tau, dt, stops)
        phys.store()
        now = self._drives.encoder_floats(q)
        velocity = [0.0] * nq
        for i in range(nq):
            mean[i] /= n
            velocity[i] = (now[i] - before[i]) / dt
        self._mean_current_a, self._velocity_rad_s = mean, velocity
        self._enc_at = (q[:], now)
        return phys

    def _add_contact(self, tau: list[float], t_s: float, q: list[float]) -> None:
        """Add (in place) J^T f of the world's contact forces on the hand at the present joint state to tau."""
        dyn = self._dyn
        hand = self._hand_at
        if hand[0] == q:  # the first sub-step: the hand the last outputs computed
            p, J = hand[1], hand[2]
        else:
            p_arr, J = dyn.hand()
            p = p_arr.tolist()
        f, _ = self._forces.contact(t_s, p, (J @ dyn.v).tolist())
        buf = self._f_buf
        buf[:] = f
        jtf = (J.T @ buf).tolist()
        for i in range(self._nq):
            tau[i] += jtf[i]

    def _check_faults(self, drives: DrivePeriod, phys: DynamicsPeriod) -> bool:
        """Latch a fault if the period ended in one; True when the joints are still where ``phys`` says."""
        dyn = self._dyn
        if not (_finite(phys.q) and _finite(phys.v)):
            dyn.set_state(np.clip(self._drives.ref, dyn.q_min, dyn.q_max))
            self._fault("sim_diverged", "physics state became non-finite; arm placed at its reference")
            return False
        err = drives.error
        if max_abs(err) > FOLLOWING_ERROR_RAD:
            size = [abs(e) for e in err]
            worst = size.index(max(size))
            name = self._desc.joints[worst].name
            self._fault("following_error", f"{name}: following error {err[worst]:+.3f} rad over the window")
        return True

    def _fault(self, code: str, message: str) -> None:
        self._faults = (*self._faults, Fault(code=code, message=message, t_s=self._t, source="arm"))
        self._enabled = False
        self._stopping = False
        self._brake()

    def _brake(self) -> None:
        """Brakes on, power stage off: the joints locked, no current, no velocity."""
        self._dyn.lock()
        self._drives.current_a[:] = 0.0
        self._mean_current_a = [0.0] * self._nq
        self._velocity_rad_s = [0.0] * self._nq

    def _update_outputs(self, q: list[float] | None = None) -> None:
        """Ground truth and the cached ArmState at the current sim time (q: the joint positions, if known)."""
        dyn, forces = self._dyn, self._forces
        if q is None:
            q = dyn.q.tolist()
        p_arr, J = dyn.hand()
        p = p_arr.tolist()
        self._hand_at = (q, p, J)
        applied: np.ndarray = forces.weight_n
        if forces.any_contact:
            contact, wall = forces.contact(self._t, p, (J @ dyn.v).tolist())
            w = forces.weight_vec_n
            total = [contact[0] + w[0], contact[1] + w[1], contact[2] + w[2]]
            self._truth = (p, total, wall)
            applied = self._f_buf
            applied[:] = total
        else:
            self._truth = (p, forces.weight_frozen_n, self._zero3)
        force_ee = (dyn.ee_rotation().T @ applied).tolist() if self._readout.ft_sensor else None
        enc_q, enc = self._enc_at
        self._state = self._readout.sample(
            self._t,
            enc if enc_q == q else self._drives.encoder_floats(q),
            self._velocity_rad_s,
            self._mean_current_a,
            force_ee,
            (self._enabled, self._stopped, self._faults),
        )


def _finite(values: list[float]) -> bool:
    """True when every value is finite (x - x is 0.0 exactly then, NaN for inf and NaN)."""
    for x in values:  # noqa: SIM110 (all() over a generator: a call per value, for the tick-work guard)
        if x - x != 0.0:
            return False
    return True
