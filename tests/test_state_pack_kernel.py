"""The state sample's C kernel (server/ipc/_pack.c) against its pure-``struct`` reference, byte for byte.

``StatePacker.pack`` hands the float run to ``_pack.pack_floats``; ``StatePacker.pack_reference`` packs the same
sample with one ``struct.pack_into`` of plain floats. Both are fed the same sequence of varied snapshots (every
optional part present and absent, 2, 5 and 6 joints, NaN with a payload, infinities, -0.0, subnormals, the largest
double) and must leave the whole sample, header, float run, world and texts, the same bytes. Then the kernel's
refusals: a value longer than its slots, a wrong kind of value or array, a run that does not fit; each leaves the
buffer as it was (a guard band around the target shows nothing is written outside it either).
"""

from __future__ import annotations

import itertools
import math
import random
import struct
import sys
from dataclasses import replace

import numpy as np
import pytest

from controller.collision_values import COLLISION_REACTIONS, CollisionStatus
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
from hardware.base import ArmState, Fault, frozen_array
from hardware.world import ExternalForce, HandSpring, Payload, SimWorld, Wall
from server.ipc import _pack
from server.ipc.state import MAX_JOINTS, REPLAY_PHASES, StatePacker
from server.ipc.state_decode import StateDecoder

#: A quiet NaN with a payload and a signalling one: their bits must cross unchanged, like every other double.
NAN_PAYLOAD = struct.unpack("<d", struct.pack("<Q", 0x7FF8_0000_DEAD_BEEF))[0]
SNAN = struct.unpack("<d", struct.pack("<Q", 0x7FF0_0000_0000_0001))[0]
#: Doubles at the edges: NaNs, infinities, both zeros, the smallest subnormal, a subnormal, the largest finite.
SPECIALS = (math.nan, -math.nan, NAN_PAYLOAD, SNAN, math.inf, -math.inf, -0.0, 0.0, 5e-324, -2e-308, sys.float_info.max)
WORLDS = (
    SimWorld(),
    SimWorld(force=ExternalForce((1.0, -2.0, 3.5), start_s=0.25, duration_s=1.5)),
    SimWorld(spring=HandSpring((0.4, 0.1, 0.9), 300.0, 12.0), payload=Payload(2.5)),
    SimWorld(wall=Wall(True, (0.6, 0.0, 0.0), (0.0, 0.0, -1.0), 50000.0, 100.0)),
)


def _number(rng: random.Random) -> float:
    """Mostly ordinary values of both signs and many magnitudes; one in five a special double."""
    if rng.random() < 0.2:
        return rng.choice(SPECIALS)
    return rng.choice((1.0, -1.0)) * rng.random() * 10.0 ** rng.randint(-12, 12)


def _array(rng: random.Random, n: int) -> np.ndarray:
    return frozen_array([_number(rng) for _ in range(n)])


def _gains(rng: random.Random) -> Gains:
    """Valid gains, or now and then gains with special values (made past the validation: the packer must not care)."""
    if rng.random() < 0.7:
        return Gains(
            tuple(rng.uniform(0.1, 100.0) for _ in range(3)),  # type: ignore[arg-type]
            tuple(rng.uniform(0.0, 1e4) for _ in range(3)),  # type: ignore[arg-type]
            tuple(rng.uniform(0.0, 1e5) for _ in range(3)),  # type: ignore[arg-type]
        )
    odd: Gains = object.__new__(Gains)
    for name in ("mass_kg", "damping_ns_per_m", "stiffness_n_per_m"):
        object.__setattr__(odd, name, tuple(_number(rng) for _ in range(3)))
    return odd


