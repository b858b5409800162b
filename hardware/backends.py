"""Backends chosen by name and imported lazily: the simulator needs no CAN stack, the CAN path no simulator.

``open_backend("sim" | "can-sim" | "can" | "ideal", arm="workpartner" | "simpartner", rate_hz=...)``
returns a ``hardware.Arm``. ``sim_world(arm)`` gives the simulated world of a simulated backend (or None
on the real arm), which is how the server and the browser push, load and wall the simulated arm.
"""

from __future__ import annotations

from typing import Any, Literal, Protocol, get_args

from hardware.base import Arm
from hardware.description import ArmDescription, simpartner_description, workpartner_description
from hardware.sim.world import WorldCommand

Backend = Literal["sim", "can-sim", "can", "ideal"]
BACKENDS: tuple[Backend, ...] = get_args(Backend)
ARMS = ("workpartner", "simpartner")
#: Default control rate per backend [Hz]: CAN is limited by the bus (FIELD-NOTES: 250 Hz ~ 45 % load).
DEFAULT_RATE_HZ: dict[str, float] = {"sim": 1000.0, "ideal": 1000.0, "can-sim": 250.0, "can": 250.0}


class SimWorld(Protocol):
    """The part of a simulated arm that the world commands reach."""

    def set_world(self, cmd: WorldCommand) -> None: ...


def description_by_name(arm: str) -> ArmDescription:
    if arm == "workpartner":
        return workpartner_description()
    if arm == "simpartner":
        return simpartner_description()
    raise ValueError(f"arm must be one of {ARMS}, got {arm!r}")


def open_backend(
    backend: str,
    arm: str = "workpartner",
    rate_hz: float | None = None,
    seed: int = 0,
    *,
    ft_sensor: bool = True,
    can_interface: str | None = None,
    can_channel: str | int | None = None,
    can_bitrate: int = 1_000_000,
    can_log: str | None = None,
    sim_perturb: int | None = None,
) -> Arm:
    """Open the named backend at the control rate ``rate_hz`` (default per backend); ValueError on bad names.
    sim_perturb: a seed for a simulated arm that differs from its description (``hardware.sim.perturb``)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    desc = description_by_name(arm)
    rate = DEFAULT_RATE_HZ[backend] if rate_hz is None else float(rate_hz)
    if not 1.0 <= rate <= 5000.0:
        raise ValueError(f"rate_hz must be within [1, 5000], got {rate_hz!r}")
    if backend in ("can", "can-sim") and not 20.0 <= rate <= 500.0:
        raise ValueError(f"rate_hz must be within [20, 500] on a CAN backend (SYNC rate), got {rate_hz!r}")
    if backend == "sim":
        from hardware.sim import SimArm

        return SimArm(desc, control_period_s=1.0 / rate, seed=seed, ft_sensor=ft_sensor, sim_perturb=sim_perturb)
    if sim_perturb is not None and backend != "can-sim":
        raise ValueError(f"sim_perturb needs a simulated arm (sim or can-sim), not {backend!r}")
    if backend == "ideal":
        from hardware.ideal import IdealArm

        return IdealArm(desc, control_period_s=1.0 / rate, ft_sensor=ft_sensor)
    if backend == "can-sim":
        from hardware.elmo import open_can_sim
        from hardware.sim import SimArm

        sim = SimArm(desc, control_period_s=1.0 / rate, seed=seed, ft_sensor=ft_sensor, sim_perturb=sim_perturb)
        return open_can_sim(desc, sync_rate_hz=rate, seed=seed, ft_sensor=ft_sensor, sim=sim)
    from hardware.elmo import open_elmo_arm

    if can_interface is None or can_channel is None:
        raise ValueError("can_interface and can_channel are required for the 'can' backend")
    kwargs: dict[str, Any] = {"bitrate": can_bitrate, "sync_rate_hz": rate, "log_path": can_log}
    return open_elmo_arm(can_interface, can_channel, joints=desc.joints, **kwargs)


def sim_world(arm: Arm) -> SimWorld | None:
    """The simulated world behind ``arm`` (sim: the arm; can-sim: its emulator's sim), None on real hardware."""
    if hasattr(arm, "set_world"):
        return arm  # type: ignore[return-value]
    emulator = getattr(arm, "emulator", None)
    sim = getattr(emulator, "sim", None)
    if sim is not None and hasattr(sim, "set_world"):
        return sim  # type: ignore[no-any-return]
    return None
