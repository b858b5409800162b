"""Benchmark (issue 23): whole-arm contact detection on the simulated WorkPartner arm, the served loop in sim time
(``tests/collision_rig.py``). Prints, per force source:
- the detection latency distribution of 40 N pushes on the forearm (link3) at random points 0.1-0.3 m from the
  elbow in random directions at right angles to it, while follow moves the hand (and on the wrist's link5 0.1 m out,
  which from currents is the only kind of off-hand contact that shows);
- the smallest force on the forearm detected within 0.2 s, pushed down at 0.15 m and at 0.28 m from the elbow.

    .venv/bin/python bench/bench_collision.py [--trials N]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from collision_rig import Rig, collision_fault, push_link


def latency_s(source: str, link: str, point_m: tuple[float, float, float], force_n: np.ndarray) -> float | None:
    """Seconds from the push's start to the stopped arm, or None when nothing stopped it within 0.2 s."""
    rig = Rig(source)
    try:
        rig.enable_follow()
        rig.move_hand((0.0, 0.06, 0.0))
        rig.run(0.3)
        start = push_link(rig, link, point_m, tuple(force_n.tolist()))  # type: ignore[arg-type]
        snap = rig.run(0.2, until=lambda s: collision_fault(s) is not None)
        return snap.t_s - start if collision_fault(snap) is not None else None
    finally:
        rig.close()


def perpendicular(rng: np.random.Generator, axis: np.ndarray) -> np.ndarray:
    v = rng.normal(size=3)
    v -= v.dot(axis) * axis
    return v / np.linalg.norm(v)


def distribution(source: str, link: str, trials: int, seed: int) -> str:
    rng = np.random.default_rng(seed)
    forearm = np.array([np.cos(0.7), 0.0, np.sin(0.7)])  # along the forearm at home (0.7 rad above horizontal)
    forearm /= np.linalg.norm(forearm)
    got: list[float] = []
    for _ in range(trials):
        along = rng.uniform(0.1, 0.3) if link == "link3" else 0.1
        t = latency_s(source, link, (along, 0.0, 0.0), 40.0 * perpendicular(rng, forearm))
        if t is not None:
            got.append(t * 1e3)
    if not got:
        return f"{link}: 0 of {trials} detected"
    a = np.array(got)
    return (
        f"{link}: {len(a)} of {trials} detected; latency ms median {np.median(a):.0f}, p90 {np.percentile(a, 90):.0f},"
        f" max {a.max():.0f}, min {a.min():.0f}"
    )


def smallest_n(source: str, along_m: float) -> float | None:
    """Bisection on the downward force's size [N] at ``along_m`` on the forearm (None: not even at 300 N)."""
    lo, hi = 0.0, 300.0
    if latency_s(source, "link3", (along_m, 0.0, 0.0), np.array([0.0, 0.0, -hi])) is None:
        return None
    while hi - lo > 1.0:
        mid = 0.5 * (lo + hi)
        if latency_s(source, "link3", (along_m, 0.0, 0.0), np.array([0.0, 0.0, -mid])) is None:
            lo = mid
        else:
            hi = mid
    return hi


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=30)
    args = parser.parse_args()
    for source in ("sensor", "current"):
        print(f"== force source {source}")
        print(" ", distribution(source, "link3", args.trials, 1))
        print(" ", distribution(source, "link5", max(args.trials // 3, 3), 2))
        for along in (0.15, 0.28):
            n = smallest_n(source, along)
            print(f"  smallest downward forearm force stopped within 0.2 s at {along:.2f} m from the elbow: "
                  + ("none up to 300 N" if n is None else f"{n:.0f} N"))  # fmt: skip


if __name__ == "__main__":
    main()
