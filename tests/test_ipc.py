"""The shared-memory layer on its own: fixed-layout codecs, the control side's command handling, stale nodes."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import pytest

from controller.collision_values import CollisionSetting
from controller.commands import (
    ArmCommand,
    FixtureBox,
    FixturePlane,
    FixturesConfig,
    PayloadConfig,
    ReplayChunk,
    ReplayStart,
    ReplayStop,
    SensorRebias,
    StabilitySetting,
)
from controller.types import ControlRequest, Gains, ModeCommand, StabilityState
from hardware.backends import open_backend, sim_world
from hardware.world import DriveFault, ExternalForce, HandSpring, Obstacle, Payload, SimWorld, Wall
from server.console.control_client import IpcLink
from server.control.io import ControlIO
from server.ipc import bus, codec
from server.ipc.commands import COMMAND_TYPES, decode_command, encode_command
from server.ipc.state import StatePacker
from server.ipc.state_decode import StateDecoder

COMMANDS = [
    ControlRequest(mode=ModeCommand("push", "y", -12.5)),
    ControlRequest(gains=Gains((1.0, 2.0, 3.0), (10.0, 20.0, 30.0), (0.0, 500.0, 1e5))),
    ControlRequest(mode=ModeCommand("adapt", "z"), gains=Gains((5.0,) * 3, (800.0,) * 3, (3e4,) * 3)),
    ControlRequest(),
    ArmCommand("reset"),
    Payload(3.11),
    ExternalForce((15.0, -2.0, 0.5), start_s=1.25, duration_s=None),
    ExternalForce((0.0, 0.0, 1.0), start_s=0.0, duration_s=2.0),
    HandSpring(None),
    HandSpring((0.4, 0.1, 0.9), 300.0, 12.0),
    Wall(True, (0.6, 0.0, 0.0), (0.0, 0.0, -1.0), 50000.0, 100.0),
    PayloadConfig(1.5),
    SensorRebias(reanchor=False),
    ReplayChunk(0xFFFFFFFF, 199, 15, tuple(float(i) * 0.01 for i in range(45))),
    ReplayStart(7, 3001, 0.25, (1000.0, 0.0, 2e4)),
    ReplayStart(7, 2),
    ReplayStop(),
    FixturesConfig(
        tuple(FixturePlane((0.1 * i, -0.2, 0.3), (0.0, 1.0, -1.0)) for i in range(6)),
        FixtureBox((-0.5, -0.5, 0.0), (1.0, 0.5, 1.2)),
    ),
    FixturesConfig(),
    StabilitySetting(False),
    CollisionSetting(True, "retract", 2.5),
    CollisionSetting(False, "stop", 0.25),
    DriveFault(3, "heartbeat_loss"),
    Obstacle(True, "sphere", (0.45, 0.0, 0.1), 0.08, stiffness_n_per_m=2e4),
    Obstacle(False, "plane", point_m=(0.0, 0.0, -0.1), normal=(0.0, 0.0, -1.0)),
    ExternalForce((0.0, 0.0, -40.0), start_s=0.5, link="link3", point_m=(0.2, 0.0, 0.0)),
]


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: type(c).__name__)
def test_every_command_type_round_trips(command: object) -> None:
    assert decode_command(encode_command(command)) == command  # type: ignore[arg-type]


def test_command_types_cover_every_kind() -> None:
    assert {type(c) for c in COMMANDS} == set(COMMAND_TYPES)


@pytest.mark.parametrize(
    ("kind", "numbers", "match"),
    [
        (0, [1.0, 0.0, 0.0, math.nan, 0.0], "target_force_n"),  # NaN target force
        (0, [1.0, 7.0, 0.0, 0.0, 0.0], "index 7.0"),  # no such mode
        (1, [9.0], "index 9.0"),  # no such arm action
        (2, [-1.0], "mass_kg"),
        (5, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5000.0, 50.0], "normal"),  # a zero normal
        (99, [], "unknown command kind"),
        (2, [], "too few numbers"),
        (6, [math.inf], "mass_kg"),  # PayloadConfig: no infinite payload
        (8, [1.0, 0.0, 1.0, *([math.nan] * 45)], "xyz_m"),  # ReplayChunk: NaN never reaches the loop
        (8, [1.0, 0.0, 16.0, *([0.0] * 45)], "count"),  # more points than a chunk holds
        (9, [1.0, 10.0, 0.0, 0.0], "speed"),  # ReplayStart at speed 0
        (9, [1.0, 4000.0, 1.0, 0.0], "points"),  # longer than the loop's buffer
        (11, [7.0, *([0.5, 0.0, 0.0, 1.0, 0.0, 0.0] * 7)], "too few numbers|planes must be at most"),
        (11, [math.nan, 0.0], "bad item count"),
        (11, [1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], "normal"),  # a zero normal
        (11, [0.0, 1.0, 0.0, 0.0, 0.0, 1.0, -1.0, 1.0], "max_m must exceed min_m"),
    ],
)
def test_bad_command_bytes_are_refused_with_the_field(kind: int, numbers: list[float], match: str) -> None:
    sample = bus.CommandSample()
    sample.kind, sample.n = kind, len(numbers)
    sample.numbers[: len(numbers)] = numbers
    with pytest.raises(ValueError, match=match):
        decode_command(sample)


def test_state_sample_decodes_to_the_same_snapshot() -> None:
    arm = open_backend("sim", "workpartner", 1000.0)
    from server.control.build import build_loop
    from server.settings import Settings

    loop = build_loop(Settings(realtime=False), arm)
    loop.paced = False
    world = sim_world(arm)
    assert world is not None
    world.set_world(Wall(True, (0.7, 0.0, 0.0), (1.0, 0.0, 0.0), 8000.0, 40.0))
    loop.submit(PayloadConfig(1.25))
    loop.submit(ArmCommand("enable"))
    loop.run_ticks(5)
    loop.submit(ArmCommand("stop"))
    snap = loop.run_ticks(3)
    assert snap is not None and snap.stopped
    assert snap.step.payload_kg == 1.25 and snap.step.force_current_n is not None  # cross-check on by default
    packer, decoder = StatePacker(pid=1234), StateDecoder(snap.backend)
    got = decoder.decode(packer.pack(snap, world.world))  # type: ignore[attr-defined]
    assert got.pid == 1234 and got.world == world.world  # type: ignore[attr-defined]
    a, b = got.snapshot, snap
    assert (a.tick, a.t_s, a.enabled, a.stopped, a.faults, a.loop) == (
        b.tick,
        b.t_s,
        b.enabled,
        b.stopped,
        b.faults,
        b.loop,
    )
    assert (a.period_s, a.compute_s) == (b.period_s, b.compute_s) and b.compute_s > 0
    for name in ("q_rad", "dq_rad_s", "current_a", "wrench"):
        np.testing.assert_array_equal(getattr(a.arm, name), getattr(b.arm, name))
    assert (a.arm.enabled, a.arm.stopped, a.arm.faults) == (b.arm.enabled, b.arm.stopped, b.arm.faults)
    for name in ("q_cmd_rad", "setpoint_m", "anchor_m", "ee_position_m", "force_n"):
        np.testing.assert_array_equal(getattr(a.step, name), getattr(b.step, name))
    assert (a.step.mode, a.step.gains, a.step.notes, a.step.force_detectable) == (
        b.step.mode,
        b.step.gains,
        b.step.notes,
        b.step.force_detectable,
    )
    for name in ("force_current_n", "force_difference_n"):
        np.testing.assert_array_equal(getattr(a.step, name), getattr(b.step, name))
    assert (a.step.payload_kg, a.step.force_drift) == (1.25, False)
    # the drift flag and the absence of the second estimate cross too
    drifting = replace(b, step=replace(b.step, force_drift=True))
    assert decoder.decode(packer.pack(drifting)).snapshot.step.force_drift is True  # type: ignore[attr-defined]
    alone = replace(b, step=replace(b.step, force_current_n=None, force_difference_n=None))
    got_alone = decoder.decode(packer.pack(alone)).snapshot.step  # type: ignore[attr-defined]
    assert got_alone.force_current_n is None and got_alone.force_difference_n is None and not got_alone.force_drift
    arm.close()


def test_fault_texts_survive_the_trip() -> None:
    from hardware.base import Fault

    arm = open_backend("ideal", "simpartner", 1000.0)
    from server.control.build import build_loop
    from server.settings import Settings

    loop = build_loop(Settings(backend="ideal", arm="simpartner", realtime=False), arm)
    loop.paced = False
    loop.run_ticks(2)
    loop.add_fault("console_lost", "no heartbeat from the console (pid 7) for 0.51 s: ünïcode ok")
    snap = loop.run_ticks(1)
    assert snap is not None
    decoded = StateDecoder("ideal").decode(StatePacker(pid=1).pack(snap))
    got = decoded.snapshot
    assert decoded.world is None
    assert got.faults == snap.faults and got.faults[0] == Fault(
        "console_lost", "no heartbeat from the console (pid 7) for 0.51 s: ünïcode ok", 0.0, "loop"
    )
    arm.close()


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_control_io_answers_commands_and_latches_console_lost() -> None:
    """The control side in-process, with a real link over shared memory and a fake clock for the heartbeat."""
    instance = f"test{os.getpid()}io"
    from server.control.build import build_loop
    from server.settings import Settings

    arm = open_backend("sim", "workpartner", 1000.0)
    loop = build_loop(Settings(realtime=False), arm)
    loop.paced = False
    clock = _Clock()
    io = ControlIO(
        bus.open_node(), instance, os.getpid(), world_state=loop.world_state, clock=clock, console_timeout_s=0.5
    )
    loop.io = io
    link = IpcLink(instance, backend="sim", rate_hz=1000.0, force_limit_n=150.0)
    link.start()
    try:
        deadline = time.monotonic() + 10
        while link.latest() is None:
            loop.tick()
            assert time.monotonic() < deadline
        enable = link.submit(ArmCommand("enable"))
        payload = link.submit(Payload(2.0))
        while not (enable.done() and payload.done()):
            loop.tick()
            assert time.monotonic() < deadline
        assert enable.exception() is None and payload.exception() is None
        assert loop.latest().enabled  # type: ignore[union-attr]
        link.beat()
        while io.last_beat_s is None:  # the first heartbeat arms the console watch
            loop.tick()
            assert time.monotonic() < deadline
        link.close()  # the console is gone: its pump (and so its heartbeat) has stopped
        loop.tick()  # takes any beat still in flight
        clock.t += 0.49
        loop.tick()
        assert not loop.latest().faults  # type: ignore[union-attr]
        clock.t += 0.02
        snap = loop.tick()
        assert [f.code for f in snap.faults] == ["console_lost"] and not snap.enabled
        refused = loop.submit(ArmCommand("enable"))
        loop.tick()
        assert "reset first" in str(refused.exception(timeout=0))
    finally:
        link.close()
        arm.close()


def test_stale_nodes_of_a_killed_process_are_cleaned_at_start() -> None:
    code = (
        "import iceoryx2 as i, ctypes, time\n"
        "n = i.NodeBuilder.new().create(i.ServiceType.Ipc)\n"
        "from server.ipc import bus\n"
        f"bus.state_service(n, 'stale{os.getpid()}').publisher_builder().create()\n"
        "print('up', flush=True); time.sleep(60)\n"
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None and p.stdout.readline().strip() == "up"
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    assert bus.dead_node_count() >= 1
    bus.open_node()  # what every process of the console does first
    assert bus.dead_node_count() == 0
    # The killed publisher's service opens again with a new publisher (max_publishers is 1).
    bus.state_service(bus.open_node(), f"stale{os.getpid()}").publisher_builder().create()


def test_codec_refuses_types_without_a_layout() -> None:
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Odd:
        name: str

    with pytest.raises(TypeError, match="no fixed-layout encoding"):
        codec.encode(Odd("x"))
    assert codec.decode(SimWorld, codec.encode(SimWorld())) == SimWorld()


def test_texts_that_do_not_fit_are_dropped_whole() -> None:
    from hardware.base import Fault
    from server.ipc.state_texts import TEXT_BYTES, decode_texts, encode_texts

    faults = tuple(Fault(f"code{i}", "x" * 1000, float(i), "loop") for i in range(20))
    data = encode_texts((), faults[:2], faults, ("a note",), "link3")
    assert len(data) <= TEXT_BYTES
    texts = decode_texts(data)
    assert texts.notes == () and texts.link == "link3"  # the note did not fit after the faults: dropped whole
    got = texts.every
    assert 3 <= len(got) < 20 and [f.code for f in got] == [f"code{i}" for i in range(len(got))]
    assert all(len(f.message) == 300 for f in got) and texts.step == got[:2] and texts.arm == ()


def test_a_new_console_is_a_lost_console_even_when_it_came_up_in_time() -> None:
    """The heartbeat carries the console's pid: another pid means the old console (and its operator) is gone."""
    instance = f"test{os.getpid()}pid"
    from server.control.build import build_loop
    from server.settings import Settings

    arm = open_backend("ideal", "simpartner", 1000.0)
    loop = build_loop(Settings(backend="ideal", arm="simpartner", realtime=False), arm)
    loop.paced = False
    node = bus.open_node()
    io = ControlIO(node, instance, os.getpid(), world_state=loop.world_state, clock=_Clock())
    loop.io = io
    beats = bus.heartbeat_service(node, instance).publisher_builder().create()
    beats.send_copy(bus.Heartbeat(pid=1111, seq=1))
    loop.tick()
    beats.send_copy(bus.Heartbeat(pid=1111, seq=2))
    assert not loop.tick().faults
    beats.send_copy(bus.Heartbeat(pid=2222, seq=1))
    snap = loop.tick()
    assert [f.code for f in snap.faults] == ["console_lost"]
    assert "the console (pid 1111) was replaced by pid 2222" in snap.faults[0].message
    arm.close()


