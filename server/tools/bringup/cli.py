"""``wpconsole bringup``: a first-contact check of the drives that moves nothing unless ``--jog`` is given and
confirmed (typed ``yes``, or ``--yes``).

    wpconsole bringup --backend can|can-sim [--can-interface I --can-channel C --can-bitrate B]
        [--node-ids 1,2,3,4,5] [--arm workpartner] [--jog] [--yes] [--sim-fault direction:N|reboot:N] --out DIR

Stages: scan and configuration (``scan``), then with ``--jog`` one joint at a time (``jog``); the first failing
check stops the run. Writes ``DIR/bringup.md`` and ``DIR/bringup.json`` (``report``). Exit 0 when every check
passed (or was skipped with its reason), 1 when one failed, 2 on bad input. On ``can-sim``,
``--sim-fault direction:N`` reverses node N's drive and ``--sim-fault reboot:N`` reboots it in its jog.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

SIM_FAULTS = ("direction", "reboot")


@dataclass(frozen=True)
class SimFault:
    kind: str
    node: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.node}"


def _node_ids(text: str) -> tuple[int, ...]:
    try:
        ids = tuple(int(t) for t in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"comma-separated node ids expected, got {text!r}") from None
    if not all(1 <= n <= 126 for n in ids) or len(set(ids)) != len(ids):
        raise argparse.ArgumentTypeError(f"distinct node ids within [1, 126] expected, got {text!r}")
    return ids


def _sim_fault(text: str) -> SimFault:
    kind, _, node = text.partition(":")
    if kind not in SIM_FAULTS or not node.isdigit():
        raise argparse.ArgumentTypeError(f"KIND:NODE with KIND one of {', '.join(SIM_FAULTS)} expected, got {text!r}")
    return SimFault(kind, int(node))


def add_bringup_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``bringup`` to a ``wpconsole`` subparsers object; dispatches to ``run_bringup``."""
    from hardware.backends import ARMS

    p: argparse.ArgumentParser = subparsers.add_parser(
        "bringup", help="first contact with the drives: scan, configuration, --jog one joint at a time; a report"
    )
    p.add_argument("--backend", choices=("can", "can-sim"), required=True)
    p.add_argument("--arm", choices=ARMS, default="workpartner")
    p.add_argument("--can-interface", default=None, help="python-can interface (can backend), e.g. socketcan")
    p.add_argument("--can-channel", default=None, help="python-can channel (can backend), e.g. can0")
    p.add_argument("--can-bitrate", type=int, default=1_000_000)
    p.add_argument("--node-ids", type=_node_ids, default=None, help="one per joint (default 1,2,...)")
    p.add_argument("--jog", action="store_true", help="move each joint 2 degrees and back, one at a time")
    p.add_argument("--yes", action="store_true", help="do not ask before jogging")
    p.add_argument("--sim-fault", type=_sim_fault, default=None, help="can-sim only: direction:N or reboot:N")
    p.add_argument("--out", required=True, help="folder for bringup.md and bringup.json (created)")
    p.set_defaults(func=run_bringup)
    return p


def _bad_input(msg: str) -> int:
    print(f"wpconsole bringup: error: {msg}", file=sys.stderr)
    return 2


def _validate(args: argparse.Namespace, nq: int) -> str | None:
    ids = args.node_ids or tuple(range(1, nq + 1))
    if len(ids) != nq:
        return f"--node-ids: {nq} ids expected (one per joint of {args.arm}), got {len(ids)}"
    if args.backend == "can" and (args.can_interface is None or args.can_channel is None):
        return "--can-interface and --can-channel are required with --backend can"
    if args.sim_fault is not None:
        if args.backend != "can-sim":
            return "--sim-fault is for --backend can-sim only"
        if args.sim_fault.node not in ids:
            return f"--sim-fault: node {args.sim_fault.node} is not one of {ids}"
    if args.can_bitrate <= 0:
        return f"--can-bitrate must be positive, got {args.can_bitrate}"
    return None