def _snapshot(
    rng: random.Random,
    nq: int,
    *,
    wrench: bool,
    cross: str,
    replay: bool,
    fixture: float | None,
    texts: int,
    collision: int = 0,
) -> Snapshot:
    """A snapshot with random numbers; cross: "both" (the two estimates), "none", or "half" (one of them: not sent);
    collision: 0 none, 1 the detector's state without a hit link, 2 with one."""
    faults = tuple(Fault(f"code{i}", f"message {i} ünï", float(i), "loop") for i in range(texts))
    arm = ArmState(
        t_s=_number(rng),
        q_rad=_array(rng, nq),
        dq_rad_s=_array(rng, nq),
        current_a=_array(rng, nq),
        wrench=_array(rng, 6) if wrench else None,
        enabled=rng.random() < 0.5,
        stopped=rng.random() < 0.5,
        faults=faults[:1],
    )
    mode = ModeCommand(rng.choice(MODES), rng.choice(AXES), rng.uniform(-50.0, 50.0))
    step = Step(
        q_cmd_rad=_array(rng, nq),
        setpoint_m=_array(rng, 3),
        anchor_m=_array(rng, 3),
        ee_position_m=_array(rng, 3),
        force_n=_array(rng, 3),
        force_detectable=rng.random() < 0.5,
        mode=mode,
        gains=_gains(rng),
        faults=faults[1:],
        notes=tuple(f"note {i}" for i in range(texts % 3)),
        force_difference_n=_array(rng, 3) if cross in ("both", "half") else None,
        force_drift=rng.random() < 0.5,
        force_current_n=_array(rng, 3) if cross == "both" else None,
        payload_kg=_number(rng),
        replay=ReplayStatus(rng.randint(0, 2**31), rng.choice(REPLAY_PHASES), _number(rng)) if replay else None,
        fixture_distance_m=fixture,
        stability=StabilityState(rng.random() < 0.5, rng.random() < 0.5, _number(rng), _number(rng)),
        collision=_collision(rng, nq, rng.choice(("hand", f"link{nq}", "link1")) if collision == 2 else None)
        if collision
        else None,
    )
    rate, achieved, mean, p99, jitter, tick99 = (_number(rng) for _ in range(6))
    overruns, ticks = rng.randint(0, 2**40), rng.randint(0, 2**40)
    stats = LoopStats(rate, achieved, mean, p99, jitter, tick99, overruns, ticks, _number(rng), _number(rng))
    return Snapshot(
        tick=rng.randint(0, 2**63),
        t_s=_number(rng),
        backend="sim",
        arm=arm,
        step=step,
        enabled=rng.random() < 0.5,
        stopped=rng.random() < 0.5,
        faults=faults,
        loop=stats,
        period_s=_number(rng),
        compute_s=_number(rng),
    )


def _floats(rng: random.Random, n: int) -> tuple[float, ...]:
    return tuple(_number(rng) for _ in range(n))


def _collision(rng: random.Random, nq: int, link: str | None) -> CollisionStatus:
    flag = [rng.random() < 0.5 for _ in range(3)]
    return CollisionStatus(
        flag[0], flag[1], rng.choice(COLLISION_REACTIONS), _number(rng), _number(rng),
        _floats(rng, nq), _floats(rng, nq), _number(rng), _number(rng), link, flag[2],
    )  # fmt: skip


def _assert_same(kernel: StatePacker, reference: StatePacker, snap: Snapshot, world: SimWorld | None) -> None:
    got = bytes(kernel.pack(snap, world))
    want = bytes(reference.pack_reference(snap, world))
    if got != want:
        diff = [i for i in range(len(got)) if got[i] != want[i]]
        pytest.fail(f"pack differs from pack_reference at byte(s) {diff[:12]} of {len(got)}")


CASES = list(
    itertools.product(
        (2, 5, MAX_JOINTS),  # nq
        (False, True),  # wrench
        ("both", "none", "half"),  # cross-check
        (False, True),  # replay
        (None, 0.0125, -0.0),  # fixture distance
        (False, True),  # world
    )
)


