"""The thesis' four demonstration cases (section 4.2) on the simulated arm, reported in numbers.

Each demo returns a ``DemoResult``: named measurements with the check each must pass, so the CLI,
the tests and the CAN path (can-sim) judge a run the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.modes import PRESETS
from hardware.calibration import Calibration
from hardware.world import ExternalForce, Payload, Wall
from server.tools.experiments.rig import Rig

DEMOS = ("follow", "hold", "adapt", "push")
#: The thesis' payload (section 4.3, figure 4.11) [kg].
THESIS_PAYLOAD_KG = 3.11
#: Push with the force from motor currents: the contact force is known only to within the joints' static
#: friction (at rest against the wall each joint holds up to its Coulomb level c unseen; mapped to the hand
#: along x that is up to 11 N at the demo's pose), so the force band is +-4 N instead of +-1 N (and the time
#: and overshoot bounds widen with it). Measured over seeds 0-5 with a 4 s trace: the force wanders back out
#: of +-3 N as late as 3.65 s, but stays within +-3.8 N from 1.5 s on; overshoot 17-20 %.
CURRENT_PUSH_TOLERANCE = 4.0
#: Length of the push trace [s]. A settling time counts only if the force then stays in its band for the
#: last PUSH_HOLD_S of the trace: the settling bound is at most PUSH_TRACE_S - PUSH_HOLD_S, however wide
#: the tolerance (with force from currents: 3 s; measured <= 1.5 s over seeds 0-5 on the simulated arm).
PUSH_TRACE_S = 4.0
PUSH_HOLD_S = 1.0


@dataclass(frozen=True)
class Check:
    """One measurement [unit] and its bound: passed = value <= limit (or >= when ``at_least``)."""

    name: str
    value: float
    limit: float
    unit: str
    at_least: bool = False

    @property
    def passed(self) -> bool:
        return self.value >= self.limit if self.at_least else self.value <= self.limit

    def line(self) -> str:
        op = ">=" if self.at_least else "<="
        mark = "ok  " if self.passed else "FAIL"
        return f"  [{mark}] {self.name:<44} {self.value:12.5g} {self.unit:<5} ({op} {self.limit:g})"


@dataclass(frozen=True)
class DemoResult:
    demo: str
    arm: str
    backend: str
    force_source: str
    checks: tuple[Check, ...]
    summary: str

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    def report(self) -> str:
        head = f"demo {self.demo} on {self.arm} ({self.backend}, force from {self.force_source}): {self.summary}"
        return "\n".join([head, *(c.line() for c in self.checks)])


def _gravity_axis(rig: Rig) -> tuple[int, float]:
    g = np.array(rig.model.description.gravity_m_s2)
    i = int(np.argmax(np.abs(g)))
    return i, float(g[i])


def demo_follow(rig: Rig, tolerance: float = 1.0) -> DemoResult:
    """Follow: a 10 N push along x for 1 s moves the hand; 0.5 s after release it stays put."""
    rig.enable()
    rig.mode("follow")
    rig.run(0.3, "settle")
    p0 = rig.last.step.ee_position_m.copy()
    rig.set_world(ExternalForce((10.0, 0.0, 0.0), start_s=rig.sim_time_s, duration_s=1.0))
    rig.run(1.0, "push 10 N")
    p_release = rig.last.step.ee_position_m.copy()
    rig.run(0.5, "released")
    p_after = rig.last.step.ee_position_m.copy()
    moved = float(p_release[0] - p0[0])
    drift = float(np.linalg.norm(p_after - p_release))
    return DemoResult(
        "follow", rig.model.description.name, "", "", (
            Check("hand moved along x during the 1 s push", moved, 0.05 / tolerance, "m", at_least=True),
            Check("drift 0.5 s after release", drift, 0.005 * tolerance, "m"),
        ), f"moved {moved * 1000:.1f} mm, then drifted {drift * 1000:.2f} mm",
    )  # fmt: skip


def demo_hold(rig: Rig, stiffness_n_per_m: float = 40000.0, tolerance: float = 1.0) -> DemoResult:
    """Hold: the thesis' 3.11 kg payload at K = 40000 N/m sags by F/K (within 10 % or 0.1 mm)."""
    rig.enable()
    rig.mode("hold", gains=PRESETS["hold"].with_changes(stiffness_n_per_m=(stiffness_n_per_m,) * 3))
    rig.run(0.5, "settle")
    axis, g = _gravity_axis(rig)
    z0 = float(rig.last.step.ee_position_m[axis])
    rig.set_world(Payload(THESIS_PAYLOAD_KG))
    trace = rig.run(2.0, "payload")
    # the mean over the last 0.2 s: the force from currents leaves the held hand dithering by its noise
    tail = trace.ee_position_m[-max(1, round(0.2 * rig.rate_hz)) :, axis]
    sag = float(z0 - float(np.mean(tail))) * math.copysign(1.0, -g)
    expected = THESIS_PAYLOAD_KG * abs(g) / stiffness_n_per_m
    err = abs(sag - expected)
    limit = max(0.10 * expected, 1e-4) * tolerance
    return DemoResult(
        "hold", rig.model.description.name, "", "",
        (Check("sag error |sag - F/K|", err, limit, "m"),),
        f"sag {sag * 1000:.3f} mm, F/K = {expected * 1000:.3f} mm at K = {stiffness_n_per_m:g} N/m",
    )  # fmt: skip


