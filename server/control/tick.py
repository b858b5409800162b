"""One control tick (ARCHITECTURE.md) over any ``hardware.Arm``, and the loop's latches.

One tick: take commands from the inbox (``server.control.inbox``), ``arm.read()``, ``controller.step()``, the safety
guard (finiteness, joint limits, joint speed, watchdog, overruns; ``server.control.guard``), ``arm.command()``,
publish one immutable ``Snapshot`` (latest value wins) and hand it to every subscriber (bounded, never blocking).
Any fault stops the arm (latched safe hold) until an explicit ``ArmCommand("reset")``, which never enables.
``tick()`` runs exactly one tick, for deterministic tests; ``server.control.loop.ControlLoop`` runs it in a thread.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

import numpy as np

from controller.commands import ArmCommand, Command, CommandRefused
from controller.types import ControlRequest, Snapshot, Step
from hardware.backends import RATE_BOUNDS_HZ, WorldTarget
from hardware.base import Arm, ArmError, ArmState, Fault, frozen_array
from server.control.budget import BudgetWatch
from server.control.guard import SetpointGuard, finite_state, hold_step
from server.control.inbox import Applied, Inbox
from server.control.pacing import LoopThread
from server.control.ports import ControllerLike, TickIO
from server.control.timing import LoopTiming
from server.ipc.subscriptions import Subscriptions
from server.settings import OVERRUN_FAULT_AFTER

_new = object.__new__


class LoopTick:
    """The control tick over ``arm`` with ``controller`` at ``rate_hz``, and the loop's latches (module doc).

    clock: monotonic seconds (injectable for tests); sleep: seconds -> None, used when paced;
    overrun_fault_after: this many consecutive overruns fault the loop; watchdog_s: a gap between
    ticks longer than this faults the loop (default max(0.25 s, 50 periods)); stale_after: this many
    ticks without the arm's time advancing while enabled faults it (stale state); rt_priority: run the
    thread under SCHED_FIFO at this priority (1-99) when the OS allows it (``rt_error`` says why not);
    world: the simulated world that world commands go to (None: they are refused).
    Unpaced (headless) loops are ticked by their caller: overruns are counted there but the wall-clock watchdog and the
    overrun fault apply to paced loops only.
    """

    def __init__(
        self,
        arm: Arm,
        controller: ControllerLike,
        *,
        rate_hz: float,
        backend: str,
        paced: bool = True,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        overrun_fault_after: int = OVERRUN_FAULT_AFTER,
        watchdog_s: float | None = None,
        stale_after: int = 50,
        rt_priority: int | None = None,
        world: WorldTarget | None = None,
    ) -> None:
        lo, hi = RATE_BOUNDS_HZ
        if not (math.isfinite(rate_hz) and lo <= rate_hz <= hi):
            raise ValueError(f"rate_hz must be within [{lo:g}, {hi:g}], got {rate_hz!r}")
        if overrun_fault_after < 1:
            raise ValueError(f"overrun_fault_after must be >= 1, got {overrun_fault_after}")
        self.arm = arm
        self.controller = controller
        self.rate_hz = float(rate_hz)
        self.period_s = 1.0 / self.rate_hz
        self.backend = backend
        self.paced = paced
        self.clock = clock
        self.sleep = sleep
        self.overrun_fault_after = overrun_fault_after
        self.watchdog_s = watchdog_s if watchdog_s is not None else max(0.25, 50 * self.period_s)
        self.stale_after = stale_after
        self.rt_priority = rt_priority
        self.rt_error: str | None = None
        self.world = world
        self.guard = SetpointGuard(arm.description, self.period_s)
        self._inbox = Inbox(controller, world, backend, self._apply_action)
        self._subs = Subscriptions()
        self._latest: Snapshot | None = None
        self._timing = LoopTiming(self.rate_hz)
        #: Each stage's time, and the warning when the loop runs short of time (``server.control.budget``).
        self.budget = BudgetWatch()
        self._loop_faults: tuple[Fault, ...] = ()
        self._stopped_by_loop = False
        self._tick = 0
        self._last_start: float | None = None
        self._last_step: Step | None = None
        self._last_cmd: np.ndarray | None = None
        self._consecutive_overruns = 0
        self._last_arm_t: float | None = None
        self._stale_ticks = 0
        self._thread = LoopThread("control-loop")
        self.io: TickIO | None = None

    # --- one tick -------------------------------------------------------------------------------
    def submit(self, command: Command) -> Future[None]:
        """Queue a request, arm action or world value; the returned future resolves after the tick that
        applied it (exception ``CommandRefused`` when the loop refused it, e.g. enable while faulted)."""
        if not isinstance(command, Command):  # type: ignore[arg-type]
            kind = type(command).__name__
            raise TypeError(f"command must be a ControlRequest, ArmCommand or world value, got {kind}")
        return self._inbox.put(command)

    def tick(self) -> Snapshot:
        """Run one tick and return its snapshot."""
        clock, stage = self.clock, self.budget.stage_s
        t0 = clock()
        period = None if self._last_start is None else t0 - self._last_start
        self._last_start = t0
        if self.paced and period is not None and period > self.watchdog_s:
            self._add_fault("watchdog", f"loop stalled: {period * 1e3:.1f} ms between ticks", 0.0)

        if self.io is not None:
            self._exchange(self.io.poll, self)
        request, applied = self._inbox.take()
        t1 = clock()
        state = self.arm.read()
        t2 = clock()
        step = self._step(state, request)  # the controller's stage and the guard's, timed inside

        faults = state.faults + step.faults + self._loop_faults
        if faults and not state.stopped and not self._stopped_by_loop:
            self.arm.stop()
            self._stopped_by_loop = True
        t4 = clock()
        q_out = step.q_cmd_rad if not faults else self._safe_q(state)
        self.arm.command(q_out)
        self._last_cmd = None if (faults or not state.enabled) else step.q_cmd_rad
        self._last_step = step

        t5 = clock()
        compute = t5 - t0
        stage[0] += t1 - t0
        stage[1] += t2 - t1
        stage[4] += t5 - t4
        overrun = compute > self.period_s or (period is not None and period > 2.0 * self.period_s)
        self._consecutive_overruns = self._consecutive_overruns + 1 if overrun else 0
        if self.paced and self._consecutive_overruns == self.overrun_fault_after:
            self._add_fault("overrun", f"{self.overrun_fault_after} consecutive ticks overran the period", state.t_s)
            faults = state.faults + step.faults + self._loop_faults
            if not self._stopped_by_loop:
                self.arm.stop()
                self._stopped_by_loop = True
        if self._timing.record(period, compute, overrun):
            self.budget.check(self._timing.stats, t0)
        self._tick += 1
        # Snapshot's fields set as its frozen dataclass __init__ sets them (it validates nothing), without its eleven
        # object.__setattr__ calls: half the cost
        snap = _new(Snapshot)
        fields = snap.__dict__
        fields["tick"] = self._tick
        fields["t_s"] = state.t_s
        fields["backend"] = self.backend
        fields["arm"] = state
        fields["step"] = step
        fields["enabled"] = state.enabled and not faults
        fields["stopped"] = state.stopped or self._stopped_by_loop
        fields["faults"] = faults
        fields["loop"] = self._timing.stats
        fields["period_s"] = period or 0.0
        fields["compute_s"] = compute
        self._publish(snap, applied)
        stage[5] += clock() - t5
        return snap

    def _step(self, state: ArmState, request: ControlRequest | None) -> Step:
        """The controller's step on ``state`` through the guard; a hold step when either cannot be used."""
        clock, stage = self.clock, self.budget.stage_s
        t2 = clock()
        bad = finite_state(state)
        if bad is not None:
            self._add_fault("bad_state", f"arm reported non-finite {bad}", 0.0)
            step = self._hold_step(state)
            stage[2] += clock() - t2
            return step
        self._watch_staleness(state)
        try:
            step = self.controller.step(state, request, self.period_s)
        except ValueError as exc:
            self._add_fault("controller_error", f"controller refused the state: {exc}", state.t_s)
            step = self._hold_step(state)
        t3 = clock()
        step = self._guard(state, step)
        stage[2] += t3 - t2
        stage[3] += clock() - t3
        return step

    def _publish(self, snap: Snapshot, applied: Applied) -> None:
        """The tick's snapshot out (latest, every subscriber, the other process) and the commands it took answered."""
        self._latest = snap
        self._subs.put(snap)
        for fut, err in applied:
            if err is None:
                fut.set_result(None)
            else:
                fut.set_exception(err)
        if self.io is not None:
            self._exchange(self.io.publish, snap)

    def _exchange(self, call: Callable[[Any], None], arg: object) -> None:
        """One ``TickIO`` call; a failure latches ``ipc_error`` (the arm stops) and never ends the loop."""
        try:
            call(arg)
        except Exception as exc:
            self._add_fault("ipc_error", f"shared-memory exchange failed: {type(exc).__name__}: {exc}", 0.0)

    def _apply_action(self, cmd: ArmCommand) -> Exception | None:
        try:
            if cmd.action == "enable":
                return self._enable()
            if cmd.action == "disable":
                self.arm.disable()
            elif cmd.action == "stop":
                self.arm.stop()
                self._stopped_by_loop = True
            elif cmd.action == "reset":
                self.arm.reset()
                self.controller.reset()
                self._loop_faults = ()
                self._stopped_by_loop = False
                self._consecutive_overruns = 0
                self._stale_ticks = 0
        except ArmError as exc:
            return CommandRefused(f"{cmd.action} refused by the arm: {exc}")
        return None

    def _enable(self) -> Exception | None:
        snap = self._latest
        if self._stopped_by_loop or (snap is not None and snap.stopped):
            return CommandRefused("enable refused: the arm is stopped; reset first")
        if self._loop_faults or (snap is not None and snap.faults):
            return CommandRefused("enable refused: faults are active; reset first")
        payload = self.controller.payload_problem()
        if payload is not None:
            return CommandRefused(payload)
        self.arm.enable()
        return None

    def add_fault(self, code: str, message: str, t_s: float = 0.0) -> None:
        """Latch a loop fault (loop thread only, e.g. from ``TickIO.poll``): the tick stops the arm."""
        self._add_fault(code, message, t_s)

    def _add_fault(self, code: str, message: str, t_s: float) -> None:
        if any(f.code == code for f in self._loop_faults):
            return
        self._loop_faults = (*self._loop_faults, Fault(code, message, t_s, "loop"))

    def _watch_staleness(self, state: ArmState) -> None:
        if state.enabled and self._last_arm_t is not None and state.t_s <= self._last_arm_t:
            self._stale_ticks += 1
            if self._stale_ticks == self.stale_after:
                self._add_fault("stale_state", f"arm time did not advance for {self.stale_after} ticks", state.t_s)
        else:
            self._stale_ticks = 0
        self._last_arm_t = state.t_s

    def _guard(self, state: ArmState, step: Step) -> Step:
        """Last line of defence on the joint set-points (``server.control.guard``): a refusal latches and holds."""
        problem = self.guard.check(state, step.q_cmd_rad, self._last_cmd)
        if problem is None:
            return step
        self._add_fault(*problem, state.t_s)
        return self._hold_step(state, step)

    def _safe_q(self, state: ArmState) -> np.ndarray:
        """The set-point sent while faulted: the measured pose when finite, else the last command."""
        if np.all(np.isfinite(state.q_rad)):
            return state.q_rad
        if self._last_step is not None:
            return self._last_step.q_cmd_rad
        return frozen_array(self.arm.description.home_q_rad)

    def _hold_step(self, state: ArmState, like: Step | None = None) -> Step:
        """A Step that holds the arm where it is (used when the controller's output cannot be used)."""
        return hold_step(like or self._last_step, self._safe_q(state), self.controller.mode, self.controller.gains)