def test_every_combination_of_optional_parts_packs_the_same_bytes() -> None:
    """One pair of packers through all combinations in turn: also the caches (texts, world, mode, joint padding)
    carried from one snapshot to the next, as in the loop."""
    rng = random.Random(20261222)
    kernel, reference = StatePacker(pid=4321), StatePacker(pid=4321)
    for i, (nq, wrench, cross, replay, fixture, world) in enumerate(CASES):
        kw = {"texts": i % 4, "collision": i % 3}
        snap = _snapshot(rng, nq, wrench=wrench, cross=cross, replay=replay, fixture=fixture, **kw)
        _assert_same(kernel, reference, snap, WORLDS[i % len(WORLDS)] if world else None)


@pytest.mark.parametrize("seed", range(4))
def test_random_sequences_pack_the_same_bytes(seed: int) -> None:
    rng = random.Random(seed)
    kernel, reference = StatePacker(pid=seed), StatePacker(pid=seed)
    for _ in range(150):
        nq, wrench, cross, replay, fixture, world = rng.choice(CASES)
        fixture = _number(rng) if fixture is not None and rng.random() < 0.5 else fixture
        kw = {"texts": rng.randint(0, 3), "collision": rng.randint(0, 2)}
        snap = _snapshot(rng, nq, wrench=wrench, cross=cross, replay=replay, fixture=fixture, **kw)
        _assert_same(kernel, reference, snap, rng.choice(WORLDS) if world else None)


def test_the_packed_sample_decodes_to_its_numbers() -> None:
    """The kernel writes where the decoder reads (the byte comparison ties it to the reference; this ties both to the
    layout the console decodes): NaN, -0.0, the joints' zero padding and the absent parts' zeros included."""
    snap = _snapshot(random.Random(7), 5, wrench=True, cross="half", replay=True, fixture=-0.0, texts=2)
    q = frozen_array([NAN_PAYLOAD, -0.0, math.inf, 1.5, -2.5])
    gains = Gains((1.0, 2.0, 3.0), (10.0, 20.0, 30.0), (0.0, 500.0, 1e5))  # the decoder validates them
    step = replace(snap.step, replay=ReplayStatus(12, "path", 0.75), gains=gains)
    snap = replace(snap, arm=replace(snap.arm, q_rad=q), step=step)
    packer = StatePacker(pid=9)
    got = StateDecoder("sim").decode(packer.pack(snap)).snapshot
    assert got.arm.q_rad.tobytes() == q.tobytes()
    assert packer.sample.floats[2 + 5] == 0.0  # q_rad's sixth slot: padding
    assert got.arm.wrench is not None and snap.arm.wrench is not None
    assert got.arm.wrench.tobytes() == snap.arm.wrench.tobytes()
    assert got.step.force_difference_n is None and got.step.force_current_n is None  # half a cross-check: not sent
    assert got.step.replay == ReplayStatus(12, "path", 0.75)
    assert got.step.fixture_distance_m is not None and math.copysign(1.0, got.step.fixture_distance_m) == -1.0
    assert got.faults == snap.faults and got.step.notes == snap.step.notes
    assert got.step.collision is None  # absent: not sent


def test_the_contact_detectors_state_decodes_to_its_values() -> None:
    """``Step.collision`` crosses whole: its flags, its reaction, its nq-long residual and thresholds (the padding
    not read back), its four numbers and its hit link (among the texts), and a cleared link clears."""
    snap = _snapshot(random.Random(11), 5, wrench=False, cross="none", replay=False, fixture=None, texts=1)
    hit = CollisionStatus(
        True, True, "retract", 1.5, 2.0, (0.1, -2.5, 7.0, 0.0, -0.0), (3.0, 3.5, 4.0, 1.0, 0.5), 42.0, 60.0,
        "link3", True,
    )  # fmt: skip
    packer, decoder = StatePacker(pid=3), StateDecoder("sim")
    got = decoder.decode(packer.pack(replace(snap, step=replace(snap.step, collision=hit)))).snapshot
    c = got.step.collision
    assert c is not None and (c.enabled, c.armed, c.reaction, c.retracting, c.link) == (
        True,
        True,
        "retract",
        True,
        "link3",
    )
    assert (c.sensitivity, c.margin, c.hand_n, c.hand_threshold_n) == (1.5, 2.0, 42.0, 60.0)
    assert (c.residual_nm, c.threshold_nm) == (hit.residual_nm, hit.threshold_nm)  # nq long: no padding read back
    assert math.copysign(1.0, c.residual_nm[4]) == -1.0 and got.faults == snap.faults
    off = replace(hit, enabled=False, armed=False, reaction="stop", link=None, retracting=False)
    c = decoder.decode(packer.pack(replace(snap, step=replace(snap.step, collision=off)))).snapshot.step.collision
    assert c is not None and (c.enabled, c.armed, c.reaction, c.retracting, c.link) == (
        False,
        False,
        "stop",
        False,
        None,
    )


