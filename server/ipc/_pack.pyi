"""Type stubs of the state sample's C kernel (server/ipc/_pack.c)."""

from collections.abc import Sequence
from typing import SupportsFloat, SupportsIndex

import numpy as np

#: What struct's 'd' takes as one double (a float, an int, a numpy scalar).
Number = SupportsFloat | SupportsIndex
#: One field's value: a number, numbers, a 1-D C-contiguous float64 array, or None (the field's slots zero).
Value = Number | Sequence[Number] | np.ndarray | memoryview | None

def pack_floats(
    out: bytearray | memoryview | object, offset: int, layout: tuple[tuple[str, int], ...], values: Sequence[Value], /
) -> None: ...
