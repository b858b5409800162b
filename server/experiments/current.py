"""Active current against payload mass (thesis figure 4.14) and the fitted force-estimator calibration.

For each payload a fresh simulated arm holds its home pose stiffly; the mean active current of every
joint over one second is recorded. Small loads vanish inside the gear-friction band (the thesis saw
loads under 1.03-1.3 kg indistinguishable); above it the current grows linearly with the mass.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controller.force import CurrentCalibration, calibrate_current
from controller.kinematics import arm_by_name
from hardware.world import Payload
from server.experiments.report import markdown_table, new_figure, save_figure, write_csv, write_markdown
from server.experiments.rig import Rig

DEFAULT_MASSES_KG = tuple(float(m) for m in np.round(np.arange(0.0, 5.01, 0.5), 2))
#: The thesis found the current linear in the load above 1.3 kg (section 4.4.1).
LINEAR_FROM_KG = 1.3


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


def calibration_table(names: list[str], fit: CurrentCalibration) -> str:
    """The fit per joint, as a markdown table."""
    rows = [
        (n, float(fit.torque_per_amp_nm[j]), "yes" if fit.fitted[j] else "no (nominal)", float(fit.intercept_a[j]),
         float(fit.slope_a_per_kg[j]), float(fit.friction_band_nm[j]), float(fit.min_detectable_mass_kg[j]),
         float(fit.r_squared[j]))
        for j, n in enumerate(names)
    ]  # fmt: skip
    return markdown_table(
        "Fitted calibration of the current-based force estimator",
        ("joint", "k [N m/A]", "fitted", "I0 [A]", "dI/dm [A/kg]", "friction band [N m]", "min mass [kg]", "R^2"),
        rows,
        note=f"Line I = I0 + m dI/dm fitted on the {fit.n_samples} loads at or above {LINEAR_FROM_KG} kg.",
    )


def run_current_vs_mass(
    out: Path, *, masses_kg: tuple[float, ...] = DEFAULT_MASSES_KG, arm: str = "workpartner",
    backend: str = "sim", seed: int = 0, progress: bool = True,
) -> CurrentCalibration:  # fmt: skip
    """Measure, fit on the linear region, and write current_vs_mass.{csv,png,md}."""
    model = arm_by_name(arm)
    measured = [mean_currents(m, arm=arm, backend=backend, seed=seed, progress=progress) for m in masses_kg]
    currents = np.array([c for c, _ in measured])
    q_hold = np.mean([q for _, q in measured], axis=0)
    linear = [(m, c) for m, c in zip(masses_kg, currents, strict=True) if m >= LINEAR_FROM_KG]
    if len(linear) < 2:
        raise ValueError(f"masses_kg: need at least two loads at or above {LINEAR_FROM_KG} kg to fit")
    fit = calibrate_current(model, q_hold, linear)
    names = [j.name for j in model.description.joints]
    table = [(m, *map(float, row)) for m, row in zip(masses_kg, currents, strict=True)]
    write_csv(out / "current_vs_mass.csv", ("mass_kg", *[f"current_{n}_a" for n in names]), table)
    write_markdown(
        out / "current_vs_mass.md",
        markdown_table(
            f"Mean active current vs payload on {arm} ({backend})", ("mass [kg]", *[f"{n} [A]" for n in names]),
            table,
            note="Thesis figure 4.14: 0.43 kg -> 0.4325 A but 0.65 kg -> 0.404 A (noise below ~1.03 kg), "
            "linear above 1.3 kg.",
        )
        + "\n"
        + calibration_table(names, fit),
    )  # fmt: skip
    fig, ax = new_figure(f"Mean active current vs payload ({arm})")
    for j, n in enumerate(names):
        if np.ptp(currents[:, j]) > 1e-3:
            ax.plot(masses_kg, currents[:, j], "o-", label=n)
            ms = np.array([0.0, max(masses_kg)])
            ax.plot(ms, fit.intercept_a[j] + fit.slope_a_per_kg[j] * ms, ":", color="grey")
    band = [float(v) for v in fit.min_detectable_mass_kg if np.isfinite(v)]
    if band:
        ax.axvspan(0.0, max(band), color="r", alpha=0.08, label="friction band (min detectable mass)")
    ax.set_xlabel("payload mass [kg]")
    ax.set_ylabel("mean active current [A]")
    ax.legend()
    save_figure(fig, out / "current_vs_mass.png")
    return fit
