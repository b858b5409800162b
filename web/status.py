"""Texts and keys the operator page derives from a snapshot: the status as text, the fault log, scene change key.

``status_markdown`` is the whole status as markdown (banner, state line, details); the page pins the state line
and the banners in its strip (``web.strip``, coloured) and shows ``details_markdown`` under it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from controller.types import Snapshot
from hardware.base import Fault
from web.collision_panel import collision_line
from web.fault_log import LoggedFault, wall_clock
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


def arm_not_ready(snap: Snapshot | None) -> str | None:
    """Why the arm cannot start a motion now (its faults with their reasons, the STOP latch, or that it is not
    enabled), None when it is enabled."""
    if snap is None:
        return "no state from the control loop yet"
    if snap.faults:
        faults = "; ".join(f"{f.code}: {f.message}" for f in snap.faults)
        return f"the arm is faulted ({faults}); reset faults, then enable"
    if snap.stopped:
        return "the arm is stopped (STOP was pressed); reset faults, then enable"
    return None if snap.enabled else "the arm is not enabled; enable it first"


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


def mode_text(snap: Snapshot) -> str:
    """The mode in force, with its axis for adapt and push; ``replay (phase)`` while a taught path replays."""
    m = snap.step.mode
    if snap.step.replay is not None:  # the state's mode "replay" (controller.replay)
        return f"replay ({snap.step.replay.phase})"
    return m.mode + (f" ({m.axis})" if m.mode in ("adapt", "push") else "")


def details_markdown(snap: Snapshot, backend: str) -> str:
    """What the status shows beyond the strip: backend, loop rate, p99 period, overruns, budget, force, payload,
    the stability guard and the nearest fixture, the contact detector, and the step's notes."""
    loop = snap.loop
    f = float(np.linalg.norm(snap.step.force_n))
    force = f"{f:.1f} N" if snap.step.force_detectable else f"< detectable ({f:.1f} N)"
    fc = snap.step.force_current_n
    if fc is not None:
        force += f" (currents {float(np.linalg.norm(fc)):.1f} N)"
    force += f" · payload {snap.step.payload_kg:.2f} kg"
    return (
        f"backend `{backend}` · loop {loop.achieved_rate_hz:.0f}/{loop.rate_hz:.0f} Hz · p99 period "
        f"{loop.period_p99_ms:.2f} ms · overruns {loop.overruns} · budget {loop.budget_used:.0%} (compute p99 "
        f"{loop.compute_p99_ms:.2f} ms)  \n|F| {force}  \n{stability_line(snap)}  \n{collision_line(snap)}"
        + (f"  \n_{'; '.join(snap.step.notes)}_" if snap.step.notes else "")
    )


def status_markdown(snap: Snapshot, backend: str, owner: str | None) -> str:
    """The whole status as markdown, under a banner for process faults and the drift alarm: the arm's state, mode,
    control owner, then ``details_markdown``."""
    return (
        banner_markdown(snap)
        + f"**{arm_state_word(snap)}** · mode **{mode_text(snap)}** · control: {owner or 'free'}  \n"
        + details_markdown(snap, backend)
    )


def fault_markdown(faults: Sequence[Fault | LoggedFault]) -> str:
    """Faults, newest first. Logged ones (``web.fault_log``) as a list, one per line, with the times they were raised
    and cleared on the console's clock, then code, source, loop time and reason (a table is too wide for the
    panel); plain ones as a table of loop time [s], source, code, reason."""
    if not faults:
        return "No faults."
    if all(isinstance(f, LoggedFault) for f in faults):
        return "\n".join(_logged_line(f) for f in reversed(faults) if isinstance(f, LoggedFault))
    rows = [
        f"| {f.t_s:.3f} | {f.source} | `{f.code}` | {f.message} |" for f in reversed(faults) if isinstance(f, Fault)
    ]
    return "| t [s] | source | code | reason |\n|---|---|---|---|\n" + "\n".join(rows)


def _logged_line(e: LoggedFault) -> str:
    f = e.fault
    when = (
        f"since {wall_clock(e.raised_wall_s)}"
        if e.cleared_wall_s is None
        else (f"{wall_clock(e.raised_wall_s)} to {wall_clock(e.cleared_wall_s)}")
    )
    return f"- {when}: **{f.code}** ({f.source}, loop {f.t_s:.3f} s): {f.message}"
