"""Active current against payload mass (thesis figure 4.14) and the fitted force-estimator calibration.

The thesis held the arm with the drive alone (Elmo Composer, a position loop and a load) and averaged
five identical experiments per load. Here a simulated arm holds its home pose under its drives' position
loops (through the ``hardware.Arm`` seam, no admittance controller in between) and each load is approached
``trials`` times from both sides: the joints are moved away from the hold pose and brought back to it from
below (``up``, against gravity) or from above (``down``), at a distance and speed that differ per trial
(seeded). The mean active current of every joint over a window at rest is one sample. Stiction and rest
hysteresis (``hardware.sim.dynamics``) leave the held current anywhere within the friction band depending
on the approach, so loads closer than the band (about 1 kg at the shoulder) overlap; the trial means grow
linearly with the mass (the thesis: linear above 1.3 kg).

Outputs: ``current_vs_mass.csv`` (``mass_kg, trial, approach, current_<joint>_a``), ``.md`` (the samples'
means and spread, the line fitted on the means above ``LINEAR_FROM_KG``, the smallest distinguishable mass
per joint = mean trial spread / slope, and the force-estimator calibration) and ``.png``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.current_calibration import CurrentCalibration, calibrate_current
from controller.kinematics import ArmModel, arm_by_name
from hardware.backends import DEFAULT_RATE_HZ, open_backend, sim_world
from hardware.base import Arm
from hardware.world import Payload
from server.tools.experiments.rig import RigError
from server.tools.report import markdown_table, new_figure, save_figure, write_csv, write_markdown

DEFAULT_MASSES_KG = tuple(float(m) for m in np.round(np.arange(0.0, 5.01, 0.5), 2))
#: The thesis found the current linear in the load above 1.3 kg (section 4.4.1).
LINEAR_FROM_KG = 1.3
APPROACHES = ("up", "down")
#: How far [rad] and how fast [s] a trial approaches; rest windows [s].
APPROACH_RAD = (0.02, 0.06)
APPROACH_S = (0.3, 0.6)
SETTLE_S = 0.3
MEASURE_S = 0.4


@dataclass(frozen=True)
class JointFit:
    """Per joint: line I = intercept + slope m on the trial means at or above LINEAR_FROM_KG, its R^2, the mean
    spread (max - min) of the trials at one load [A] and the smallest distinguishable mass = spread / |slope|."""

    name: str
    intercept_a: float
    slope_a_per_kg: float
    r_squared: float
    spread_a: float
    distinguishable_kg: float


def fit_joint(name: str, masses_kg: np.ndarray, current_a: np.ndarray) -> JointFit:
    """Fit one joint's samples (masses (n,), currents (n,)): the means per distinct mass and their line."""
    loads = np.unique(masses_kg)
    means = np.array([current_a[masses_kg == m].mean() for m in loads])
    spread = float(np.mean([np.ptp(current_a[masses_kg == m]) for m in loads]))
    lin = loads >= LINEAR_FROM_KG
    if lin.sum() < 2:
        raise ValueError(f"masses_kg: need at least two loads at or above {LINEAR_FROM_KG} kg to fit")
    slope, intercept = np.polyfit(loads[lin], means[lin], 1)
    resid = means[lin] - (intercept + slope * loads[lin])
    ss_tot = float(np.sum((means[lin] - means[lin].mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0.0 else 0.0
    dist = spread / abs(slope) if abs(slope) > 1e-6 else float("inf")
    return JointFit(name, float(intercept), float(slope), r2, spread, dist)


def _ramp(arm: Arm, q_from: np.ndarray, q_to: np.ndarray, seconds: float, period_s: float) -> None:
    n = max(1, round(seconds / period_s))
    for k in range(1, n + 1):
        arm.command(q_from + (q_to - q_from) * (k / n))


def _hold_mean(arm: Arm, q: np.ndarray, seconds: float, period_s: float) -> np.ndarray:
    n = max(1, round(seconds / period_s))
    total = np.zeros(q.shape)
    for _ in range(n):
        arm.command(q)
        state = arm.read()
        if state.faults:
            raise RigError(f"the arm faulted: {state.faults[0].code}: {state.faults[0].message}")
        total += state.current_a
    return total / n


def measure(
    arm: Arm, model: ArmModel, masses_kg: tuple[float, ...], trials: int, seed: int, progress: bool, period_s: float
) -> list[tuple[float, int, str, np.ndarray]]:
    """(mass, trial, approach, mean current per joint) for every load, trial and side (module doc)."""
    from tqdm import tqdm

    world = sim_world(arm)
    if world is None:
        raise RigError("current-vs-mass needs a simulated world to hang the loads on")
    rng = np.random.default_rng(seed)
    q0 = model.home_q_rad.copy()
    up = np.sign(model.gravity_torque(q0))  # moving along +g(q) raises the arm
    up[up == 0.0] = 1.0
    arm.enable()
    out = []
    bar = tqdm(total=len(masses_kg) * trials * 2, desc="current-vs-mass", disable=not progress, leave=False)
    for m in masses_kg:
        world.set_world(Payload(m))
        _hold_mean(arm, q0, SETTLE_S, period_s)
        for t in range(trials):
            for side in APPROACHES:
                dist = rng.uniform(*APPROACH_RAD)
                start = q0 - up * dist if side == "up" else q0 + up * dist
                _ramp(arm, q0, start, 0.2, period_s)
                _ramp(arm, start, q0, rng.uniform(*APPROACH_S), period_s)
                _hold_mean(arm, q0, SETTLE_S, period_s)
                out.append((m, t, side, _hold_mean(arm, q0, MEASURE_S, period_s)))
                bar.update(1)
    bar.close()
    return out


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
        note=f"Line I = I0 + m dI/dm fitted on all {fit.n_samples} samples at or above {LINEAR_FROM_KG} kg.",
    )


def fit_table(fits: list[JointFit]) -> str:
    rows = [(f.name, f.intercept_a, f.slope_a_per_kg, f.r_squared, f.spread_a, f.distinguishable_kg) for f in fits]
    return markdown_table(
        "Linear fit and the smallest distinguishable mass per joint",
        ("joint", "I0 [A]", "dI/dm [A/kg]", f"R^2 of the means >= {LINEAR_FROM_KG} kg", "trial spread [A]",
         "smallest distinguishable mass [kg]"),
        rows,
        note="Line fitted on the trial means (as the thesis averaged five experiments); trial spread: max - min of "
        "the samples at one load, averaged over the loads; distinguishable mass = spread / |slope|.",
    )  # fmt: skip


def run_current_vs_mass(
    out: Path, *, masses_kg: tuple[float, ...] = DEFAULT_MASSES_KG, arm: str = "workpartner",
    backend: str = "sim", seed: int = 0, progress: bool = True, trials: int = 1, sim_perturb: int | None = None,
) -> list[JointFit]:  # fmt: skip
    """Measure, fit, and write current_vs_mass.{csv,png,md}; returns the fit of every joint."""
    if not (isinstance(trials, int) and 1 <= trials <= 100):
        raise ValueError(f"trials must be an integer in [1, 100], got {trials!r}")
    model = arm_by_name(arm)
    rate = DEFAULT_RATE_HZ[backend]
    hw = open_backend(backend, arm, rate, seed, sim_perturb=sim_perturb)
    try:
        samples = measure(hw, model, masses_kg, trials, seed, progress, 1.0 / rate)
    finally:
        hw.close()
    names = [j.name for j in model.description.joints]
    masses = np.array([s[0] for s in samples])
    currents = np.array([s[3] for s in samples])
    fits = [fit_joint(n, masses, currents[:, j]) for j, n in enumerate(names)]
    linear = [(m, c) for m, c in zip(masses, currents, strict=True) if m >= LINEAR_FROM_KG]
    calib = calibrate_current(model, model.home_q_rad, linear)
    rows = [(m, t, side, *map(float, c)) for m, t, side, c in samples]
    write_csv(out / "current_vs_mass.csv", ("mass_kg", "trial", "approach", *[f"current_{n}_a" for n in names]), rows)
    loads = np.unique(masses)
    summary = [(float(m), *[float(currents[masses == m, j].mean()) for j in range(len(names))]) for m in loads]
    write_markdown(
        out / "current_vs_mass.md",
        markdown_table(
            f"Mean active current vs payload on {arm} ({backend}), {trials} trial(s) from each side",
            ("mass [kg]", *[f"{n} [A]" for n in names]), summary,
            note="Thesis figure 4.14: 0.43 kg -> 0.4325 A but 0.65 kg -> 0.404 A (noise below ~1.03 kg), "
            "linear above 1.3 kg.",
        )
        + "\n" + fit_table(fits) + "\n" + calibration_table(names, calib),
    )  # fmt: skip
    _plot(out / "current_vs_mass.png", arm, masses, currents, [s[2] for s in samples], fits)
    return fits


def _plot(
    path: Path, arm: str, masses: np.ndarray, currents: np.ndarray, sides: list[str], fits: list[JointFit]
) -> None:
    fig, ax = new_figure(f"Active current vs payload, every trial ({arm})")
    up = np.array([s == "up" for s in sides])
    band = []
    for j, f in enumerate(fits):
        if not f.distinguishable_kg < 5.0:  # joints the payload does not load
            continue
        line = ax.plot(masses[up], currents[up, j], "^", alpha=0.5, label=f"{f.name} (up / down)")[0]
        ax.plot(masses[~up], currents[~up, j], "v", alpha=0.5, color=line.get_color())
        ms = np.array([0.0, float(masses.max())])
        ax.plot(ms, f.intercept_a + f.slope_a_per_kg * ms, ":", color=line.get_color())
        band.append(f.distinguishable_kg)
    if band:
        ax.axvspan(0.0, max(band), color="r", alpha=0.08, label="trials overlap (smallest distinguishable mass)")
    ax.set_xlabel("payload mass [kg]")
    ax.set_ylabel("mean active current at rest [A]")
    ax.legend()
    save_figure(fig, path)
