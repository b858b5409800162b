"""hardware.base.frozen_array and frozen3: the tick's read-only arrays. The fast paths (a flat list or tuple, a 1-D
float64 array: an array over immutable bytes) give what ``np.array(values, dtype=float)`` gives, and every other input
goes to numpy, with numpy's errors."""

from __future__ import annotations

import numpy as np
import pytest

from hardware.base import frozen3, frozen_array

SAME_AS_NUMPY = [
    [1.0, 2.0, 3.0],
    (1, 2),  # ints become floats
    [True, 0.5],
    [float("nan"), float("inf"), -0.0],
    [None],  # numpy's NaN
    ["1.5"],  # numpy parses it; struct refuses, so numpy answers
    list(range(16)),
    list(range(17)),  # beyond the packers: numpy
    [],
    np.arange(5.0),
    np.arange(10.0)[::2],  # strided
    np.arange(4),  # int64: numpy converts
    np.eye(3),  # 2-D: numpy
    3.0,
    [[1, 2], [3, 4]],
]


@pytest.mark.parametrize("values", SAME_AS_NUMPY, ids=repr)
def test_a_frozen_array_is_numpys_float64_copy_and_read_only(values: object) -> None:
    got, want = frozen_array(values), np.array(values, dtype=float)
    assert got.dtype == np.float64 and got.shape == want.shape
    assert np.array_equal(got, want, equal_nan=True)
    assert np.array_equal(np.signbit(got), np.signbit(want))
    assert not got.flags.writeable
    with pytest.raises(ValueError):
        got[...] = 0.0


def test_a_frozen_array_is_a_copy() -> None:
    source = np.arange(3.0)
    frozen = frozen_array(source)
    source[0] = 9.0
    assert frozen.tolist() == [0.0, 1.0, 2.0]


@pytest.mark.parametrize("bad", [["x"], [1.0, [2.0]]], ids=repr)
def test_what_numpy_refuses_it_refuses(bad: object) -> None:
    with pytest.raises(ValueError):
        np.array(bad, dtype=float)
    with pytest.raises(ValueError):
        frozen_array(bad)


def test_frozen3_is_three_floats_read_only() -> None:
    a = frozen3(1.0, -0.0, 2.5)
    assert a.dtype == np.float64 and a.shape == (3,) and a.tolist() == [1.0, -0.0, 2.5]
    assert np.signbit(a[1]) and not a.flags.writeable
