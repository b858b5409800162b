"""The golden run of the control tick (issue 20): one fixed, scripted run per mode and force source.

The whole tick at the loop level, as the served console builds it: ``server.control.build.build_loop`` over
``load_settings(None, realtime=False, ...)`` and a ``SimArm`` of the default 5-joint WorkPartner arm (seed
``SEED``), at 1 kHz, unpaced (``loop.paced = False``: no wall-clock watchdog, no overrun fault, so nothing in
it depends on the machine's speed), ticked one ``tick()`` at a time. Every feature that runs each tick is on:
the wrist sensor's cross-check (the default with the sensor), one keep-out fixture plane, the stability guard
(the default). Commands reach the loop through ``submit`` before fixed ticks, the way the console's routes
send them: enable, the mode, the fixture plane, and the simulated world's hand pushes (``ExternalForce``),
a payload (``Payload``, then ``PayloadConfig`` telling the controller) and a contact ``Wall``.

Timeline (seconds; the command goes in before tick round(t * 1000)), the same for every case but the wall's
distance. The script runs 10 s (the lead's length); the data holds its first ``SECONDS`` (see there):
  0.000 enable; 0.001 the keep-out plane z >= -0.01 m (a floor 6 cm under the hand's home pose);
  0.010 the mode (adapt: free axis x; push: axis x, 15 N against the contact);
  0.050 a wall ahead of the hand along +x (``WALL_AHEAD_M``: push presses on it from 0.3 s on, 15 N);
  0.350 push +x 8 N for 0.6 s (follow, adapt and hold meet the wall, follow with up to 8-11 N);
  1.000 push (0, -12, 6) N for 0.3 s;
  1.350 push (-5, 10, -12) N for 1.0 s, the long one: follow's set-point travels 8 cm in y and z and rests on
        the keep-out plane, adapt's 5 cm along its free axis x;
  2.400 push up (0, 0, 20) N for 0.2 s;
  2.650 a 2 kg payload in the hand (its weight unknown to the controller: follow sinks back to the floor);
  2.850 ``PayloadConfig(2 kg)``: both force estimates take its weight out;
  2.900 push +x 25 N for 0.3 s (into the wall);
  3.300 a 40 N jab (0, 0, -40) N for 0.05 s; 3.500 push (-15, -5, 0) N for 0.4 s;
  4.500 the wall is removed (push then moves on at 7.5 cm/s to the edge of the workspace: refused set-points);
  5.000 push (3, 8, 8) N for 0.4 s; 5.500 push (0, 15, 0) N for 0.8 s;
  6.500 the payload is taken away (the controller still believes 2 kg), 7.000 ``PayloadConfig(0)``;
  7.500 push (-10, -10, 10) N for 0.6 s; 8.500 push (5, -5, -5) N for 0.5 s.
No case faults (tests/golden_generate.py checks that, and what the timeline says the hand does, before writing).

Recorded per tick (``QUANTITIES``): the commanded joints ``q_cmd_rad`` (5), the step's end-effector set-point
``setpoint_m`` (3), the force estimate ``force_n`` (3), the measured joints ``q_rad`` (5) and, with the sensor,
the cross-check's current-based estimate ``force_current_n`` (3; NaN with the force from currents, which has
no cross-check).

Imports only what exists both at the golden base commit and after the ``server/`` move (``server.settings``,
``server.control.build``), because the generator runs it against the old code and the test against the new.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from controller.commands import ArmCommand, Command, FixturePlane, FixturesConfig, PayloadConfig
from controller.types import ControlRequest, ModeCommand, Snapshot
from hardware.description import workpartner_description
from hardware.sim import SimArm
from hardware.world import ExternalForce, Payload, Wall
from server.control.build import build_loop
from server.settings import Settings, load_settings

RATE_HZ = 1000.0
PERIOD_S = 1.0 / RATE_HZ
#: Recorded (and replayed) seconds per case: the script's whole 10 s (first recorded 3 s while the tick still
#: cost 0.4-0.9 ms; regenerated at 10 s from the same base commit once it was lean: the first 3 s are the same).
SECONDS = 10.0
TICKS = round(SECONDS * RATE_HZ)
#: The simulated arm's seed (F/T bias and noise, current noise).
SEED = 0
MODES = ("follow", "hold", "adapt", "push")
FORCE_SOURCES = ("sensor", "current")
CASES = tuple(f"{mode}-{source}" for mode in MODES for source in FORCE_SOURCES)
#: name -> width per tick.
QUANTITIES = {"q_cmd_rad": 5, "setpoint_m": 3, "force_n": 3, "q_rad": 5, "force_current_n": 3}

#: The hand's x at the home pose [m] (0.49273 m) and the wall's distance ahead of it per mode [m]: hold moves
#: F/K = 0.27 mm under an 8 N push, so its wall is 0.1 mm ahead; push approaches at 7.5 cm/s.
HOME_X_M = 0.49273
WALL_AHEAD_M = {"follow": 0.03, "hold": 0.0001, "adapt": 0.03, "push": 0.02}
FLOOR = FixturePlane((0.45, 0.0, -0.01), (0.0, 0.0, 1.0))
PUSH_TARGET_N = 15.0
PAYLOAD_KG = 2.0
#: (start [s], force [N], duration [s]) of each hand push.
PUSHES = (
    (0.35, (8.0, 0.0, 0.0), 0.6),
    (1.0, (0.0, -12.0, 6.0), 0.3),
    (1.35, (-5.0, 10.0, -12.0), 1.0),
    (2.4, (0.0, 0.0, 20.0), 0.2),
    (2.9, (25.0, 0.0, 0.0), 0.3),
    (3.3, (0.0, 0.0, -40.0), 0.05),
    (3.5, (-15.0, -5.0, 0.0), 0.4),
    (5.0, (3.0, 8.0, 8.0), 0.4),
    (5.5, (0.0, 15.0, 0.0), 0.8),
    (7.5, (-10.0, -10.0, 10.0), 0.6),
    (8.5, (5.0, -5.0, -5.0), 0.5),
)


_NAN3 = np.full(3, np.nan)


def tick_of(t_s: float) -> int:
    """The tick before which a command timed ``t_s`` is submitted."""
    return round(t_s * RATE_HZ)


def mode_command(mode: str) -> ModeCommand:
    if mode == "push":
        return ModeCommand("push", "x", PUSH_TARGET_N)
    return ModeCommand(mode, "x")  # type: ignore[arg-type]


#: When the wall is taken away [s] (push presses on it until then).
WALL_REMOVED_S = 4.5


def events(mode: str) -> dict[int, tuple[Command, ...]]:
    """tick -> the commands submitted before it (in order)."""
    wall = Wall(True, (HOME_X_M + WALL_AHEAD_M[mode], 0.0, 0.0), (1.0, 0.0, 0.0))
    timed: list[tuple[float, Command]] = [
        (0.0, ArmCommand("enable")),
        (0.001, FixturesConfig(planes=(FLOOR,))),
        (0.01, ControlRequest(mode=mode_command(mode))),
        (0.05, wall),
        (2.65, Payload(PAYLOAD_KG)),
        (2.85, PayloadConfig(PAYLOAD_KG)),
        (WALL_REMOVED_S, Wall(False)),
        (6.5, Payload(0.0)),
        (7.0, PayloadConfig(0.0)),
    ]
    # a push starts at the sim time of the tick it is submitted before (as PUT /api/sim/external_force does)
    timed += [(t, ExternalForce(f, start_s=tick_of(t) * PERIOD_S, duration_s=d)) for t, f, d in PUSHES]
    out: dict[int, tuple[Command, ...]] = {}
    for t, cmd in sorted(timed, key=lambda e: e[0]):
        out[tick_of(t)] = (*out.get(tick_of(t), ()), cmd)
    return out


def settings(source: str, settings_dir: str) -> Settings:
    """The served console's settings for the golden run; the environment must not change what the loop runs."""
    s = load_settings(
        None,
        realtime=False,
        backend="sim",
        arm="workpartner",
        rate_hz=RATE_HZ,
        seed=SEED,
        force_source=source,
        recordings_dir=settings_dir,
        settings_dir=settings_dir,  # empty: no persisted fixtures from a console run here
    )
    defaults = (
        *("sim_perturb", "calibration", "deadband_n", "force_limit_n", "current_observer_per_s"),
        *("current_cutoff_hz", "cross_check", "payload_tolerance_kg"),
    )
    changed = [k for k in defaults if getattr(s, k) != Settings.model_fields[k].default]
    if changed:
        raise RuntimeError(f"the golden run needs the default settings; WPCONSOLE_* changed {changed}")
    return s


