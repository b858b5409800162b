"""Active current against payload mass (thesis figure 4.14) and the fitted force-estimator calibration.

For each payload a fresh simulated arm holds its home pose stiffly; the mean active current of every
joint over one second is recorded. Small loads vanish inside the gear-friction band (the thesis saw
loads under 1.03-1.3 kg indistinguishable); above it the current grows linearly with the mass.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from controller.force import CurrentCalibration, fit_current_calibration

from hardware.sim.world import Payload
from server.experiments.report import markdown_table, new_figure, save_figure, write_csv, write_markdown
from server.experiments.rig import Rig

DEFAULT_MASSES_KG = tuple(float(m) for m in np.round(np.arange(0.0, 5.01, 0.5), 2))


def mean_currents(
    mass_kg: float, *, arm: str, backend: str, seed: int, progress: bool
) -> tuple[np.ndarray, np.ndarray]:
    """(mean current per joint [A] (nq,), the hold pose q [rad] (nq,)) with ``mass_kg`` at the hand."""
    with Rig(arm, backend, "sensor", seed=seed, progress=progress) as rig:
        rig.enable()
        rig.mode("hold")
        rig.run(0.3, f"{mass_kg:g} kg settle")
        rig.set_world(Payload(mass_kg))
        rig.run(1.5, f"{mass_kg:g} kg load")
        trace = rig.run(1.0, f"{mass_kg:g} kg measure")
        return trace.current_a.mean(axis=0), rig.last.arm.q_rad.copy()


def run_current_vs_mass(
    out: Path, *, masses_kg: tuple[float, ...] = DEFAULT_MASSES_KG, arm: str = "workpartner",
    backend: str = "sim", seed: int = 0, progress: bool = True,
) -> CurrentCalibration:  # fmt: skip
    rig_model = None
    currents, poses = [], []
    for m in masses_kg:
        i_mean, q = mean_currents(m, arm=arm, backend=backend, seed=seed, progress=progress)
        currents.append(i_mean)
        poses.append(q)
    I = np.array(currents)
    from controller.kinematics import arm_by_name

    rig_model = arm_by_name(arm)
    fit = fit_current_calibration(rig_model, np.array(masses_kg), I, np.array(poses))
    names = [j.name for j in rig_model.description.joints]
    write_csv(
        out / "current_vs_mass.csv", ("mass_kg", *[f"current_{n}_a" for n in names]),
        [(m, *map(float, row)) for m, row in zip(masses_kg, I, strict=True)],
    )  # fmt: skip
    write_markdown(
        out / "current_vs_mass.md",
        markdown_table(
            f"Mean active current vs payload on {arm} ({backend})", ("mass [kg]", *[f"{n} [A]" for n in names]),
            [(m, *map(float, row)) for m, row in zip(masses_kg, I, strict=True)],
            note="Thesis figure 4.14 (0.43 kg -> 0.4325 A, 0.65 kg -> 0.404 A: noise below ~1.03 kg; linear "
            "above 1.3 kg).\n\n" + fit.report(),
        ),
    )  # fmt: skip
    fig, ax = new_figure(f"Mean active current vs payload ({arm})")
    for j, n in enumerate(names):
        if np.ptp(I[:, j]) > 1e-3:
            ax.plot(masses_kg, I[:, j], "o-", label=n)
    ax.axvspan(0.0, fit.detectable_mass_kg, color="r", alpha=0.08, label="friction band")
    ax.set_xlabel("payload mass [kg]")
    ax.set_ylabel("mean active current [A]")
    ax.legend()
    save_figure(fig, out / "current_vs_mass.png")
    return fit
