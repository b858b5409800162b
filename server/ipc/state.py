"""The per-tick state sample: one fixed-layout ctypes structure, packed in the control process and decoded
into the same frozen ``Snapshot`` on the other side.

Layout: integer header (tick, control pid, flags, mode, counters), a flat run of float64 (``FLOATS`` says
which field sits where, one source for both directions), the simulated world as numbers
(``server.ipc.codec``), and the fault and note texts. The texts change rarely: the packer re-encodes them
only when the fault or note tuples change (identity first, then equality), so a tick costs a few numpy
slice copies and one ``memmove`` — no JSON, no pickle, no allocation per field.
"""

from __future__ import annotations

import ctypes

import numpy as np

from controller.types import (
    AXES,
    MODES,
    ReplayPhase,
    Snapshot,
)
from hardware.base import Fault
from hardware.world import ExternalForce, HandSpring, SimWorld
from server.ipc import codec

#: Most joints a sample carries.
MAX_JOINTS = 6
#: (field, length) of the float run, in order. Joint-sized fields take MAX_JOINTS slots.
FLOATS: tuple[tuple[str, int], ...] = (
    ("t_s", 1),
    ("arm_t_s", 1),
    ("q_rad", MAX_JOINTS),
    ("dq_rad_s", MAX_JOINTS),
    ("current_a", MAX_JOINTS),
    ("wrench", 6),
    ("q_cmd_rad", MAX_JOINTS),
    ("setpoint_m", 3),
    ("anchor_m", 3),
    ("ee_position_m", 3),
    ("force_n", 3),
    ("target_force_n", 1),
    ("mass_kg", 3),
    ("damping_ns_per_m", 3),
    ("stiffness_n_per_m", 3),
    ("rate_hz", 1),
    ("achieved_rate_hz", 1),
    ("period_mean_ms", 1),
    ("period_p99_ms", 1),
    ("jitter_ms", 1),
    ("tick_p99_ms", 1),
    ("period_s", 1),
    ("compute_s", 1),
    ("force_current_n", 3),
    ("force_difference_n", 3),
    ("payload_kg", 1),
    ("replay", 3),  # key, phase (index in REPLAY_PHASES), progress
    ("fixture_distance_m", 1),
    ("damping_scale", 1),
    ("stiffness_scale", 1),
)
SLICES: dict[str, slice] = {}
_at = 0
for _name, _n in FLOATS:
    SLICES[_name] = slice(_at, _at + _n)
    _at += _n
N_FLOATS = _at
#: Numbers of the simulated world (``SimWorld`` through the codec) at its longest: every optional part present
#: (a push with a duration, a hand spring with a target); a shorter world leaves the rest zero.
N_WORLD = len(codec.encode(SimWorld(force=ExternalForce(duration_s=0.0), spring=HandSpring(target_m=(0.0, 0.0, 0.0)))))
TEXT_BYTES = 2048
#: A fault message or note is cut to this many characters in the sample (codes and sources never are).
MESSAGE_CHARS = 300
#: Flag bits.
ARM_ENABLED, ARM_STOPPED, HAS_WRENCH, FORCE_DETECTABLE, ENABLED, STOPPED, HAS_WORLD, HAS_CROSS, FORCE_DRIFT = (
    1 << i for i in range(9)
)
HAS_REPLAY = 1 << 9
REPLAY_PHASES: tuple[ReplayPhase, ...] = ("approach", "path")
HAS_FIXTURES, STABILITY_ENABLED, STABILITY_ACTIVE = (1 << i for i in range(10, 13))
SEP_FIELD, SEP_ITEM = "\x1e", "\x1f"


