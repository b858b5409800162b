"""The stability guard against stiff walls, headless on the simulated arm (the figures of docs/stability.md):
push 20 N with the push preset (D = 200 N s/m, M = 5 kg) at a wall 2 cm ahead, guard off and on; the contact
force's peak-to-peak and mean over the last second of 4 s, when the guard acted, or the fault that ended it."""

from __future__ import annotations

import sys

import numpy as np

from controller.commands import StabilitySetting
from hardware.world import Wall
from server.tools.experiments.rig import Rig, RigError

TARGET_N = 20.0


def push(wall_n_per_m: float, guard: bool, seconds: float = 4.0, force_source: str = "sensor") -> str:
    with Rig(progress=False, force_source=force_source) as rig:
        rig.loop.submit(StabilitySetting(guard))
        rig.enable()
        rig.mode("hold")
        rig.run(0.3)
        p = rig.last.step.ee_position_m
        rig.set_world(Wall(True, (float(p[0]) + 0.02, float(p[1]), float(p[2])), (1.0, 0.0, 0.0), wall_n_per_m))
        rig.mode("push", axis="x", target_force_n=TARGET_N)
        t0 = rig.sim_time_s
        scales: list[float] = []
        try:
            trace = rig.run(seconds, on_tick=lambda s: scales.append(s.step.stability.damping_scale))
        except RigError as exc:
            return f"faulted: {exc}"
    t = trace.t_s - t0
    contact = -trace.contact_force_n[:, 0]
    tail = contact[t > seconds - 1.0]
    touch = float(t[np.argmax(contact > 1.0)])
    acted = np.nonzero(np.array(scales) > 1.0)[0]
    text = f"contact force p-p {np.ptp(tail):.2f} N, mean {tail.mean():.2f} N"
    if acted.size:
        text += f", active {float(t[acted[0]]) - touch:.3f} s after contact, scale up to {max(scales):.2f}"
    return text


if __name__ == "__main__":
    walls = [float(x) for x in sys.argv[1:]] or [50_000.0, 200_000.0]
    for source in ("sensor", "current"):
        for k in walls:
            for guard in (False, True):
                result = push(k, guard, force_source=source)
                print(f"{source}, wall {k:6.0f} N/m, guard {'on ' if guard else 'off'}: {result}")
