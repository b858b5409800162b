"""``ControllerConfig``: the controller's settings, validated, and the bounds of the numeric ones (``CONFIG_BOUNDS``).

Plain numbers and strings (served by ``GET /api/config``; the server's settings derive their bounds from here).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from controller.admittance import LAWS, Law
from controller.collision_values import (
    COLLISION_REACTIONS,
    HAND_THRESHOLD_BOUNDS_N,
    SENSITIVITY_BOUNDS,
    THRESHOLD_BOUNDS_NM,
    CollisionReaction,
)
from controller.types import FORCE_SOURCES, ForceSource
from hardware.values import check_float

#: Bounds of the numeric settings, inclusive [unit of the field] (server settings derive theirs from these).
CONFIG_BOUNDS: dict[str, tuple[float, float]] = {
    "force_limit_n": (1.0, 1000.0),
    "max_speed_m_s": (1e-3, 2.0),
    "max_offset_m": (1e-3, 2.0),
    "deadband_n": (0.0, 50.0),
    "force_cutoff_hz": (0.1, 500.0),
    "joint_limit_margin_rad": (0.0, 0.5),
    "workspace_margin_m": (0.0, 0.2),
    "min_radius_m": (0.0, 1.0),
    "ik_tol_m": (1e-9, 1e-2),
    "ik_max_iterations": (1.0, 100.0),
    "tare_samples": (1.0, 10000.0),
    "joint_speed_fraction": (0.05, 1.0),
    "current_settle_s": (0.0, 5.0),
    "current_observer_per_s": (0.1, 1000.0),
    "current_cutoff_hz": (0.1, 100.0),
    "cross_check_n": (0.0, 1000.0),
    "cross_check_s": (0.0, 3600.0),
    "payload_tolerance_kg": (0.0, 20.0),
    "collision_sensitivity": SENSITIVITY_BOUNDS,
    "collision_hand_n": HAND_THRESHOLD_BOUNDS_N,
}


@dataclass(frozen=True)
class ControllerConfig:
    """Controller settings (plain numbers and strings: served by /api/config). Validated on construction.

    force_source: 'sensor' (wrist F/T) or 'current' (motor currents); force_limit_n: |F| above this
    latches ``force_limit``; max_speed_m_s: set-point speed limit; max_offset_m: per-axis saturation of
    the set-point offset from its anchor; deadband_n: force deadband (magnitude); force_cutoff_hz:
    low-pass corner of the force estimate; joint_limit_margin_rad: IK keeps this far from the limits;
    workspace_margin_m: set-points stay this far inside full reach; min_radius_m: and this far out of the
    shoulder; ik_tol_m: IK acceptance; ik_max_iterations: DLS iterations per tick; tare_samples: sensor
    bias average; law: 'admittance' (eq. 3.17/3.21) or 'stiffness' (eq. 3.24); joint_speed_fraction:
    q_cmd moves each joint at most this fraction of ArmModel.max_speed_rad_s (drives that cap their
    own speed just under the limit then never fall behind the command); current_settle_s: with
    force_source 'current', the force reads zero (not detectable) while the drives are disabled and for
    this long after they are enabled, while their hold current winds up; current_observer_per_s: the
    bandwidth K_O of the momentum observer that takes the drives' tracking effort out of the current
    (``controller.force``); current_cutoff_hz: low-pass corner after it; cross_check: with the sensor as
    the source, also estimate the force from currents and compare (``controller.crosscheck``): the drift
    alarm when they differ by more than cross_check_n [N] for cross_check_s [s]; payload_tolerance_kg: with a
    payload configured, enable is refused while the wrist sensor measures a mass further from it than this.
    """

    force_source: ForceSource = "sensor"
    force_limit_n: float = 150.0
    max_speed_m_s: float = 0.25
    max_offset_m: float = 0.3
    deadband_n: float = 0.5
    force_cutoff_hz: float = 20.0
    joint_limit_margin_rad: float = 0.02
    workspace_margin_m: float = 0.005
    min_radius_m: float = 0.12
    ik_tol_m: float = 1e-6
    ik_max_iterations: int = 10
    tare_samples: int = 50
    law: Law = "admittance"
    joint_speed_fraction: float = 0.9
    current_settle_s: float = 0.3
    current_observer_per_s: float = 150.0
    current_cutoff_hz: float = 30.0
    cross_check: bool = False
    cross_check_n: float = 10.0
    cross_check_s: float = 1.0
    payload_tolerance_kg: float = 0.5
    collision: bool = True
    collision_reaction: CollisionReaction = "stop"
    collision_sensitivity: float = 1.0
    collision_threshold_nm: tuple[float, ...] | None = None
    collision_hand_n: float = 100.0

    def __post_init__(self) -> None:
        if self.force_source not in FORCE_SOURCES:
            raise ValueError(f"force_source must be 'sensor' or 'current', got {self.force_source!r}")
        if not isinstance(self.cross_check, bool):
            raise ValueError(f"cross_check must be a bool, got {self.cross_check!r}")
        if not isinstance(self.collision, bool):
            raise ValueError(f"collision must be a bool, got {self.collision!r}")
        if self.collision_reaction not in COLLISION_REACTIONS:
            raise ValueError(
                f"collision_reaction must be one of {COLLISION_REACTIONS}, got {self.collision_reaction!r}"
            )
        if self.collision_threshold_nm is not None:
            lo, hi = THRESHOLD_BOUNDS_NM
            values = tuple(check_float("collision_threshold_nm", v, lo, hi) for v in self.collision_threshold_nm)
            object.__setattr__(self, "collision_threshold_nm", values)
        if self.law not in LAWS:
            raise ValueError(f"law must be one of {LAWS}, got {self.law!r}")
        for f in fields(self):
            if f.name in CONFIG_BOUNDS:
                lo, hi = CONFIG_BOUNDS[f.name]
                v = check_float(f.name, getattr(self, f.name), lo, hi)
                if f.name in ("ik_max_iterations", "tare_samples"):
                    if v != int(v):
                        raise ValueError(f"{f.name} must be an integer, got {getattr(self, f.name)!r}")
                    object.__setattr__(self, f.name, int(v))
                else:
                    object.__setattr__(self, f.name, v)
