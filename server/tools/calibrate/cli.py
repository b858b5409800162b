"""The ``calibrate`` command's parser: ``wpconsole calibrate identify ...`` (registered by ``server.cli``)."""

from __future__ import annotations

import argparse
import sys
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
    pay = what.add_parser("payload", help="what the hand holds, from the wrist sensor at several poses")
    pay.add_argument("--backend", choices=("sim", "can-sim"), default="sim")
    pay.add_argument("--arm", choices=ARMS, default="workpartner")
    pay.add_argument("--out", required=True, help="output folder (created)")
    pay.add_argument("--config", default=None, help="a calibration.toml to extend with the tool")
    pay.add_argument("--sim-payload-kg", type=float, default=0.0, help="what the simulated hand holds [kg]")
    pay.add_argument("--sim-perturb", type=seed_type, metavar="SEED", help="simulate an arm unlike its description")
    pay.add_argument("--seed", type=int, default=0)
    pay.set_defaults(func=run_payload_command)


def run_payload_command(args: argparse.Namespace) -> int:
    from controller.kinematics import ArmModel
    from hardware.backends import DEFAULT_RATE_HZ, open_backend, sim_world
    from hardware.calibration import calibrated_description, load_calibration
    from hardware.world import Payload
    from server.tools.calibrate.excite import ExcitationError
    from server.tools.calibrate.payload import run_payload

    if not 0.0 <= args.sim_payload_kg <= 50.0:
        print("wpconsole calibrate: error: --sim-payload-kg must be within [0, 50] kg")
        return 2
    try:
        base = None if args.config is None else load_calibration(args.config)
    except ValueError as exc:
        print(f"wpconsole calibrate: error: --config: {exc}")
        return 2
    rate = DEFAULT_RATE_HZ[args.backend]
    arm = open_backend(args.backend, args.arm, rate, args.seed, sim_perturb=args.sim_perturb)
    try:
        world = sim_world(arm)
        if world is not None:
            world.set_world(Payload(args.sim_payload_kg))
        model = ArmModel.from_description(calibrated_description(arm.description, base))
        est = run_payload(arm, model, Path(args.out), 1.0 / rate, base)
    except ExcitationError as exc:
        print(f"calibrate payload: FAULT: {exc}")
        return 1
    finally:
        arm.close()
    print((Path(args.out) / "payload.md").read_text())
    print(f"payload {est.mass_kg:.3f} kg; wrote {Path(args.out) / 'calibration.toml'}")
    return 0


def run_calibrate(args: argparse.Namespace) -> int:
    from server.tools.calibrate.excite import ExcitationError
    from server.tools.calibrate.identify import run_identify

    if args.backend == "can" and (args.can_interface is None or args.can_channel is None):
        print("wpconsole calibrate: error: --can-interface and --can-channel are required with --backend can")
        return 2
    if args.backend == "can":
        from hardware.elmo import other_master_heard

        if other_master_heard(args.can_interface, args.can_channel):
            print(
                "wpconsole calibrate: error: another console drives this bus (its heartbeat 0x77F is on the bus): "
                "stop it first, identification needs the drives to itself",
                file=sys.stderr,
            )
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
