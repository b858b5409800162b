"""``wpconsole retune REC.mcap [--stiffness K,K,K] [--damping D,D,D] [--mass M,M,M] [--arm A] [--config F] --out DIR``.

Bad input (a missing or unreadable file, no /state, gains of the wrong count, not finite, negative or outside
``GAIN_BOUNDS``): a message on stderr, exit 2, nothing written. A self-check that does not reproduce the
recorded set-point within ``SELF_CHECK_BOUND_M`` exits 1 (the files say so); else 0.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from controller.config import ControllerConfig
from controller.types import GAIN_BOUNDS, GainsChange
from hardware.backends import ARMS

#: option -> Gains field.
GAIN_OPTIONS = {"stiffness": "stiffness_n_per_m", "damping": "damping_ns_per_m", "mass": "mass_kg"}


def parse_gains(args: argparse.Namespace) -> dict[str, tuple[float, float, float]]:
    """The given gain options as Gains fields; ValueError naming the option and why."""
    changes: dict[str, tuple[float, float, float]] = {}
    for option, field in GAIN_OPTIONS.items():
        text = getattr(args, option)
        if text is None:
            continue
        parts = [t.strip() for t in text.split(",")]
        try:
            values = tuple(float(t) for t in parts)
        except ValueError:
            raise ValueError(f"--{option}: three comma-separated numbers expected, got {text!r}") from None
        lo, hi = GAIN_BOUNDS[field]
        if len(values) != 3 or not all(math.isfinite(v) and lo <= v <= hi for v in values):
            raise ValueError(f"--{option}: three finite values within [{lo:g}, {hi:g}] (x,y,z) expected, got {text!r}")
        changes[field] = (values[0], values[1], values[2])
    GainsChange(**changes)  # type: ignore[arg-type]  # the same checks as the loop's
    return changes


def controller_config(path: str | None) -> ControllerConfig | None:
    """The controller's configuration from the TOML settings ``wpconsole serve --config`` took (None: defaults);
    ValueError for a missing or bad file."""
    if path is None:
        return None
    from server.settings import controller_config as from_settings
    from server.settings import load_settings

    try:
        return from_settings(load_settings(path))
    except ValueError as exc:
        raise ValueError(f"--config: {exc}") from None


def run_retune_cli(args: argparse.Namespace) -> int:
    from server.tools.retune.replay import RetuneError
    from server.tools.retune.report import SELF_CHECK_BOUND_M, run_retune

    try:
        changes = parse_gains(args)
        config = controller_config(args.config)
        result = run_retune(Path(args.recording), Path(args.out), changes, arm=args.arm, config=config)
    except (RetuneError, ValueError) as exc:
        print(f"wpconsole retune: error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    print((out / "retune.md").read_text())
    print(f"wrote retune.csv, retune.png and retune.md to {out}/")
    if not result.self_check_passed:
        rms_mm = result.self_check_rms_m * 1e3
        print(f"self-check FAILED: {rms_mm:.3f} mm RMS > {SELF_CHECK_BOUND_M * 1e3:g} mm", file=sys.stderr)
        return 1
    return 0


def add_retune_parser(sub: Any) -> None:
    p = sub.add_parser("retune", help="replay a recording's force through new gains before trying them on the arm")
    p.add_argument("recording", help="an MCAP recording (POST /api/recordings)")
    for option, field in GAIN_OPTIONS.items():
        p.add_argument(f"--{option}", metavar="X,Y,Z", help=f"new {field} per axis (default: the recorded)")
    p.add_argument("--arm", choices=ARMS, default=None, help="the arm (default: told from the joint count)")
    p.add_argument("--config", default=None, help="the TOML settings the recording was served with (deadband, limits)")
    p.add_argument("--out", required=True, help="output folder (created)")
    p.set_defaults(func=run_retune_cli)
