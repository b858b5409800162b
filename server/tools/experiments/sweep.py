"""Stiffness sweep (thesis figures 4.4-4.6 and 4.11): position change under a load, per stiffness K.

For each K a fresh simulated arm holds its pose with K on every axis and critical damping, then the
thesis' 3.11 kg payload is hung at the hand (or a given push is applied along x); the settled position
change along the load is compared with F/K.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.modes import PRESETS
from hardware.calibration import Calibration
from hardware.world import ExternalForce, Payload
from server.tools.experiments.demos import THESIS_PAYLOAD_KG
from server.tools.experiments.rig import Rig
from server.tools.report import markdown_table, new_figure, save_figure, write_csv, write_markdown

DEFAULT_STIFFNESS_N_PER_M = (100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0, 10000.0, 20000.0, 40000.0)
SWEEP_MASS_KG = 2.0
CSV_HEADER = (
    "stiffness_n_per_m", "load_force_n", "position_change_m", "expected_change_m", "relative_error",
    "estimated_force_n", "force_source",
)  # fmt: skip


@dataclass(frozen=True)
class SweepRow:
    stiffness_n_per_m: float
    load_force_n: float
    position_change_m: float
    expected_change_m: float
    estimated_force_n: float
    force_source: str

    @property
    def relative_error(self) -> float:
        return abs(self.position_change_m - self.expected_change_m) / self.expected_change_m


def sweep_point(
    stiffness_n_per_m: float, *, arm: str, backend: str, force_source: str, payload_kg: float | None,
    push_n: float | None, seed: int, progress: bool, sim_perturb: int | None = None,
    calibration: Calibration | None = None,
) -> SweepRow:  # fmt: skip
    """One stiffness: settle, load, wait ~8 time constants (at least 2 s), measure."""
    with Rig(
        arm, backend, force_source, seed=seed, progress=progress, sim_perturb=sim_perturb, calibration=calibration
    ) as rig:
        k = stiffness_n_per_m
        d = min(2.0 * math.sqrt(k * SWEEP_MASS_KG), 1.0e4)
        gains = PRESETS["hold"].with_changes(
            stiffness_n_per_m=(k,) * 3, damping_ns_per_m=(d,) * 3, mass_kg=(SWEEP_MASS_KG,) * 3
        )
        rig.enable()
        rig.mode("hold", gains=gains)
        rig.run(0.5, f"K={k:g} settle")
        g = np.array(rig.model.description.gravity_m_s2)
        if push_n is not None:
            direction = np.array([1.0, 0.0, 0.0])
            load_n = abs(push_n)
            rig.set_world(ExternalForce((push_n, 0.0, 0.0), start_s=rig.sim_time_s))
            direction *= math.copysign(1.0, push_n)
        else:
            mass = THESIS_PAYLOAD_KG if payload_kg is None else payload_kg
            direction = g / np.linalg.norm(g)
            load_n = mass * float(np.linalg.norm(g))
            rig.set_world(Payload(mass))
        p0 = rig.last.step.ee_position_m.copy()
        wait_s = max(2.0, 8.0 * math.sqrt(SWEEP_MASS_KG / k), 1.5 * (load_n / k) / 0.25)
        trace = rig.run(wait_s, f"K={k:g} load")
        tail = slice(-max(1, round(0.2 * rig.rate_hz)), None)
        change = float(np.mean((trace.ee_position_m[tail] - p0) @ direction))
        est = float(np.mean(trace.force_n[tail] @ direction))
        return SweepRow(k, load_n, change, load_n / k, est, force_source)


def run_sweep(
    out: Path, *, stiffness: tuple[float, ...] = DEFAULT_STIFFNESS_N_PER_M, arm: str = "workpartner",
    backend: str = "sim", force_source: str = "sensor", payload_kg: float | None = None,
    push_n: float | None = None, seed: int = 0, progress: bool = True, sim_perturb: int | None = None,
    calibration: Calibration | None = None,
) -> list[SweepRow]:  # fmt: skip
    rows = [
        sweep_point(k, arm=arm, backend=backend, force_source=force_source, payload_kg=payload_kg,
                    push_n=push_n, seed=seed, progress=progress, sim_perturb=sim_perturb, calibration=calibration)
        for k in stiffness
    ]  # fmt: skip
    write_csv(
        out / "stiffness_sweep.csv", CSV_HEADER,
        [(r.stiffness_n_per_m, r.load_force_n, r.position_change_m, r.expected_change_m, r.relative_error,
          r.estimated_force_n, r.force_source) for r in rows],
    )  # fmt: skip
    load = f"{rows[0].load_force_n:.2f} N" if rows else ""
    table = markdown_table(
        f"Stiffness sweep on {arm} ({backend}, force from {force_source})",
        ("K [N/m]", "load [N]", "measured [mm]", "F/K [mm]", "error [%]", "estimated F [N]"),
        [(r.stiffness_n_per_m, r.load_force_n, r.position_change_m * 1e3, r.expected_change_m * 1e3,
          100 * r.relative_error, r.estimated_force_n) for r in rows],
        note=f"Thesis figures 4.4-4.6 and 4.11: position change under a load of {load} against stiffness; "
        "measured beside the ideal F/K.",
    )  # fmt: skip
    write_markdown(out / "stiffness_sweep.md", table)
    fig, ax = new_figure(f"Position change vs stiffness ({arm}, {force_source})")
    ks = [r.stiffness_n_per_m for r in rows]
    ax.loglog(ks, [abs(r.position_change_m) * 1e3 for r in rows], "o-", label="measured")
    ax.loglog(ks, [r.expected_change_m * 1e3 for r in rows], "k--", label="F/K")
    ax.set_xlabel("stiffness K [N/m]")
    ax.set_ylabel("position change [mm]")
    ax.legend()
    save_figure(fig, out / "stiffness_sweep.png")
    return rows