# --- the kernel's refusals --------------------------------------------------------------------------------------

GUARD = 64  # sentinel bytes on each side of the run
SENTINEL = 0xA5
LAYOUT = (("a", 3), ("b", 1), ("c", 2))  # 6 slots
RUN = 6 * 8


def _buffer() -> bytearray:
    return bytearray([SENTINEL]) * (GUARD + RUN + GUARD)


def _doubles(buf: bytearray) -> list[float]:
    return list(struct.unpack_from("@6d", buf, GUARD))


def test_each_kind_of_value_lands_as_struct_writes_it() -> None:
    buf = _buffer()
    values = (frozen_array([1.5, -0.0]), 7, np.float64(2.25))
    _pack.pack_floats(buf, GUARD, LAYOUT, values)
    assert bytes(buf[GUARD : GUARD + RUN]) == struct.pack("@6d", 1.5, -0.0, 0.0, 7, 2.25, 0.0)
    assert buf[:GUARD] == buf[GUARD + RUN :] == bytearray([SENTINEL]) * GUARD  # nothing outside the run
    others = ([SNAN, True, np.int64(3)], np.array(4.5), (np.float32(0.1), -math.inf))
    _pack.pack_floats(buf, GUARD, LAYOUT, others)
    want = struct.pack("@6d", SNAN, True, np.int64(3), np.array(4.5), np.float32(0.1), -math.inf)
    assert bytes(buf[GUARD : GUARD + RUN]) == want
    assert bytes(buf[GUARD : GUARD + 8]) == struct.pack("<Q", 0x7FF0_0000_0000_0001)  # the signalling NaN's bits
    _pack.pack_floats(buf, GUARD, LAYOUT, (None, None, memoryview(struct.pack("@2d", 8.0, 9.0)).cast("d")))
    assert _doubles(buf) == [0.0, 0.0, 0.0, 0.0, 8.0, 9.0]


ARRAY = np.arange(6.0)
REFUSED = [
    ((frozen_array([1.0, 2.0, 3.0, 4.0]), None, None), ValueError, "a: 4 values for 3 slots"),
    ((None, (1.0, 2.0), None), ValueError, "b: 2 values for 1 slots"),
    ((None, None, [1.0, 2.0, 3.0]), ValueError, "c: 3 values for 2 slots"),
    ((np.arange(3), None, None), TypeError, "a: an array must be 1-D float64"),  # int64: refused, not converted
    ((np.arange(3, dtype=np.float32), None, None), TypeError, "1-D float64"),
    ((ARRAY[::2], None, None), TypeError, "not a C-contiguous buffer"),
    ((np.zeros((1, 2)), None, None), TypeError, "1-D float64"),
    ((None, "1.0", None), TypeError, "b: a float, a tuple or list of floats, a float64 array or None, not str"),
    ((None, b"\x00" * 8, None), TypeError, "1-D float64"),  # bytes: a buffer, but of unsigned bytes
    ((None, None, ("x", 1.0)), TypeError, "c: a float"),
    ((None, object(), None), TypeError, "not object"),
    ((None, 10**400, None), ValueError, "out of a double's range"),
    ((None, None), ValueError, "2 values for 3 fields"),
]


