"""``wpconsole calibrate identify``: excite, record, fit, validate on held-out data, write the calibration.

Writes into ``--out``: ``excitation.mcap`` (the data), ``calibration.toml`` (``hardware.calibration``),
``identification.csv`` (one row per joint: values, standard errors, on a simulated backend the true values),
``identification.md`` and ``identification.png`` (held-out currents against the model, residuals).
Held out: every ``HOLDOUT_EVERY``-th block of ``HOLDOUT_BLOCK`` samples of each joint (never fitted).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.identification import JointFit, Regressors, Samples, fit_joint, fit_mass_moments, predict_current
from controller.kinematics import ArmModel
from hardware.backends import DEFAULT_RATE_HZ, description_by_name, open_backend, sim_world
from hardware.calibration import Calibration, JointCalibration, LinkCalibration, dump_calibration
from hardware.description import ArmDescription
from server.tools.calibrate.excite import DEFAULT_PAYLOAD_KG, read_samples, run_excitation, set_sim_payload
from server.tools.report import markdown_table, new_figure, save_figure, write_csv, write_markdown

#: Control rate of the excitation on the simulator [Hz] (the physics keeps its 0.5 ms steps; half the ticks).
SIM_RATE_HZ = 500.0
HOLDOUT_BLOCK = 100
HOLDOUT_EVERY = 5


@dataclass(frozen=True)
class Identification:
    """What one run found: the fits per joint, the calibration, the held-out rms per joint [A]."""

    fits: tuple[JointFit, ...]
    calibration: Calibration
    holdout_rms_a: tuple[float, ...]
    true: ArmDescription | None


def split(samples: Samples) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks (fit, held-out) over the samples (module doc)."""
    held = np.zeros(len(samples.joint), dtype=bool)
    for j in np.unique(samples.joint):
        idx = np.flatnonzero(samples.joint == j)
        held[idx[(np.arange(len(idx)) // HOLDOUT_BLOCK) % HOLDOUT_EVERY == HOLDOUT_EVERY - 1]] = True
    return ~held, held


def _subset(s: Samples, mask: np.ndarray) -> Samples:
    return Samples(
        s.q_rad[mask], s.v_rad_s[mask], s.a_rad_s2[mask], s.current_a[mask], s.joint[mask], s.payload_kg[mask]
    )


def identify(samples: Samples, desc: ArmDescription) -> tuple[list[JointFit], np.ndarray, Calibration]:
    """Per-joint fits, the mass moments and the calibration they make."""
    reg = Regressors(desc)
    fits = [fit_joint(reg, samples, j) for j in range(desc.nq)]
    pi = fit_mass_moments(reg, samples, fits)
    link_inertia = np.diag(ArmModel.from_description(desc).mass_matrix(np.array(desc.home_q_rad))) - np.array(
        [j.reflected_inertia_kg_m2 for j in desc.joints]
    )
    links = []
    for i, j in enumerate(desc.joints):
        m = float(pi[4 * i])
        com = tuple(float(c) / m for c in pi[4 * i + 1 : 4 * i + 4]) if m > 1e-3 else j.link.com_m
        links.append(LinkCalibration(mass_kg=max(m, 1e-3), com_m=com))  # type: ignore[arg-type]
    joints = tuple(
        JointCalibration(
            name=f.name, coulomb_nm=max(f.coulomb_nm, 0.0), viscous_nm_s_per_rad=max(f.viscous_nm_s_per_rad, 0.0),
            torque_per_amp_nm=f.torque_per_amp_nm, current_offset_a=f.current_offset_a, k_identified=f.k_identified,
            rotor_inertia_kg_m2=_rotor(desc, j, f, link_inertia),
        )
        for j, f in enumerate(fits)
    )  # fmt: skip
    return fits, pi, Calibration(arm=desc.name, joints=joints, links=tuple(links))


def _rotor(desc: ArmDescription, j: int, f: JointFit, link_inertia: np.ndarray) -> float:
    """Rotor inertia [kg m^2] from the identified joint inertia less the links' (at home, the description's)."""
    spec = desc.joints[j]
    rotor = (f.inertia_kg_m2 - float(link_inertia[j])) / spec.gear_ratio**2
    return rotor if rotor > 0.0 else spec.rotor_inertia_kg_m2


def run_identify(
    out: Path, *, arm: str = "workpartner", backend: str = "sim", sim_perturb: int | None = None, seed: int = 0,
    payload_kg: float = DEFAULT_PAYLOAD_KG, progress: bool = True, can_interface: str | None = None,
    can_channel: str | None = None,
) -> Identification:  # fmt: skip
    """Run the whole identification (module doc) and write its files."""
    desc = description_by_name(arm)
    rate = SIM_RATE_HZ if backend == "sim" else DEFAULT_RATE_HZ[backend]
    kwargs = {"can_interface": can_interface, "can_channel": can_channel} if backend == "can" else {}
    hw = open_backend(backend, arm, rate, seed, sim_perturb=sim_perturb, **kwargs)  # type: ignore[arg-type]
    try:
        world = sim_world(hw)
        true = None if world is None else world.true_description
        path = run_excitation(hw, desc, out / "excitation.mcap", period_s=1.0 / rate, payload_kg=payload_kg,
                              set_payload=set_sim_payload(hw), progress=progress)  # fmt: skip
        hw.disable()
    finally:
        hw.close()
    samples = read_samples(path, desc.nq)
    fit_mask, held = split(samples)
    fits, pi, cal = identify(_subset(samples, fit_mask), desc)
    reg = Regressors(desc)
    h = _subset(samples, held)
    predicted = np.array([predict_current(reg, fits[j], pi, q, float(v[j]), float(a[j]), float(m), j)
                          for q, v, a, m, j in zip(h.q_rad, h.v_rad_s, h.a_rad_s2, h.payload_kg, h.joint,
                                                   strict=True)])  # fmt: skip
    measured = h.current_a[np.arange(len(h.joint)), h.joint]
    rms = tuple(float(np.sqrt(np.mean((measured - predicted)[h.joint == j] ** 2))) for j in range(desc.nq))
    result = Identification(tuple(fits), cal, rms, true)
    header = f"wpconsole calibrate identify: {arm} on {backend}" + (f", sim_perturb {sim_perturb}" if sim_perturb
                                                                     is not None else "")  # fmt: skip
    (out / "calibration.toml").write_text(dump_calibration(cal, header))
    _write_reports(out, result, h, measured, predicted)
    return result


def _write_reports(out: Path, r: Identification, h: Samples, measured: np.ndarray, predicted: np.ndarray) -> None:
    true = r.true.joints if r.true is not None else None
    header = [
        "joint", "coulomb_nm", "coulomb_se", "viscous_nm_s_per_rad", "viscous_se", "torque_per_amp_nm",
        "torque_per_amp_se", "current_offset_a", "current_offset_se", "k_identified", "holdout_rms_a",
    ]  # fmt: skip
    if true is not None:
        header += ["true_coulomb_nm", "true_viscous_nm_s_per_rad", "true_torque_per_amp_nm"]
    rows = []
    for i, f in enumerate(r.fits):
        row: list[object] = [f.name, f.coulomb_nm, f.coulomb_se, f.viscous_nm_s_per_rad, f.viscous_se,
                             f.torque_per_amp_nm, f.torque_per_amp_se, f.current_offset_a, f.current_offset_se,
                             f.k_identified, r.holdout_rms_a[i]]  # fmt: skip
        if true is not None:
            t = true[i]
            row += [t.coulomb_friction_nm, t.viscous_friction_nm_s_per_rad, t.torque_per_amp_nm]
        rows.append(row)
    write_csv(out / "identification.csv", header, rows)
    notes = [
        f"- {f.name}: k not identifiable (the known payload does not load this joint): the description's "
        f"{f.torque_per_amp_nm:.4g} N m/A is kept, Coulomb and viscous are converted with it."
        for f in r.fits if not f.k_identified
    ]  # fmt: skip
    notes += [
        f"- {f.name}: the current offset cannot be told from a constant gravity torque over the sweep: taken as 0."
        for f in r.fits if not f.offset_identified
    ]  # fmt: skip
    notes.append("- Breakaway friction is not excited by sliding: the calibration keeps the description's ratio.")
    notes.append("- Mass moments: the smallest change from the description that fits (unexcited directions kept).")
    table = markdown_table(
        "Identified joint model (least squares per joint, standard errors)", header[:11],
        [[_fmt(v) for v in row[:11]] for row in rows],
        note=f"{len(h.joint)} held-out samples (never fitted) validate the calibrated model: holdout_rms_a.",
    )  # fmt: skip
    if true is not None:
        table += "\n" + markdown_table(
            "Against the simulated arm's true values (ratio identified / true)", ("joint", "Coulomb", "viscous", "k"),
            [(f.name, f.coulomb_nm / t.coulomb_friction_nm, f.viscous_nm_s_per_rad / t.viscous_friction_nm_s_per_rad,
              f.torque_per_amp_nm / t.torque_per_amp_nm) for f, t in zip(r.fits, true, strict=True)],
        )  # fmt: skip
    write_markdown(out / "identification.md", table + "\n## What the data cannot tell\n\n" + "\n".join(notes) + "\n")
    fig, ax = new_figure("Held-out currents: measured against the calibrated model")
    for j, f in enumerate(r.fits):
        sel = h.joint == j
        ax.plot(measured[sel], predicted[sel], ".", ms=2, label=f"{f.name} (rms {r.holdout_rms_a[j]:.3f} A)")
    lim = [float(min(measured.min(), predicted.min())), float(max(measured.max(), predicted.max()))]
    ax.plot(lim, lim, "k:", lw=1)
    ax.set_xlabel("measured current [A]")
    ax.set_ylabel("model current [A]")
    ax.legend(markerscale=4)
    save_figure(fig, out / "identification.png")


def _fmt(v: object) -> object:
    return v if not isinstance(v, float) else (float(f"{v:.4g}") if np.isfinite(v) else "n/a")