def demo_adapt(rig: Rig, tolerance: float = 1.0) -> DemoResult:
    """Adapt along x: a 10 N push at 45 degrees in x-y moves the hand >= 10x more along x than y."""
    rig.enable()
    rig.mode("adapt", axis="x")
    rig.run(0.3, "settle")
    p0 = rig.last.step.ee_position_m.copy()
    f = 10.0 / math.sqrt(2.0)
    rig.set_world(ExternalForce((f, f, 0.0), start_s=rig.sim_time_s, duration_s=1.0))
    rig.run(1.0, "push 45 deg")
    d = rig.last.step.ee_position_m - p0
    ratio = abs(float(d[0])) / max(abs(float(d[1])), 1e-9)
    return DemoResult(
        "adapt", rig.model.description.name, "", "",
        (Check("motion along x / motion along y", ratio, 10.0 / tolerance, "", at_least=True),),
        f"moved {d[0] * 1000:.1f} mm along x, {d[1] * 1000:.2f} mm along y",
    )  # fmt: skip


def demo_push_trace(
    rig: Rig, target_n: float = 20.0, wall_n_per_m: float = 5000.0, tolerance: float = 1.0
) -> tuple[DemoResult, np.ndarray, np.ndarray, np.ndarray]:
    """Push against a wall 2 cm ahead along x; returns the result and (t [s], contact [N], estimate [N])."""
    rig.enable()
    rig.mode("hold")
    rig.run(0.3, "settle")
    p = rig.last.step.ee_position_m
    rig.set_world(Wall(True, (float(p[0]) + 0.02, float(p[1]), float(p[2])), (1.0, 0.0, 0.0), wall_n_per_m))
    t0 = rig.sim_time_s
    rig.mode("push", axis="x", target_force_n=target_n)
    trace = rig.run(PUSH_TRACE_S, "push")
    contact = -trace.contact_force_n[:, 0]
    estimate = -trace.force_n[:, 0]
    t = trace.t_s - t0
    band_n = 1.0 * tolerance
    outside = np.nonzero(np.abs(contact - target_n) > band_n)[0]
    if outside.size == 0:
        settle_s = 0.0
    elif outside[-1] + 1 < t.size:
        settle_s = float(t[outside[-1] + 1])
    else:
        settle_s = math.inf
    overshoot = max(0.0, float(contact.max()) / target_n - 1.0)
    settle_limit_s = min(2.0 * tolerance, PUSH_TRACE_S - PUSH_HOLD_S)
    result = DemoResult(
        "push", rig.model.description.name, "", "", (
            Check(f"settling time to {target_n:g} N +-{band_n:g} N", settle_s, settle_limit_s, "s"),
            Check("overshoot", overshoot, 0.20 * tolerance, ""),
            Check("final contact force error", abs(float(contact[-1]) - target_n), band_n, "N"),
        ), f"contact force {contact[-1]:.2f} N (target {target_n:g} N), settled in {settle_s:.2f} s",
    )  # fmt: skip
    return result, t, contact, estimate


def demo_push(rig: Rig, tolerance: float = 1.0) -> DemoResult:
    """Push: against a 5000 N/m wall 2 cm ahead along x, the contact force settles to 20 N +-1 N within 2 s."""
    return demo_push_trace(rig, tolerance=tolerance)[0]


def default_tolerance(demo: str, force_source: str) -> float:
    """How much a demo's bounds widen by default: 1, and ``CURRENT_PUSH_TOLERANCE`` for push from currents."""
    return CURRENT_PUSH_TOLERANCE if (demo, force_source) == ("push", "current") else 1.0


def run_demo(
    name: str, arm: str = "workpartner", backend: str = "sim", force_source: str = "sensor",
    tolerance: float | None = None, progress: bool = True, sim_perturb: int | None = None,
    calibration: Calibration | None = None, force_limit_n: float | None = None,
) -> DemoResult:  # fmt: skip
    """Run one demo on a fresh rig; ``tolerance`` widens the bounds (can-sim: 2; default 1, and
    ``CURRENT_PUSH_TOLERANCE`` for push with the force from currents); ``force_limit_n``: the controller's
    force limit [N] (None: its default). A run that faults raises ``RigError``."""
    if tolerance is None:
        tolerance = default_tolerance(name, force_source)
    if name not in DEMOS:
        raise ValueError(f"demo must be one of {DEMOS}, got {name!r}")
    fn = {"follow": demo_follow, "hold": demo_hold, "adapt": demo_adapt, "push": demo_push}[name]
    with Rig(
        arm, backend, force_source, progress=progress, sim_perturb=sim_perturb, calibration=calibration,
        force_limit_n=force_limit_n,
    ) as rig:  # fmt: skip
        result = fn(rig, tolerance=tolerance)  # type: ignore[operator]
    return DemoResult(name, arm, backend, force_source, result.checks, result.summary)
