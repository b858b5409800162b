"""The arm's description as data: DH table, limits, inertias, gear and drive parameters.

Everything the simulator, the drive backends and the controller need to know about an arm lives here,
as frozen values. Numbers come from the thesis (table 3.1, table 3.2, section 4.4) where it gives them;
the rest are stated assumptions, marked ``assumed`` with the reasoning, to be replaced by measurements
of the real arm.

Conventions
- Modified Denavit-Hartenberg (Craig 2005, thesis eq. 3.1): ``{i-1}T_i = RotX(alpha_{i-1}) TransX(a_{i-1})
  RotZ(theta_i) TransZ(d_i)``; ``theta_i = q_i + theta_offset_i``.
- Base frame: x forward, z up for WorkPartner; the planar SimPartner arm moves in base x-y and its
  gravity points along -y (thesis figure 3.7: the shoulder frame of a vertical plane).
- Inertial parameters of link i are given in frame i (the frame of joint i).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class LinkInertia:
    """Rigid-body parameters of one link, in the link's own (joint) frame.

    mass_kg: link mass [kg]; com_m: centre of mass [m] in the link frame; inertia_kg_m2: 3x3 inertia
    about the centre of mass [kg m^2], in the link frame's axes.
    """

    mass_kg: float
    com_m: Vec3
    inertia_kg_m2: Mat3


@dataclass(frozen=True)
class JointSpec:
    """One revolute joint: its DH row, limits, gear train and Elmo drive parameters.

    Joint-side quantities are at the output of the gear; motor-side ones at the motor shaft.
    joint torque [N m] = gear_ratio * efficiency * torque_constant_nm_per_a * motor current [A].
    """

    name: str
    alpha_prev_rad: float
    a_prev_m: float
    d_m: float
    theta_offset_rad: float
    q_min_rad: float
    q_max_rad: float
    max_speed_rad_s: float
    gear_ratio: float
    efficiency: float
    torque_constant_nm_per_a: float
    rated_current_a: float
    peak_current_a: float
    rotor_inertia_kg_m2: float
    coulomb_friction_nm: float
    viscous_friction_nm_s_per_rad: float
    encoder_counts_per_motor_rev: int
    direction: int
    zero_offset_counts: int
    link: LinkInertia
    #: Breakaway (static) friction [N m]: the torque that starts a joint at rest; 0 means the Coulomb level.
    breakaway_friction_nm: float = 0.0
    #: Stribeck velocity [rad/s]: the friction falls from breakaway to Coulomb over about this joint speed.
    stribeck_rad_s: float = 0.002
    #: Offset of the drive's current readout [A] (read = true + offset); 0 unless calibrated.
    current_offset_a: float = 0.0

    @property
    def static_friction_nm(self) -> float:
        """Breakaway friction [N m]: ``breakaway_friction_nm``, or the Coulomb level when that is 0."""
        return max(self.breakaway_friction_nm, self.coulomb_friction_nm)

    @property
    def torque_per_amp_nm(self) -> float:
        """Joint torque per ampere of motor current [N m / A]."""
        return self.gear_ratio * self.efficiency * self.torque_constant_nm_per_a

    @property
    def counts_per_rad(self) -> float:
        """Encoder counts per radian of joint motion (sign not included: see ``direction``)."""
        return self.encoder_counts_per_motor_rev * self.gear_ratio / (2.0 * math.pi)

    @property
    def reflected_inertia_kg_m2(self) -> float:
        """Rotor inertia seen at the joint, N^2 J_rotor [kg m^2]."""
        return self.gear_ratio**2 * self.rotor_inertia_kg_m2


@dataclass(frozen=True)
class Tool:
    """A rigid tool at the end-effector: offset of its tip from frame N [m] and its mass (may be 0)."""

    offset_m: Vec3 = (0.0, 0.0, 0.0)
    mass_kg: float = 0.0
    com_m: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ArmDescription:
    """A serial arm of revolute joints.

    task_axes: which base translational axes (x, y, z) the hand can move along (planar arms: z is
    not). home_q_rad: a well-conditioned start pose, away from singularities and limits.
    """

    name: str
    joints: tuple[JointSpec, ...]
    gravity_m_s2: Vec3
    home_q_rad: tuple[float, ...]
    task_axes: tuple[bool, bool, bool]
    tool: Tool = field(default_factory=Tool)
    max_reach_m: float = 0.0

    @property
    def nq(self) -> int:
        return len(self.joints)

    def __post_init__(self) -> None:
        if len(self.home_q_rad) != len(self.joints):
            raise ValueError("home_q_rad: one value per joint")
        for j, q in zip(self.joints, self.home_q_rad, strict=True):
            if not j.q_min_rad < j.q_max_rad:
                raise ValueError(f"{j.name}: q_min_rad must be below q_max_rad")
            if not j.q_min_rad <= q <= j.q_max_rad:
                raise ValueError(f"home_q_rad: {j.name} home outside its limits")


def _box_inertia(mass_kg: float, lx: float, ly: float, lz: float) -> Mat3:
    """Inertia of a solid box about its centre [kg m^2]."""
    k = mass_kg / 12.0
    return ((k * (ly**2 + lz**2), 0.0, 0.0), (0.0, k * (lx**2 + lz**2), 0.0), (0.0, 0.0, k * (lx**2 + ly**2)))


# Elmo Whistle WHI-5/60 (thesis section 3.2, FIELD-NOTES): 5 A continuous, 10 A peak, 12-60 V.
_RATED_A = 5.0
_PEAK_A = 10.0
# assumed: graphite-brush DC motor of the 48 V arm (table 3.1). k_t 0.0235 N m/A and a 0.6 gear
# efficiency give the shoulder ~160 N m at 5 A, enough for the 10 kg payload at 1 m reach (table 3.1).
_KT = 0.0235
_ETA = 0.6
# assumed: rotor 3.3e-6 kg m^2 (a 30 mm brush motor); with 2272.4:1 this reflects to ~17 kg m^2.
_ROTOR = 3.3e-6
# assumed: 500-line quadrature encoder (2000 counts/motor rev). With 2272.4:1 that gives ~724 000
# counts/joint rev; the thesis' "400000 ticks ~ 30 deg" (section 4.4.1) implies a finer count at the
# shoulder: per-joint values are parameters of the drive backend and are checked on the real arm.
_COUNTS = 2000
# Friction of a harmonic-drive joint (assumed; what the numbers rest on): harmonic drives show stiction
# (breakaway above the sliding level) and a hysteresis of the held torque at rest (Tuttle and Seering 1996,
# a nonlinear model of a harmonic-drive transmission); the thesis gives no friction numbers. Breakaway
# 1.3 x Coulomb is an assumed, typical ratio. The magnitudes are set from the thesis' figure 4.14: coming
# to rest from above or below leaves the held torque anywhere within about +-Coulomb of gravity; the
# shoulder's 2.5 N m makes that spread 5 N m = 1.04 kg at the 0.49 m home lever (section 4.4.1: loads under
# 1.03-1.3 kg not distinguishable in the active current, linear above). The elbow and wrist scale with
# their gears (1.2 and 0.5 N m). Stribeck velocity 2 mrad/s at the joint (about 40 rpm at the motor).
BREAKAWAY_RATIO = 1.3
STRIBECK_RAD_S = 0.002
# assumed: motor speed limit 8000 rpm -> joint speed = 837.8 rad/s / gear ratio.
_MOTOR_MAX_RAD_S = 8000.0 * 2.0 * math.pi / 60.0


def _joint(
    name: str,
    alpha_deg: float,
    a_m: float,
    limits_deg: tuple[float, float],
    gear: float,
    link: LinkInertia,
    coulomb_nm: float,
    viscous: float,
    direction: int = 1,
) -> JointSpec:
    """One joint of the tables below; breakaway friction ``BREAKAWAY_RATIO`` times the Coulomb level."""
    return JointSpec(
        name=name,
        alpha_prev_rad=alpha_deg * _DEG,
        a_prev_m=a_m,
        d_m=0.0,
        theta_offset_rad=0.0,
        q_min_rad=limits_deg[0] * _DEG,
        q_max_rad=limits_deg[1] * _DEG,
        max_speed_rad_s=_MOTOR_MAX_RAD_S / gear,
        gear_ratio=gear,
        efficiency=_ETA,
        torque_constant_nm_per_a=_KT,
        rated_current_a=_RATED_A,
        peak_current_a=_PEAK_A,
        rotor_inertia_kg_m2=_ROTOR,
        coulomb_friction_nm=coulomb_nm,
        viscous_friction_nm_s_per_rad=viscous,
        encoder_counts_per_motor_rev=_COUNTS,
        direction=direction,
        zero_offset_counts=0,
        link=link,
        breakaway_friction_nm=BREAKAWAY_RATIO * coulomb_nm,
        stribeck_rad_s=STRIBECK_RAD_S,
    )


def workpartner_description(tool: Tool | None = None) -> ArmDescription:
    """One WorkPartner arm: five revolute joints, modified DH table 3.2 exactly.

    a = (0, 0, 0.3, 0.3, 0) m, alpha = (0, -90, 0, 0, -90) deg, d = 0; the end-effector is frame 5
    (the wrist centre) unless a tool is given. Joints: shoulder yaw, shoulder inclination, elbow,
    wrist inclination, wrist rotation (section 3.1). At q = 0 the arm is stretched along +x
    (a singularity); positive shoulder and elbow angles lower the arm.

    Gear ratios: table 3.1 gives the range 957.6:1 to 2272.4:1 only; assumed: the shoulder joints
    carry the highest (2272.4), the elbow 1520, the wrist the lowest (957.6).
    Joint limits: figure 3.2's ranges are not legible in the text source; assumed, conservative:
    yaw +-100 deg, shoulder -90..+90, elbow -160..+10, wrist inclination +-100, wrist rotation +-180.
    Link masses: the thesis gives none; assumed from a 10 kg-payload aluminium arm of 0.6 m:
    shoulder housing 2.0 kg (on the yaw axis), upper arm 3.0 kg, forearm 2.0 kg, wrist 1.0 kg + 0.5 kg.
    Friction: assumed Coulomb 2.5 N m (breakaway 3.25 N m) at the joint for the big gears, which puts the
    rest-hysteresis band of the shoulder (+-Coulomb around gravity) at ~1 kg at the hand, as the thesis
    measured (section 4.4.1: loads under 1.03-1.3 kg not distinguishable in active current); see
    ``BREAKAWAY_RATIO`` for what the numbers rest on.
    """
    links = (
        LinkInertia(2.0, (0.0, 0.0, 0.05), _box_inertia(2.0, 0.12, 0.12, 0.15)),
        LinkInertia(3.0, (0.15, 0.0, 0.0), _box_inertia(3.0, 0.30, 0.08, 0.08)),
        LinkInertia(2.0, (0.15, 0.0, 0.0), _box_inertia(2.0, 0.30, 0.07, 0.07)),
        LinkInertia(1.0, (0.0, 0.0, 0.0), _box_inertia(1.0, 0.08, 0.08, 0.08)),
        LinkInertia(0.5, (0.0, 0.0, 0.03), _box_inertia(0.5, 0.06, 0.06, 0.06)),
    )
    joints = (
        _joint("shoulder_yaw", 0.0, 0.0, (-100.0, 100.0), 2272.4, links[0], 2.5, 2.0),
        _joint("shoulder_pitch", -90.0, 0.0, (-90.0, 90.0), 2272.4, links[1], 2.5, 2.0),
        _joint("elbow", 0.0, 0.3, (-160.0, 10.0), 1520.0, links[2], 1.2, 1.5),
        _joint("wrist_pitch", 0.0, 0.3, (-100.0, 100.0), 957.6, links[3], 0.5, 0.5),
        _joint("wrist_roll", -90.0, 0.0, (-180.0, 180.0), 957.6, links[4], 0.5, 0.5),
    )
    tool = tool or Tool()
    reach = 0.6 + math.sqrt(sum(c * c for c in tool.offset_m))
    return ArmDescription(
        name="workpartner",
        joints=joints,
        gravity_m_s2=(0.0, 0.0, -9.81),
        # Upper arm 0.5 rad below horizontal, forearm 0.7 rad above: hand 0.49 m forward, 0.05 m up.
        home_q_rad=(0.0, 0.5, -1.2, 0.7, 0.0),
        task_axes=(True, True, True),
        tool=tool,
        max_reach_m=reach,
    )


def simpartner_description(l1_m: float = 0.3, l2_m: float = 0.3) -> ArmDescription:
    """The planar 2-link SimPartner arm of section 3.4.1 (shoulder and elbow in one vertical plane).

    Joint axes along base z, the arm moves in base x-y; gravity along -y (the shoulder frame of
    figure 3.7). Link lengths default to WorkPartner's 0.3 m; masses as WorkPartner's upper arm and
    forearm (assumed); the hand is the tip of link 2.
    """
    for name, value in (("l1_m", l1_m), ("l2_m", l2_m)):
        if not (math.isfinite(value) and 0.01 <= value <= 5.0):
            raise ValueError(f"{name} must be a finite length in [0.01, 5] m, got {value!r}")
    link1 = LinkInertia(3.0, (l1_m / 2, 0.0, 0.0), _box_inertia(3.0, l1_m, 0.08, 0.08))
    link2 = LinkInertia(2.0, (l2_m / 2, 0.0, 0.0), _box_inertia(2.0, l2_m, 0.07, 0.07))
    joints = (
        _joint("shoulder", 0.0, 0.0, (-170.0, 170.0), 2272.4, link1, 2.5, 2.0),
        _joint("elbow", 0.0, l1_m, (-170.0, 170.0), 1520.0, link2, 1.2, 1.5),
    )
    return ArmDescription(
        name="simpartner",
        joints=joints,
        gravity_m_s2=(0.0, -9.81, 0.0),
        # Upper arm 0.6 rad below horizontal, elbow bent up 1.2 rad.
        home_q_rad=(-0.6, 1.2),
        task_axes=(True, True, False),
        tool=Tool(offset_m=(l2_m, 0.0, 0.0)),
        max_reach_m=l1_m + l2_m,
    )
