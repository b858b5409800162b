"""Every REST call of the console once: its method, path, body and the type of its answer.

``Console`` and ``AsyncConsole`` are made of these (``endpoints.py``); each builder's signature and
docstring are those of the console's method. A gain or a vector given as one number applies to all three
axes. Writes need the control lock (``console.control()``) except ``stop``, which needs only the token.
The console checks every value (``Invalid`` naming the field); nothing is checked twice here.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar
from urllib.parse import quote

from wpconsole_client.decode import decoder, list_of
from wpconsole_client.types import (
    Axis,
    Config,
    ControlStatus,
    FixtureBox,
    FixturePlane,
    Fixtures,
    Health,
    Lease,
    Mode,
    Ok,
    PayloadEstimate,
    RecordingInfo,
    State,
    TaughtPath,
    TaughtPathDetail,
    TeachId,
)

T = TypeVar("T")
Vector = float | Sequence[float]


@dataclass(frozen=True)
class Call(Generic[T]):
    """One request: ``decode`` turns the JSON answer into its value. Inside ``control()`` every call carries the
    lease, and after the lease was lost every call raises ``LeaseLost`` but those ``despite_lost_lease`` (STOP)."""

    method: str
    path: str
    decode: Callable[[Any], T]
    body: dict[str, Any] | None = field(default=None)
    despite_lost_lease: bool = False


def _vec(value: Vector) -> list[float]:
    return [float(value)] * 3 if isinstance(value, int | float) else [float(v) for v in value]


def _id(value: str) -> str:
    return quote(str(value), safe="")


_STATE = decoder(State)
_OK = decoder(Ok)


# --- reading (open unless the console requires a token to read) ------------------------------------
def state() -> Call[State]:
    """The latest tick of the loop (``GET /api/state``)."""
    return Call("GET", "/api/state", _STATE)


def config() -> Call[Config]:
    """What the console serves: backend, arm, rate, joints, gain presets and bounds, the lease timeout."""
    return Call("GET", "/api/config", decoder(Config))


def health() -> Call[Health]:
    """``ok`` / ``starting`` / ``control_lost`` and the processes (``GET /api/health``)."""
    return Call("GET", "/api/health", decoder(Health))


def control_status() -> Call[ControlStatus]:
    """Who holds the control lock (``GET /api/control``)."""
    return Call("GET", "/api/control", decoder(ControlStatus))


# --- the control lock (``control()`` uses these) --------------------------------------------------------
def acquire(owner: str, force: bool = False) -> Call[Lease]:
    """Take the control lock as ``owner`` (``force``: from whoever holds it)."""
    return Call("POST", "/api/control/acquire", decoder(Lease), {"owner": owner, "force": bool(force)})


def renew() -> Call[Ok]:
    """Refresh the lease's inactivity timer."""
    return Call("POST", "/api/control/renew", _OK)


def release() -> Call[Ok]:
    """Give the lock back (the console then disables the arm)."""
    return Call("POST", "/api/control/release", _OK)


# --- the arm ------------------------------------------------------------------------------------------
def mode(mode: Mode, axis: Axis = "x", target_force_n: float = 0.0) -> Call[State]:
    """Switch the admittance mode (follow, hold, adapt along ``axis``, push with ``target_force_n``)."""
    return Call("PUT", "/api/mode", _STATE, {"mode": mode, "axis": axis, "target_force_n": float(target_force_n)})


def gains(
    stiffness_n_per_m: Vector | None = None, damping_ns_per_m: Vector | None = None, mass_kg: Vector | None = None
) -> Call[State]:
    """Change any of the gains (x, y, z, or one number for all); the loop merges them onto those in force."""
    given = {"stiffness_n_per_m": stiffness_n_per_m, "damping_ns_per_m": damping_ns_per_m, "mass_kg": mass_kg}
    return Call("PUT", "/api/gains", _STATE, {k: _vec(v) for k, v in given.items() if v is not None})


def enable() -> Call[State]:
    """Power on and hold the present pose (Refused while stopped or faulted)."""
    return Call("POST", "/api/enable", _STATE)


def disable() -> Call[State]:
    """Hold the pose (brakes) and stop following set-points."""
    return Call("POST", "/api/disable", _STATE)


def stop() -> Call[State]:
    """Quick stop, latched until ``reset``. Needs the token, not the control lock: works outside ``control()``."""
    return Call("POST", "/api/stop", _STATE, despite_lost_lease=True)


def reset() -> Call[State]:
    """Clear the faults and the stop latch; never enables."""
    return Call("POST", "/api/reset", _STATE)


# --- payload, wrist sensor, fixtures, stability, contact detection ---------------------------------
def payload(mass_kg: float) -> Call[State]:
    """Set the payload the hand holds [kg] (0: none); both force estimates take its weight out."""
    return Call("PUT", "/api/payload", _STATE, {"mass_kg": float(mass_kg)})


def identify_payload() -> Call[PayloadEstimate]:
    """Watch the enabled arm hold still ~0.5 s and store the held mass as the payload."""
    return Call("POST", "/api/payload/identify", decoder(PayloadEstimate))


def rebias() -> Call[State]:
    """Re-tare the wrist force/torque sensor at the present pose (the set-point does not move)."""
    return Call("POST", "/api/ft/rebias", _STATE)


def fixtures() -> Call[Fixtures]:
    """The virtual fixtures in force."""
    return Call("GET", "/api/fixtures", decoder(Fixtures))