class StateSample(ctypes.Structure):
    """One tick of the control process, as it lies in shared memory."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("pid", ctypes.c_int64),
        ("nq", ctypes.c_int32),
        ("flags", ctypes.c_uint32),
        ("mode", ctypes.c_int32),
        ("axis", ctypes.c_int32),
        ("overruns", ctypes.c_int64),
        ("ticks", ctypes.c_int64),
        ("text_version", ctypes.c_uint64),
        ("text_len", ctypes.c_int32),
        ("floats", ctypes.c_double * N_FLOATS),
        ("world", ctypes.c_double * N_WORLD),
        ("text", ctypes.c_char * TEXT_BYTES),
    ]


def _encode_texts(
    arm: tuple[Fault, ...], step: tuple[Fault, ...], every: tuple[Fault, ...], notes: tuple[str, ...]
) -> bytes:
    """Each fault of the snapshot once, tagged with where else it stands (a: the arm's, s: the step's),
    then the notes; whole items only, as many as fit in ``TEXT_BYTES``."""
    items = [
        SEP_FIELD.join(
            ("f" + "a" * (f in arm) + "s" * (f in step), f.code, f.message[:MESSAGE_CHARS], repr(f.t_s), f.source)
        )
        for f in every
    ]
    items += [SEP_FIELD.join(("n", note[:MESSAGE_CHARS])) for note in notes]
    out, size = [], 0
    for item in items:
        data = item.encode("utf-8", "replace")
        if size + len(data) + 1 > TEXT_BYTES:
            break
        out.append(data)
        size += len(data) + 1
    return SEP_ITEM.encode().join(out)


class StatePacker:
    """Packs snapshots into one reusable ``StateSample`` (owned by the control thread)."""

    def __init__(self, pid: int) -> None:
        self.sample = StateSample()
        self.sample.pid = pid
        self._f = np.ctypeslib.as_array(self.sample.floats)
        self._w = np.ctypeslib.as_array(self.sample.world)
        self._texts: tuple[object, ...] = ((), (), (), ())
        self._world: SimWorld | None = None

    def pack(self, snap: Snapshot, world: SimWorld | None = None) -> StateSample:
        """Fill the sample from ``snap`` (and the simulated world, when there is one); returns it."""
        s, f, arm, step = self.sample, self._f, snap.arm, snap.step
        nq = arm.q_rad.shape[0]
        s.tick, s.nq = snap.tick, nq
        f[0] = snap.t_s
        f[1] = arm.t_s
        for name, values in (("q_rad", arm.q_rad), ("dq_rad_s", arm.dq_rad_s), ("current_a", arm.current_a)):
            f[SLICES[name].start : SLICES[name].start + nq] = values
        f[SLICES["q_cmd_rad"].start : SLICES["q_cmd_rad"].start + nq] = step.q_cmd_rad
        if arm.wrench is not None:
            f[SLICES["wrench"]] = arm.wrench
        for name in ("setpoint_m", "anchor_m", "ee_position_m", "force_n"):
            f[SLICES[name]] = getattr(step, name)
        cross = step.force_difference_n is not None and step.force_current_n is not None
        if cross:
            f[SLICES["force_current_n"]] = step.force_current_n
            f[SLICES["force_difference_n"]] = step.force_difference_n
        f[SLICES["payload_kg"].start] = step.payload_kg
        if step.replay is not None:
            r = step.replay
            f[SLICES["replay"]] = (r.key, REPLAY_PHASES.index(r.phase), r.progress)
        stab = step.stability
        f[SLICES["fixture_distance_m"].start] = 0.0 if step.fixture_distance_m is None else step.fixture_distance_m
        f[SLICES["damping_scale"].start] = stab.damping_scale
        f[SLICES["stiffness_scale"].start] = stab.stiffness_scale
        g = step.gains
        f[SLICES["mass_kg"]] = g.mass_kg
        f[SLICES["damping_ns_per_m"]] = g.damping_ns_per_m
        f[SLICES["stiffness_n_per_m"]] = g.stiffness_n_per_m
        f[SLICES["target_force_n"].start] = step.mode.target_force_n
        st = snap.loop
        at = SLICES["rate_hz"].start
        f[at : at + 6] = (
            st.rate_hz,
            st.achieved_rate_hz,
            st.period_mean_ms,
            st.period_p99_ms,
            st.jitter_ms,
            st.tick_p99_ms,
        )
        s.overruns, s.ticks = st.overruns, st.ticks
        f[SLICES["period_s"].start] = snap.period_s
        f[SLICES["compute_s"].start] = snap.compute_s
        s.mode, s.axis = MODES.index(step.mode.mode), AXES.index(step.mode.axis)
        flags = 0
        for bit, on in (
            (ARM_ENABLED, arm.enabled),
            (ARM_STOPPED, arm.stopped),
            (HAS_WRENCH, arm.wrench is not None),
            (FORCE_DETECTABLE, step.force_detectable),
            (ENABLED, snap.enabled),
            (STOPPED, snap.stopped),
            (HAS_WORLD, world is not None),
            (HAS_CROSS, cross),
            (FORCE_DRIFT, step.force_drift),
            (HAS_REPLAY, step.replay is not None),
            (HAS_FIXTURES, step.fixture_distance_m is not None),
            (STABILITY_ENABLED, stab.enabled),
            (STABILITY_ACTIVE, stab.active),
        ):
            if on:
                flags |= bit
        s.flags = flags
        if world is not None and world is not self._world:
            self._world = world
            numbers = codec.encode(world)
            self._w[: len(numbers)] = numbers
            self._w[len(numbers) :] = 0.0
        self._pack_texts(arm.faults, step.faults, snap.faults, step.notes)
        return s

    def _pack_texts(self, *texts: tuple[object, ...]) -> None:
        old = self._texts
        if all(a is b for a, b in zip(texts, old, strict=True)) or texts == old:
            self._texts = texts
            return
        self._texts = texts
        data = _encode_texts(*texts)  # type: ignore[arg-type]
        self.sample.text = data
        self.sample.text_len = len(data)
        self.sample.text_version += 1
