"""The console's and the recorder's side of the per-tick state sample (``server.ipc.state``): a ``StateSample``
decoded into the frozen ``Snapshot`` the control process packed (texts parsed once per change, the simulated
world once per change)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
from hardware.base import ArmState, Fault
from hardware.world import SimWorld
from server.ipc import codec
from server.ipc.state import (
    ARM_ENABLED,
    ARM_STOPPED,
    ENABLED,
    FORCE_DETECTABLE,
    FORCE_DRIFT,
    HAS_CROSS,
    HAS_FIXTURES,
    HAS_REPLAY,
    HAS_WORLD,
    HAS_WRENCH,
    REPLAY_PHASES,
    SEP_FIELD,
    SEP_ITEM,
    SLICES,
    STABILITY_ACTIVE,
    STABILITY_ENABLED,
    STOPPED,
    StateSample,
)


def _decode_texts(data: bytes) -> tuple[dict[str, tuple[Fault, ...]], tuple[str, ...]]:
    faults: dict[str, list[Fault]] = {"a": [], "s": [], "l": []}
    notes: list[str] = []
    for item in data.decode("utf-8", "replace").split(SEP_ITEM) if data else ():
        parts = item.split(SEP_FIELD)
        if parts[0] == "n" and len(parts) == 2:
            notes.append(parts[1])
        elif parts[0].startswith("f") and len(parts) == 5:
            fault = Fault(parts[1], parts[2], float(parts[3]), parts[4])
            faults["l"].append(fault)
            for tag in parts[0][1:]:
                faults[tag].append(fault)
    return {k: tuple(v) for k, v in faults.items()}, tuple(notes)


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
        self._texts: tuple[dict[str, tuple[Fault, ...]], tuple[str, ...]] = ({"a": (), "s": (), "l": ()}, ())
        self._world_key: bytes | None = None
        self._world: SimWorld | None = None

    def decode(self, s: StateSample) -> Decoded:
        f = np.ctypeslib.as_array(s.floats).copy()
        f.setflags(write=False)
        nq = int(s.nq)
        if s.text_version != self._text_version:
            self._text_version = s.text_version
            self._texts = _decode_texts(bytes(s.text[: s.text_len]))
        faults, notes = self._texts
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
            faults=faults["a"],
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
            faults=faults["s"],
            notes=notes,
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
            faults=faults["l"],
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
