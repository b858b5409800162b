"""The control process: the arm, the controller and the loop, and nothing else (no HTTP, viser, JSON or files).

Started by the supervisor (``server.supervisor``) as ``python -m server.control INSTANCE --supervisor-pid PID
[--restarted REASON]`` with the settings as JSON in ``WPCONSOLE_CHILD_SETTINGS``. It talks to the other
processes only through the shared-memory services of ``server.ipc.bus``. The loop thread runs under
SCHED_FIFO where allowed; the start-up heap is frozen out of the garbage collector.

SIGTERM / SIGINT: the arm is disabled (it holds), the loop stops, the arm is closed. When the supervisor
dies, the kernel sends SIGTERM (PR_SET_PDEATHSIG), and the process also sees that its parent is no longer
the supervisor it was started by (one killed before that request took effect). The signal handlers only
append to a list: a handler runs on the main thread between two bytecodes, so one that takes a lock
(``threading.Event.set``) deadlocks when the signal lands while that thread holds the same lock, e.g. inside
``Event.wait`` (the ``signal`` module's documentation warns of it; a storm of signals made it happen here
about one time in four, and a soak run found an orphaned control process deadlocked that way).
A process started with ``--restarted`` comes up disabled with the fault ``control_restarted`` latched.
"""

from __future__ import annotations

import argparse
import gc
import logging
import os
import signal
import sys
import time
from typing import TYPE_CHECKING

from controller.commands import ArmCommand
from server.lifecycle import child_settings, die_with_parent

if TYPE_CHECKING:
    from server.control.loop import ControlLoop

log = logging.getLogger("wpconsole.control")

#: How often the main thread looks for a stop request or a dead supervisor [s].
POLL_S = 0.1


def scheduling(loop: ControlLoop) -> str:
    """How the loop's thread is scheduled, for the operator: SCHED_FIFO and its priority, or normal and why."""
    if loop.rt_priority is None:
        return "normal scheduling (--no-rt)"
    if loop.rt_error is not None:
        return f"normal scheduling ({loop.rt_error})"
    return f"SCHED_FIFO {loop.rt_priority}"


def run(instance: str, restarted: str | None, parent_pid: int) -> int:
    """Serve until a SIGTERM / SIGINT or until the supervisor ``parent_pid`` is gone; 0 after a clean stop."""
    from server.control.build import build_loop, open_arm
    from server.control.io import ControlIO
    from server.ipc import bus

    settings = child_settings()
    try:
        arm = open_arm(settings)
    except Exception as exc:
        print(f"wpconsole control: could not open the {settings.backend!r} backend: {exc}", file=sys.stderr, flush=True)
        return 1
    try:
        loop = build_loop(settings, arm)
        io = ControlIO(
            bus.open_node(),
            instance,
            os.getpid(),
            world_state=loop.world_state,
            clock=time.monotonic,
            console_timeout_s=settings.console_timeout_s,
        )
        loop.io = io
        if restarted:
            loop.add_fault("control_restarted", f"the control process was restarted ({restarted}): reset to go on")
        requested: list[int] = []  # the signals received; appended by the handlers, no lock taken
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda signum, _frame: requested.append(signum))
        sys.setswitchinterval(settings.switch_interval_s)
        gc.collect()
        gc.freeze()
        loop.start()
        loop.wait_tick(0, 2.0)  # the thread has asked for its scheduling before its first tick
        (log.warning if loop.rt_error else log.info)("the control loop runs under %s", scheduling(loop))
        while not requested:
            time.sleep(POLL_S)
            if not loop.running:
                log.error("the control loop thread ended")
                return 1
            if os.getppid() != parent_pid:
                log.error("the supervisor (pid %d) is gone: stopping", parent_pid)
                break
            if (short := loop.budget.warning) is not None:  # logged here, never on the loop's thread
                loop.budget.warning = None
                log.warning("%s", short)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            loop.submit(ArmCommand("disable")).exception(timeout=2.0)
            snap = loop.latest()
            loop.wait_tick(snap.tick + 2 if snap else 2, timeout_s=1.0)  # the recorder sees it disabled
        finally:
            loop.stop()
    finally:
        arm.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m server.control")
    parser.add_argument("instance")
    parser.add_argument("--restarted", default=None, help="why this process replaces an earlier one")
    parser.add_argument("--supervisor-pid", type=int, default=None, help="the parent to stop without (default: ours)")
    args = parser.parse_args(argv)
    die_with_parent()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    # Given by the supervisor: a supervisor killed before die_with_parent() took effect is noticed too.
    return run(args.instance, args.restarted, args.supervisor_pid or os.getppid())
