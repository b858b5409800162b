"""The golden run of the control tick (issue 20): the tick's numbers do not change while it is made lean.

Every case of tests/golden_scenario.py (each mode with each force source: pushes, a payload, a wall, the
keep-out plane, the cross-check and the stability guard on) is replayed tick by tick with the current code
and compared with tests/data/golden_tick.npz, which tests/golden_generate.py wrote from the untouched base
commit (its ``commit``). Every tick of ``golden_scenario.SECONDS`` per case is compared.

Open loop at the ``Arm`` seam: the simulated arm is driven by the golden run's own joint commands (``q_cmd_rad``,
``golden_scenario.run_case(commands_rad=...)``), not by today's controller; the controller reads the simulated
arm as usual. So the simulator is held to the golden states it produces from the golden commands (``q_rad``),
and the controller to the golden outputs (``q_cmd_rad``, ``setpoint_m``, ``force_n``, ``force_current_n``) from
the states it reads: each half is checked on the other half's golden data.
Why not closed loop: there the controller's last bits reach the plant, and the plant amplifies them. Measured
with the compiled kinematics (controller/_chain.c, rounding ~1e-16 off pinocchio's): the hand's contact with the
wall and the spring of the hand turn 1e-16 rad of command into force differences of 1e-14 N at tick 772, 1e-10 N at
1643; at 2307 a drive's current crosses its per-mille quantum (the force from currents then jumps 3.4 N) and at
2411 an encoder crosses a count (2.07e-6 rad). A closed-loop golden run thus holds any reordered float to
bitwise equality, which no compiled kernel (nor numpy's BLAS on another machine) can promise; open, nothing
feeds back and rounding stays rounding.

Tolerance: the run is deterministic (fixed seeds, the same noise RNG draws in the same order, no wall clock:
the loop is unpaced). Reordered or fused float operations change last bits (~1e-15 relative); the filters and
the admittance law are stable, so they do not grow to 1e-9. Every quantity is held to the issue's bar,
``TOLERANCE`` absolute, in its own unit: rad (q_cmd_rad, q_rad), m (setpoint_m), N (force_n, force_current_n;
about 1e-14 N of rounding on forces of 1-60 N). A real change in the law, the filters, the physics or the order
of the noise draws moves them by far more (a follow damping 1e-6 higher: 1e-9 N off at tick 404). The simulator
must stay bitwise (tests/test_tick_kernel_sim.py): its encoder and current readouts are quantised.
NaN (force_current_n with the force from currents: no cross-check) must stay NaN at the same places.
"""

from __future__ import annotations

from pathlib import Path

import golden_scenario as g
import numpy as np
import pytest

DATA = Path(__file__).resolve().parent / "data" / "golden_tick.npz"
#: Largest absolute difference per tick and quantity [rad, m or N] (module doc).
TOLERANCE = {"q_cmd_rad": 1e-9, "setpoint_m": 1e-9, "force_n": 1e-9, "q_rad": 1e-9, "force_current_n": 1e-9}


@pytest.fixture(scope="module")
def golden() -> dict[str, np.ndarray]:
    with np.load(DATA, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def first_difference(name: str, expected: np.ndarray, got: np.ndarray, tol: float) -> tuple[int, str] | None:
    """(first tick, description) where ``got`` leaves ``expected`` by more than ``tol``, None when it never does."""
    nan_moved = np.isnan(expected) != np.isnan(got)
    err = np.where(np.isnan(expected) & np.isnan(got), 0.0, np.abs(got - expected))
    bad = nan_moved | ~(err <= tol)  # a NaN difference counts as bad
    rows = np.flatnonzero(bad.any(axis=1))
    if rows.size == 0:
        return None
    i = int(rows[0])
    j = int(np.flatnonzero(bad[i])[0])
    worst = float("nan") if np.isnan(err).all() else float(np.nanmax(err))
    return i, (
        f"{name}: first differs at tick {i} (t = {i * g.PERIOD_S:.3f} s) column {j}: golden {float(expected[i, j])!r}, "
        f"now {float(got[i, j])!r}, off by {err[i, j]:.3g} (tolerance {tol:g}); {rows.size} of {bad.shape[0]} ticks "
        f"differ, worst by {worst:.3g}"
    )


def test_the_data_is_the_scenarios(golden: dict[str, np.ndarray]) -> None:
    """The file holds every case and quantity at the scenario's length (else: regenerate, see golden_generate)."""
    assert float(golden["rate_hz"]) == g.RATE_HZ and float(golden["seconds"]) == g.SECONDS
    assert int(golden["seed"]) == g.SEED and len(str(golden["commit"])) == 40
    for case in g.CASES:
        for q, width in g.QUANTITIES.items():
            assert golden[f"{case}/{q}"].shape == (g.TICKS, width), f"{case}/{q}"
            assert golden[f"{case}/{q}"].dtype == np.float64


@pytest.mark.parametrize("case", g.CASES)
def test_golden_tick(case: str, golden: dict[str, np.ndarray]) -> None:
    got = g.run_case(g.Case.named(case), commands_rad=golden[f"{case}/q_cmd_rad"])
    found = []
    for q in g.QUANTITIES:
        diff = first_difference(q, golden[f"{case}/{q}"], got[q], TOLERANCE[q])
        if diff is not None:
            found.append(diff)
    found.sort()
    commit = str(golden["commit"])[:9]
    assert not found, f"golden case {case} (data of {commit}) differs:\n  " + "\n  ".join(d for _, d in found)
