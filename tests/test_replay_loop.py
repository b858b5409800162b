"""The replay commands in the real loop over the simulated arm (headless), across the command codec and the
state sample: a start is refused unless every chunk arrived; faults, STOP, a mode change end a replay."""

from __future__ import annotations

import numpy as np
import pytest

from controller.commands import CHUNK_POINTS, ArmCommand, CommandRefused, ReplayChunk, ReplayStart, ReplayStop
from controller.config import ControllerConfig
from controller.kinematics import workpartner_arm
from controller.replay import APPROACH_SPEED_M_S, MIN_APPROACH_S, path_problem
from controller.types import ControlRequest, ModeCommand, ReplayStatus
from hardware.backends import open_backend, sim_world
from hardware.world import ExternalForce, HandSpring
from server.console.teach_service import chunks
from server.control.build import build_loop
from server.control.loop import ControlLoop
from server.ipc.bus import COMMAND_NUMBERS
from server.ipc.commands import decode_command, encode_command
from server.ipc.state import StatePacker
from server.ipc.state_decode import StateDecoder
from server.settings import Settings

KEY = 0xC0FFEE


def _loop() -> ControlLoop:
    arm = open_backend("sim", "workpartner", 1000.0)
    loop = build_loop(Settings(realtime=False), arm)
    loop.paced = False
    loop.submit(ArmCommand("enable"))
    loop.run_ticks(300)
    return loop


def _path(loop: ControlLoop, n: int = 40) -> np.ndarray:
    """n points at 50 Hz: 2 cm along +y from the hand."""
    snap = loop.latest()
    assert snap is not None and snap.enabled
    p0 = np.asarray(snap.step.setpoint_m)
    return p0 + np.outer(np.linspace(0.0, 1.0, n), [0.0, 0.02, 0.0])


def _send(loop: ControlLoop, cmd: object) -> None:
    """Through the command codec, as the console sends it to the control process."""
    sample = encode_command(cmd)  # type: ignore[arg-type]
    assert sample.n <= COMMAND_NUMBERS
    fut = loop.submit(decode_command(sample))
    loop.run_ticks(1)
    fut.result(timeout=0)


def test_a_start_is_refused_unless_every_chunk_arrived() -> None:
    loop = _loop()
    xyz = _path(loop)
    parts = chunks(KEY, xyz)
    assert len(parts) == 3 and parts[-1].count == 40 - 2 * CHUNK_POINTS
    start = ReplayStart(KEY, len(xyz), 1.0)
    with pytest.raises(CommandRefused, match="no chunk of path 00c0ffee"):
        _send(loop, start)
    for part in parts[:2]:
        _send(loop, part)
    with pytest.raises(CommandRefused, match="1 of the path's 3 chunks missing"):
        _send(loop, start)
    _send(loop, ReplayChunk(KEY + 1, 0, 1, (0.0,) * 3 * CHUNK_POINTS))  # another path: the buffer starts over
    _send(loop, parts[2])
    with pytest.raises(CommandRefused, match="2 of the path's 3 chunks missing"):
        _send(loop, start)
    for part in parts[:2]:
        _send(loop, part)
    _send(loop, start)
    snap = loop.latest()
    assert snap is not None and snap.step.replay == ReplayStatus(KEY, "approach", pytest.approx(0.0, abs=0.01))


def test_approach_then_path_then_hold_at_the_last_point() -> None:
    loop = _loop()
    xyz = _path(loop) + np.array([0.0, 0.0, 0.01])  # the start 1 cm above the hand: an approach of MIN_APPROACH_S
    for part in chunks(KEY, xyz):
        _send(loop, part)
    _send(loop, ReplayStart(KEY, len(xyz), 2.0))
    approach_s = max(MIN_APPROACH_S, 1.875 * 0.01 / APPROACH_SPEED_M_S)
    snaps = [loop.tick() for _ in range(int(approach_s * 1000) + 2 + 400)]
    phases = [s.step.replay.phase if s.step.replay else None for s in snaps]
    n_approach = phases.count("approach")
    assert abs(n_approach - approach_s * 1000) <= 2, n_approach
    assert abs(phases.count("path") - (len(xyz) - 1) / 50.0 / 2.0 * 1000) <= 2  # 0.78 s taught, at speed 2
    last = snaps[-1]
    assert last.step.replay is None and last.step.mode == ModeCommand("hold")
    assert np.allclose(last.step.anchor_m, xyz[-1], atol=1e-12)
    assert np.linalg.norm(np.asarray(last.step.ee_position_m) - xyz[-1]) < 0.001


