"""``wpconsole retune REC.mcap [--stiffness K,K,K] [--damping D,D,D] [--mass M,M,M] [--arm A] [--config F] --out DIR``.

The controller's settings (deadband, limits) and the arm are the recording's own (the metadata it was written
with, ``server.formats.provenance``) unless ``--config`` / ``--arm`` override them.

Bad input (a missing or unreadable file, no /state, gains of the wrong count, not finite, negative or outside
``GAIN_BOUNDS``): a message on stderr, exit 2, nothing written. A self-check that does not reproduce the
recorded set-point within ``SELF_CHECK_BOUND_M`` exits 1 (the files say so); else 0.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from controller.config import ControllerConfig
from controller.types import GAIN_BOUNDS, GainsChange
from hardware.backends import ARMS

if TYPE_CHECKING:
    from server.settings import Settings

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


def served_settings(config: str | None, recording: Path) -> tuple[Settings | None, str]:
    """The settings the recording was served with, and where they came from: ``--config``'s TOML file when given
    (an override), else the recording's own (its ``wpconsole.settings`` metadata, ``server.formats.provenance``),
    else None (the controller's defaults, a recording made before it carried them). ValueError for a bad file."""
    from server.formats.provenance import recorded_settings
    from server.settings import load_settings

    if config is not None:
        try:
            return load_settings(config), f"--config {config}"
        except ValueError as exc:
            raise ValueError(f"--config: {exc}") from None
    recorded = recorded_settings(recording) if recording.is_file() else None  # no file: the replay says so
    if recorded is None:
        return None, "the controller's defaults (the recording carries no settings)"
    return recorded[0], f"the recording's own (sha256 {recorded[1][:12]})"


def controller_config(settings: Settings | None) -> ControllerConfig | None:
    """The controller's configuration from the served settings (None: the controller's defaults)."""
    from server.settings import controller_config as from_settings

    return None if settings is None else from_settings(settings)


def run_retune_cli(args: argparse.Namespace) -> int:
    from server.tools.retune.replay import RetuneError
    from server.tools.retune.report import SELF_CHECK_BOUND_M, run_retune

    try:
        changes = parse_gains(args)
        settings, source = served_settings(args.config, Path(args.recording))
        arm = args.arm or (settings.arm if settings is not None else None)
        result = run_retune(Path(args.recording), Path(args.out), changes, arm=arm, config=controller_config(settings))
    except (RetuneError, ValueError) as exc:
        print(f"wpconsole retune: error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    print(f"settings: {source}")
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
    p.add_argument("--arm", choices=ARMS, default=None, help="the arm (default: the recording's, or its joint count)")
    p.add_argument(
        "--config", default=None, help="TOML settings overriding those the recording carries (deadband, limits)"
    )
    p.add_argument("--out", required=True, help="output folder (created)")
    p.set_defaults(func=run_retune_cli)