def _confirmed(args: argparse.Namespace, ids: tuple[int, ...]) -> bool:
    if args.yes:
        return True
    print(f"--jog moves each joint (nodes {', '.join(map(str, ids))}) 2 degrees and back, one at a time.")
    try:
        return input("Clear the arm's workspace, keep the e-stop in reach, and type yes to go on: ").strip() == "yes"
    except EOFError:
        return False


def _open(args: argparse.Namespace, ids: tuple[int, ...]) -> Any:
    from hardware.backends import description_by_name

    desc = description_by_name(args.arm)
    if args.backend == "can":
        from hardware.elmo import open_elmo_arm

        return open_elmo_arm(args.can_interface, args.can_channel, args.can_bitrate, node_ids=ids, description=desc)
    from hardware.elmo import open_can_sim

    fault: SimFault | None = args.sim_fault
    setup: Callable[[Any], None] | None = None
    if fault is not None and fault.kind == "direction":
        setup = lambda emu: emu.reverse_direction(fault.node)  # noqa: E731
    return open_can_sim(desc, node_ids=ids, setup=setup)


def run_bringup(args: argparse.Namespace) -> int:
    """The run of the module docstring; the exit code."""
    from hardware.backends import description_by_name
    from hardware.base import ArmError
    from server.tools.bringup.report import Check, Report

    nq = description_by_name(args.arm).nq
    problem = _validate(args, nq)
    if problem is not None:
        return _bad_input(problem)
    ids = tuple(args.node_ids or range(1, nq + 1))
    out = Path(args.out)
    report = Report(args.backend, args.arm, ids, args.can_interface, args.can_channel, None, jog_requested=args.jog)
    report.sim_fault = None if args.sim_fault is None else str(args.sim_fault)
    try:
        arm = _open(args, ids)
    except ArmError as exc:
        report.add(Check("scan", 0, "start-up", "fail", str(exc)))
        arm = None
    except (ValueError, OSError) as exc:
        return _bad_input(str(exc))
    try:
        if arm is not None:
            _stages(arm, args, report, ids)
    finally:
        if arm is not None:
            arm.close()
    js, md = report.write(out)
    print(report.to_markdown())
    print(f"wrote {md} and {js}")
    return 0 if report.passed else 1


def _stages(arm: Any, args: argparse.Namespace, report: Any, ids: tuple[int, ...]) -> None:
    from controller.kinematics import ArmModel
    from server.tools.bringup.jog import RETURN_TOL_DEG, jog_joint
    from server.tools.bringup.report import Check
    from server.tools.bringup.scan import configuration, scan

    report.add(Check("scan", 0, "start-up", "pass", f"{len(ids)} drives configured, mode {arm.mode}"))
    scan(arm, report)
    if report.passed:
        configuration(arm, report)
    if not args.jog:
        return
    if not report.passed:
        report.add(Check("jog", 0, "jog", "skip", "not jogged: an earlier check failed"))
        return
    if not _confirmed(args, ids):
        report.add(Check("jog", 0, "confirmation", "fail", "not confirmed (type yes, or --yes): nothing moved"))
        return
    model = ArmModel.from_description(arm.description)
    fault = args.sim_fault
    q_begin = arm.read().q_rad.copy()
    for i, nid in enumerate(ids):
        midway = None
        if fault is not None and fault.kind == "reboot" and fault.node == nid:
            emu = arm.emulator
            midway = lambda emu=emu, nid=nid: emu.reboot(nid)  # noqa: E731
        if not jog_joint(arm, model, i, report, midway):
            report.add(Check("jog", 0, "jog", "skip", f"stopped at node {nid}: no further joint moved"))
            break
    moved = [math.degrees(d) for d in arm.read().q_rad - q_begin]
    ok = max(abs(m) for m in moved) <= RETURN_TOL_DEG
    msg = "every joint back where it started" if ok else "a joint did not come back"
    report.add(Check("jog", 0, "end pose", "pass" if ok else "fail", msg, {"moved_deg": moved}))
