"""Type stubs of the controller's C kernel (controller/_kernel.c)."""

def observer_joints(
    q: list[float], dq: list[float], cur: list[float], k: list[float], g: list[float], p: list[float],
    ct: list[float], Jx: list[float], Jy: list[float], Jz: list[float], w: tuple[float, float, float] | None,
    refl: list[float], coulomb: list[float], viscous: list[float], band: list[float], memory: list[float],
    play: list[float], d: list[float], anchor: list[float], blind: list[float], tau: list[float],
    integral: list[float], p0: list[float], r: list[float], v_f: list[float],
    va: float, inv: float, gain: float, dt_s: float, moving: float, started: bool, /,
) -> bool: ...  # fmt: skip
