"""The ``calibrate`` command's parser: ``wpconsole calibrate identify ...`` (registered by ``server.cli``)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from hardware.backends import ARMS


def add_calibrate_parser(sub: Any, seed_type: Any) -> None:
    cal = sub.add_parser("calibrate", help="identify the arm's joint model from its currents")
    what = cal.add_subparsers(dest="calibrate", required=True)
    ident = what.add_parser("identify", help="excite, record to MCAP, fit, write DIR/calibration.toml")
    ident.add_argument("--backend", choices=("sim", "can-sim", "can"), default="sim")
    ident.add_argument("--arm", choices=ARMS, default="workpartner")
    ident.add_argument("--out", required=True, help="output folder (created)")
    ident.add_argument("--sim-perturb", type=seed_type, metavar="SEED", help="simulate an arm unlike its description")
    ident.add_argument("--seed", type=int, default=0)
    ident.add_argument("--no-progress", action="store_true", help="no progress bar")
    ident.add_argument("--can-interface", default=None, help="python-can interface (can backend)")
    ident.add_argument("--can-channel", default=None, help="python-can channel (can backend)")
    ident.set_defaults(func=run_calibrate)


def run_calibrate(args: argparse.Namespace) -> int:
    from server.calibrate.excite import ExcitationError
    from server.calibrate.identify import run_identify

    if args.backend == "can" and (args.can_interface is None or args.can_channel is None):
        print("wpconsole calibrate: error: --can-interface and --can-channel are required with --backend can")
        return 2
    out = Path(args.out)
    try:
        r = run_identify(
            out, arm=args.arm, backend=args.backend, sim_perturb=args.sim_perturb, seed=args.seed,
            progress=not args.no_progress, can_interface=args.can_interface, can_channel=args.can_channel,
        )  # fmt: skip
    except ExcitationError as exc:
        print(f"calibrate identify: FAULT: {exc}")
        return 1
    except KeyboardInterrupt:
        print("calibrate identify: stopped (the arm was quick-stopped)")
        return 1
    print((out / "identification.md").read_text())
    print(f"wrote {out / 'calibration.toml'} ({len(r.fits)} joints), CSV, PNG, markdown and the MCAP")
    return 0
