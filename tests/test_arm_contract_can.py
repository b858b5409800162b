"""The ``hardware.Arm`` contract (tests/arm_contract.py) on ``ElmoArm`` over emulated drives (can-sim):
WorkPartner in IP mode, SimPartner on drives that offer only profile position mode."""

from __future__ import annotations

from collections.abc import Callable

import pytest
from arm_contract import ALL_CHECKS, ArmFactory, ContractConfig

from hardware.description import simpartner_description, workpartner_description
from hardware.elmo import open_can_sim

CFG = ContractConfig(period_s=0.004)
CASES: dict[str, tuple[ArmFactory, ContractConfig]] = {
    "workpartner-ip": (lambda: open_can_sim(workpartner_description(), seed=1), CFG),
    "simpartner-pp": (lambda: open_can_sim(simpartner_description(), seed=2, profile_position_only=True), CFG),
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("check", ALL_CHECKS, ids=lambda c: c.__name__)
def test_contract(check: Callable[[ArmFactory, ContractConfig], None], case: str) -> None:
    make_arm, cfg = CASES[case]
    check(make_arm, cfg)
