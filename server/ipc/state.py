"""The per-tick state sample: one fixed-layout ctypes structure, packed in the control process and decoded
into the same frozen ``Snapshot`` on the other side.

Layout: integer header (tick, control pid, flags, mode, counters), a flat run of float64 (``FLOATS`` says
which field sits where, one source for both directions), the simulated world as numbers
(``server.ipc.codec``), and the texts: faults, notes, the contact detector's hit link (``server.ipc.state_texts``).
The texts change rarely: the packer re-encodes them only when the fault or note tuples or the link change
(identity first, then equality), so a tick costs one small
``struct.pack_into`` for the header and one call of the C kernel ``server.ipc._pack`` for the float run, which
takes each field's value as it is (a float64 array, a tuple of floats, a float, None) — no JSON, no pickle, no
list per field. ``StatePacker.pack_reference`` is the same packing in pure ``struct``, byte for byte.
"""

from __future__ import annotations

import ctypes
import struct

import numpy as np

import server.ipc._pack as _pack
from controller.types import (
    AXES,
    MODES,
    ReplayPhase,
    Snapshot,
)
from hardware.base import Fault
from hardware.world import ExternalForce, HandSpring, SimWorld
from server.ipc import codec
from server.ipc.state_texts import TEXT_BYTES, encode_texts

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
    ("compute_p99_ms", 1),
    ("budget_used", 1),
    ("collision_residual_nm", MAX_JOINTS),
    ("collision_threshold_nm", MAX_JOINTS),
    ("collision", 4),  # sensitivity, margin, hand_n, hand_threshold_n (CollisionStatus)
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
#: Flag bits.
ARM_ENABLED, ARM_STOPPED, HAS_WRENCH, FORCE_DETECTABLE, ENABLED, STOPPED, HAS_WORLD, HAS_CROSS, FORCE_DRIFT = (
    1 << i for i in range(9)
)
HAS_REPLAY = 1 << 9
REPLAY_PHASES: tuple[ReplayPhase, ...] = ("approach", "path")
HAS_FIXTURES, STABILITY_ENABLED, STABILITY_ACTIVE = (1 << i for i in range(10, 13))
#: The contact detector's (``Step.collision``): present, its switch, watching, reaction ``retract``, retracting.
HAS_COLLISION, COLLISION_ENABLED, COLLISION_ARMED, COLLISION_RETRACT, COLLISION_RETRACTING = (
    1 << i for i in range(13, 18)
)


_ZERO3 = (0.0, 0.0, 0.0)
_ZERO6 = (0.0,) * 6
_ZERO_JOINTS = (0.0,) * MAX_JOINTS
_ZERO4 = (0.0,) * 4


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


#: The header's integers (tick .. text_len, as ``StateSample`` lays them out) then the float run: the reference
#: packs both in one ``struct`` (native alignment pads text_len to the floats' offset); ``pack`` the header alone.
_HEAD = "@QqiIiiqqQi"
_HEAD_ONLY = struct.Struct(_HEAD)
_HEAD_AND_FLOATS = struct.Struct(f"{_HEAD}{N_FLOATS}d")
#: Where the float run starts in the sample [bytes].
FLOATS_OFFSET = StateSample.floats.offset
assert struct.calcsize(f"{_HEAD}0d") == FLOATS_OFFSET, "the header's layout differs from StateSample's"


