"""Push with force (thesis 4.2.4, not tested there for lack of time): contact force regulation on a wall."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hardware.calibration import Calibration
from server.tools.experiments.demos import DemoResult, default_tolerance, demo_push_trace
from server.tools.experiments.rig import Rig
from server.tools.report import markdown_table, new_figure, save_figure, write_csv, write_markdown


def run_push(
    out: Path, *, target_n: float = 20.0, wall_n_per_m: float = 5000.0, arm: str = "workpartner",
    backend: str = "sim", force_source: str = "sensor", seed: int = 0, progress: bool = True,
    sim_perturb: int | None = None, calibration: Calibration | None = None,
) -> DemoResult:  # fmt: skip
    tolerance = default_tolerance("push", force_source)  # the demo's +-1 N, or the friction band from currents
    with Rig(
        arm, backend, force_source, seed=seed, progress=progress, sim_perturb=sim_perturb, calibration=calibration
    ) as rig:
        result, t, contact, estimate = demo_push_trace(rig, target_n, wall_n_per_m, tolerance=tolerance)
    write_csv(
        out / "push.csv", ("t_s", "contact_force_n", "estimated_force_n", "target_force_n"),
        [(float(a), float(b), float(c), target_n) for a, b, c in zip(t, contact, estimate, strict=True)],
    )  # fmt: skip
    rows = [(c.name, c.value, c.limit, c.unit, "yes" if c.passed else "NO") for c in result.checks]
    write_markdown(
        out / "push.md",
        markdown_table(
            f"Push with force on {arm} ({backend}, force from {force_source})",
            ("measure", "value", "bound", "unit", "passed"), rows,
            note=f"Wall {wall_n_per_m:g} N/m 2 cm ahead of the hand along x, target {target_n:g} N. {result.summary}",
        ),
    )  # fmt: skip
    fig, ax = new_figure(f"Contact force, push mode ({arm})")
    ax.plot(t, contact, label="contact force (wall)")
    ax.plot(t, estimate, alpha=0.7, label=f"estimated ({force_source})")
    ax.axhline(target_n, color="k", ls="--", label="target")
    ax.fill_between(t, target_n - tolerance, target_n + tolerance, color="k", alpha=0.08)  # +-1 N x tolerance
    ax.set_xlabel("time since push command [s]")
    ax.set_ylabel("force along x [N]")
    ax.set_ylim(bottom=min(-1.0, float(np.min(contact)) - 1))
    ax.legend()
    save_figure(fig, out / "push.png")
    return DemoResult("push", arm, backend, force_source, result.checks, result.summary)
