"""The status strip: the few facts that must be in view at every scroll position, as one HTML element.

The strip (pinned under STOP by ``web.layout``) shows the arm's state word in its colour (FAULT red, STOPPED
amber, ENABLED green), the mode, who is in control and the loop's budget; the active faults with their reason
and wall-clock time; the banners (a lost control process, the force estimates disagreeing); the running
recordings (REC, elapsed time, size); the push-mode warning; and how old what it shows is.

Never stale without saying so, on both sides of the wire:
- the console side: ``loop_silent_s``, the time since the page last saw a new tick, is a warning from 0.5 s;
- the browser side: the strip is resent every status pass with a new stamp, so the browser re-creates its
  elements; a CSS counter in it counts the seconds since it arrived, and an overlay saying the page is not
  updating becomes visible ``STALE_AFTER_S`` after it arrived unless a newer strip replaced it first. That
  runs in the browser alone, so it also shows when nothing reaches the page any more.
Every text is HTML-escaped (fault messages, names typed by operators).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from html import escape

from controller.types import Snapshot
from web.fault_log import LoggedFault, wall_clock
from web.layout import STALE_AFTER_S, STATE_COLORS, STRIP_ID
from web.port import RecordingRun
from web.status import BANNERS, DRIFT_BANNER, arm_state_word, mode_text

#: The console warns when the loop's newest tick is older than this, as the page saw it [s].
LOOP_SILENT_S = 0.5


@dataclass(frozen=True)
class StripFacts:
    """What the strip shows beyond the snapshot: the lock's owner (None: free), the active faults (the page's
    ``FaultLog``), the running recordings, the push warning (None: none), the seconds since the page saw a new
    tick, the console's wall clock now [s since the epoch] and a sequence number (a new strip every pass)."""

    owner: str | None
    faults: tuple[LoggedFault, ...]
    recordings: tuple[RecordingRun, ...]
    push_warning: str | None
    loop_silent_s: float
    now_wall_s: float
    seq: int


def size_text(n_bytes: int) -> str:
    """A file size for people: 512 B, 34.5 kB, 12.3 MB."""
    if n_bytes < 1000:
        return f"{n_bytes} B"
    if n_bytes < 1_000_000:
        return f"{n_bytes / 1e3:.1f} kB"
    return f"{n_bytes / 1e6:.1f} MB"


def elapsed_text(seconds: float) -> str:
    """``m:ss`` (``h:mm:ss`` from an hour)."""
    s = max(0, int(seconds))
    h, rem = divmod(s, 3600)
    return f"{h}:{rem // 60:02d}:{rem % 60:02d}" if h else f"{rem // 60}:{rem % 60:02d}"


def budget_html(budget_used: float) -> str:
    """The loop's budget (share of the period its p99 tick takes), amber from 50 %, red from 90 %."""
    pct = 100.0 * budget_used if math.isfinite(budget_used) else 0.0
    color = "#c92a2a" if pct >= 90 else "#e67700" if pct >= 50 else "inherit"
    return f'<span style="white-space:nowrap">loop budget <b style="color:{color}">{pct:.0f} %</b></span>'


def _banners(snap: Snapshot) -> list[str]:
    codes = {f.code for f in snap.faults}
    lines = [f'<div class="wp-alarm">⚠ {escape(text)}</div>' for code, text in BANNERS.items() if code in codes]
    if snap.step.force_drift:
        lines.append(f'<div class="wp-warn">⚠ {escape(DRIFT_BANNER)} Use <b>Re-bias the wrist sensor</b> below.</div>')
    return lines


def _faults(faults: tuple[LoggedFault, ...]) -> list[str]:
    lines = [
        f'<div class="wp-fault">⚠ {escape(e.fault.code)}: {escape(e.fault.message)}'
        f' <span class="wp-dim">({escape(e.fault.source)}, {wall_clock(e.raised_wall_s)})</span></div>'
        for e in faults
    ]
    if lines:
        lines.append('<div class="wp-dim">The arm is stopped. <b>Reset faults</b> once the cause is gone.</div>')
    return lines


def _recordings(runs: tuple[RecordingRun, ...], now_wall_s: float) -> list[str]:
    return [
        f'<div><span class="wp-rec">● REC</span> {escape(r.name)} <code>{escape(r.id)}</code>'
        f" {elapsed_text(now_wall_s - r.started_s)} · {size_text(r.size_bytes)}</div>"
        for r in runs
    ]


def strip_html(snap: Snapshot, facts: StripFacts) -> str:
    """The strip for ``snap`` (the same for every browser)."""
    word = arm_state_word(snap)
    owner = f"<b>{escape(facts.owner)}</b>" if facts.owner else "free"
    head = (
        f'<div class="wp-line"><span class="wp-state" style="background:{STATE_COLORS[word]}">{word}</span>'
        f" · mode <b>{escape(mode_text(snap))}</b> · control: {owner} · {budget_html(snap.loop.budget_used)}</div>"
    )
    lines = [*_banners(snap), head, *_faults(facts.faults), *_recordings(facts.recordings, facts.now_wall_s)]
    if facts.push_warning:
        lines.append(f'<div class="wp-warn">⚠ {escape(facts.push_warning)}</div>')
    if facts.loop_silent_s >= LOOP_SILENT_S:
        lines.append(f'<div class="wp-alarm">No new tick from the control loop for {facts.loop_silent_s:.1f} s.</div>')
    lines.append(
        f'<div class="wp-dim">as of {wall_clock(facts.now_wall_s)} (tick {snap.tick}) · shown for'
        ' <span class="wp-age"></span></div>'
    )
    stale = (
        f'<div class="wp-stale">NOT UPDATING: no update has reached this page for <span class="wp-age"></span>'
        f" (more than {STALE_AFTER_S:g} s); what it shows is out of date. The console reconnects a page it cannot"
        " reach within a second.</div>"
    )
    return f'<div id="{STRIP_ID}" data-seq="{facts.seq}" data-state="{word}">{"".join(lines)}{stale}</div>'
