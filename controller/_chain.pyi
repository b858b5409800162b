"""Type stubs of the compiled serial-chain kinematics (controller/_chain.c)."""

from typing import Any

def fk(chain: Any, q: Any, p_out: Any, J_out: Any, R_out: Any, /) -> bytes | None: ...
def within(x: Any, lo: list[float], hi: Any, /) -> bool: ...
def dls3(
    chain: Any, target: Any, q_start: Any, lo: Any, hi: Any,
    settings: tuple[float, int, float, float, float, float, float], start_p: Any, start_J: Any, /,
) -> tuple[list[float], list[float], int, float, int]: ...  # fmt: skip
def damped_force3(J: Any, tau: Any, lam2: float, tau2: Any = ..., /) -> list[float] | None: ...
def state_usable(q: Any, dq: Any, current: Any, wrench: Any, nq: int, t_s: float, /) -> bool: ...
def reach3(
    chain: Any, target: Any, q_prev: Any, q_min: Any, q_max: Any, margin_rad: float,
    settings: tuple[float, int, float, float, float, float, float], start_p: Any, start_J: Any, max_step: Any, /,
) -> tuple[list[float], int, float, int, float, list[float]]: ...  # fmt: skip
def observer_terms(chain: Any, q: Any, dq: Any, /) -> tuple[list[float], list[float], list[float]]: ...
def current_force(
    chain: Any, q: Any, dq: Any, current: Any, J: Any, lists: tuple[Any, ...], w: list[float] | None, va: float,
    inv: float, gain: float, dt: float, moving: float, started: bool, lam2: float, alpha: float, force: Any, /,
) -> tuple[bool, list[float] | None]: ...  # fmt: skip
def sensor_force(R: Any, wrench: Any, bias: list[float], weight: list[float], force: Any, alpha: float, /) -> bytes: ...
def collision_residual(
    J: Any, tau: Any, blind: Any, f: Any, lam2: float, margin: float, floor_nm: float, override: Any, filt: list[float],
    alpha: float, /,
) -> tuple[tuple[float, ...], tuple[float, ...], int] | None: ...  # fmt: skip
