"""The columns of a recording's ``state`` table: each field of ``/state`` (``types.State``) flattened.

- ``ee_position_m``, ``setpoint_m``, ``anchor_m`` -> ``ee_x_m``, ``ee_y_m``, ``ee_z_m``; ``setpoint_x_m`` ...;
  ``anchor_x_m`` ... (base axes);
- ``wrench_n`` (the hand force the controller uses) -> ``force_x_n``, ``force_y_n``, ``force_z_n``;
- ``force_current_n``, ``force_difference_n`` -> ``force_current_x_n`` ...; ``force_difference_x_n`` ...
  (NaN without the cross-check);
- ``q_rad``, ``dq_rad_s``, ``current_a`` (per joint) -> ``q_0_rad`` ... ``q_4_rad``; ``dq_0_rad_s`` ...;
  ``current_0_a`` ...;
- ``gains`` -> ``stiffness_x_n_per_m`` ..., ``damping_x_ns_per_m`` ..., ``mass_x_kg`` ...;
- ``loop``, ``control``, ``stability``, ``replay`` -> ``loop_rate_hz``, ``loop_period_p99_ms`` ...;
  ``control_held``, ``control_owner``; ``stability_active`` ...; ``replay_id``, ``replay_phase``,
  ``replay_progress`` (None without a replay);
- ``collision`` -> ``collision_enabled`` ... ``collision_link``, its per-joint lists as ``collision_residual_0_nm`` ...,
  ``collision_threshold_0_nm`` ... (all None without a detector);
- ``faults``, ``notes`` -> the fault codes (the notes) joined with ``;`` (empty: none);
- every other field keeps its name (``tick``, ``mode``, ``enabled``, ``payload_kg``, ``fixture_distance_m`` ...).

The table is indexed by the loop's time ``t_s`` [s]. A value the arm could not measure is NaN.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from typing import Any

from wpconsole_client.types import Collision, ControlStatus, Gains, LoopStats, Replay, Stability, State

AXES = ("x", "y", "z")
#: Vector fields in base axes: (column prefix, unit); a column is ``<prefix>_<axis>_<unit>``.
AXIS_VECTORS: dict[str, tuple[str, str]] = {
    "ee_position_m": ("ee", "m"),
    "setpoint_m": ("setpoint", "m"),
    "anchor_m": ("anchor", "m"),
    "wrench_n": ("force", "n"),
    "force_current_n": ("force_current", "n"),
    "force_difference_n": ("force_difference", "n"),
}
#: Per-joint vector fields: (column prefix, unit); a column is ``<prefix>_<joint index>_<unit>``.
JOINT_VECTORS: dict[str, tuple[str, str]] = {
    "q_rad": ("q", "rad"),
    "dq_rad_s": ("dq", "rad_s"),
    "current_a": ("current", "a"),
}
#: The gains (each per axis): (column prefix, unit).
GAIN_VECTORS: dict[str, tuple[str, str]] = {
    "stiffness_n_per_m": ("stiffness", "n_per_m"),
    "damping_ns_per_m": ("damping", "ns_per_m"),
    "mass_kg": ("mass", "kg"),
}
#: Lists of text joined with ";" into one column.
JOINED = ("faults", "notes")
#: The loop's time, the state table's index.
INDEX = "t_s"


#: Objects whose fields become ``<field>_<subfield>`` columns (all None when the object is: no replay).
NESTED: dict[str, tuple[str, ...]] = {
    name: tuple(f.name for f in dataclasses.fields(cls))
    for name, cls in (("loop", LoopStats), ("control", ControlStatus), ("stability", Stability), ("replay", Replay))
}
assert tuple(f.name for f in dataclasses.fields(Gains)) == tuple(GAIN_VECTORS)
#: The contact detector's per-joint lists: (field, column prefix, unit); a column is ``collision_<prefix>_<i>_<unit>``.
COLLISION_JOINTS = (("residual_nm", "residual", "nm"), ("threshold_nm", "threshold", "nm"))
#: Its other fields, one column each (``collision_<field>``).
COLLISION_SCALARS = tuple(
    f.name for f in dataclasses.fields(Collision) if f.name not in {name for name, _, _ in COLLISION_JOINTS}
)


def _collision_columns(n_joints: int) -> list[str]:
    out = [f"collision_{k}" for k in COLLISION_SCALARS]
    for _, prefix, unit in COLLISION_JOINTS:
        out += [f"collision_{prefix}_{i}_{unit}" for i in range(n_joints)]
    return out


def _collision_row(value: Any) -> dict[str, Any]:
    sub = value if isinstance(value, dict) else {}
    row = {f"collision_{k}": sub.get(k) for k in COLLISION_SCALARS}
    for name, prefix, unit in COLLISION_JOINTS:
        row.update({f"collision_{prefix}_{i}_{unit}": v for i, v in enumerate(sub.get(name) or ())})
    return row


def state_columns(n_joints: int) -> list[str]:
    """The columns of the state table of an arm with ``n_joints`` joints, in order (the index excluded)."""
    out: list[str] = []
    for f in dataclasses.fields(State):
        out.extend(_columns_of(f.name, n_joints))
    return out


def _columns_of(name: str, n_joints: int) -> Iterable[str]:
    if name == INDEX:
        return ()
    if name in AXIS_VECTORS:
        prefix, unit = AXIS_VECTORS[name]
        return [f"{prefix}_{a}_{unit}" for a in AXES]
    if name in JOINT_VECTORS:
        prefix, unit = JOINT_VECTORS[name]
        return [f"{prefix}_{i}_{unit}" for i in range(n_joints)]
    if name == "gains":
        return [f"{p}_{a}_{u}" for p, u in GAIN_VECTORS.values() for a in AXES]
    if name in NESTED:
        return [f"{name}_{k}" for k in NESTED[name]]
    if name == "collision":
        return _collision_columns(n_joints)
    return (name,)


def flatten_state(msg: dict[str, Any]) -> dict[str, Any]:
    """One ``/state`` message as one row (``state_columns`` plus ``t_s``); unknown fields keep their name."""
    row: dict[str, Any] = {}
    for name, value in msg.items():
        if name in AXIS_VECTORS:
            prefix, unit = AXIS_VECTORS[name]
            vals = value if isinstance(value, list) else [None] * 3
            row.update({f"{prefix}_{a}_{unit}": v for a, v in zip(AXES, vals, strict=False)})
        elif name in JOINT_VECTORS:
            prefix, unit = JOINT_VECTORS[name]
            row.update({f"{prefix}_{i}_{unit}": v for i, v in enumerate(value or ())})
        elif name == "gains":
            for key, (p, u) in GAIN_VECTORS.items():
                row.update({f"{p}_{a}_{u}": v for a, v in zip(AXES, value.get(key) or (), strict=False)})
        elif name in NESTED:
            sub = value if isinstance(value, dict) else {}
            row.update({f"{name}_{k}": sub.get(k) for k in NESTED[name]})
        elif name == "collision":
            row.update(_collision_row(value))
        elif name == "faults":
            row[name] = ";".join(f.get("code", "") for f in value or ())
        elif name == "notes":
            row[name] = ";".join(value or ())
        else:
            row[name] = value
    return row
