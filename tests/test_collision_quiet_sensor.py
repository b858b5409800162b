"""No false collision with the wrist sensor (issue 23): 75 s of each mode with hand pushes up to 60 N,
payloads within the tolerance and the fixtures' walls (tests/collision_quiet.py; with the other source's file: ten
minutes of sim time)."""

from __future__ import annotations

import pytest
from collision_quiet import MODES, quiet_run


@pytest.mark.parametrize("mode", MODES)
def test_75_s_of_hand_pushes_payloads_and_walls_raise_no_collision(mode: str) -> None:
    quiet_run(mode, "sensor")
