"""Write the golden run of the control tick (tests/data/golden_tick.npz) from an UNTOUCHED base commit.

Run it ONLY against code that has not been changed since the golden commit: the data is the reference that
tests/test_golden_tick.py holds every later version of the tick to, so data written by changed code would
bless whatever that change did. The data in the repository was made from commit fc9b444 (before the
tick was made lean for issue 20), like this, from the project root:

    git worktree add /work/golden-base fc9b444
    PYTHONPATH=/work/golden-base .venv/bin/python tests/golden_generate.py
    git worktree remove --force /work/golden-base

``PYTHONPATH`` makes Python import ``controller``, ``hardware`` and ``server`` from the base checkout (before
the editable install's copy); the scenario itself (tests/golden_scenario.py) comes from beside this script.
The script refuses to write when those packages do not come from one git checkout without changes in them,
and stores that checkout's commit in the file (``commit``). It also refuses a scenario that faulted or
did not do what tests/golden_scenario.py says (the wall met, the set-point moved, push pressing).

The file: one compressed .npz, float64 arrays ``<case>/<quantity>`` of shape (ticks, width) for every case
in ``golden_scenario.CASES`` and quantity in ``QUANTITIES``, every tick; scalars ``commit``, ``rate_hz``,
``seconds``, ``seed``.
"""

from __future__ import annotations

import argparse
import subprocess
import time
from pathlib import Path
from typing import Any

import golden_scenario as g
import numpy as np

import controller
import hardware
import server

DATA = Path(__file__).resolve().parent / "data" / "golden_tick.npz"


def base_checkout() -> tuple[Path, str]:
    """The checkout the tick's packages are imported from and its commit; SystemExit when they are not all
    from one clean git checkout."""
    roots = {Path(m.__file__).resolve().parent.parent for m in (controller, hardware, server)}  # type: ignore[arg-type]
    if len(roots) != 1:
        raise SystemExit(f"controller, hardware and server come from different places: {sorted(map(str, roots))}")
    root = roots.pop()

    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True, text=True).stdout

    dirty = git("status", "--porcelain", "--untracked-files=all", "--", "controller", "hardware", "server")
    if dirty.strip():
        raise SystemExit(f"{root} has changes in the tick's packages; generate from an untouched commit:\n{dirty}")
    return root, git("rev-parse", "HEAD").strip()


def run_checked(case: g.Case) -> dict[str, np.ndarray]:
    """The recorded arrays of ``case``, after checking the run did what the scenario promises."""
    out = {k: np.empty((g.TICKS, w)) for k, w in g.QUANTITIES.items()}
    contact_n = np.empty(g.TICKS)
    with g.GoldenRun(case) as run:
        for i, snap in run.ticks():
            if snap.faults:
                raise SystemExit(f"{case.name} faulted at tick {i}: {snap.faults}")
            if not snap.enabled:
                raise SystemExit(f"{case.name}: the arm is not enabled at tick {i}")
            for k, v in g.record(snap).items():
                out[k][i] = v
            contact_n[i] = float(np.linalg.norm(run.arm.contact_force_n()))
    travel = np.ptp(out["setpoint_m"], axis=0)
    touching = int(np.count_nonzero(contact_n > 0.0))
    print(
        f"{case.name}: set-point travel (x, y, z) {np.round(travel * 1000, 1)} mm, lowest z "
        f"{out['setpoint_m'][:, 2].min():.4f} m, wall contact {touching} ticks, up to {contact_n.max():.1f} N"
    )
    if touching == 0:
        raise SystemExit(f"{case.name}: the hand never met the wall")
    if case.mode in ("follow", "adapt") and travel.max() < 0.04:
        raise SystemExit(f"{case.name}: the pushes moved the set-point only {travel.max():.3f} m")
    if case.mode == "follow" and out["setpoint_m"][:, 2].min() > g.FLOOR.point_m[2] + 0.001:
        raise SystemExit(f"{case.name}: the long push did not reach the keep-out plane")
    wall_ticks = min(g.TICKS, round(g.WALL_REMOVED_S * g.RATE_HZ))  # while the wall stands
    if case.mode == "push" and touching < 0.8 * wall_ticks:
        raise SystemExit(f"{case.name}: push pressed on the wall for only {touching} of {wall_ticks} ticks")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DATA, help=f"where to write (default {DATA})")
    args = parser.parse_args()
    root, commit = base_checkout()
    print(f"golden run from {root} at {commit} ({g.SECONDS:g} s per case at {g.RATE_HZ:g} Hz)")
    arrays: dict[str, Any] = {
        "commit": np.array(commit),
        "rate_hz": np.array(g.RATE_HZ),
        "seconds": np.array(g.SECONDS),
        "seed": np.array(g.SEED),
    }
    for name in g.CASES:
        t0 = time.process_time()
        for k, v in run_checked(g.Case.named(name)).items():
            arrays[f"{name}/{k}"] = v
        print(f"  {time.process_time() - t0:.1f} CPU-s")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, **arrays)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