@dataclass(frozen=True)
class Case:
    """One golden case: mode and force source."""

    mode: str
    source: str

    @property
    def name(self) -> str:
        return f"{self.mode}-{self.source}"

    @classmethod
    def named(cls, name: str) -> Case:
        mode, source = name.split("-")
        return cls(mode, source)


def record(snap: Snapshot) -> dict[str, np.ndarray]:
    """The recorded quantities of one tick's snapshot."""
    fc = snap.step.force_current_n
    return {
        "q_cmd_rad": snap.step.q_cmd_rad,
        "setpoint_m": snap.step.setpoint_m,
        "force_n": snap.step.force_n,
        "q_rad": snap.arm.q_rad,
        "force_current_n": _NAN3 if fc is None else fc,
    }


class GoldenRun:
    """One case's loop and simulated arm (use ``with``); ``ticks`` runs the script."""

    def __init__(self, case: Case) -> None:
        self.case = case
        self._tmp = tempfile.TemporaryDirectory(prefix="wpconsole-golden-")
        self.arm = SimArm(workpartner_description(), control_period_s=PERIOD_S, seed=SEED)
        self.loop = build_loop(settings(case.source, self._tmp.name), self.arm)
        self.loop.paced = False  # ticked here: nothing may depend on the wall clock

    def __enter__(self) -> GoldenRun:
        return self

    def __exit__(self, *exc: object) -> None:
        self.arm.close()
        self._tmp.cleanup()

    def ticks(self, n: int = TICKS) -> Iterator[tuple[int, Snapshot]]:
        """Run ticks 0 .. n-1 with the scripted commands; yields (tick, its snapshot) after each one.
        Raises RuntimeError when the loop refuses a scripted command."""
        script = events(self.case.mode)
        for i in range(n):
            futures = [(cmd, self.loop.submit(cmd)) for cmd in script.get(i, ())]
            snap = self.loop.tick()
            for cmd, fut in futures:
                err = fut.exception(timeout=0)
                if err is not None:
                    raise RuntimeError(f"{self.case.name} tick {i}: {cmd} refused: {err}")
            yield i, snap


def run_case(case: Case, n: int = TICKS, commands_rad: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """All ``n`` ticks of ``case``: quantity -> float64 array (n, width). ``commands_rad`` (n, nq): open loop, the
    simulated arm is driven by these joint commands (a golden run's ``q_cmd_rad``) instead of the loop's own, so
    the controller's output does not feed back into what it measures (tests/test_golden_tick.py says why)."""
    out = {k: np.empty((n, w)) for k, w in QUANTITIES.items()}
    with GoldenRun(case) as run:
        if commands_rad is not None:
            drive, ticked = run.arm.command, iter(commands_rad)
            run.arm.command = lambda q_rad: drive(next(ticked))  # type: ignore[method-assign]
        for i, snap in run.ticks(n):
            for k, v in record(snap).items():
                out[k][i] = v
    return out
