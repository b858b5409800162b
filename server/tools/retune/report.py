"""``wpconsole retune``'s outputs: the self-check, the prediction with the new gains, ``retune.csv``, the PNG
overlay and the markdown (peak speed and acceleration, which limits would have acted or tripped).

``run_retune`` loads and checks everything before it writes anything: a bad recording raises
``server.tools.retune.replay.RetuneError`` and leaves ``out`` untouched.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.config import ControllerConfig
from server.tools.report import markdown_table, save_figure, write_csv, write_markdown
from server.tools.retune.replay import Recording, Replay, load_recording, refused_recorded, replay, rms_m

#: The self-check (recorded gains) must reproduce the recorded set-point within this RMS [m].
SELF_CHECK_BOUND_M = 0.5e-3
CSV_HEADER = (
    "t_s", "recorded_x_m", "recorded_y_m", "recorded_z_m", "predicted_x_m", "predicted_y_m", "predicted_z_m",
)  # fmt: skip


@dataclass(frozen=True)
class Motion:
    """Peak set-point speed [m/s], acceleration [m/s^2] and offset from the anchor per axis [m] of a replay."""

    peak_speed_m_s: float
    peak_accel_m_s2: float
    peak_offset_m: float


@dataclass(frozen=True)
class RetuneResult:
    """self_check_rms_m / max_m: recorded gains vs the recorded set-point [m]; recorded / predicted: motions."""

    self_check_rms_m: float
    self_check_max_m: float
    recorded: Motion
    predicted: Motion
    prediction: Replay
    ticks: int

    @property
    def self_check_passed(self) -> bool:
        return self.self_check_rms_m <= SELF_CHECK_BOUND_M


def motion(rec: Recording, rp: Replay) -> Motion:
    """Finite differences of the replayed set-point over consecutive active ticks (re-anchoring jumps left out)."""
    sp, dt = rp.setpoint_m, rec.dt_s
    ok = rec.active.copy()
    ok[1:] &= rec.active[:-1] & ~rp.reanchored[1:]
    ok[0] = False
    v = np.zeros_like(sp)
    v[1:] = np.diff(sp, axis=0) / dt
    speed = np.linalg.norm(v, axis=1)
    both = ok.copy()
    both[1:] &= ok[:-1]
    both[0] = False
    a = np.zeros(len(sp))
    a[1:] = np.linalg.norm(np.diff(v, axis=0), axis=1) / dt
    anchor = rec.anchor_m if rec.anchor_m is not None else rec.ee_position_m
    offset = np.abs(sp - anchor)[rec.active]
    return Motion(float(speed[ok].max(initial=0.0)), float(a[both].max(initial=0.0)), float(offset.max(initial=0.0)))


def run_retune(
    path: Path,
    out: Path,
    changes: dict[str, tuple[float, float, float]],
    arm: str | None = None,
    config: ControllerConfig | None = None,
) -> RetuneResult:
    """Self-check with the recorded gains, then predict with ``changes`` (none: the recorded gains); writes
    ``out/retune.csv``, ``retune.png``, ``retune.md``. RetuneError (nothing written) for a bad recording.
    ``config``: the controller's configuration the recording was made with (default: ``ControllerConfig()``)."""
    cfg = config or ControllerConfig()
    rec = load_recording(path, arm)
    check = replay(rec, config=cfg)
    pred = replay(rec, changes, cfg) if changes else check
    err = np.linalg.norm(check.setpoint_m - rec.setpoint_m, axis=1)[rec.active]
    result = RetuneResult(
        rms_m(check.setpoint_m, rec.setpoint_m, rec.active), float(err.max(initial=0.0)),
        motion(rec, check), motion(rec, pred), pred, len(rec.t_s),
    )  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    series = zip(rec.t_s, rec.setpoint_m, pred.setpoint_m, strict=True)
    rows = [(float(t), *map(float, r), *map(float, p)) for t, r, p in series]
    write_csv(out / "retune.csv", CSV_HEADER, rows)
    _plot(out / "retune.png", rec, pred, changes)
    write_markdown(out / "retune.md", _markdown(path, rec, result, changes, cfg))
    return result


