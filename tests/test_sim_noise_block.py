"""The simulated sensors' noise, drawn ``NOISE_ROWS`` samples at a time, is the sequence one draw per sample gives:
the same numbers in the same order, across refills (issue 20: one generator call per 256 ticks, not per tick)."""

from __future__ import annotations

import numpy as np

from hardware.description import workpartner_description
from hardware.sim.drive import DriveBank
from hardware.sim.readout import FT_BIAS_N, NOISE_ROWS, Readout


def test_the_noise_rows_are_the_draws_one_per_sample() -> None:
    desc = workpartner_description()
    readout = Readout(DriveBank(desc, np.ones(desc.nq)), np.random.default_rng(7), ft_sensor=True)
    rows = np.array([readout.next_noise().copy() for _ in range(2 * NOISE_ROWS + 5)])  # two refills and a bit
    rng = np.random.default_rng(7)
    rng.uniform(-FT_BIAS_N, FT_BIAS_N, 3)  # the bias, drawn at construction
    per_sample = np.array([rng.standard_normal(desc.nq + 6) for _ in range(len(rows))])
    assert rows.tobytes() == per_sample.tobytes()
