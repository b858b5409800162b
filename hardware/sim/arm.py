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

Readout (``hardware.sim.readout``): ``q_rad`` is the encoder position (quantised to one count),
``dq_rad_s`` the drive's velocity estimate: the encoder difference over its last physics sub-step (0.5 ms at
1 kHz; one count per sub-step is 2.8 mrad/s on the shoulder), ``current_a`` the drive's active current
averaged over the control period (the drive filters its current readout; a single loop sample would alias
the loop's sub-period activity into the force estimate), with noise and per-mille quantisation, ``wrench``
the F/T sensor or None. A period's physics: ``hardware.sim.physics``.

Bare dynamics (no drives, friction and stops switchable): ``hardware.sim.dynamics.RigidArm``; ``SimArm(...,
friction=False)`` runs the drives on a frictionless arm.

Ground truth for tests and the browser (base axes, state at the end of the last ``command()``):
``hand_position_m()``, ``applied_force_n()``, ``contact_force_n()`` (read-only arrays, made when first
asked after a tick), ``t_s`` / ``sim_time_s``; ``link_contacts()``: what a push on a link or the obstacle exerts
on which link (``hardware.sim.link_contact``; neither is in the hand's forces nor the F/T sensor's reading).
"""

from __future__ import annotations

import math
import threading

import numpy as np

from hardware.base import ArmError, ArmState, Fault, frozen_array
from hardware.description import ArmDescription
from hardware.sim.link_contact import LinkContact, LinkContacts
from hardware.sim.perturb import perturb_description
from hardware.sim.physics import FOLLOWING_ERROR_RAD as FOLLOWING_ERROR_RAD
from hardware.sim.physics import STOP_MARGIN_RAD as STOP_MARGIN_RAD
from hardware.sim.physics import ArmPhysics, Truth
from hardware.sim.readout import FT_BIAS_N as FT_BIAS_N
from hardware.sim.readout import FT_NOISE_N as FT_NOISE_N
from hardware.sim.readout import FT_NOISE_NM as FT_NOISE_NM
from hardware.sim.readout import Readout
from hardware.world import LINK_NAMES, ExternalForce, SimWorld, WorldCommand, with_command

#: Largest physics sub-step [s].
MAX_PHYSICS_DT_S = 0.0005
#: Quick stop: time to bring a reference moving at full speed to rest [s].
QUICK_STOP_S = 0.1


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
        self._nq = desc.nq
        self._period = float(control_period_s)
        self._nsub = max(substeps, math.ceil(self._period / MAX_PHYSICS_DT_S - 1e-9))
        self._dt = self._period / self._nsub
        q0 = np.array(desc.home_q_rad if q0_rad is None else q0_rad, dtype=float)
        self._physics = ArmPhysics(self._true, q0, friction=friction, period_s=self._period, substeps=self._nsub)
        self._decel = self._physics.drives.max_speed / QUICK_STOP_S
        self._readout = Readout(self._physics.drives, np.random.default_rng(seed), ft_sensor)
        self._physics.ft_sensor = ft_sensor
        self._physics.readout_args = self._readout.kernel_args()  # a following period samples the sensors itself
        self._world_lock = threading.Lock()
        self._world = SimWorld()
        self._t = 0.0
        self._enabled = False
        self._stopping = False  # quick-stop deceleration in progress
        self._stopped = False  # stop latch
        self._faults: tuple[Fault, ...] = ()
        self._closed = False
        # the last tick's ground truth (physics.outputs) and its arrays, made when asked (_ground_truth)
        self._truth: Truth = ([], [], (0.0, 0.0, 0.0))
        none = frozen_array(np.zeros(3))
        self._truth_arrays: tuple[object, tuple[np.ndarray, np.ndarray, np.ndarray]] = (None, (none, none, none))
        # the last tick's link contacts' inputs (compiled world, t, q, v), or None when nothing may act on a link
        self._link_state: tuple[LinkContacts, float, np.ndarray, list[float]] | None = None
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
        if q.shape != (self._nq,) or not math.isfinite(sum(q_list := q.tolist())):
            raise ValueError(f"q_rad must be {self._nq} finite joint positions [rad], got {q_rad!r}")
        if self._closed:
            return
        physics, world = self._physics, self._world
        if world is not physics.forces.world:
            physics.set_world(world)
        driven = False
        if self._enabled or self._stopping:
            driven, code, message = physics.period(q_list if self._enabled else None, self._t, self._decel)
            if not driven:  # the quick stop is done
                self._stopping = False
            elif code:
                self._fault(code, message)
        if not driven:
            physics.brake()
        self._t += self._period
        self._update_outputs()

    @property
    def current_limit_a(self) -> np.ndarray:
        """Each drive's present current limit [A] (nq,): the peak, or the rated current once I^2t is spent."""
        return self._physics.drives.limit_a.copy()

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
        self._physics.hold(keep_integrator=self._stopping)
        self._stopping = False
        self._enabled = True
        self._update_outputs()

    def disable(self) -> None:
        """Brakes on, power stage off: the pose is held, set-points are ignored."""
        self._enabled = False
        self._stopping = False
        self._physics.brake()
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
        """Replace one part of the world (payload, push, hand spring, wall or obstacle); takes effect next command().
        ValueError for a push on a link this arm does not have."""
        if isinstance(cmd, ExternalForce) and (k := cmd.link_index()) is not None and k > self._nq:
            raise ValueError(f"link must be one of {', '.join(LINK_NAMES[: self._nq])} (this arm's), got {cmd.link!r}")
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

    def link_contacts(self) -> tuple[LinkContact, ...]:
        """What acts on the links at the end of the last tick (base axes): the push on a link while it acts, and the
        obstacle on each link it touches (force along its normal, point on the link's surface); () when nothing."""
        state = self._link_state
        if state is None:
            return ()
        links, t_s, q, v = state
        mine = LinkContacts(links.model, links.ee_frame_id, links.world)  # its own kinematics data: any thread may ask
        return mine.contacts(t_s, q, v)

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

    def _fault(self, code: str, message: str) -> None:
        self._faults = (*self._faults, Fault(code=code, message=message, t_s=self._t, source="arm"))
        self._enabled = False
        self._stopping = False
        self._physics.brake()

    def _update_outputs(self) -> None:
        """Ground truth and the cached ArmState at the current sim time."""
        physics = self._physics
        q_enc, force_ee, self._truth = physics.outputs(self._t, self._readout.ft_sensor)
        links, dyn = physics.links, physics.dyn
        self._link_state = (links, self._t, dyn.q.copy(), dyn.v.tolist()) if links.active else None
        flags = (self._enabled, self._stopped, self._faults)
        if physics.sampled is not None:  # the period's kernel sampled the sensors (Readout.kernel_args)
            self._state = self._readout.state(self._t, physics.sampled, force_ee is not None, flags)
            return
        self._state = self._readout.sample(
            self._t, q_enc, physics.velocity_rad_s, physics.mean_current_a, force_ee, flags
        )  # fmt: skip
