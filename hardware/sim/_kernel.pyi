"""Type stubs of the simulated arm's C kernel (hardware/sim/_kernel.c)."""

from typing import Any

def drive_update(*args: Any) -> tuple[list[float], list[float], list[float], list[float], bool]:
    """(constants, ref_start, dref, ff_a, integ, i2t, folded, limit_a, q, v, frac, dt) -> (tau, current, error,
    encoder, folds)."""

def dynamics_step(*args: Any) -> tuple[list[float] | None, list[float] | None, list[float] | None]:
    """(constants, q, v, z, stop_nm, relax, friction, stops, aba and its 5 arguments (RigidArm.aba_call), state,
    tau_nm, dt) -> (friction_nm, stop_nm, relax)."""

def period(*args: Any) -> tuple[Any, ...]:
    """(drive arguments, joint arguments, substeps, dt, t_s, contact) -> ((friction_nm, stop_nm, relax), current,
    error, encoder, folds, mean_current, velocity, encoder_end)."""

def readout(*args: Any) -> bytes:
    """(q_enc, dq, mean_current, noise, lsb, current_noise_a, ft_noise, ft_bias, force_ee) -> the packed floats."""

def follow(*args: Any) -> tuple[Any, ...]:
    """(drive arguments, ref, v_ff, tau_ff, setpoint constants, q_cmd, period_s, joint arguments, substeps, dt, t_s,
    stop_margin, contact, drive state, folded, following_error, outputs) -> ((friction_nm, stop_nm, relax), current,
    error, encoder, folds, mean_current, velocity, encoder_end, no_fault, (p, total, force_ee, J, sample) | None)."""

def rt_times(rt: Any, f: Any) -> list[float]:
    """R^T f (RT a C-contiguous (3, 3), f (3,)) as the follow kernel computes it where it equals numpy's matmul."""

def aba(chain: Any, out: Any, q: Any, v: Any, tau: Any) -> Any:
    """Joint accelerations (n,) of a chain (hardware.chain.pack_chain, armature appended) into ``out``, returned."""

def hand(chain: Any, q: Any, p_out: Any, rt_out: Any, j_like: Any) -> Any:
    """The hand's position into p_out (3,), R^T into rt_out (3, 3); with j_like a new (6, n) Jacobian, else None."""

def position(chain: Any, q: Any, outs: tuple[Any, Any]) -> None:
    """``hand`` without the Jacobian: the pose into outs = (p_out, rt_out)."""