class StatePacker:
    """Packs snapshots into one reusable ``StateSample`` (owned by the control thread).

    Every slot is written every tick (an absent optional field as zeros, its flag clear). ``pack`` writes the
    float run with one call of the C kernel ``_pack.pack_floats``, which takes the fields' values as the snapshot
    holds them (arrays through the buffer protocol), then the header's integers with one small ``struct.pack_into``
    (~0.2 us; in C it would save ~0.15 us for a copy of struct's integer checks). ``pack_reference`` is the same
    packing in pure ``struct`` (one ``pack_into`` of ~90 plain arguments, built with a ``tolist`` per array and
    star-unpacking), the reference tests/test_state_pack_kernel.py compares ``pack`` with, byte for byte. Medians
    of 3 on a sim snapshot (2026-12-22): ``pack`` 3.6 us, the pure-``struct`` pack 4.8 us; most of what is left is
    reading the snapshot's ~60 attributes and making the flags, which both do."""

    def __init__(self, pid: int) -> None:
        self.sample = StateSample()
        self.sample.pid = pid
        self._pid = pid
        #: The header and the float run as bytes: ``pack_into`` writes into a plain buffer faster than into ctypes.
        self._head_bytes = (ctypes.c_char * _HEAD_AND_FLOATS.size).from_buffer(self.sample)
        self._w = np.ctypeslib.as_array(self.sample.world)
        self._texts: tuple[object, ...] = ((), (), (), (), None)
        self._text_version = 0  # the header's text_version and text_len (written with its other integers)
        self._text_len = 0
        self._world: SimWorld | None = None
        self._pad: list[float] = []
        self._mode: object = None  # the ModeCommand whose (mode, axis) indices are in _mode_axis
        self._mode_axis = (0, 0)

    def pack(self, snap: Snapshot, world: SimWorld | None = None) -> StateSample:
        """Fill the sample from ``snap`` (and the simulated world, when there is one); returns it.

        Raises ``TypeError`` for a snapshot array that is not 1-D C-contiguous float64 (every producer's
        ``frozen_array``/``frozen3`` is; another dtype is refused, not converted), ``ValueError`` for one longer
        than its slots (more joints than ``MAX_JOINTS``); the header and the float run are then left as they were."""
        s, arm, step, st = self.sample, snap.arm, snap.step, snap.loop
        g, stab, mode = step.gains, step.stability, step.mode
        flags, cross = self._prepare(snap, world)
        r, c = step.replay, step.collision
        _pack.pack_floats(
            self._head_bytes, FLOATS_OFFSET, FLOATS,
            (  # one value per field, in FLOATS order; None: the field's slots zero
                snap.t_s, arm.t_s, arm.q_rad, arm.dq_rad_s, arm.current_a, arm.wrench, step.q_cmd_rad,
                step.setpoint_m, step.anchor_m, step.ee_position_m, step.force_n,
                mode.target_force_n, g.mass_kg, g.damping_ns_per_m, g.stiffness_n_per_m,
                st.rate_hz, st.achieved_rate_hz, st.period_mean_ms, st.period_p99_ms, st.jitter_ms, st.tick_p99_ms,
                snap.period_s, snap.compute_s,
                step.force_current_n if cross else None, step.force_difference_n if cross else None,
                step.payload_kg,
                None if r is None else (r.key, REPLAY_PHASES.index(r.phase), r.progress),
                step.fixture_distance_m,
                stab.damping_scale, stab.stiffness_scale, st.compute_p99_ms, st.budget_used,
                None if c is None else c.residual_nm, None if c is None else c.threshold_nm,
                None if c is None else (c.sensitivity, c.margin, c.hand_n, c.hand_threshold_n),
            ),
        )  # fmt: skip
        # The header after the floats: a refused value leaves the sample's numbers as they were.
        _HEAD_ONLY.pack_into(
            self._head_bytes, 0,
            snap.tick, self._pid, len(arm.q_rad), flags, *self._mode_axis, st.overruns, st.ticks,
            self._text_version, self._text_len,
        )  # fmt: skip
        return s

    def pack_reference(self, snap: Snapshot, world: SimWorld | None = None) -> StateSample:
        """``pack`` in pure ``struct``: the header and the float run in one ``pack_into`` of plain floats
        (``tolist``), the zeros of absent fields and short joint runs spelled out. The same bytes as ``pack``
        (tests/test_state_pack_kernel.py), ~1.3 us more a tick; the reference, not used by the loop."""
        s, arm, step, st = self.sample, snap.arm, snap.step, snap.loop
        g, stab, mode = step.gains, step.stability, step.mode
        flags, cross = self._prepare(snap, world)
        nq = arm.q_rad.shape[0]
        pad = self._pad if len(self._pad) == MAX_JOINTS - nq else [0.0] * (MAX_JOINTS - nq)
        self._pad = pad
        r, wrench, fixture, c = step.replay, arm.wrench, step.fixture_distance_m, step.collision
        c_pad = [0.0] * (MAX_JOINTS - (0 if c is None else len(c.residual_nm)))
        _HEAD_AND_FLOATS.pack_into(
            self._head_bytes, 0,
            snap.tick, self._pid, nq, flags, *self._mode_axis, st.overruns, st.ticks,
            self._text_version, self._text_len,
            snap.t_s, arm.t_s,
            *arm.q_rad.tolist(), *pad, *arm.dq_rad_s.tolist(), *pad, *arm.current_a.tolist(), *pad,
            *(_ZERO6 if wrench is None else wrench.tolist()),
            *step.q_cmd_rad.tolist(), *pad,
            *step.setpoint_m.tolist(), *step.anchor_m.tolist(), *step.ee_position_m.tolist(), *step.force_n.tolist(),
            mode.target_force_n, *g.mass_kg, *g.damping_ns_per_m, *g.stiffness_n_per_m,
            st.rate_hz, st.achieved_rate_hz, st.period_mean_ms, st.period_p99_ms, st.jitter_ms, st.tick_p99_ms,
            snap.period_s, snap.compute_s,
            *(step.force_current_n.tolist() if cross else _ZERO3),  # type: ignore[union-attr]
            *(step.force_difference_n.tolist() if cross else _ZERO3),  # type: ignore[union-attr]
            step.payload_kg,
            *(_ZERO3 if r is None else (r.key, REPLAY_PHASES.index(r.phase), r.progress)),
            0.0 if fixture is None else fixture,
            stab.damping_scale, stab.stiffness_scale, st.compute_p99_ms, st.budget_used,
            *(() if c is None else c.residual_nm), *c_pad,
            *(() if c is None else c.threshold_nm), *c_pad,
            *(_ZERO4 if c is None else (c.sensitivity, c.margin, c.hand_n, c.hand_threshold_n)),
        )  # fmt: skip
        return s

    def _prepare(self, snap: Snapshot, world: SimWorld | None) -> tuple[int, bool]:
        """What both packings share: the world's numbers and the texts (when they changed), the mode's indices;
        returns the flags and whether the cross-check's two fields are present (both, or neither is sent)."""
        arm, step, mode, stab, c = snap.arm, snap.step, snap.step.mode, snap.step.stability, snap.step.collision
        if mode is not self._mode:
            self._mode, self._mode_axis = mode, (MODES.index(mode.mode), AXES.index(mode.axis))
        cross = step.force_difference_n is not None and step.force_current_n is not None
        flags = (
            (ARM_ENABLED if arm.enabled else 0)
            | (ARM_STOPPED if arm.stopped else 0)
            | (HAS_WRENCH if arm.wrench is not None else 0)
            | (FORCE_DETECTABLE if step.force_detectable else 0)
            | (ENABLED if snap.enabled else 0)
            | (STOPPED if snap.stopped else 0)
            | (HAS_WORLD if world is not None else 0)
            | (HAS_CROSS if cross else 0)
            | (FORCE_DRIFT if step.force_drift else 0)
            | (HAS_REPLAY if step.replay is not None else 0)
            | (HAS_FIXTURES if step.fixture_distance_m is not None else 0)
            | (STABILITY_ENABLED if stab.enabled else 0)
            | (STABILITY_ACTIVE if stab.active else 0)
        )
        if c is not None:  # the contact detector: its booleans and reaction here, its link among the texts
            flags |= (
                HAS_COLLISION
                | (COLLISION_ENABLED if c.enabled else 0)
                | (COLLISION_ARMED if c.armed else 0)
                | (COLLISION_RETRACT if c.reaction == "retract" else 0)
                | (COLLISION_RETRACTING if c.retracting else 0)
            )
        if world is not None and world is not self._world:
            self._world = world
            numbers = codec.encode(world)
            self._w[: len(numbers)] = numbers
            self._w[len(numbers) :] = 0.0
        link = None if c is None else c.link
        self._pack_texts(arm.faults, step.faults, snap.faults, step.notes, link)  # before the header: text version
        return flags, cross

    def _pack_texts(
        self,
        arm: tuple[Fault, ...],
        step: tuple[Fault, ...],
        every: tuple[Fault, ...],
        notes: tuple[str, ...],
        link: str | None,
    ) -> None:
        old = self._texts
        if arm is old[0] and step is old[1] and every is old[2] and notes is old[3] and link is old[4]:
            return
        texts = (arm, step, every, notes, link)
        self._texts = texts
        if texts == old:
            return
        data = encode_texts(arm, step, every, notes, link)
        self._text_len, self._text_version = len(data), self._text_version + 1  # into the header with its integers
        self.sample.text = data