def set_fixtures(planes: Sequence[FixturePlane] = (), box: FixtureBox | None = None) -> Call[Fixtures]:
    """Replace the virtual fixtures: up to 6 keep-out planes and an optional keep-in box (None: none)."""
    body = {
        "planes": [{"name": p.name, "point_m": _vec(p.point_m), "normal": _vec(p.normal)} for p in planes],
        "box": None if box is None else {"min_m": _vec(box.min_m), "max_m": _vec(box.max_m)},
    }
    return Call("PUT", "/api/fixtures", decoder(Fixtures), body)


def stability(enabled: bool) -> Call[State]:
    """Turn the stability guard (raises the damping in a sustained oscillation) on or off."""
    return Call("PUT", "/api/stability", _STATE, {"enabled": bool(enabled)})


def set_collision(
    enabled: bool | None = None, reaction: str | None = None, sensitivity: float | None = None
) -> Call[State]:
    """Whole-arm contact detection on or off, its reflex (``"stop"``: latch the fault ``collision``; ``"retract"``:
    back off 10 mm first) and its sensitivity (0.25-4; higher: lower thresholds). None keeps the value in force;
    the state after it shows the setting (``State.collision``)."""
    body: dict[str, Any] = {}
    if enabled is not None:
        body["enabled"] = bool(enabled)
    if reaction is not None:
        body["reaction"] = reaction
    if sensitivity is not None:
        body["sensitivity"] = float(sensitivity)
    return Call("PUT", "/api/collision", _STATE, body)


# --- teach and replay ----------------------------------------------------------------------------------
def teach_start(name: str) -> Call[TeachId]:
    """Start teaching: the hand positions are recorded (at most 60 s) until ``teach_stop``."""
    return Call("POST", "/api/teach/start", decoder(TeachId), {"name": name})


def teach_stop() -> Call[TaughtPath]:
    """Stop teaching; the path as stored."""
    return Call("POST", "/api/teach/stop", decoder(TaughtPath))


def taught_paths() -> Call[tuple[TaughtPath, ...]]:
    """The taught paths on the console."""
    return Call("GET", "/api/teach", list_of(TaughtPath))


def taught_path(path_id: str) -> Call[TaughtPathDetail]:
    """One taught path with its samples."""
    return Call("GET", f"/api/teach/{_id(path_id)}", decoder(TaughtPathDetail))


def delete_path(path_id: str) -> Call[Ok]:
    """Remove a taught path."""
    return Call("DELETE", f"/api/teach/{_id(path_id)}", _OK)


def replay(path_id: str, speed: float = 1.0, stiffness_n_per_m: Vector | None = None) -> Call[State]:
    """Approach the path's start, then move the admittance anchor along it at ``speed`` x the taught timing."""
    body: dict[str, Any] = {"speed": float(speed)}
    if stiffness_n_per_m is not None:
        body["stiffness_n_per_m"] = _vec(stiffness_n_per_m)
    return Call("POST", f"/api/teach/{_id(path_id)}/replay", _STATE, body)


def stop_replay() -> Call[State]:
    """End the running replay; the arm holds where its set-point is."""
    return Call("POST", "/api/replay/stop", _STATE)


# --- recordings ----------------------------------------------------------------------------------------
def start_recording(name: str | None = None) -> Call[RecordingInfo]:
    """Start an MCAP recording on the console (``record()`` is the context form)."""
    return Call("POST", "/api/recordings", decoder(RecordingInfo), {"name": name} if name else None)


def stop_recording(recording_id: str) -> Call[RecordingInfo]:
    """Stop a recording: the file is complete once this returns."""
    return Call("POST", f"/api/recordings/{_id(recording_id)}/stop", decoder(RecordingInfo))


def recordings() -> Call[tuple[RecordingInfo, ...]]:
    """The recordings this console made."""
    return Call("GET", "/api/recordings", list_of(RecordingInfo))


def mcap_path(recording_id: str) -> str:
    """Where a recording's MCAP file is downloaded from."""
    return f"/api/recordings/{_id(recording_id)}.mcap"


# --- the simulated world (NotFound on the real arm) ----------------------------------------------------
def sim_payload(mass_kg: float) -> Call[Ok]:
    """Hang a mass [kg] at the simulated hand (0: none)."""
    return Call("PUT", "/api/sim/payload", _OK, {"mass_kg": float(mass_kg)})


def sim_force(force_n: Vector, duration_s: float | None = None) -> Call[Ok]:
    """Push the simulated hand with ``force_n`` [N, base axes] for ``duration_s`` (None: until changed)."""
    body: dict[str, Any] = {"force_n": _vec(force_n)}
    if duration_s is not None:
        body["duration_s"] = float(duration_s)
    return Call("PUT", "/api/sim/external_force", _OK, body)


def sim_wall(
    enabled: bool = True,
    point_m: Vector | None = None,
    normal: Vector | None = None,
    stiffness_n_per_m: float | None = None,
    damping_ns_per_m: float | None = None,
) -> Call[Ok]:
    """A spring-damper wall in the simulated world (what is not given keeps the console's default)."""
    given = {"point_m": point_m, "normal": normal}
    body: dict[str, Any] = {"enabled": bool(enabled), **{k: _vec(v) for k, v in given.items() if v is not None}}
    for k, v in (("stiffness_n_per_m", stiffness_n_per_m), ("damping_ns_per_m", damping_ns_per_m)):
        if v is not None:
            body[k] = float(v)
    return Call("PUT", "/api/sim/wall", _OK, body)
