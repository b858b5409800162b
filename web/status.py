"""Texts and keys the operator page derives from a snapshot: status strip, fault log, scene change key."""

from __future__ import annotations

import numpy as np

from controller.types import Snapshot
from hardware.base import Fault
from web.fixtures_panel import stability_line


def scene_key(snap: Snapshot, drag_m: np.ndarray | None) -> bytes:
    """What the scene shows, quantised (q 1e-5 rad, positions 0.1 mm, force 0.2 N): equal keys, same picture."""
    step = snap.step
    parts = [
        np.round(np.asarray(snap.arm.q_rad) * 1e5),
        np.round(np.concatenate([step.setpoint_m, step.anchor_m]) * 1e4),
        np.round(np.asarray(step.force_n) * 5.0),
        np.zeros(3) if drag_m is None else np.round(drag_m * 1e4) + 1e9,
    ]
    return np.concatenate(parts).astype(np.int64).tobytes()


def arm_state_word(snap: Snapshot) -> str:
    """FAULT, STOPPED, ENABLED or disabled: what the status strip shows first."""
    if snap.faults:
        return "FAULT"
    if snap.stopped:
        return "STOPPED"
    return "ENABLED" if snap.enabled else "disabled"


#: Faults that concern the console's processes, shown as a banner above the status strip.
BANNERS: dict[str, str] = {
    "control_lost": "The control process is not running: the arm is stopped. A new one is being started; "
    "it comes up disabled.",
    "control_restarted": "The control process was restarted: the arm is disabled. Reset, then enable.",
    "console_lost": "The console was lost and replaced: the arm was stopped. Reset, then enable.",
}


#: The drift alarm's banner: the two force estimates disagree (an alarm, not a stop: module doc of
#: ``controller.crosscheck``).
DRIFT_BANNER = (
    "Force estimates disagree: the wrist sensor and the motor currents differ by more than the set force for the"
    " set time. Check the sensor (re-bias) and the payload."
)


def banner_markdown(snap: Snapshot) -> str:
    """The banner lines for the process faults and the force drift alarm in ``snap`` (empty when there are none)."""
    codes = {f.code for f in snap.faults}
    lines = [text for code, text in BANNERS.items() if code in codes]
    if snap.step.force_drift:
        lines.append(DRIFT_BANNER)
    return "".join(f"> **⚠ {text}**\n\n" for text in lines)


def status_markdown(snap: Snapshot, backend: str, owner: str | None) -> str:
    """The status strip (under a banner for process faults): backend, loop rate and p99 period, the share of the
    period the loop uses (``budget_used``), arm state, mode, control owner, force."""
    loop = snap.loop
    m = snap.step.mode
    f = float(np.linalg.norm(snap.step.force_n))
    mode = m.mode + (f" ({m.axis})" if m.mode in ("adapt", "push") else "")
    if snap.step.replay is not None:  # the state's mode "replay" (controller.replay)
        mode = f"replay ({snap.step.replay.phase})"
    force = f"{f:.1f} N" if snap.step.force_detectable else f"< detectable ({f:.1f} N)"
    fc = snap.step.force_current_n
    if fc is not None:
        force += f" (currents {float(np.linalg.norm(fc)):.1f} N)"
    force += f" · payload {snap.step.payload_kg:.2f} kg"
    return banner_markdown(snap) + (
        f"**{arm_state_word(snap)}** · mode **{mode}** · backend `{backend}`  \n"
        f"loop {loop.achieved_rate_hz:.0f}/{loop.rate_hz:.0f} Hz · p99 period {loop.period_p99_ms:.2f} ms · "
        f"overruns {loop.overruns} · budget {loop.budget_used:.0%} (compute p99 {loop.compute_p99_ms:.2f} ms)  \n"
        f"|F| {force} · control: {owner or 'free'}  \n{stability_line(snap)}"
        + (f"  \n_{'; '.join(snap.step.notes)}_" if snap.step.notes else "")
    )


def fault_markdown(faults: list[Fault]) -> str:
    """The fault log, newest first: time [s], source, code, reason."""
    if not faults:
        return "No faults."
    rows = [f"| {f.t_s:.3f} | {f.source} | `{f.code}` | {f.message} |" for f in reversed(faults)]
    return "| t [s] | source | code | reason |\n|---|---|---|---|\n" + "\n".join(rows)
