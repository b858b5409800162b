"""Rigid-body dynamics of the simulated arm: pinocchio's ABA (or its compiled equal, ``hardware.sim.rigid_calls``),
joint friction, hard joint stops.

``RigidArm`` owns a private copy of the pinocchio model of ``hardware.model.build_pinocchio_arm`` with

- reflected rotor inertia N^2 J_rotor on the joint diagonal (``model.armature``, used by ABA and CRBA);
- the payload as a point mass added to the last body's inertia at the end-effector origin (the model
  copy is updated when the payload changes, so gravity, inertia and Coriolis effects of the payload are
  exact and the system stays conservative).

Friction is the LuGre bristle model with a Stribeck peak (Canudas de Wit et al. 1995), as geared joints
show it: a bristle deflection z [rad] with ``dz/dt = v - |v| z / z_max(v)``, ``z_max(v) = s(v) / sigma0``,
``s(v) = F_c + (F_s - F_c) exp(-(v / v_s)^2)``; friction torque ``sigma0 z + sigma1 dz/dt + b v``.
- stiction: at rest it holds any load within +-F_s (breakaway ``JointSpec.static_friction_nm``); sliding
  it falls to F_c sign(v) + b v (Coulomb ``coulomb_friction_nm``) above the Stribeck velocity v_s;
- rest hysteresis: at rest z keeps the deflection it had when the joint stopped, so a joint held still by
  its position loop holds a torque anywhere in the band, depending on how it got there (coming down it
  stops with the friction holding the load up, coming up with the friction against the motor).
The pre-sliding deflection at breakaway is ``PRESLIDE_RAD`` (under one encoder count).

Hard stops: beyond a joint limit, a stiff spring-damper that only pushes back.

Integration: semi-implicit (symplectic) Euler, v += a dt then q += v dt, with the bristle state updated
implicitly (unconditionally stable). ``step`` with zero friction and no stops conserves energy to
O(dt) (tested: < 1 % over 10 s at 0.5 ms).

All arrays are shape (nq,) joint-side quantities [rad, rad/s, N m] unless stated. The step's arithmetic runs
on Python floats in ``hardware.sim.dynamics_period`` (``begin()``), bit for bit the numpy it replaced.
"""

from __future__ import annotations

import struct

import numpy as np
import pinocchio as pin

from hardware.description import ArmDescription
from hardware.model import build_pinocchio_arm
from hardware.sim.dynamics_period import STATE_ROWS, DynamicsPeriod
from hardware.sim.rigid_calls import rigid_calls

#: Bristle deflection at full Coulomb friction [rad] (pre-sliding displacement, under one encoder count).
PRESLIDE_RAD = 1e-6
#: Natural frequency of a hard stop on the joint's own inertia [rad/s]; damping ratio of the stop.
STOP_OMEGA_RAD_S = 300.0
STOP_ZETA = 0.7


