"""The no-false-collision run (issue 23), shared by tests/test_collision_quiet_sensor.py and ..._current.py (two
files: the suite runs a file on one worker, so the two sources share its two workers). Ten minutes of sim time in
all, 75 s per mode and source, with the hand pushed up to 60 N, payloads changed within the tolerance and the virtual
fixtures' walls: not one ``collision`` fault, nor any other.

The person: every 1.5 s a hand push of up to 60 N (seeded), for 0.3-1.0 s, biased back toward the start so follow
keeps the hand in the workspace; follow and adapt run the hand into two keep-out planes (a floor and a side wall)
and press on them; push presses 15 N on a contact wall ahead. Runs in sim time (~6 s of wall time per case)."""

from __future__ import annotations

import contextlib
import os
import threading

import numpy as np
from collision_rig import RATE_HZ, Rig

from controller.commands import FixturePlane, FixturesConfig, PayloadConfig
from controller.types import ModeCommand
from hardware.world import ExternalForce, Payload, Wall

SECONDS_PER_CASE = 75.0  # x 4 modes x 2 sources = 600 s
MAX_PUSH_N = 60.0
#: (time [s], the simulated hand's payload [kg], the payload the controller is told [kg]): within 0.5 kg.
PAYLOADS = ((15.0, 0.4, 0.0), (30.0, 1.2, 1.0), (45.0, 0.7, 1.0), (60.0, 0.0, 0.0))
FLOOR = FixturePlane((0.45, 0.0, -0.02), (0.0, 0.0, 1.0))
SIDE = FixturePlane((0.45, 0.07, 0.0), (0.0, -1.0, 0.0))


def mode_of(mode: str) -> ModeCommand:
    return ModeCommand("push", "x", 15.0) if mode == "push" else ModeCommand(mode, "x")  # type: ignore[arg-type]


MODES = ("follow", "hold", "adapt", "push")


#: The run's thread is reniced to this (Linux: a thread's own nice value): it computes in sim time, so it takes the
#: cores' spare time and leaves the suite's browser tests, which wait on wall time, the share they had before.
QUIET_NICE = 10


def quiet_run(mode: str, source: str) -> None:
    """``_quiet_run`` in a thread of lower priority (``QUIET_NICE``); its failure raised here."""
    failed: list[BaseException] = []

    def run() -> None:
        with contextlib.suppress(OSError):  # not everywhere allowed: then at the worker's own priority
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), QUIET_NICE)
        try:
            _quiet_run(mode, source)
        except BaseException as exc:  # re-raised in the test's thread
            failed.append(exc)

    thread = threading.Thread(target=run, name=f"quiet-{mode}-{source}")
    thread.start()
    thread.join()
    if failed:
        raise failed[0]


def _quiet_run(mode: str, source: str) -> None:
    """75 s of ``mode`` from ``source``: no fault of any kind, the detector watching, the hand moved and pushed."""
    rig = Rig(source)
    try:
        rig.send(FixturesConfig(planes=(FLOOR, SIDE)))
        rig.enable_follow(mode_of(mode))
        home = np.asarray(rig.snap.step.ee_position_m)
        if mode == "push":
            rig.send(Wall(True, (float(home[0]) + 0.02, 0.0, 0.0), (1.0, 0.0, 0.0)))
        rng = np.random.default_rng(23)
        worst = [0.0] * 5
        tick = rig.loop.tick
        travel = 0.0
        largest_push = 0.0
        payloads = list(PAYLOADS)
        last_p = home
        ticks = round(SECONDS_PER_CASE * RATE_HZ)
        for k in range(ticks):
            t = k / RATE_HZ
            if payloads and t >= payloads[0][0]:
                _, held, told = payloads.pop(0)
                rig.send(Payload(held), PayloadConfig(told))
            elif k % 1500 == 0:
                p = np.asarray(rig.snap.step.ee_position_m)
                back = (home - p) / 0.05
                direction = rng.normal(size=3) + back
                force = direction / np.linalg.norm(direction) * rng.uniform(5.0, MAX_PUSH_N)
                largest_push = max(largest_push, float(np.linalg.norm(force)))
                push = ExternalForce(tuple(force.tolist()), start_s=rig.now_s(), duration_s=rng.uniform(0.3, 1.0))  # type: ignore[arg-type]
                rig.send(push)
            else:
                rig.snap = tick()
            snap = rig.snap
            assert not snap.faults, f"{mode}-{source} at {t:.3f} s: {[(f.code, f.message) for f in snap.faults]}"
            col = snap.step.collision
            assert col is not None and col.enabled
            if col.armed:  # plain floats: this runs 75 000 times a case
                for i, (r, th) in enumerate(zip(col.residual_nm, col.threshold_nm, strict=True)):
                    if abs(r) > worst[i] * th:
                        worst[i] = abs(r) / th
            if k % 100 == 0:
                p = np.asarray(snap.step.ee_position_m)
                travel += float(np.linalg.norm(p - last_p))
                last_p = p
        print(f"{mode}-{source}: worst residual / threshold per joint {np.round(worst, 2)}, hand travel {travel:.2f} m")
        assert largest_push > 55.0
        assert max(worst) > 0.05  # the detector watched: residuals were computed against live thresholds
        assert travel > (0.01 if mode == "hold" else 0.2)
    finally:
        rig.close()
