"""The identification excitation, run on any ``hardware.Arm`` and recorded to MCAP, and read back.

From the home pose, each joint in turn (the others held) sweeps ``SWEEP_RAD`` below to above home and back at
``SPEED_FRACTIONS`` of its speed limit, with raised-cosine speed ramps of ``RAMP_S`` (their acceleration
excites the joint's inertia), once without and once with the known ``payload_kg`` at the hand (set in the
simulated world; a real arm has no way to hang it from software: ``set_payload`` None, one pass only).
Every ``DECIMATE``-th control period of a pass faster than ``SLOW_FRACTION`` of its speed, one message goes
to the MCAP channel ``/identification``: t, q, the reference velocity and acceleration, the currents, the
swept joint and the payload. Stopping: a KeyboardInterrupt (Ctrl-C) quick-stops the arm.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.well_known import MessageEncoding
from mcap.writer import Writer

from controller.identification import Samples
from hardware.base import Arm
from hardware.description import ArmDescription
from hardware.world import Payload

TOPIC = "/identification"
SWEEP_RAD = 0.12
#: Time of the raised-cosine speed ramp at each end of a pass [s] (the acceleration excites the inertia).
RAMP_S = 0.25
#: Samples slower than this fraction of the pass speed are skipped (stiction, Stribeck: not in the model).
SLOW_FRACTION = 0.2
SPEED_FRACTIONS = (0.25, 0.85)
#: One message per this many control periods.
DECIMATE = 4
DEFAULT_PAYLOAD_KG = 2.0


class ExcitationError(RuntimeError):
    """The arm faulted or refused during the excitation."""


def sweep_plan(desc: ArmDescription) -> list[tuple[int, float, float]]:
    """(joint, from_rad, to_rad at speed [rad/s]) per pass: out and back, per speed (module doc)."""
    home = np.array(desc.home_q_rad)
    plan = []
    for j, spec in enumerate(desc.joints):
        lo = max(spec.q_min_rad + 0.05, home[j] - SWEEP_RAD)
        hi = min(spec.q_max_rad - 0.05, home[j] + SWEEP_RAD)
        for f in SPEED_FRACTIONS:
            speed = f * spec.max_speed_rad_s
            plan += [(j, lo, speed), (j, hi, speed), (j, float(home[j]), speed)]
    return plan


def run_excitation(
    arm: Arm, desc: ArmDescription, out: Path, *, period_s: float, payload_kg: float = DEFAULT_PAYLOAD_KG,
    set_payload: Callable[[float], None] | None = None, progress: bool = True,
) -> Path:  # fmt: skip
    """Enable the arm at its pose, run the sweeps, write ``out`` (MCAP); returns its path."""
    from tqdm import tqdm

    plan = sweep_plan(desc)
    loads = (0.0, payload_kg) if set_payload is not None else (0.0,)
    out.parent.mkdir(parents=True, exist_ok=True)
    q = np.array(arm.read().q_rad, dtype=float)
    arm.enable()
    bar = tqdm(total=len(plan) * len(loads), desc="identify", disable=not progress, leave=False)
    try:
        with out.open("wb") as f:
            writer = Writer(f)
            writer.start()
            schema = writer.register_schema("identification", "jsonschema", b"{}")
            channel = writer.register_channel(TOPIC, MessageEncoding.JSON, schema)
            for m in loads:
                if set_payload is not None:
                    set_payload(m)
                q = _hold(arm, q, 0.5, period_s)
                for j, target, speed in plan:
                    q = _pass(arm, q, j, target, speed, m, period_s, writer, channel)
                    bar.update(1)
            writer.finish()
    except KeyboardInterrupt:
        arm.stop()
        raise
    finally:
        bar.close()
    return out


def _step(arm: Arm, q: np.ndarray) -> np.ndarray:
    arm.command(q)
    state = arm.read()
    if state.faults or not state.enabled:
        why = f"{state.faults[0].code}: {state.faults[0].message}" if state.faults else "the arm is not enabled"
        raise ExcitationError(f"excitation stopped: {why}")
    return np.asarray(state.current_a)


def _hold(arm: Arm, q: np.ndarray, seconds: float, period_s: float) -> np.ndarray:
    for _ in range(max(1, round(seconds / period_s))):
        _step(arm, q)
    return q


def _pass(
    arm: Arm, q: np.ndarray, j: int, target: float, speed: float, payload_kg: float, period_s: float,
    writer: Writer, channel: int,
) -> np.ndarray:  # fmt: skip
    start = float(q[j])
    pos, vel, acc = speed_profile(target - start, speed, period_s)
    cmd = q.copy()
    for k in range(len(pos)):
        cmd[j] = start + pos[k]
        current = _step(arm, cmd)
        if abs(vel[k]) >= SLOW_FRACTION * speed and k % DECIMATE == 0:
            s = arm.read()
            msg = {
                "t_s": s.t_s, "q_rad": list(map(float, s.q_rad)), "v_rad_s": float(vel[k]), "joint": j,
                "dq_rad_s": float(s.dq_rad_s[j]),
                "a_rad_s2": float(acc[k]), "current_a": list(map(float, current)), "payload_kg": payload_kg,
            }  # fmt: skip
            t_ns = round(s.t_s * 1e9)
            writer.add_message(channel, log_time=t_ns, data=json.dumps(msg).encode(), publish_time=t_ns)
    return _hold(arm, cmd, 0.1, period_s)


def speed_profile(distance: float, speed: float, period_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration per period of a pass over ``distance`` [rad]: raised-cosine ramps of
    ``RAMP_S`` (shorter for a short pass) to ``speed`` [rad/s] and back to rest."""
    d = abs(distance)
    ramp = min(RAMP_S, d / speed)
    total = d / speed + ramp
    t = np.arange(1, max(2, round(total / period_s)) + 1) * period_s
    up = np.clip(t / ramp, 0.0, 1.0)
    down = np.clip((total - t) / ramp, 0.0, 1.0)
    vel = speed * 0.5 * (1.0 - np.cos(np.pi * np.minimum(up, down)))
    acc = np.where(t < ramp, 1.0, np.where(t > total - ramp, -1.0, 0.0)) * speed * 0.5 * np.pi / ramp
    acc *= np.sin(np.pi * np.minimum(up, down))
    pos = np.cumsum(vel) * period_s
    pos *= d / pos[-1]
    sign = 1.0 if distance >= 0 else -1.0
    return sign * pos, sign * vel, sign * acc


def read_samples(path: Path, nq: int, measured_velocity: bool = True) -> Samples:
    """The samples of an excitation MCAP (ValueError when it holds none)."""
    q, v, a, cur, joint, pay = [], [], [], [], [], []
    with path.open("rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=[TOPIC]):
            m = json.loads(message.data)
            vel = np.zeros(nq)
            vel[m["joint"]] = m["dq_rad_s"] if measured_velocity else m["v_rad_s"]
            accel = np.zeros(nq)
            accel[m["joint"]] = m["a_rad_s2"]
            q.append(m["q_rad"])
            v.append(vel)
            a.append(accel)
            cur.append(m["current_a"])
            joint.append(m["joint"])
            pay.append(m["payload_kg"])
    if not q:
        raise ValueError(f"{path}: no {TOPIC} messages")
    return Samples(np.array(q), np.array(v), np.array(a), np.array(cur), np.array(joint), np.array(pay, dtype=float))


def set_sim_payload(arm: Arm) -> Callable[[float], None] | None:
    """A setter for the payload of a simulated arm's world, None on a real arm."""
    from hardware.backends import sim_world

    world = sim_world(arm)
    if world is None:
        return None
    return lambda m: world.set_world(Payload(m))