class RigidArm:
    """Joint state (q, v) of the arm and one physics step. Not thread-safe: one owner thread.

    friction: False = frictionless (for energy tests and bare-dynamics runs); stops: False = no hard stops.
    The state arrays are views of ``state`` (write them in place); the constants are fixed at construction.
    """

    q: np.ndarray  # joint positions [rad]
    v: np.ndarray  # joint velocities [rad/s]
    z: np.ndarray  # friction bristle deflections [rad]
    friction_nm: np.ndarray  # friction torque of the last step [N m]
    stop_nm: np.ndarray  # hard-stop torque of the last step that checked the stops [N m]

    def __init__(self, desc: ArmDescription, *, friction: bool = True, stops: bool = True) -> None:
        pa = build_pinocchio_arm(desc)
        self.desc = desc
        self.nq = desc.nq
        self.model: pin.Model = pin.Model(pa.model)
        self.model.armature = np.array([j.reflected_inertia_kg_m2 for j in desc.joints])
        self.ee_frame_id = pa.ee_frame_id
        self._last_joint = self.model.frames[self.ee_frame_id].parentJoint
        self._ee_in_joint = self.model.frames[self.ee_frame_id].placement.translation.copy()
        self._base_inertia = pin.Inertia(self.model.inertias[self._last_joint])
        self.data = self.model.createData()
        self.payload_kg = 0.0
        self.friction_enabled = friction
        self.stops_enabled = stops
        self.q_min = np.array([j.q_min_rad for j in desc.joints])
        self.q_max = np.array([j.q_max_rad for j in desc.joints])
        self.coulomb_nm = np.maximum([j.coulomb_friction_nm for j in desc.joints], 1e-9)
        self.breakaway_nm = np.array([j.static_friction_nm for j in desc.joints])
        self.viscous = np.array([j.viscous_friction_nm_s_per_rad for j in desc.joints])
        self._inv_vs = 1.0 / np.array([j.stribeck_rad_s for j in desc.joints])
        self.sigma0 = np.maximum(self.breakaway_nm, 1e-9) / PRESLIDE_RAD
        # Joint inertia scale at home: armature + link inertia on the diagonal, for stop and bristle damping.
        self.inertia_diag = np.diag(self.mass_matrix(np.array(desc.home_q_rad))).copy()
        self.sigma1 = 2.0 * 0.7 * np.sqrt(self.sigma0 * self.inertia_diag)
        self._s1_plus_b = self.sigma1 + self.viscous
        self._stribeck_nm = self.breakaway_nm - self.coulomb_nm
        self._q_mid = (self.q_min + self.q_max) / 2.0
        self._q_half = (self.q_max - self.q_min) / 2.0
        self.k_stop = self.inertia_diag * STOP_OMEGA_RAD_S**2
        self.c_stop = 2.0 * STOP_ZETA * self.inertia_diag * STOP_OMEGA_RAD_S
        #: Per joint, the floats ``DynamicsPeriod`` uses (fixed at construction): 1/v_s, sigma0, F_c, F_s - F_c,
        #: sigma1 + b, sigma1, q_min, q_max, stop stiffness, stop damping, limits' mid-point, half range.
        self.constants: list[tuple[float, ...]] = list(
            zip(*(a.tolist() for a in (
                self._inv_vs, self.sigma0, self.coulomb_nm, self._stribeck_nm, self._s1_plus_b, self.sigma1,
                self.q_min, self.q_max, self.k_stop, self.c_stop, self._q_mid, self._q_half)), strict=True)
        )  # fmt: skip
        #: The same, packed as doubles row by row for the C kernel (``hardware.sim._kernel.dynamics_step``).
        self.constants_packed = b"".join(struct.pack(f"@{len(c)}d", *c) for c in self.constants)
        n = self.nq
        #: The state, one array (rows of nq in ``STATE_ROWS`` order; ``DynamicsPeriod`` copies it in and out).
        self.state = np.zeros(len(STATE_ROWS) * n)
        for k, name in enumerate(STATE_ROWS):
            setattr(self, name, self.state[k * n : (k + 1) * n])
        self.q[:] = desc.home_q_rad
        self.tau_buffer = np.zeros(n)  # the torques handed to ABA
        self._new_calls()
        # floats into the arrays (struct packs a list twice as fast as numpy's slice assignment converts it)
        self.qv_packer = struct.Struct(f"@{2 * n}d")  # q and v, the first rows of state
        self.rest_packer = struct.Struct(f"@{(len(STATE_ROWS) - 2) * n}d")  # the rows after them
        self.tau_packer = struct.Struct(f"@{n}d")
        self.state_buffer, self.tau_view = self.state.data, self.tau_buffer.data
        #: (v, the bristles' relaxation rate at v) of the last step with friction (``DynamicsPeriod``).
        self.relax_at: tuple[list[float], list[float] | None] = ([], None)

    # --- configuration -------------------------------------------------------------------------------

    def set_state(self, q_rad: np.ndarray, v_rad_s: np.ndarray | None = None) -> None:
        """Place the arm at q (and v, default rest); friction bristles relax."""
        self.q[:] = q_rad
        self.v[:] = 0.0 if v_rad_s is None else v_rad_s
        self.z[:] = 0.0

    def set_payload(self, mass_kg: float) -> None:
        """A point mass [kg] at the end-effector origin, added to the last body's inertia."""
        if mass_kg == self.payload_kg:
            return
        point = pin.Inertia(mass_kg, self._ee_in_joint, np.zeros((3, 3)))
        self.model.inertias[self._last_joint] = self._base_inertia + point
        self.data = self.model.createData()
        self._new_calls()
        self.payload_kg = mass_kg

    def _new_calls(self) -> None:
        """The rigid-body calls for the model as it is now (``hardware.sim.rigid_calls``; the data object, and with
        it the calls, change with the payload: the periods take them anew)."""
        calls = rigid_calls(self.model, self.data, self.ee_frame_id, self.q, self.v, self.tau_buffer)
        #: ABA as a call (``RigidCalls.aba``): the periods call it on ``q``, ``v`` and ``tau_buffer``.
        self.aba_call = calls.aba
        #: ``hand()``'s Jacobian and ``hand_position()``'s kinematics as calls (function, its arguments).
        self.jacobian_call, self.fk_call = calls.jacobian, calls.kinematics
        #: Live arrays of the hand's position (3,) and the transpose of its rotation (3, 3): what the last
        #: kinematics call left there (renewed with the calls).
        self.ee_views = calls.ee_views

    # --- dynamics quantities --------------------------------------------------------------------------

    def mass_matrix(self, q_rad: np.ndarray) -> np.ndarray:
        """M(q) + armature, (nq, nq) symmetric [kg m^2]."""
        M = pin.crba(self.model, self.data, q_rad)
        return np.triu(M) + np.triu(M, 1).T

    def gravity_torque(self, q_rad: np.ndarray) -> np.ndarray:
        """Joint torques [N m] that hold the arm (with payload) at rest at q (RNEA with v = a = 0)."""
        return pin.computeGeneralizedGravity(self.model, self.data, q_rad).copy()

    def energy_j(self) -> float:
        """Kinetic (links + rotors) plus potential energy [J] of the current state."""
        T = 0.5 * float(self.v @ self.mass_matrix(self.q) @ self.v)
        V = float(pin.computePotentialEnergy(self.model, self.data, self.q))
        return T + V

    def hand_position(self) -> np.ndarray:
        """Hand position [m] (3,) in base axes at the current q (forward kinematics only; a view that the next
        kinematics call overwrites), as ``hand()`` gives it."""
        fk, *args = self.fk_call
        fk(*args)
        return self.ee_views[0]

    def hand(self) -> tuple[np.ndarray, np.ndarray]:
        """Hand position [m] (3,) and linear Jacobian (3, nq) in base axes at the current q."""
        jacobian, *args = self.jacobian_call
        return self.ee_views[0], jacobian(*args)[:3]

    def ee_rotation(self) -> np.ndarray:
        """Rotation of the end-effector frame in base axes (3, 3), from the last ``hand()``/``hand_position()``."""
        return self.ee_views[1].T

    # --- one step -------------------------------------------------------------------------------------

    def near_limits(self, margin_rad: float) -> bool:
        """True when some joint is within ``margin_rad`` of (or beyond) one of its limits."""
        return self.begin().near_limits(margin_rad)

    def step(self, tau_nm: np.ndarray, dt_s: float, stops: bool = True) -> None:
        """Advance by dt under applied joint torques tau (motor + external, without friction and stops).

        LuGre friction: F = s0 z + s1 dz + b v with dz = v - |v| z / z_max(v), i.e.
        F = s0 z + (s1 + b) v - (s0 s1 / s(v)) |v| z (opposes motion); then the hard stops (a stiff
        spring-damper for joints beyond a limit, pushing only), ABA, v += a dt, q += v dt, and the bristle
        state's implicit update. stops: False skips the hard-stop check for this step (the caller knows no
        joint is near a limit). The arithmetic is ``DynamicsPeriod.step``'s.
        """
        period = self.begin()
        period.step(np.asarray(tau_nm, dtype=float).tolist(), dt_s, stops)
        period.store()

    def begin(self) -> DynamicsPeriod:
        """The joint state as floats, for the steps of one control period; ``store()`` it when done."""
        return DynamicsPeriod(self)

    def lock(self) -> None:
        """Brakes: the joints stop instantly and stay where they are (velocity zero, bristles kept)."""
        self.v[:] = 0.0