def test_the_fixture_distance_and_the_guard_cross_in_the_state_sample() -> None:
    arm = open_backend("sim", "workpartner", 1000.0)
    from server.control.build import build_loop
    from server.settings import Settings

    loop = build_loop(Settings(realtime=False), arm)
    loop.paced = False
    snap = loop.run_ticks(2)
    assert snap is not None and snap.step.fixture_distance_m is None and snap.step.stability == StabilityState()
    packer, decoder = StatePacker(pid=1), StateDecoder(snap.backend)
    got = decoder.decode(packer.pack(snap)).snapshot.step  # type: ignore[attr-defined]
    assert got.fixture_distance_m is None and got.stability == StabilityState()
    acting = StabilityState(enabled=True, active=True, damping_scale=6.25, stiffness_scale=0.16)
    inside = replace(snap, step=replace(snap.step, fixture_distance_m=-0.0012, stability=acting))
    got = decoder.decode(packer.pack(inside)).snapshot.step  # type: ignore[attr-defined]
    assert got.fixture_distance_m == -0.0012 and got.stability == acting
    off = replace(snap, step=replace(snap.step, fixture_distance_m=0.0, stability=StabilityState(enabled=False)))
    got = decoder.decode(packer.pack(off)).snapshot.step  # type: ignore[attr-defined]
    assert got.fixture_distance_m == 0.0 and got.stability.enabled is False
    arm.close()
