"""``wpconsole``: serve the console, run the thesis' demos and experiments headless, decode CAN logs, repair
recordings.

Bad input prints a message and exits with code 2 (argparse's convention); a run that faulted or whose
checks failed exits with 1.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from controller.types import FORCE_SOURCES
from hardware.backends import ARMS, SIMULATED_BACKENDS

EXPERIMENTS = ("stiffness-sweep", "current-vs-mass", "push")


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (v > 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return v


def _float_list(text: str) -> tuple[float, ...]:
    try:
        values = tuple(_positive_float(t.strip()) for t in text.split(",") if t.strip())
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"comma-separated positive numbers expected: {exc}") from None
    if not values:
        raise argparse.ArgumentTypeError("at least one value expected")
    return values


def _nonneg_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (0 <= v < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return v


def _trials(text: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= 100:
        raise argparse.ArgumentTypeError(f"must be an integer in [1, 100], got {text!r}")
    return int(text)


def _seed(text: str) -> int:
    if not text.isdigit():
        raise argparse.ArgumentTypeError(f"must be a non-negative integer seed, got {text!r}")
    return int(text)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--arm", choices=ARMS, default="workpartner")
    p.add_argument("--backend", choices=SIMULATED_BACKENDS, default="sim", help="simulated arm, or through CAN")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--sim-perturb", type=_seed, metavar="SEED", help="simulate an arm unlike its description")
    p.add_argument("--config", default=None, help="a calibration.toml (calibrate identify) for the controller")


def _calibration(args: argparse.Namespace) -> Any:
    """The --config calibration (None without); ValueError with the reason for a bad file."""
    from hardware.calibration import load_calibration

    return None if args.config is None else load_calibration(args.config)


def _run_demo(args: argparse.Namespace) -> int:
    from server.tools.experiments.demos import run_demo
    from server.tools.experiments.rig import RigError

    try:
        cal = _calibration(args)
    except ValueError as exc:
        print(f"wpconsole demo: error: --config: {exc}", file=sys.stderr)
        return 2

    names = [args.demo] if args.demo != "all" else ["follow", "hold", "adapt", "push"]
    ok = True
    for name in names:
        try:
            result = run_demo(
                name, args.arm, args.backend, args.force_source, tolerance=args.tolerance,
                progress=not args.no_progress, force_limit_n=args.force_limit_n,
                sim_perturb=args.sim_perturb, calibration=cal,
            )  # fmt: skip
        except RigError as exc:
            print(f"demo {name}: FAULT: {exc}")
            return 1
        print(result.report())
        ok = ok and result.passed
    return 0 if ok else 1


def _run_experiment(args: argparse.Namespace) -> int:
    from server.tools.experiments.rig import RigError

    out = Path(args.out)
    progress = not args.no_progress
    try:
        cal = _calibration(args)
    except ValueError as exc:
        print(f"wpconsole experiment: error: --config: {exc}", file=sys.stderr)
        return 2
    try:
        if args.experiment == "stiffness-sweep":
            from server.tools.experiments.sweep import DEFAULT_STIFFNESS_N_PER_M, run_sweep

            rows = run_sweep(
                out, stiffness=args.stiffness or DEFAULT_STIFFNESS_N_PER_M, arm=args.arm, backend=args.backend,
                force_source=args.force_source, payload_kg=args.payload_kg, push_n=args.push_n, seed=args.seed,
                progress=progress, sim_perturb=args.sim_perturb, calibration=cal,
            )  # fmt: skip
            print((out / "stiffness_sweep.md").read_text())
            del rows
        elif args.experiment == "current-vs-mass":
            from server.tools.experiments.current import run_current_vs_mass

            run_current_vs_mass(
                out, arm=args.arm, backend=args.backend, seed=args.seed, progress=progress, trials=args.trials,
                sim_perturb=args.sim_perturb,
            )  # fmt: skip
            print((out / "current_vs_mass.md").read_text())
        else:
            from server.tools.experiments.push import run_push

            result = run_push(
                out, target_n=args.target_n, wall_n_per_m=args.wall_stiffness, arm=args.arm, backend=args.backend,
                force_source=args.force_source, seed=args.seed, progress=progress, sim_perturb=args.sim_perturb,
                calibration=cal,
            )  # fmt: skip
            print((out / "push.md").read_text())
            if not result.passed:
                return 1
    except RigError as exc:
        print(f"experiment {args.experiment}: FAULT: {exc}")
        return 1
    print(f"wrote CSV, PNG and markdown to {out}/")
    return 0


def _run_can_replay(args: argparse.Namespace) -> int:
    from hardware.elmo.replay import main as replay_main

    return replay_main([args.log, *args.replay_args])


def _run_repair(args: argparse.Namespace) -> int:
    """``wpconsole recordings repair FILE...``: mend recordings a killed recorder left; 2 on bad input."""
    from server.recorder.repair import Busy, repair

    for name in args.files:
        try:
            done = repair(Path(name))
        except (ValueError, Busy, OSError) as exc:
            print(f"wpconsole recordings repair: error: {exc}", file=sys.stderr)
            return 2
        if done is None:
            print(f"{name}: finished, nothing to repair")
        else:
            print(f"{name}: repaired: {done.messages} messages ({done.states} /state samples) kept, "
                  f"{done.lost_bytes} bytes after the cut dropped")  # fmt: skip
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wpconsole", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    from server.serve import add_serve_parser

    add_serve_parser(sub)

    demo = sub.add_parser("demo", help="run a thesis demonstration case headless and print what happened")
    demo.add_argument("demo", choices=("follow", "hold", "adapt", "push", "all"))
    demo.add_argument("--force-source", choices=FORCE_SOURCES, default="sensor")
    demo.add_argument("--tolerance", type=_positive_float, help="factor on every check's bound (default 1; can-sim: 2)")
    demo.add_argument("--force-limit-n", type=_positive_float, help="the controller's force limit [N], 1-1000")
    _common(demo)
    demo.set_defaults(func=_run_demo)

    exp = sub.add_parser("experiment", help="reproduce a thesis experiment: CSV, PNG and markdown into --out")
    exp.add_argument("experiment", choices=EXPERIMENTS)
    exp.add_argument("--out", default="out", help="output folder (created)")
    exp.add_argument("--force-source", choices=FORCE_SOURCES, default="sensor")
    exp.add_argument("--stiffness", type=_float_list, help="comma-separated K values [N/m] (stiffness-sweep)")
    exp.add_argument("--payload-kg", type=_nonneg_float, help="payload [kg] (stiffness-sweep; default 3.11)")
    exp.add_argument("--push-n", type=float, help="a push along x [N] instead of the payload (stiffness-sweep)")
    exp.add_argument("--target-n", type=_positive_float, default=20.0, help="push target force [N] (push)")
    exp.add_argument(
        "--trials", type=_trials, default=1, help="approaches of each load from each side (current-vs-mass)"
    )
    exp.add_argument("--wall-stiffness", type=_positive_float, default=5000.0, help="wall stiffness [N/m] (push)")
    _common(exp)
    exp.set_defaults(func=_run_experiment)

    from server.tools.bringup.cli import add_bringup_parser
    from server.tools.calibrate.cli import add_calibrate_parser

    add_bringup_parser(sub)
    add_calibrate_parser(sub, _seed)

    from server.tools.retune.cli import add_retune_parser

    add_retune_parser(sub)

    replay = sub.add_parser("can-replay", help="print a CAN log (BLF/ASC) decoded as CANopen")
    replay.add_argument("log")
    replay.add_argument("replay_args", nargs=argparse.REMAINDER)
    replay.set_defaults(func=_run_can_replay)

    recs = sub.add_parser("recordings", help="recordings on disk")
    recs_sub = recs.add_subparsers(dest="recordings_command", required=True)
    fix = recs_sub.add_parser("repair", help="mend a recording a killed recorder left without its summary")
    fix.add_argument("files", nargs="+", metavar="FILE", help="an .mcap recording")
    fix.set_defaults(func=_run_repair)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "push_n", None) is not None and not (abs(args.push_n) < 500.0 and args.push_n != 0.0):
        parser.error("--push-n must be a non-zero force within +-500 N")
    if getattr(args, "force_limit_n", None) is not None and not 1.0 <= args.force_limit_n <= 1000.0:
        parser.error("--force-limit-n must be within [1, 1000] N")
    func: Callable[[argparse.Namespace], int] | None = getattr(args, "func", None)
    if func is None:  # the serve parser dispatches through run_serve
        from server.serve import run_serve

        func = run_serve
    return func(args)


if __name__ == "__main__":
    sys.exit(main())
