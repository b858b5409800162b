"""The console's and the recorder's side of the per-tick state sample (``server.ipc.state``): a ``StateSample``
decoded into the frozen ``Snapshot`` the control process packed (texts parsed once per change, the simulated
world once per change)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controller.collision_values import CollisionStatus
from controller.types import (
    AXES,
    MODES,
    Gains,
    LoopStats,
    ModeCommand,
    ReplayStatus,
    Snapshot,
    StabilityState,
    Step,
)
from hardware.base import ArmState
from hardware.world import SimWorld
from server.ipc import codec
from server.ipc.state import (
    ARM_ENABLED,
    ARM_STOPPED,
    COLLISION_ARMED,
    COLLISION_ENABLED,
    COLLISION_RETRACT,
    COLLISION_RETRACTING,
    ENABLED,
    FORCE_DETECTABLE,
    FORCE_DRIFT,
    HAS_COLLISION,
    HAS_CROSS,
    HAS_FIXTURES,
    HAS_REPLAY,
    HAS_WORLD,
    HAS_WRENCH,
    REPLAY_PHASES,
    SLICES,
    STABILITY_ACTIVE,
    STABILITY_ENABLED,
    STOPPED,
    StateSample,
)
from server.ipc.state_texts import Texts, decode_texts


@dataclass(frozen=True)
class Decoded:
    """A snapshot and what travels beside it: the control process's pid and the simulated world."""

    snapshot: Snapshot
    pid: int
    world: SimWorld | None


class StateDecoder:
    """Decodes samples of one control process into ``Snapshot`` values (texts parsed once per change)."""

    def __init__(self, backend: str) -> None:
        self.backend = backend
        self._text_version = -1
        self._texts = Texts()
        self._world_key: bytes | None = None
        self._world: SimWorld | None = None

    def decode(self, s: StateSample) -> Decoded:
        f = np.ctypeslib.as_array(s.floats).copy()
        f.setflags(write=False)
        nq = int(s.nq)
        if s.text_version != self._text_version:
            self._text_version = s.text_version
            self._texts = decode_texts(bytes(s.text[: s.text_len]))
        texts = self._texts
        flags = int(s.flags)

        def joints(name: str) -> np.ndarray:
            return f[SLICES[name].start : SLICES[name].start + nq]

        arm = ArmState(
            t_s=float(f[1]),
            q_rad=joints("q_rad"),
            dq_rad_s=joints("dq_rad_s"),
            current_a=joints("current_a"),
            wrench=f[SLICES["wrench"]] if flags & HAS_WRENCH else None,
            enabled=bool(flags & ARM_ENABLED),
            stopped=bool(flags & ARM_STOPPED),
            faults=texts.arm,
        )
        gains = Gains(
            mass_kg=tuple(f[SLICES["mass_kg"]]),  # type: ignore[arg-type]
            damping_ns_per_m=tuple(f[SLICES["damping_ns_per_m"]]),  # type: ignore[arg-type]
            stiffness_n_per_m=tuple(f[SLICES["stiffness_n_per_m"]]),  # type: ignore[arg-type]
        )
        step = Step(
            q_cmd_rad=joints("q_cmd_rad"),
            setpoint_m=f[SLICES["setpoint_m"]],
            anchor_m=f[SLICES["anchor_m"]],
            ee_position_m=f[SLICES["ee_position_m"]],
            force_n=f[SLICES["force_n"]],
            force_detectable=bool(flags & FORCE_DETECTABLE),
            mode=ModeCommand(MODES[s.mode], AXES[s.axis], float(f[SLICES["target_force_n"].start])),
            gains=gains,
            faults=texts.step,
            notes=texts.notes,
            force_difference_n=f[SLICES["force_difference_n"]] if flags & HAS_CROSS else None,
            force_drift=bool(flags & FORCE_DRIFT),
            force_current_n=f[SLICES["force_current_n"]] if flags & HAS_CROSS else None,
            payload_kg=float(f[SLICES["payload_kg"].start]),
            replay=_replay(f) if flags & HAS_REPLAY else None,
            fixture_distance_m=float(f[SLICES["fixture_distance_m"].start]) if flags & HAS_FIXTURES else None,
            stability=StabilityState(
                enabled=bool(flags & STABILITY_ENABLED),
                active=bool(flags & STABILITY_ACTIVE),
                damping_scale=float(f[SLICES["damping_scale"].start]),
                stiffness_scale=float(f[SLICES["stiffness_scale"].start]),
            ),
            collision=_collision(flags, joints, f, texts.link) if flags & HAS_COLLISION else None,
        )
        at = SLICES["rate_hz"].start
        rate, achieved, mean, p99, jitter, tick99 = (float(x) for x in f[at : at + 6])
        stats = LoopStats(
            rate, achieved, mean, p99, jitter, tick99, overruns=int(s.overruns), ticks=int(s.ticks),
            compute_p99_ms=float(f[SLICES["compute_p99_ms"].start]), budget_used=float(f[SLICES["budget_used"].start]),
        )  # fmt: skip
        snap = Snapshot(
            tick=int(s.tick),
            t_s=float(f[0]),
            backend=self.backend,
            arm=arm,
            step=step,
            enabled=bool(flags & ENABLED),
            stopped=bool(flags & STOPPED),
            faults=texts.every,
            loop=stats,
            period_s=float(f[SLICES["period_s"].start]),
            compute_s=float(f[SLICES["compute_s"].start]),
        )
        return Decoded(snap, int(s.pid), self._decode_world(s) if flags & HAS_WORLD else None)

    def _decode_world(self, s: StateSample) -> SimWorld:
        key = bytes(s.world)
        if key != self._world_key:
            self._world_key = key
            self._world = codec.decode(SimWorld, list(s.world))
        assert self._world is not None
        return self._world


def _replay(f: np.ndarray) -> ReplayStatus:
    key, phase, progress = f[SLICES["replay"]]
    return ReplayStatus(int(key), REPLAY_PHASES[int(phase)], float(progress))


def _collision(flags: int, joints: Callable[[str], np.ndarray], f: np.ndarray, link: str | None) -> CollisionStatus:
    sensitivity, margin, hand_n, hand_threshold_n = (float(x) for x in f[SLICES["collision"]])
    return CollisionStatus(
        enabled=bool(flags & COLLISION_ENABLED),
        armed=bool(flags & COLLISION_ARMED),
        reaction="retract" if flags & COLLISION_RETRACT else "stop",
        sensitivity=sensitivity,
        margin=margin,
        residual_nm=tuple(joints("collision_residual_nm").tolist()),
        threshold_nm=tuple(joints("collision_threshold_nm").tolist()),
        hand_n=hand_n,
        hand_threshold_n=hand_threshold_n,
        link=link,
        retracting=bool(flags & COLLISION_RETRACTING),
    )
