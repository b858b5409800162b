"""The ``hardware.Arm`` contract, as plain functions any backend's test file can run.

Each ``check_*(make_arm, cfg)`` builds a fresh arm with ``make_arm()`` (a zero-argument factory returning
an object implementing ``hardware.Arm``, disabled and healthy), exercises one rule of the seam, asserts with
numbers, and closes the arm. ``ALL_CHECKS`` lists them all. Use from a backend's test file (pytest
puts ``tests/`` on ``sys.path``, so the module imports as ``arm_contract``)::

    import pytest
    from arm_contract import ALL_CHECKS, ContractConfig

    @pytest.mark.parametrize("check", ALL_CHECKS, ids=lambda c: c.__name__)
    def test_contract(check):
        check(lambda: MyArm(...), ContractConfig(period_s=0.004))

Time: the checks advance the arm only through ``command()`` (one call = one control period
``cfg.period_s``), as a loop would; they never sleep. A backend whose ``command()`` does not advance time
by itself (a real bus) must pace inside ``command()`` or its factory must provide a virtual clock.

State changes: ``enable()``, ``disable()``, ``stop()`` and ``reset()`` are requests that return at once
(``STATE_CHANGE_RETURN_S``); their progress shows in ``read()``: ``enabled`` turns True within
``STATE_CHANGE_S`` of ticks after ``enable()`` (a CAN arm walks its drives one step per SYNC), ``stopped``
turns False within ``STATE_CHANGE_S`` after ``reset()``, which never enables.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from hardware.base import Arm, ArmError, ArmState

ArmFactory = Callable[[], Arm]
#: A state change request returns within this [s] (nothing waits on a bus or the drives).
STATE_CHANGE_RETURN_S = 1e-3
#: Within this much arm time [s] of ticks a requested enable or reset shows in read().
STATE_CHANGE_S = 1.0


@dataclass(frozen=True)
class ContractConfig:
    """Tolerances of the contract for one backend.

    period_s: control period of one ``command()`` [s]; move_rad: size of the small move per joint [rad];
    move_s: its ramp duration [s]; settle_s: time allowed to settle after the ramp [s]; track_tol_rad:
    final tracking error allowed [rad]; hold_tol_rad: drift allowed while holding [rad].
    """

    period_s: float = 0.001
    move_rad: float = 0.02
    move_s: float = 0.5
    settle_s: float = 0.5
    track_tol_rad: float = 2e-3
    hold_tol_rad: float = 1e-3


def _ticks(seconds: float, cfg: ContractConfig) -> int:
    return max(1, round(seconds / cfg.period_s))


def _run(arm: Arm, q_rad: np.ndarray, seconds: float, cfg: ContractConfig) -> ArmState:
    """Command the same set-point for ``seconds``; return the last state."""
    for _ in range(_ticks(seconds, cfg)):
        arm.command(q_rad)
    return arm.read()


def _move_target(arm: Arm, q_rad: np.ndarray, cfg: ContractConfig) -> np.ndarray:
    """q plus ``move_rad`` on every joint, away from the nearer limit."""
    desc = arm.description
    lo = np.array([j.q_min_rad for j in desc.joints])
    hi = np.array([j.q_max_rad for j in desc.joints])
    sign = np.where(hi - q_rad >= q_rad - lo, 1.0, -1.0)
    return q_rad + sign * cfg.move_rad


def _away(arm: Arm, q_rad: np.ndarray, cfg: ContractConfig) -> np.ndarray:
    """A set-point ten small moves away (to show that it is ignored)."""
    return q_rad + 10.0 * (_move_target(arm, q_rad, cfg) - q_rad)


def _ramp(arm: Arm, q_from: np.ndarray, q_to: np.ndarray, cfg: ContractConfig) -> float:
    """Ramp the set-point from q_from to q_to over ``move_s``; return the largest tracking error [rad]."""
    n = _ticks(cfg.move_s, cfg)
    worst = 0.0
    for k in range(1, n + 1):
        target = q_from + (q_to - q_from) * (k / n)
        arm.command(target)
        worst = max(worst, float(np.max(np.abs(arm.read().q_rad - target))))
    return worst


def _until(arm: Arm, done: Callable[[ArmState], bool], cfg: ContractConfig, what: str) -> tuple[int, ArmState]:
    """Hold the measured pose tick by tick until ``done(read())``; (ticks taken, state). Fails after
    ``STATE_CHANGE_S`` of arm time."""
    s = arm.read()
    for k in range(_ticks(STATE_CHANGE_S, cfg) + 1):
        if done(s):
            return k, s
        arm.command(s.q_rad)
        s = arm.read()
    raise AssertionError(f"{what} not shown within {STATE_CHANGE_S} s: {s}")


def _enable(arm: Arm, cfg: ContractConfig) -> ArmState:
    """Request enable and tick until read() shows it."""
    arm.enable()
    return _until(arm, lambda s: s.enabled, cfg, "enabled")[1]


def _reset(arm: Arm, cfg: ContractConfig) -> ArmState:
    """Request reset and tick until the stop latch is clear."""
    arm.reset()
    return _until(arm, lambda s: not s.stopped, cfg, "reset (stopped False)")[1]


def _timed(call: Callable[[], None]) -> float:
    t0 = time.perf_counter()
    call()
    return time.perf_counter() - t0


def _enable_and_move(arm: Arm, cfg: ContractConfig) -> np.ndarray:
    """Enable, hold a moment, do the small move; return the pose reached."""
    _enable(arm, cfg)
    q0 = arm.read().q_rad.copy()
    _run(arm, q0, 0.1, cfg)
    target = _move_target(arm, q0, cfg)
    _ramp(arm, q0, target, cfg)
    return _run(arm, target, cfg.settle_s, cfg).q_rad.copy()


def _assert_vector(name: str, a: object, n: int) -> None:
    assert isinstance(a, np.ndarray), f"{name} is {type(a).__name__}, not an ndarray"
    assert a.shape == (n,), f"{name} shape {a.shape}, expected ({n},)"
    assert a.dtype == np.float64, f"{name} dtype {a.dtype}"
    assert np.all(np.isfinite(a)), f"{name} not finite: {a}"
    assert not a.flags.writeable, f"{name} must be read-only"


def check_read_shapes(make_arm: ArmFactory, cfg: ContractConfig = ContractConfig()) -> None:
    """read(): arrays (nq,) float64 finite read-only, wrench None or (6,), time finite and advancing."""
    arm = make_arm()
    try:
        n = arm.description.nq
        s0 = arm.read()
        for s in (s0, _run(arm, s0.q_rad, 10 * cfg.period_s, cfg)):
            _assert_vector("q_rad", s.q_rad, n)
            _assert_vector("dq_rad_s", s.dq_rad_s, n)
            _assert_vector("current_a", s.current_a, n)
            if s.wrench is not None:
                _assert_vector("wrench", s.wrench, 6)
            assert isinstance(s.t_s, float) and math.isfinite(s.t_s)
            assert isinstance(s.enabled, bool) and isinstance(s.stopped, bool)
            assert isinstance(s.faults, tuple)
        s1 = arm.read()
        assert s1.t_s > s0.t_s, f"time did not advance over 10 commands: {s0.t_s} -> {s1.t_s}"
    finally:
        arm.close()


def check_starts_disabled_and_holds(make_arm: ArmFactory, cfg: ContractConfig = ContractConfig()) -> None:
    """A new arm is disabled, not stopped, healthy, and ignores set-points (holds its pose)."""
    arm = make_arm()
    try:
        s0 = arm.read()
        assert not s0.enabled and not s0.stopped and s0.faults == ()
        s1 = _run(arm, _away(arm, s0.q_rad, cfg), 0.3, cfg)
        drift = float(np.max(np.abs(s1.q_rad - s0.q_rad)))
        assert drift <= cfg.hold_tol_rad, f"disabled arm moved {drift:.2e} rad"
        assert not s1.enabled
    finally:
        arm.close()


def check_enable_follows_small_move(make_arm: ArmFactory, cfg: ContractConfig = ContractConfig()) -> None:
    """enable() holds the current pose; a small ramp is then followed to within track_tol_rad."""
    arm = make_arm()
    try:
        q0 = arm.read().q_rad.copy()
        _enable(arm, cfg)
        s = _run(arm, q0, 0.2, cfg)
        assert s.enabled and not s.stopped and s.faults == ()
        drift = float(np.max(np.abs(s.q_rad - q0)))
        assert drift <= cfg.hold_tol_rad, f"enabled arm drifted {drift:.2e} rad from its pose"
        target = _move_target(arm, q0, cfg)
        worst = _ramp(arm, q0, target, cfg)
        assert worst <= 5 * cfg.track_tol_rad, f"tracking error during the ramp {worst:.2e} rad"
        s = _run(arm, target, cfg.settle_s, cfg)
        err = float(np.max(np.abs(s.q_rad - target)))
        assert err <= cfg.track_tol_rad, f"final error {err:.2e} rad after the move"
        moved = float(np.min(np.abs(s.q_rad - q0)))
        assert moved >= 0.5 * cfg.move_rad, f"a joint moved only {moved:.2e} rad"
    finally:
        arm.close()


def check_disable_holds(make_arm: ArmFactory, cfg: ContractConfig = ContractConfig()) -> None:
    """disable(): enabled False, the pose is held, set-points are ignored."""
    arm = make_arm()
    try:
        q1 = _enable_and_move(arm, cfg)
        arm.disable()
        s = _run(arm, _away(arm, q1, cfg), 0.3, cfg)
        assert not s.enabled and not s.stopped
        drift = float(np.max(np.abs(s.q_rad - q1)))
        assert drift <= cfg.hold_tol_rad, f"disabled arm moved {drift:.2e} rad"
    finally:
        arm.close()


def check_stop_latches_and_ignores(make_arm: ArmFactory, cfg: ContractConfig = ContractConfig()) -> None:
    """stop(): stopped and disabled at once, holds, ignores set-points, stays latched."""
    arm = make_arm()
    try:
        q1 = _enable_and_move(arm, cfg)
        arm.stop()
        s = arm.read()
        assert s.stopped and not s.enabled
        s = _run(arm, _away(arm, q1, cfg), 0.5, cfg)
        assert s.stopped and not s.enabled, "stop latch cleared by itself"
        drift = float(np.max(np.abs(s.q_rad - q1)))
        assert drift <= cfg.hold_tol_rad, f"stopped arm moved {drift:.2e} rad"
    finally:
        arm.close()


def check_enable_while_stopped_raises(make_arm: ArmFactory, cfg: ContractConfig = ContractConfig()) -> None:
    """enable() while the stop latch is set raises ArmError and leaves the arm stopped and disabled."""
    arm = make_arm()
    try:
        arm.stop()
        _run(arm, arm.read().q_rad, 0.05, cfg)
        with pytest.raises(ArmError):
            arm.enable()
        s = _run(arm, arm.read().q_rad, 0.05, cfg)
        assert s.stopped and not s.enabled
    finally:
        arm.close()


def check_reset_clears_but_does_not_enable(make_arm: ArmFactory, cfg: ContractConfig = ContractConfig()) -> None:
    """reset() after a stop clears the latch, leaves the arm disabled and holding; enable() then works."""
    arm = make_arm()
    try:
        q1 = _enable_and_move(arm, cfg)
        arm.stop()
        _run(arm, q1, 0.2, cfg)
        arm.reset()
        away = _away(arm, q1, cfg)
        for _ in range(_ticks(0.3, cfg)):  # the reset's progress never enables, nor follows
            arm.command(away)
            s = arm.read()
            assert not s.enabled, "reset enabled the arm"
        assert not s.stopped and not s.enabled and s.faults == ()
        drift = float(np.max(np.abs(s.q_rad - q1)))
        assert drift <= cfg.hold_tol_rad, f"reset arm moved {drift:.2e} rad"
        _enable(arm, cfg)
        q2 = arm.read().q_rad.copy()
        target = _move_target(arm, q2, cfg)
        _ramp(arm, q2, target, cfg)
        s = _run(arm, target, cfg.settle_s, cfg)
        assert s.enabled
        err = float(np.max(np.abs(s.q_rad - target)))
        assert err <= cfg.track_tol_rad, f"after reset + enable the move ended {err:.2e} rad off"
    finally:
        arm.close()


def check_command_rejects_bad_input(make_arm: ArmFactory, cfg: ContractConfig = ContractConfig()) -> None:
    """command() with a wrong shape or a non-finite value raises ValueError and moves nothing."""
    arm = make_arm()
    try:
        _enable(arm, cfg)
        q0 = _run(arm, arm.read().q_rad, 0.05, cfg).q_rad.copy()
        n = arm.description.nq
        bad_nan = q0.copy()
        bad_nan[0] = math.nan
        bad_inf = q0.copy()
        bad_inf[-1] = math.inf
        for bad in (np.zeros(n + 1), np.zeros((n, 1)), bad_nan, bad_inf):
            with pytest.raises(ValueError):
                arm.command(bad)
        s = _run(arm, q0, 0.05, cfg)
        assert s.enabled and s.faults == ()
        drift = float(np.max(np.abs(s.q_rad - q0)))
        assert drift <= cfg.hold_tol_rad
    finally:
        arm.close()


def check_close_idempotent(make_arm: ArmFactory, cfg: ContractConfig = ContractConfig()) -> None:
    """close() disables and may be called again without error."""
    arm = make_arm()
    _enable(arm, cfg)
    _run(arm, arm.read().q_rad, 0.05, cfg)
    arm.close()
    arm.close()
    assert not arm.read().enabled


def check_state_changes_return_at_once(make_arm: ArmFactory, cfg: ContractConfig = ContractConfig()) -> None:
    """enable(), disable(), stop(), reset() return within STATE_CHANGE_RETURN_S (the best of 3 rounds: a
    loaded machine may preempt any single call); progress shows in read(): enabled within STATE_CHANGE_S after
    enable, stopped False within STATE_CHANGE_S after reset (never enabled by it); enabled stays True while
    nothing is requested."""
    arm = make_arm()
    took: dict[str, list[float]] = {"enable": [], "disable": [], "stop": [], "reset": []}
    try:
        arm.command(arm.read().q_rad)
        for _ in range(3):
            took["enable"].append(_timed(arm.enable))
            k, s = _until(arm, lambda s: s.enabled, cfg, "enabled after enable()")
            assert k * cfg.period_s <= STATE_CHANGE_S and not s.stopped and s.faults == ()
            s = _run(arm, s.q_rad, 0.1, cfg)
            assert s.enabled, "enabled went away by itself"
            took["disable"].append(_timed(arm.disable))
            _until(arm, lambda s: not s.enabled, cfg, "disabled after disable()")
            _enable(arm, cfg)
            took["stop"].append(_timed(arm.stop))
            s = arm.read()
            assert s.stopped and not s.enabled, "stop() must show at once"
            _run(arm, s.q_rad, 0.1, cfg)
            took["reset"].append(_timed(arm.reset))
            _k, s = _until(arm, lambda s: not s.stopped, cfg, "stop latch cleared after reset()")
            assert not s.enabled and s.faults == ()
            s = _run(arm, s.q_rad, 0.2, cfg)
            assert not s.enabled and not s.stopped, "reset enabled the arm"
        slow = {name: f"{1e3 * min(t):.2f} ms" for name, t in took.items() if min(t) > STATE_CHANGE_RETURN_S}
        assert not slow, f"state changes must return at once (<= {1e3 * STATE_CHANGE_RETURN_S:g} ms): {slow}"
    finally:
        arm.close()


ALL_CHECKS: tuple[Callable[[ArmFactory, ContractConfig], None], ...] = (
    check_read_shapes,
    check_starts_disabled_and_holds,
    check_enable_follows_small_move,
    check_disable_holds,
    check_stop_latches_and_ignores,
    check_enable_while_stopped_raises,
    check_reset_clears_but_does_not_enable,
    check_command_rejects_bad_input,
    check_close_idempotent,
    check_state_changes_return_at_once,
)
