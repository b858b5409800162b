"""The ``hardware.Arm`` contract (tests/arm_contract.py) on ``SimArm`` (both arms, 1 kHz and a 4 ms CAN period)
and on ``IdealArm`` (the controller tests' perfect position servo)."""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest
from arm_contract import ALL_CHECKS, ArmFactory, ContractConfig

from hardware.description import simpartner_description, workpartner_description
from hardware.ideal import IdealArm
from hardware.sim import SimArm

CASES: dict[str, tuple[ArmFactory, ContractConfig]] = {
    "workpartner-1ms": (lambda: SimArm(workpartner_description(), seed=1), ContractConfig()),
    "simpartner-1ms": (lambda: SimArm(simpartner_description(), seed=2), ContractConfig()),
    "workpartner-4ms": (
        lambda: SimArm(workpartner_description(), control_period_s=0.004, seed=3),
        ContractConfig(period_s=0.004),
    ),
    "ideal-1ms": (lambda: IdealArm(workpartner_description()), ContractConfig()),
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("check", ALL_CHECKS, ids=lambda c: c.__name__)
def test_contract(check: Callable[[ArmFactory, ContractConfig], None], case: str) -> None:
    make_arm, cfg = CASES[case]
    check(make_arm, cfg)


class _FollowsWhileDisabled(SimArm):
    """A broken arm: it is always enabled underneath (disable/stop do not hold)."""

    def disable(self) -> None:
        pass

    def stop(self) -> None:
        self._stopped = True


class _ResetEnables(SimArm):
    """A broken arm: reset() re-enables."""

    def reset(self) -> None:
        super().reset()
        self.enable()


class _BlockingEnable(SimArm):
    """A broken arm: enable() waits for the drives (as the CAN driver's SDO walk once did)."""

    def enable(self) -> None:
        time.sleep(0.01)
        super().enable()


@pytest.mark.parametrize(
    ("broken", "check"),
    [
        (_FollowsWhileDisabled, "check_disable_holds"),
        (_FollowsWhileDisabled, "check_stop_latches_and_ignores"),
        (_ResetEnables, "check_reset_clears_but_does_not_enable"),
        (_ResetEnables, "check_state_changes_return_at_once"),
        (_BlockingEnable, "check_state_changes_return_at_once"),
    ],
)
def test_contract_catches_a_broken_arm(broken: type[SimArm], check: str) -> None:
    fn = {c.__name__: c for c in ALL_CHECKS}[check]
    with pytest.raises(AssertionError):
        fn(lambda: broken(simpartner_description()), ContractConfig())
