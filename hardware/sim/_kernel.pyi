"""Type stubs of the simulated arm's C kernel (hardware/sim/_kernel.c)."""

from typing import Any

def drive_update(
    constants: bytes, ref_start: list[float], dref: list[float], ff_a: list[float], integ: list[float],
    i2t: list[float], folded: list[bool], limit_a: list[float], q: list[float], v: list[float], frac: float, dt: float,
) -> tuple[list[float], list[float], list[float], list[float], bool]: ...  # fmt: skip
def dynamics_step(
    constants: bytes, q: list[float], v: list[float], z: list[float], stop_nm: list[float], tau_nm: list[float],
    relax: list[float] | None, dt: float, friction: bool, stops: bool, aba: Any, model: Any, data: Any,
    q_arr: Any, v_arr: Any, tau_buffer: Any, state: Any,
) -> tuple[list[float] | None, list[float] | None, list[float] | None]: ...  # fmt: skip
