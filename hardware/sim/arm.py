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

import numpy as np

from hardware.base import ArmError, ArmState, Fault, frozen_array
from hardware.description import ArmDescription
from hardware.sim.drive import CURRENT_NOISE_A, DriveBank
from hardware.sim.dynamics import RigidArm
from hardware.sim.forces import WorldForces
from hardware.sim.perturb import perturb_description
from hardware.world import SimWorld, WorldCommand, with_command

#: Largest physics sub-step [s].
MAX_PHYSICS_DT_S = 0.0005
#: Joints closer than this to a limit [rad] (plus twice a period's travel) get the hard-stop check.
STOP_MARGIN_RAD = 0.01
#: Quick stop: time to bring a reference moving at full speed to rest [s].
QUICK_STOP_S = 0.1
#: Following-error window of the drives [rad] (Elmo 0x6065): beyond it the drive faults.
FOLLOWING_ERROR_RAD = 0.1
#: F/T sensor: noise (standard deviation) [N], [N m]; largest constant bias per force axis [N].
FT_NOISE_N = 0.1
FT_NOISE_NM = 0.005
FT_BIAS_N = 0.15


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
        self._mean_current_a = np.zeros(desc.nq)  # the active current averaged over the last period [A]
        self._velocity_rad_s = np.zeros(desc.nq)  # the drive's velocity estimate [rad/s]
        self._period = float(control_period_s)
        self._nsub = max(substeps, math.ceil(self._period / MAX_PHYSICS_DT_S - 1e-9))
        self._dt = self._period / self._nsub
        self._decel = self._drives.max_speed / QUICK_STOP_S
        self._gravity = np.array(desc.gravity_m_s2, dtype=float)
        self._rng = np.random.default_rng(seed)
        self._ft = ft_sensor
        self._ft_bias = np.concatenate([self._rng.uniform(-FT_BIAS_N, FT_BIAS_N, 3), np.zeros(3)])
        self._ft_noise = np.array([FT_NOISE_N] * 3 + [FT_NOISE_NM] * 3)
        self._current_lsb_a = self._drives.rated_a * 1e-3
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
        self._hand = np.zeros(3)
        self._applied = np.zeros(3)
        self._contact = np.zeros(3)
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
        if q.shape != (self._desc.nq,) or not math.isfinite(float(q.sum())):
            raise ValueError(f"q_rad must be {self._desc.nq} finite joint positions [rad], got {q_rad!r}")
        if self._closed:
            return
        world = self._world
        if world is not self._forces.world:
            self._forces = WorldForces(world, self._gravity)
            self._dyn.set_payload(world.payload.mass_kg)
        driven = self._enabled or self._stopping
        if self._enabled:
            self._drives.new_setpoint(q, self._period)
        elif self._stopping and self._drives.quick_stop(self._decel, self._period):
            self._stopping = False
            driven = False
        if driven:
            self._integrate()
            self._check_faults()
        else:
            self._brake()
        self._t += self._period
        self._update_outputs()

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
        self._ft_bias[:3] += np.asarray(force_n, dtype=float)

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
        return self._hand

    def applied_force_n(self) -> np.ndarray:
        """True total external force on the hand [N] (3,), base axes: person + spring + wall + payload weight."""
        return self._applied

    def contact_force_n(self) -> np.ndarray:
        """True wall contact force on the hand [N] (3,), base axes (zero without contact)."""
        return self._contact

    # --- internals ------------------------------------------------------------------------------------

    def _integrate(self) -> None:
        dyn, drives, forces = self._dyn, self._drives, self._forces
        n, dt = self._nsub, self._dt
        t = self._t
        # Hard stops are only evaluated when a joint could reach a limit within this period.
        stops = dyn.near_limits(2.0 * self._period * float(np.abs(dyn.v).max()) + STOP_MARGIN_RAD)
        contact = forces.any_contact
        mean = self._mean_current_a
        mean[:] = 0.0
        for k in range(n):
            tau = drives.update(dyn.q, dyn.v, (k + 1) / n, dt)
            mean += drives.current_a
            if contact:
                p, J = dyn.hand()
                f, _ = forces.contact(t + k * dt, p, J @ dyn.v)
                tau = tau + J.T @ f
            if k == n - 1:
                before = drives.encoder(dyn.q)
            dyn.step(tau, dt, stops)
        mean /= n
        self._velocity_rad_s = (drives.encoder(dyn.q) - before) / dt

    def _check_faults(self) -> None:
        dyn = self._dyn
        if not math.isfinite(float(dyn.q.sum() + dyn.v.sum())):
            dyn.set_state(np.clip(self._drives.ref, dyn.q_min, dyn.q_max))
            self._fault("sim_diverged", "physics state became non-finite; arm placed at its reference")
            return
        err = self._drives.error
        if np.abs(err).max() > FOLLOWING_ERROR_RAD:
            worst = int(np.argmax(np.abs(err)))
            name = self._desc.joints[worst].name
            self._fault("following_error", f"{name}: following error {err[worst]:+.3f} rad over the window")

    def _fault(self, code: str, message: str) -> None:
        self._faults = (*self._faults, Fault(code=code, message=message, t_s=self._t, source="arm"))
        self._enabled = False
        self._stopping = False
        self._brake()

    def _brake(self) -> None:
        """Brakes on, power stage off: the joints locked, no current, no velocity."""
        self._dyn.lock()
        self._drives.current_a[:] = 0.0
        self._mean_current_a[:] = 0.0
        self._velocity_rad_s = np.zeros(self._desc.nq)

    def _update_outputs(self) -> None:
        """Ground truth and the cached ArmState at the current sim time."""
        dyn, forces = self._dyn, self._forces
        n = self._desc.nq
        p, J = dyn.hand()
        if forces.any_contact:
            contact, wall = forces.contact(self._t, p, J @ dyn.v)
            applied = contact + forces.weight_n
            self._applied = frozen_array(applied)
            self._contact = frozen_array(wall)
        else:
            applied = forces.weight_n
            self._applied = forces.weight_frozen_n
            self._contact = self._zero3
        self._hand = frozen_array(p)
        noise = self._rng.standard_normal(n + 6)
        lsb = self._current_lsb_a
        current = np.rint((self._mean_current_a + CURRENT_NOISE_A * noise[:n]) / lsb) * lsb
        wrench = None
        if self._ft:
            w = noise[n:] * self._ft_noise
            w += self._ft_bias
            w[:3] += dyn.ee_rotation().T @ applied
            wrench = frozen_array(w)
        self._state = ArmState(
            t_s=self._t,
            q_rad=frozen_array(self._drives.encoder(dyn.q)),
            dq_rad_s=frozen_array(self._velocity_rad_s),
            current_a=frozen_array(current),
            wrench=wrench,
            enabled=self._enabled,
            stopped=self._stopped,
            faults=self._faults,
        )