@pytest.mark.parametrize(("values", "error", "match"), REFUSED, ids=range(len(REFUSED)))
def test_a_refused_value_leaves_the_buffer_as_it_was(values: tuple[object, ...], error: type, match: str) -> None:
    buf = _buffer()
    _pack.pack_floats(buf, GUARD, LAYOUT, ((1.0, 2.0, 3.0), 4.0, (5.0, 6.0)))
    before = bytes(buf)
    with pytest.raises(error, match=match):
        _pack.pack_floats(buf, GUARD, LAYOUT, values)  # type: ignore[arg-type]
    assert bytes(buf) == before  # the fields before the refused one were staged, not written


@pytest.mark.parametrize("offset", [-8, -1, GUARD + RUN + GUARD - RUN + 1, GUARD + RUN + GUARD, 10**6])
def test_a_run_that_does_not_fit_is_refused(offset: int) -> None:
    buf = _buffer()
    with pytest.raises(ValueError, match="do not fit"):
        _pack.pack_floats(buf, offset, LAYOUT, (None, 1.0, None))
    assert buf == _buffer()
    _pack.pack_floats(buf, len(buf) - RUN, LAYOUT, (None, 1.0, None))  # the last place it fits
    assert struct.unpack_from("@6d", buf, len(buf) - RUN) == (0.0, 0.0, 0.0, 1.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("out", "layout", "values", "error"),
    [
        (bytes(RUN), LAYOUT, (None, None, None), (TypeError, BufferError)),  # read-only
        (bytearray(RUN), [("a", 6)], (None,), TypeError),  # the layout must be a tuple
        (bytearray(RUN), (("a", 0),), (None,), ValueError),  # a field of no slot
        (bytearray(RUN), (("a", 3, 1),), (None,), TypeError),
        (bytearray(RUN), ((3, "a"),), (None,), TypeError),
        (bytearray(RUN), (("a", 1),), 1.0, TypeError),  # values must be a tuple
        (bytearray(RUN), (("a", 1),), [None], TypeError),
        (bytearray(RUN), (("a", 10**6),), (None,), ValueError),  # more slots than the kernel stages
    ],
)
def test_bad_arguments_are_refused(out: object, layout: object, values: object, error: type) -> None:
    before = bytes(out)  # type: ignore[call-overload]
    with pytest.raises(error):
        _pack.pack_floats(out, 0, layout, values)  # type: ignore[arg-type]
    assert bytes(out) == before  # type: ignore[call-overload]


def test_a_list_changed_by_its_own_items_is_read_as_it_was() -> None:
    """A list value is copied before its items are converted: an item's ``__float__`` may change the list."""

    class Shrinking:
        def __float__(self) -> float:
            values.clear()
            return 2.0

    values: list[object] = [1.0, Shrinking(), 3.0]
    buf = _buffer()
    _pack.pack_floats(buf, GUARD, LAYOUT, (values, None, None))  # type: ignore[arg-type]
    assert _doubles(buf) == [1.0, 2.0, 3.0, 0.0, 0.0, 0.0] and values == []


def test_a_snapshot_with_too_many_joints_is_refused_and_the_sample_kept() -> None:
    rng = random.Random(3)
    packer = StatePacker(pid=1)
    snap = _snapshot(rng, 5, wrench=True, cross="both", replay=False, fixture=None, texts=1)
    before = bytes(packer.pack(snap))
    seven = frozen_array([1.0] * (MAX_JOINTS + 1))
    for bad in (seven, frozen_array([1.0] * 5).reshape(1, 5), np.arange(5)):
        with pytest.raises((ValueError, TypeError)):
            packer.pack(replace(snap, tick=snap.tick + 1, arm=replace(snap.arm, dq_rad_s=bad)))
        assert bytes(packer.sample) == before  # neither the header nor the float run written