@pytest.mark.parametrize("end", ["stop", "disable", "mode", "replay_stop"])
def test_stop_disable_mode_change_and_replay_stop_end_it(end: str) -> None:
    loop = _loop()
    xyz = _path(loop, 200)
    for part in chunks(KEY, xyz):
        _send(loop, part)
    _send(loop, ReplayStart(KEY, len(xyz), 1.0, (500.0, 500.0, 500.0)))
    loop.run_ticks(400)
    assert loop.latest().step.replay is not None  # type: ignore[union-attr]
    cmd = {
        "stop": ArmCommand("stop"),
        "disable": ArmCommand("disable"),
        "mode": ControlRequest(mode=ModeCommand("follow")),
        "replay_stop": ReplayStop(),
    }[end]
    loop.submit(cmd)
    snaps = [loop.tick() for _ in range(5)]
    assert all(s.step.replay is None for s in snaps[1:]), end
    loop.run_ticks(1000)
    assert loop.latest().step.replay is None  # type: ignore[union-attr]  # nothing resumes it


def test_replay_state_and_a_world_with_every_optional_part_cross_the_state_sample() -> None:
    """The replay field survives pack/decode, and so does a world whose push has a duration and whose hand
    spring has a target (longer than the default world: it overflowed the sample's world slot)."""
    loop = _loop()
    xyz = _path(loop)
    for part in chunks(KEY, xyz):
        _send(loop, part)
    _send(loop, ReplayStart(KEY, len(xyz), 1.0))
    world = sim_world(loop.arm)
    assert world is not None
    world.set_world(ExternalForce((1.0, 2.0, 3.0), 0.5, duration_s=0.25))
    world.set_world(HandSpring((0.4, 0.1, 0.2)))
    snap = loop.run_ticks(3)
    assert snap is not None and snap.step.replay is not None
    got = StateDecoder(snap.backend).decode(StatePacker(pid=1).pack(snap, world.world))  # type: ignore[attr-defined]
    assert got.snapshot.step.replay == snap.step.replay
    assert got.world == world.world  # type: ignore[attr-defined]


def test_a_start_on_a_disabled_or_stopped_arm_is_refused_by_the_loop() -> None:
    loop = _loop()
    xyz = _path(loop)
    for part in chunks(KEY, xyz):
        _send(loop, part)
    for action in ("disable", "stop"):
        loop.submit(ArmCommand(action))  # type: ignore[arg-type]
        loop.run_ticks(5)
        with pytest.raises(CommandRefused, match="not enabled"):
            _send(loop, ReplayStart(KEY, len(xyz), 1.0))
        assert loop.latest().step.replay is None  # type: ignore[union-attr]


def test_a_path_beyond_the_joint_limits_is_refused_before_it_is_sent() -> None:
    """Straight down from home: inside the reach shell, but the elbow reaches its limit on the way (the
    controller's own IK, limits and margin: ``ControllerConfig``)."""
    arm = workpartner_arm()
    p0 = arm.position(arm.home_q_rad)
    down = np.linspace(p0, [0.0, 0.0, -0.45], 400)
    why = path_problem(arm, ControllerConfig(), down, arm.home_q_rad, 0.5)
    assert why is not None and "within the joint limits" in why, why
    i = int(why.split()[1])
    assert path_problem(arm, ControllerConfig(), down[:i], arm.home_q_rad, 0.5) is None  # the part before it
    wide = ControllerConfig(joint_limit_margin_rad=0.0)
    assert int(path_problem(arm, wide, down, arm.home_q_rad, 0.5).split()[1]) >= i  # type: ignore[union-attr]


def test_the_page_status_strip_reads_replay_and_its_phase() -> None:
    from web.status import status_markdown

    loop = _loop()
    xyz = _path(loop)
    for part in chunks(KEY, xyz):
        _send(loop, part)
    assert "mode **hold**" in status_markdown(loop.latest(), "sim", None)  # type: ignore[arg-type]
    _send(loop, ReplayStart(KEY, len(xyz), 1.0))
    assert "mode **replay (approach)**" in status_markdown(loop.latest(), "sim", None)  # type: ignore[arg-type]
