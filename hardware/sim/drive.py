"""The simulated Elmo drives of all joints, vectorised: position PID with current limit, encoder, current readout.

Per joint (joint-side units; the motor-side loop of an Elmo drive is the same loop scaled by the gear):

- reference: the drive interpolates linearly from its last reference to the new set-point over one
  control period (cyclic synchronous position), limited to ``SPEED_MARGIN * max_speed_rad_s`` (while
  that limit is active, i.e. for a set-point too far for one period, the reference speed also ramps up
  within ``ACCEL_TIME_S``, so the joint does not overshoot its speed limit) and clamped to the joint limits
  (software position limits); velocity feed-forward = reference change / period; set-points within the
  speed limit (the controller's) pass unchanged;
- loop: ``tau* = Kp e + Ki int(e) + Kd (v_ff - v)`` with e = reference - encoder position, current
  ``I = clip(tau* / (N eta k_t), +-limit)``, integrator clamped (anti-windup) while the current
  saturates; the limit is ``peak_current_a`` until the I^2t budget is spent (``I2T_PEAK_S`` seconds at the
  peak: the thermal integral of I^2 - I_rated^2 reaches (I_peak^2 - I_rated^2) I2T_PEAK_S), then
  ``rated_current_a`` (the WHI-5/60's 5 A continuous) until the integral has fallen back under half its
  budget (an Elmo drive folds its current back this way rather than faulting); the loop's own velocity
  is the exact joint velocity (an ideal observer inside the drive; what the drive reports is
  ``SimArm``'s encoder difference);
- integral dead band: the integrator does not act on the last ``INTEGRATOR_DEADBAND_COUNTS`` of the
  error (soft: it integrates e - clip(e, +-band)), as position drives hold a stuck joint instead of
  hunting it through the stiction band count by count (assumed; the thesis does not give the drives'
  settings). With stiction this is what lets a joint rest with the friction anywhere in its band;
- gains from a triple pole at ``-BANDWIDTH_RAD_S`` on the joint's inertia at home (rotor N^2 J + links):
  ``Kp = 3 J w^2, Ki = J w^3, Kd = 3 J w``;
- encoder: position quantised to 1 / counts_per_rad;
- current readout: the active current plus Gaussian noise ``CURRENT_NOISE_A``, quantised to per-mille
  of the rated current (Elmo object 0x6078).

The loop's arithmetic runs on Python floats in ``hardware.sim.drive_period`` (``DriveBank.begin()``), bit for bit
the numpy it replaced.
"""

from __future__ import annotations

import struct

import numpy as np

from hardware.description import ArmDescription
from hardware.sim.drive_period import STATE_ROWS, DrivePeriod
from hardware.sim.scalar import RINT_MAX, RINT_SHIFT, rint

#: Closed-loop bandwidth of the position loops [rad/s].
BANDWIDTH_RAD_S = 100.0
#: The drive's reference speed limit as a fraction of the joint's ``max_speed_rad_s``: head-room for the
#: loop's overshoot, so that the joint itself stays under its limit.
SPEED_MARGIN = 0.95
#: The drive's velocity limit (Elmo VH/VL): the motoring current fades to zero over the last
#: ``SPEED_CAP_BAND`` of the joint's ``max_speed_rad_s``, so the drive never drives a joint past it.
SPEED_CAP_BAND = 0.04
#: Reference acceleration limit: time to reach full speed [s].
ACCEL_TIME_S = 0.05
#: How long a drive may deliver its peak current before folding back to the rated current [s] (assumed: a
#: typical Elmo peak duration; the thesis does not give the drives' PL[2]).
I2T_PEAK_S = 3.0
#: The position error the integrator ignores [encoder counts] (see the module doc).
INTEGRATOR_DEADBAND_COUNTS = 3.0
#: Standard deviation of the current readout noise [A] (the thesis' active current is visibly noisy).
CURRENT_NOISE_A = 0.03


