"""The control process: the arm, the controller and the loop, and nothing else (no HTTP, viser, JSON or files).

Started by the supervisor (``server.supervisor``) as ``python -m server.control INSTANCE [--restarted REASON]``
with the settings as JSON in ``WPCONSOLE_CHILD_SETTINGS``. It talks to the other processes only through
the shared-memory services of ``server.ipc.bus``. The loop thread runs under SCHED_FIFO where allowed;
the start-up heap is frozen out of the garbage collector. SIGTERM / SIGINT: the arm is disabled (it holds),
the loop stops, the arm is closed. When the supervisor dies, the kernel sends SIGTERM (PR_SET_PDEATHSIG).
A process started with ``--restarted`` comes up disabled with the fault ``control_restarted`` latched.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import gc
import logging
import os
import signal
import sys
import threading
import time

from controller.types import ArmCommand
from server.settings import Settings

log = logging.getLogger("wpconsole.control")

SETTINGS_ENV = "WPCONSOLE_CHILD_SETTINGS"
_PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """Ask the kernel to send ``sig`` when the parent process dies (Linux; ignored elsewhere)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)


def child_settings() -> Settings:
    """The settings the supervisor handed down (the token travels separately, in ``WPCONSOLE_TOKEN``)."""
    return Settings.model_validate_json(os.environ[SETTINGS_ENV])


def run(instance: str, restarted: str | None) -> int:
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
        done = threading.Event()
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: done.set())
        sys.setswitchinterval(settings.switch_interval_s)
        gc.collect()
        gc.freeze()
        loop.start()
        while not done.wait(0.5):
            if not loop.running:
                log.error("the control loop thread ended")
                return 1
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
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
    args = parser.parse_args(argv)
    die_with_parent()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    return run(args.instance, args.restarted)