def _plot(path: Path, rec: Recording, pred: Replay, changes: dict[str, tuple[float, float, float]]) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8.0, 7.0), dpi=100, sharex=True)
    t = rec.t_s - rec.t_s[0]
    label = "predicted (" + ", ".join(f"{k} {list(v)}" for k, v in changes.items()) + ")" if changes else "replayed"
    for i, name in enumerate("xyz"):
        ax = axes[i]
        ax.plot(t, rec.setpoint_m[:, i] * 1e3, label="recorded set-point", lw=1.5)
        ax.plot(t, pred.setpoint_m[:, i] * 1e3, "--", label=label, lw=1.2)
        ax.set_ylabel(f"{name} [mm]")
        ax.grid(True, alpha=0.3)
    axes[0].set_title("Re-tuning on a recording: set-point, base axes")
    axes[0].legend(loc="best", fontsize=8)
    axes[2].set_xlabel("time since the recording's first tick [s]")
    save_figure(fig, path)


def _markdown(
    path: Path, rec: Recording, r: RetuneResult, changes: dict[str, tuple[float, float, float]], cfg: ControllerConfig
) -> str:
    rp, q, m = r.prediction, r.recorded, r.predicted
    force = np.linalg.norm(rec.force_n[rec.active], axis=1).max(initial=0.0)
    verdict = "passed" if r.self_check_passed else "FAILED: the prediction below is not trustworthy"
    note = (
        f"Recording `{path}`: {r.ticks} ticks at dt = {rec.dt_s * 1e3:g} ms, arm {rec.arm.name}, "
        f"{rec.lost_ticks} ticks lost by the recorder (stepped with the force interpolated). New gains: "
        + (", ".join(f"`{k}` = {list(v)}" for k, v in changes.items()) if changes else "none (the recorded ones)")
        + f".\n\nSelf-check (recorded gains and refusals through the controller's law): set-point RMS error "
        f"{r.self_check_rms_m * 1e3:.4f} mm, max {r.self_check_max_m * 1e3:.4f} mm (bound "
        f"{SELF_CHECK_BOUND_M * 1e3:g} mm RMS): {verdict}.\n\nLimits from `ControllerConfig` "
        f"(controller/config.py; force deadband `deadband_n` = {cfg.deadband_n:g} N). "
        "Not predicted: IK and joint-speed refusals (they depend on the joint path the new gains would take). "
        "The controller has no set-point acceleration bound: the peak is reported only."
    )
    header = ("quantity", "bound", "recorded gains", "new gains", "with the new gains")
    speed_bound = cfg.max_speed_m_s
    rows = [
        ("peak set-point speed [m/s]", f"max_speed_m_s = {speed_bound:g}", q.peak_speed_m_s, m.peak_speed_m_s,
         f"saturated in {rp.speed_limited} ticks" if rp.speed_limited else "within"),
        ("peak set-point acceleration [m/s^2]", "none", q.peak_accel_m_s2, m.peak_accel_m_s2, "-"),
        ("peak offset from the anchor, per axis [m]", f"max_offset_m = {cfg.max_offset_m:g}", q.peak_offset_m,
         m.peak_offset_m, f"saturated in {rp.offset_limited} ticks" if rp.offset_limited else "within"),
        ("refused set-points: workspace (reach - workspace_margin_m, min_radius_m [m]); recorded: also IK",
         f"{rec.arm.max_reach_m - cfg.workspace_margin_m:.3f}, {cfg.min_radius_m:g}", refused_recorded(rec),
         rp.workspace_refused,
         f"TRIPPED: {rp.workspace_refused} set-points refused" if rp.workspace_refused else "within"),
        ("peak recorded force [N] (the same input)", f"force_limit_n = {cfg.force_limit_n:g}", float(force),
         float(force), "TRIPPED (force_limit fault)" if force > cfg.force_limit_n else "within"),
    ]  # fmt: skip
    return markdown_table("Re-tuning on a recording", header, rows, note=note)
