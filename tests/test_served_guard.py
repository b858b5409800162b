"""The loop's state and set-point checks on their fast paths (issue 20): the one-sum finiteness test of an ``ArmState``
and the one-pass range test of a set-point give the answers of the field-by-field checks, also where the fast path
cannot decide (finite values whose sum overflows, a NaN beside a joint out of range)."""

from __future__ import annotations

import numpy as np
import pytest

from hardware.base import ArmState, frozen_array
from hardware.description import workpartner_description
from server.control.guard import SetpointGuard, finite_state


def _state(**fields: object) -> ArmState:
    desc = workpartner_description()
    zeros = frozen_array(np.zeros(desc.nq))
    base: dict[str, object] = dict(t_s=1.0, q_rad=frozen_array(desc.home_q_rad), dq_rad_s=zeros, current_a=zeros,
                                   wrench=frozen_array(np.zeros(6)), enabled=True, stopped=False)  # fmt: skip
    base.update(fields)
    return ArmState(**base)  # type: ignore[arg-type]


def test_finite_values_whose_sum_overflows_are_finite() -> None:
    huge = frozen_array(np.full(5, 1e308))
    assert finite_state(_state(q_rad=huge, dq_rad_s=huge, current_a=huge)) is None
    assert finite_state(_state(wrench=frozen_array(np.full(6, -1e308)))) is None


@pytest.mark.parametrize("field", ["q_rad", "dq_rad_s", "current_a", "wrench", "t_s"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_field_is_named_first_in_field_order(field: str, bad: float) -> None:
    n = 6 if field == "wrench" else 5
    value: object = bad if field == "t_s" else frozen_array(np.where(np.arange(n) == 2, bad, 0.0))
    assert finite_state(_state(**{field: value})) == field
    if field != "q_rad":  # an earlier field also bad: that one is named
        q = frozen_array(np.full(5, np.nan))
        assert finite_state(_state(q_rad=q, **{field: value})) == "q_rad"


def test_without_a_wrench_the_other_fields_decide() -> None:
    assert finite_state(_state(wrench=None)) is None
    assert finite_state(_state(wrench=None, current_a=frozen_array([0.0, 0.0, np.nan, 0.0, 0.0]))) == "current_a"


def test_a_set_point_out_of_range_is_non_finite_first_then_the_first_joint_outside() -> None:
    desc = workpartner_description()
    guard = SetpointGuard(desc, 0.001)
    idle = _state(enabled=False)
    q = np.array(desc.home_q_rad)
    beyond = q.copy()
    beyond[1] = 1e300  # finite, far outside
    assert guard.check(idle, beyond, None) == ("guard_joint_limit", "set-point of shoulder_pitch outside its limits: "
                                               f"{1e300:.4f} rad")  # fmt: skip
    beyond[3] = np.nan  # a NaN after the joint outside: still non-finite first
    assert guard.check(idle, beyond, None)[0] == "guard_nonfinite"  # type: ignore[index]
    inf = q.copy()
    inf[4] = np.inf
    assert guard.check(idle, inf, None)[0] == "guard_nonfinite"  # type: ignore[index]
    assert guard.check(idle, q[:4], None)[0] == "guard_nonfinite"  # type: ignore[index]  # ill-shaped
    assert guard.check(idle, q, None) is None
