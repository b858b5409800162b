"""What a replay costs inside one control tick: ``Controller.step`` replaying a 60 s path (the longest the
buffer holds) against the same controller in follow under a moving push (``bench_controller``), measured in
the same run and reported as ratios (the VM is noisy)."""

from __future__ import annotations

import os

import numpy as np
from bench_controller import step_times_us, timed_steps_us

from controller import Controller
from controller.commands import MAX_REPLAY_POINTS, REPLAY_RATE_HZ, ReplayStart
from controller.kinematics import workpartner_arm
from hardware.ideal import IdealArm
from server.console.teach_service import chunks


def replay_times_us(n: int) -> np.ndarray:
    arm = workpartner_arm()
    ctl, ideal = Controller(arm), IdealArm(arm.description)
    ideal.enable()
    for _ in range(50):
        ideal.command(ctl.step(ideal.read(), None, 0.001).q_cmd_rad)
    p0 = np.asarray(ctl.step(ideal.read(), None, 0.001).setpoint_m)
    t = np.arange(MAX_REPLAY_POINTS) / REPLAY_RATE_HZ
    xyz = p0 + 0.03 * np.stack([np.cos(t) - 1.0, np.sin(t), 0.3 * np.sin(2 * t)], axis=1)  # 3 cm circles
    for c in chunks(7, xyz):
        assert ctl.replay_command(c) is None
    assert ctl.replay_command(ReplayStart(7, len(xyz), 1.0)) is None
    times, step = timed_steps_us(ideal, ctl, n, 400)  # past the 0.2 s approach: path phase
    assert step.replay is not None and step.replay.phase == "path"
    return times


if __name__ == "__main__":
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    arm = workpartner_arm()
    base, rep = [], []
    for _ in range(3):  # interleaved
        base.append(step_times_us(IdealArm(arm.description), Controller(arm), 4000))
        rep.append(replay_times_us(4000))
    b, r = np.concatenate(base), np.concatenate(rep)
    for name, q in (("median", 50), ("p99", 99)):
        bq, rq = np.percentile(b, q), np.percentile(r, q)
        print(f"Controller.step {name}: follow {bq:.1f} us, replay {rq:.1f} us, ratio {rq / bq:.2f}")
