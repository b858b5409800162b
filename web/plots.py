"""The live plots: the last PLOT_WINDOW_S of the loop, sampled at PLOT_SAMPLE_HZ of loop time, and their widgets.

``PlotHistory.add`` keeps a sample of a new snapshot (force estimate, set-point offset, motor currents, the
force from currents); ``data`` returns the window as arrays relative to now. ``PlotsView`` is one browser's
Plots tab (a pause box and three uPlot charts); ``show`` puts the window in. Every plot update resends the
whole window to every client: the sampling rate is its cost.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import viser
import viser.uplot as uplot

from controller.types import Snapshot

#: The window the plots show, ending now [s].
PLOT_WINDOW_S = 10.0
#: Plot samples per second of loop time (each plot update resends the whole 10 s window to every client).
PLOT_SAMPLE_HZ = 25.0
#: The current-based force where there is none (no cross-check): NaN, a gap in the plot.
NO_FORCE_N = np.full(3, np.nan)


@dataclass(frozen=True)
class PlotSample:
    t_s: float
    force_n: np.ndarray
    offset_mm: np.ndarray
    current_a: np.ndarray
    force_current_n: np.ndarray


@dataclass(frozen=True)
class PlotData:
    """The window: t_s (n,) relative to now [s]; force_n (6, n): the estimate, then the one from currents
    (NaN without the cross-check); offset_mm (3, n) set-point minus anchor; current_a (nq, n)."""

    t_s: np.ndarray
    force_n: np.ndarray
    offset_mm: np.ndarray
    current_a: np.ndarray


class PlotHistory:
    """The samples of the plot window (one writer: the page's update thread)."""

    def __init__(self) -> None:
        self._samples: deque[PlotSample] = deque(maxlen=int(PLOT_WINDOW_S * PLOT_SAMPLE_HZ * 1.2) + 2)

    def __len__(self) -> int:
        return len(self._samples)

    def add(self, snap: Snapshot) -> None:
        """Keep a sample of ``snap`` unless the last one is younger than a sampling period (10 % slack)."""
        if self._samples and not snap.t_s - self._samples[-1].t_s >= 0.9 / PLOT_SAMPLE_HZ:
            return
        step = snap.step
        self._samples.append(
            PlotSample(
                snap.t_s,
                np.asarray(step.force_n, dtype=float),
                (np.asarray(step.setpoint_m) - np.asarray(step.anchor_m)) * 1000.0,
                np.asarray(snap.arm.current_a, dtype=float),
                NO_FORCE_N if step.force_current_n is None else np.asarray(step.force_current_n, dtype=float),
            )
        )

    def data(self, t_now_s: float) -> PlotData:
        hist = list(self._samples)
        force = np.array([h.force_n for h in hist]).T
        force_current = np.array([h.force_current_n for h in hist]).T
        return PlotData(
            t_s=np.array([h.t_s for h in hist]) - t_now_s,
            force_n=np.vstack([force, force_current]),
            offset_mm=np.array([h.offset_mm for h in hist]).T,
            current_a=np.array([h.current_a for h in hist]).T,
        )


#: Line colours: x, y, z, then the joints.
COLORS = ("#d62728", "#2ca02c", "#1f77b4", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2")
#: Tick steps the y axes may use: never finer than their labels' 3 decimals (uPlot's default shows 3, so
#: finer steps printed duplicates such as 0.001, 0.001, 0, 0).
Y_INCRS = tuple(m * 10.0**e for e in range(-3, 4) for m in (1.0, 2.0, 5.0))
#: The force's sign convention, said once (in the Plots tab).
FORCE_SIGN_NOTE = (
    "Force: the external force on the hand (a person or a contact pushing it), base axes (x forward, z up): a"
    " person pushing the hand along +x plots positive x; in **push** mode the contact's reaction to a +10 N"
    " target plots as -10 N. Time: seconds before now (0 = now)."
)


def y_scale(half_span: float) -> uplot.Scale:
    """A y scale that fits the data but spans at least +-``half_span`` (uPlot soft limits)."""
    limits = {"min": {"pad": 0.1, "soft": -half_span, "mode": 2}, "max": {"pad": 0.1, "soft": half_span, "mode": 2}}
    return uplot.Scale(auto=True, range=limits)


def axes(y_label: str) -> tuple[uplot.Axis, uplot.Axis]:
    """The time axis and a y axis, both labelled with their unit."""
    return (
        uplot.Axis(label="time [s] (0 = now)", labelSize=18, size=30),
        uplot.Axis(label=y_label, labelSize=18, size=48, incrs=Y_INCRS),
    )


class PlotsView:
    """One browser's plots (built in its Plots tab): force (sensor solid, currents dashed), set-point offset,
    motor current per joint, over a fixed window of relative time; ``pause`` stops the updates."""

    def __init__(self, gui: viser.GuiApi, nq: int) -> None:
        self.pause = gui.add_checkbox("Pause plots", False)
        gui.add_markdown(FORCE_SIGN_NOTE)
        # Relative time, a fixed 10 s window: with auto=True the x scale kept the range of the first data here.
        x = uplot.Scale(time=False, auto=False, range=(-PLOT_WINDOW_S, 0.0))
        empty = np.array([-PLOT_WINDOW_S, 0.0])
        legend = uplot.Legend(live=False)
        xyz = (
            uplot.Series(label="t [s]"),
            uplot.Series(label="x", stroke=COLORS[0], width=1.5),
            uplot.Series(label="y", stroke=COLORS[1], width=1.5),
            uplot.Series(label="z", stroke=COLORS[2], width=1.5),
        )
        # the sensor's estimate solid, the one from motor currents (cross-check) dashed beside it
        both = (
            *xyz,
            *(
                uplot.Series(label=f"{a} (currents)", stroke=c["stroke"], width=1.0, dash=(6.0, 4.0))
                for a, c in zip("xyz", xyz[1:], strict=True)
            ),
        )
        self.force = gui.add_uplot(
            (empty,) * 7, both, title="Force on the hand [N]: sensor, currents (dashed)", aspect=1.6,
            scales={"x": x, "y": y_scale(5.0)}, axes=axes("force [N]"), legend=legend,
        )  # fmt: skip
        self.offset = gui.add_uplot(
            (empty,) * 4, xyz, title="Set-point offset from the anchor [mm]", aspect=1.6,
            scales={"x": x, "y": y_scale(1.0)}, axes=axes("offset [mm]"), legend=legend,
        )  # fmt: skip
        cur = (
            uplot.Series(label="t [s]"),
            *(uplot.Series(label=f"j{j + 1}", stroke=COLORS[j % len(COLORS)], width=1.5) for j in range(nq)),
        )
        self.current = gui.add_uplot(
            (empty,) * (nq + 1), cur, title="Motor current per joint [A]", aspect=1.6,
            scales={"x": x, "y": y_scale(0.1)}, axes=axes("current [A]"), legend=legend,
        )  # fmt: skip

    def show(self, data: PlotData) -> None:
        """The window into the charts, unless paused."""
        if self.pause.value:
            return
        self.force.data = (data.t_s, *data.force_n)
        self.offset.data = (data.t_s, *data.offset_mm)
        self.current.data = (data.t_s, *data.current_a)
