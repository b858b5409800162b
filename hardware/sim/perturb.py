"""A simulated arm that is not its datasheet: the description's uncertain numbers scaled by seeded factors.

``perturb_description(desc, seed)`` returns the description of the "true" arm: per joint, Coulomb and
breakaway friction (one factor), viscous friction, the motor's torque constant and rotor inertia, and the
link's mass (centre of mass and inertia scaled with it: the same shape, a different density) each multiplied
by a factor drawn uniformly in [1 - ``PERTURB_FRACTION``, 1 + ``PERTURB_FRACTION``] from
``numpy.random.default_rng(seed)``. Geometry, gear ratios, limits and the drives' electrical ratings stay:
those are known from drawings and datasheets. ``SimArm(desc, sim_perturb=seed)`` simulates the perturbed
arm while its ``description`` stays ``desc`` (what the controller believes); ``true_description`` reports it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from hardware.description import ArmDescription, JointSpec, LinkInertia

#: Largest relative deviation of a perturbed number from the description.
PERTURB_FRACTION = 0.3


def _scaled_link(link: LinkInertia, factor: float) -> LinkInertia:
    inertia = tuple(tuple(factor * v for v in row) for row in link.inertia_kg_m2)
    return replace(link, mass_kg=factor * link.mass_kg, inertia_kg_m2=inertia)  # type: ignore[arg-type]


def _perturbed_joint(j: JointSpec, f: np.ndarray) -> JointSpec:
    return replace(
        j,
        coulomb_friction_nm=float(f[0]) * j.coulomb_friction_nm,
        breakaway_friction_nm=float(f[0]) * j.static_friction_nm,
        viscous_friction_nm_s_per_rad=float(f[1]) * j.viscous_friction_nm_s_per_rad,
        torque_constant_nm_per_a=float(f[2]) * j.torque_constant_nm_per_a,
        rotor_inertia_kg_m2=float(f[3]) * j.rotor_inertia_kg_m2,
        link=_scaled_link(j.link, float(f[4])),
    )


def perturb_description(desc: ArmDescription, seed: int) -> ArmDescription:
    """The true arm for ``seed`` (module doc). ValueError for a seed that is not a non-negative int."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"sim_perturb must be a non-negative integer seed, got {seed!r}")
    rng = np.random.default_rng(seed)
    factors = rng.uniform(1.0 - PERTURB_FRACTION, 1.0 + PERTURB_FRACTION, size=(desc.nq, 5))
    joints = tuple(_perturbed_joint(j, f) for j, f in zip(desc.joints, factors, strict=True))
    return replace(desc, joints=joints)
