"""Re-tuning on a recording: the recorded force fed through the controller's own admittance law with new gains.

``load_recording(path)`` reads a recording's ``/state`` channel (every tick: the force estimate the controller
used, ``wrench_n``, the set-point, the anchor, mode, gains, enabled/stopped/faults, notes and the loop rate).
``replay(rec, ...)`` runs, tick by tick with the controller's period 1/``loop.rate_hz`` (the dt the loop gives
``Controller.step``), the same steps as ``Controller._advance`` up to the set-point: the soft deadband
(``controller.safety.deadband``, none on push's force axis), ``controller.modes.law_input``, the held axes
(``ArmModel.task_axes``) and ``controller.admittance.Admittance`` (saturation included); where the recording's
anchor changes (enable, mode change, reset, re-bias) it re-anchors as the controller does (state at rest at
the anchor), and while the arm was not active (disabled, stopped, faulted) the set-point is the recorded one.

With ``recorded=True`` (the self-check) it also replays what the controller did after the law in each tick,
from that tick's notes: a refused set-point (workspace, IK: "kept the previous set-point") puts the state
back at the previous set-point at rest, a joint-speed-limited step puts it at the recorded set-point with the
velocity scaled. With new gains it applies the workspace guard itself (``controller.safety.workspace_problem``
with ``ControllerConfig``'s margins and the arm's reach) and counts the ticks the speed and offset
saturations acted; IK and joint-speed refusals need the joint trajectory the new gains would have made and
are not predicted (said in the report).

The limits come from their one source: ``ControllerConfig`` (``controller.config``) for the set-point speed,
offset, workspace and force bounds, ``GAIN_BOUNDS`` (``controller.types``) for the gains.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError

from controller.admittance import DT_MAX_S, DT_MIN_S, Admittance
from controller.config import ControllerConfig
from controller.modes import law_input
from controller.safety import deadband, workspace_problem
from controller.types import Gains, ModeCommand, axis_index
from hardware.backends import ARMS, description_by_name
from hardware.description import ArmDescription
from server.formats.recording import read_messages

_REFUSED = "kept the previous set-point"
_SCALED = re.compile(r"joint speed limited \(step scaled by ([0-9.eE+-]+)\)")


class RetuneError(ValueError):
    """The recording or the gains cannot be used; the message says why."""


@dataclass(frozen=True)
class Recording:
    """The /state channel as arrays, n ticks: tick, t_s (n,), force_n, setpoint_m, anchor_m, ee_position_m (n, 3)
    [N, m] (anchor_m None in recordings made before the anchor was recorded), active (n,) (enabled, not stopped,
    no fault), modes and gains per tick, notes per tick, dt_s (the controller's period) and the arm. Ticks the
    recorder lost (a ``gap`` event) are stepped through with the force interpolated (``lost_ticks`` counts them)."""

    tick: np.ndarray
    t_s: np.ndarray
    force_n: np.ndarray
    setpoint_m: np.ndarray
    anchor_m: np.ndarray | None
    ee_position_m: np.ndarray
    active: np.ndarray
    modes: tuple[ModeCommand, ...]
    gains: tuple[Gains, ...]
    notes: tuple[tuple[str, ...], ...]
    dt_s: float
    arm: ArmDescription

    @property
    def lost_ticks(self) -> int:
        """Ticks missing between recorded ones (a restarted control process starts its ticks anew)."""
        return int(np.sum(np.clip(np.diff(self.tick) - 1, 0, None)))


def _gains(msg: dict[str, Any]) -> Gains:
    g = msg["gains"]
    return Gains(tuple(g["mass_kg"]), tuple(g["damping_ns_per_m"]), tuple(g["stiffness_n_per_m"]))  # type: ignore[arg-type]


def _arm(nq: int, arm: str | None) -> ArmDescription:
    if arm is not None:
        desc = description_by_name(arm)
        if len(desc.joints) != nq:
            raise RetuneError(f"the recording has {nq} joints, arm {arm!r} has {len(desc.joints)}")
        return desc
    matches = [description_by_name(a) for a in ARMS if len(description_by_name(a).joints) == nq]
    if len(matches) != 1:
        raise RetuneError(f"cannot tell the arm from {nq} joints: pass --arm (one of {ARMS})")
    return matches[0]


def load_recording(path: Path, arm: str | None = None) -> Recording:
    """The /state channel of the MCAP file ``path``; RetuneError (with why) for a missing or bad file."""
    path = Path(path)
    if not path.is_file():
        raise RetuneError(f"{path}: no such file")
    try:
        states = [m for _, m in read_messages(path, "/state")]
    except (McapError, OSError, ValueError) as exc:
        raise RetuneError(f"{path}: not a readable MCAP recording ({exc})") from None
    if len(states) < 2:
        raise RetuneError(f"{path}: no /state channel (found {len(states)} /state messages, need at least 2)")
    try:
        rate_hz = float(states[0]["loop"]["rate_hz"])
        dt = 1.0 / rate_hz
        if not DT_MIN_S <= dt <= DT_MAX_S:
            raise RetuneError(f"{path}: loop rate {rate_hz:g} Hz outside the law's period range")
        has_anchor = all(s.get("anchor_m") is not None for s in states)
        rec = Recording(
            tick=np.array([s["tick"] for s in states], dtype=np.int64),
            t_s=np.array([s["t_s"] for s in states], dtype=float),
            force_n=np.array([s["wrench_n"] for s in states], dtype=float),
            setpoint_m=np.array([s["setpoint_m"] for s in states], dtype=float),
            anchor_m=np.array([s["anchor_m"] for s in states], dtype=float) if has_anchor else None,
            ee_position_m=np.array([s["ee_position_m"] for s in states], dtype=float),
            active=np.array([s["enabled"] and not s["stopped"] and not s["faults"] for s in states]),
            modes=tuple(ModeCommand(s["mode"], s["axis"], s["target_force_n"]) for s in states),
            gains=tuple(_gains(s) for s in states),
            notes=tuple(tuple(s["notes"]) for s in states),
            dt_s=dt,
            arm=_arm(len(states[0]["q_rad"]), arm),
        )
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, RetuneError):
            raise
        raise RetuneError(f"{path}: /state messages lack what retune needs ({type(exc).__name__}: {exc})") from None
    active = rec.active
    if not (np.isfinite(rec.force_n[active]).all() and np.isfinite(rec.setpoint_m[active]).all()):
        raise RetuneError(f"{path}: non-finite force or set-point while the arm was active")
    if not active.any():
        raise RetuneError(f"{path}: the arm was never enabled in this recording: nothing to re-tune")
    return rec


@dataclass(frozen=True)
class Replay:
    """Predicted set-point (n, 3) [m]; reanchored (n,): ticks that re-anchored (the set-point jumps to the
    measured hand there, as the controller's does); and what the guards did: ticks where the set-point speed
    saturated (``max_speed_m_s``), the offset saturated (``max_offset_m``), the workspace guard refused one."""

    setpoint_m: np.ndarray
    reanchored: np.ndarray
    speed_limited: int
    offset_limited: int
    workspace_refused: int


class _Law:
    """``Controller._advance`` from the force to the offset: deadband (none on push's force axis),
    ``law_input``, the held axes, ``Admittance.step``."""

    def __init__(self, rec: Recording, cfg: ControllerConfig) -> None:
        self.cfg, self.dt = cfg, rec.dt_s
        self.hold = ~np.array(rec.arm.task_axes, dtype=bool)
        self.adm = Admittance(rec.gains[0], max_offset_m=cfg.max_offset_m, max_speed_m_s=cfg.max_speed_m_s, law=cfg.law)
        self._f_db, self._u = np.zeros(3), np.zeros(3)

    def step(self, mode: ModeCommand, force_n: np.ndarray) -> np.ndarray:
        f = deadband(force_n, self.cfg.deadband_n, self._f_db)
        if mode.mode == "push":
            f[axis_index(mode.axis)] = force_n[axis_index(mode.axis)]
        u = law_input(mode, f, self._u)
        u[self.hold] = 0.0
        x = self.adm.step(u, self.dt)
        self.adm.hold_axes(self.hold)
        return x


def replay(
    rec: Recording, changes: dict[str, tuple[float, float, float]] | None = None, config: ControllerConfig | None = None
) -> Replay:
    """The set-point the law gives for the recorded force with the recorded gains (``changes`` None: the
    self-check, replaying the recorded refusals) or with ``changes`` (gain fields replaced in every tick).
    Ticks the recorder lost are stepped through with the force interpolated between their neighbours."""
    cfg = config or ControllerConfig()
    law, n, dt = _Law(rec, cfg), len(rec.t_s), rec.dt_s
    out, reanchored = np.empty((n, 3)), np.zeros(n, dtype=bool)
    anchor, setpoint = np.zeros(3), np.zeros(3)
    speed_limited = offset_limited = refused = 0
    was_active = False
    for i in range(n):
        if not rec.active[i]:
            out[i] = setpoint = rec.setpoint_m[i]
            was_active = False
            continue
        new_anchor = rec.ee_position_m[i] if rec.anchor_m is None else rec.anchor_m[i]
        mode = rec.modes[i]
        changed = rec.anchor_m is not None and not np.array_equal(new_anchor, anchor)
        if not was_active or changed or (rec.anchor_m is None and mode != rec.modes[i - 1]):
            anchor, setpoint = new_anchor.copy(), new_anchor.copy()
            law.adm.reset()
            reanchored[i] = True
        law.adm.set_gains(rec.gains[i] if changes is None else rec.gains[i].with_changes(**changes))
        lost = int(rec.tick[i] - rec.tick[i - 1]) - 1 if was_active else 0
        for k in range(1, lost + 1):
            law.step(mode, rec.force_n[i - 1] + (rec.force_n[i] - rec.force_n[i - 1]) * (k / (lost + 1)))
        was_active = True
        x = law.step(mode, rec.force_n[i])
        candidate = anchor + x
        speed_limited += float(np.linalg.norm(candidate - setpoint)) >= cfg.max_speed_m_s * dt * (1.0 - 1e-9)
        offset_limited += bool(np.any(np.abs(x) >= cfg.max_offset_m))
        if changes is None:
            setpoint = _as_recorded(rec, i, law.adm, anchor, setpoint, candidate)
        elif _outside(rec.arm, cfg, candidate):
            refused += 1
            law.adm.reset(setpoint - anchor)
        else:
            setpoint = candidate
        out[i] = setpoint
    return Replay(out, reanchored, speed_limited, offset_limited, refused)


def _as_recorded(
    rec: Recording, i: int, adm: Admittance, anchor: np.ndarray, setpoint: np.ndarray, candidate: np.ndarray
) -> np.ndarray:
    """The set-point after what the controller did in tick ``i`` after the law (its notes say)."""
    for note in rec.notes[i]:
        if note.endswith(_REFUSED):
            adm.reset(setpoint - anchor)
            return setpoint
        m = _SCALED.match(note)
        if m:
            kept = rec.setpoint_m[i].copy()
            adm.set_state(kept - anchor, float(m.group(1)))
            return kept
    return candidate


def _outside(arm: ArmDescription, cfg: ControllerConfig, p: np.ndarray) -> bool:
    reach = float(arm.max_reach_m)
    return workspace_problem(p, np.zeros(3), reach, cfg.workspace_margin_m, cfg.min_radius_m) is not None


def rms_m(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    """RMS of the distance between the rows of a and b (n, 3) where ``mask`` [m]."""
    d = a[mask] - b[mask]
    return math.sqrt(float(np.mean(np.sum(d * d, axis=1)))) if d.size else 0.0


def refused_recorded(rec: Recording) -> int:
    """Ticks whose set-point the controller refused in the recording (workspace or IK; their notes say)."""
    return sum(any(note.endswith(_REFUSED) for note in notes) for notes in rec.notes)