class DriveBank:
    """The drives of all joints. ``inertia_diag``: joint inertia at home [kg m^2] (nq,), for the gains.

    The state is in the numpy arrays below (views of ``state``; read them, or write them in place, between
    calls) and ``folded``; ``begin()`` takes it as Python floats for one control period (``DrivePeriod``) and
    ``DrivePeriod.store()`` puts it back: the simulator's tick does its arithmetic on floats. The gains and
    limits are fixed at construction.
    """

    ref: np.ndarray  # reference at the end of the current period [rad]
    ref_start: np.ndarray  # reference at the start of the current period [rad]
    dref: np.ndarray  # reference change over the current period [rad]
    v_ff: np.ndarray  # reference velocity over the current period [rad/s]
    tau_ff: np.ndarray  # acceleration feed-forward torque over the current period [N m]
    ff_a: np.ndarray  # per-period feed-forward part of the current [A]
    integ: np.ndarray  # integral of the position error [rad s]
    i2t: np.ndarray  # thermal integral of I^2 - I_rated^2, >= 0 [A^2 s]
    limit_a: np.ndarray  # present current limit: peak_a, or rated_a while folded [A]
    current_a: np.ndarray  # active current of the last loop update [A]
    error: np.ndarray  # position error of the last loop update (following error) [rad]

    def __init__(self, desc: ArmDescription, inertia_diag: np.ndarray) -> None:
        J = np.asarray(inertia_diag, dtype=float)
        self.inertia = J
        w = BANDWIDTH_RAD_S
        self.kp = 3.0 * J * w**2
        self.ki = J * w**3
        self.kd = 3.0 * J * w
        self.torque_per_a = np.array([j.torque_per_amp_nm for j in desc.joints])
        self.peak_a = np.array([j.peak_current_a for j in desc.joints])
        self.rated_a = np.array([j.rated_current_a for j in desc.joints])
        self.i2t_budget = (self.peak_a**2 - self.rated_a**2) * I2T_PEAK_S  # [A^2 s]
        self.folded = np.zeros(desc.nq, dtype=bool)  # current limited to rated_a (I^2t spent)
        self._rated2 = self.rated_a**2
        self.counts_per_rad = np.array([j.counts_per_rad for j in desc.joints])
        self.amp_per_nm = 1.0 / self.torque_per_a
        self.kp_a = self.kp * self.amp_per_nm
        self.ki_a = self.ki * self.amp_per_nm
        self.kd_a = self.kd * self.amp_per_nm
        self.rad_per_count = 1.0 / self.counts_per_rad
        self.deadband_rad = INTEGRATOR_DEADBAND_COUNTS * self.rad_per_count
        self.max_speed = SPEED_MARGIN * np.array([j.max_speed_rad_s for j in desc.joints])
        self.max_accel = self.max_speed / ACCEL_TIME_S
        self.limit_speed = np.array([j.max_speed_rad_s for j in desc.joints])
        self._inv_cap_band = 1.0 / (SPEED_CAP_BAND * self.limit_speed)
        self.q_min = np.array([j.q_min_rad for j in desc.joints])
        self.q_max = np.array([j.q_max_rad for j in desc.joints])
        n = self.nq = desc.nq
        #: The state, one array (rows of nq in ``STATE_ROWS`` order; ``DrivePeriod`` copies it in and out at once).
        self.state = np.zeros(len(STATE_ROWS) * n)
        for k, name in enumerate(STATE_ROWS):
            setattr(self, name, self.state[k * n : (k + 1) * n])
        self.limit_a[:] = self.peak_a
        # floats into ``state`` through its buffer (struct packs a list 2x as fast as a numpy slice copies it)
        self.packer = struct.Struct(f"@{len(STATE_ROWS) * n}d")
        self.state_buffer = self.state.data
        self._cpr = self.counts_per_rad.tolist()
        self._rpc = self.rad_per_count.tolist()
        self.loop_constants = self._per_joint_loop_constants()
        #: The same, packed as doubles row by row for the C kernel (``hardware.sim._kernel.drive_update``).
        self.loop_constants_packed = b"".join(struct.pack(f"@{len(c)}d", *c) for c in self.loop_constants)
        self.setpoint_constants = list(
            zip(self.q_min.tolist(), self.q_max.tolist(), self.max_speed.tolist(), self.max_accel.tolist(),
                self.inertia.tolist(), self.kd.tolist(), self.amp_per_nm.tolist(), strict=True)
        )  # fmt: skip
        #: The same, packed as doubles row by row for the C kernel (``hardware.sim._kernel.follow``).
        self.setpoint_constants_packed = b"".join(struct.pack(f"@{len(c)}d", *c) for c in self.setpoint_constants)

    def _per_joint_loop_constants(self) -> list[tuple[float, ...]]:
        """Per joint, what ``DrivePeriod.update`` needs (floats). ``free_speed``: below it the velocity cap is
        exactly 1 (its formula gives >= 2 there), so the loop may skip it."""
        free = self.limit_speed * (1.0 - 2.0 * SPEED_CAP_BAND) if SPEED_CAP_BAND < 0.5 else -self.limit_speed
        columns = (
            self.counts_per_rad, self.rad_per_count, self.deadband_rad, self.kp_a, self.ki_a, self.kd_a,
            self.limit_speed, self._inv_cap_band, self.torque_per_a, self._rated2, self.i2t_budget,
            0.5 * self.i2t_budget, self.rated_a, self.peak_a, free,
        )  # fmt: skip
        return list(zip(*(c.tolist() for c in columns), strict=True))

    def encoder(self, q_rad: np.ndarray) -> np.ndarray:
        """Joint position as the encoder reports it (quantised to one count) [rad]."""
        return np.rint(q_rad * self.counts_per_rad) * self.rad_per_count

    def encoder_floats(self, q_rad: list[float]) -> list[float]:
        """``encoder`` on floats: the same numbers, as a list."""
        out, big, shift = [0.0] * self.nq, RINT_MAX, RINT_SHIFT
        for i, c in enumerate(self._cpr):
            x = q_rad[i] * c
            if -big < x < big:  # rint(x), hardware.sim.scalar
                r = (x + shift) - shift
                out[i] = (r if r != 0.0 else 0.0 * x) * self._rpc[i]
            else:
                out[i] = rint(x) * self._rpc[i]
        return out

    def hold(self, q_rad: np.ndarray, keep_integrator: bool = False) -> None:
        """Start holding the pose q: reference = q, feed-forward (and integrator unless kept) cleared."""
        self.ref[:] = np.clip(self.encoder(q_rad), self.q_min, self.q_max)
        self.ref_start[:] = self.ref
        self.dref[:] = 0.0
        self.v_ff[:] = 0.0
        self.tau_ff[:] = 0.0
        self.error[:] = 0.0
        self._feed_forward()
        if not keep_integrator:
            self.integ[:] = 0.0

    def new_setpoint(self, q_cmd: np.ndarray, period_s: float) -> None:
        """Take a set-point for the coming period (``DrivePeriod.new_setpoint``)."""
        period = self.begin()
        period.new_setpoint(np.asarray(q_cmd, dtype=float).tolist(), period_s)
        period.store()

    def quick_stop(self, decel_rad_s2: np.ndarray, period_s: float) -> bool:
        """Decelerate the reference to rest at ``decel`` [rad/s^2]; True once the reference is at rest."""
        self.ref_start[:] = self.ref
        dv = decel_rad_s2 * period_s
        v = np.sign(self.v_ff) * np.maximum(np.abs(self.v_ff) - dv, 0.0)
        self.tau_ff[:] = self.inertia * ((v - self.v_ff) / period_s)
        self.v_ff[:] = v
        self.ref += self.v_ff * period_s
        np.clip(self.ref, self.q_min, self.q_max, out=self.ref)
        self.dref[:] = self.ref - self.ref_start
        self._feed_forward()
        return not bool(np.any(self.v_ff))

    def update(self, q_rad: np.ndarray, v_rad_s: np.ndarray, frac: float, dt_s: float) -> np.ndarray:
        """One loop update (``DrivePeriod.update``); returns the motor joint torque [N m] (nq,)."""
        period = self.begin()
        tau = period.update(np.asarray(q_rad, dtype=float).tolist(), np.asarray(v_rad_s, dtype=float).tolist(),
                            frac, dt_s)  # fmt: skip
        period.store()
        return np.array(tau)

    def begin(self) -> DrivePeriod:
        """The drives' state as floats, for one control period; ``store()`` it when done."""
        return DrivePeriod(self)

    def _feed_forward(self) -> None:
        """Per-period part of the loop output [A]: Kd v_ff + acceleration feed-forward."""
        self.ff_a[:] = (self.kd * self.v_ff + self.tau_ff) * self.amp_per_nm
