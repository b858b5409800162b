"""What the console serves as its configuration: the arm, its joints and task axes, the modes' presets and every
bound the API checks (one function, for ``GET /api/config`` and the Zenoh queryable alike)."""

from __future__ import annotations

from controller.modes import PRESETS
from controller.types import GAIN_BOUNDS, MAX_TARGET_FORCE_N
from hardware.world import MAX_EXTERNAL_FORCE_N
from server.console.hub import Hub
from server.console.schemas import ConfigOut, JointOut
from server.formats.state import gains_dict


def served_config(hub: Hub) -> ConfigOut:
    """The console's configuration as ``GET /api/config`` serves it (and the Zenoh queryable answers)."""
    desc = hub.arm.description
    return ConfigOut(
        backend=hub.backend,
        simulated=hub.simulated,
        arm=desc.name,
        rate_hz=hub.rate_hz,
        joints=[
            JointOut(name=j.name, q_min_rad=j.q_min_rad, q_max_rad=j.q_max_rad, max_speed_rad_s=j.max_speed_rad_s)
            for j in desc.joints
        ],
        task_axes=list(desc.task_axes),
        modes={m: gains_dict(g) for m, g in PRESETS.items()},  # type: ignore[misc]
        gain_bounds={k: list(v) for k, v in GAIN_BOUNDS.items()},
        max_target_force_n=MAX_TARGET_FORCE_N,
        max_external_force_n=MAX_EXTERNAL_FORCE_N,
        lease_timeout_s=hub.lock.timeout_s,
        read_requires_token=hub.read_requires_token,
    )
