"""Backends chosen by name and imported lazily: the simulator needs no CAN stack, the CAN path no simulator.

``open_backend("sim" | "can-sim" | "can" | "ideal", arm="workpartner" | "simpartner", rate_hz=...)``
returns a ``hardware.Arm``. ``sim_world(arm)`` gives the simulated world of a simulated backend (or None
on the real arm), which the control loop applies world commands to (push, load, wall the simulated arm).
The backend names and the control rate bounds are defined here once; settings, the CLI and the loop derive
theirs from them.
"""

from __future__ import annotations

from typing import Any, Literal, Protocol, get_args

from hardware.base import Arm
from hardware.description import ArmDescription, simpartner_description, workpartner_description
from hardware.world import SimWorld, WorldCommand

Backend = Literal["sim", "can-sim", "can", "ideal"]
BACKENDS: tuple[Backend, ...] = get_args(Backend)
#: The backends with a simulated arm you can drive from the experiments (the CAN one through emulated drives).
SIMULATED_BACKENDS: tuple[Backend, ...] = ("sim", "can-sim")
ArmName = Literal["workpartner", "simpartner"]
ARMS: tuple[ArmName, ...] = get_args(ArmName)
#: Default control rate per backend [Hz]: CAN is limited by the bus (FIELD-NOTES: 250 Hz ~ 45 % load).
DEFAULT_RATE_HZ: dict[str, float] = {"sim": 1000.0, "ideal": 1000.0, "can-sim": 250.0, "can": 250.0}
#: Control rates any backend accepts [Hz], inclusive.
RATE_BOUNDS_HZ = (1.0, 5000.0)
#: Control (SYNC) rates of a CAN backend [Hz], inclusive.
CAN_RATE_BOUNDS_HZ = (20.0, 500.0)


def check_rate(backend: str, rate_hz: float) -> float:
    """``rate_hz`` when ``backend`` accepts it, ValueError naming the bounds otherwise."""
    lo, hi = CAN_RATE_BOUNDS_HZ if backend in ("can", "can-sim") else RATE_BOUNDS_HZ
    if not lo <= rate_hz <= hi:  # NaN fails too
        where = " on a CAN backend (SYNC rate)" if backend in ("can", "can-sim") else ""
        raise ValueError(f"rate_hz must be within [{lo:g}, {hi:g}]{where}, got {rate_hz!r}")
    return rate_hz


class WorldTarget(Protocol):
    """The part of a simulated arm that the world commands reach (``hardware.sim.SimArm``)."""

    def set_world(self, cmd: WorldCommand) -> None: ...

    @property
    def world(self) -> SimWorld: ...

    @property
    def true_description(self) -> ArmDescription:
        """The arm as simulated (``--sim-perturb``: unlike the ``description`` the controller believes)."""
        ...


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
    ``can_log``: a CAN traffic log (BLF/ASC/... by suffix) on the 'can' and 'can-sim' backends;
    sim_perturb: a seed for a simulated arm that differs from its description (``hardware.sim.perturb``)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    desc = description_by_name(arm)
    rate = check_rate(backend, DEFAULT_RATE_HZ[backend] if rate_hz is None else float(rate_hz))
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
        return open_can_sim(desc, sync_rate_hz=rate, seed=seed, ft_sensor=ft_sensor, sim=sim, log_path=can_log)
    from hardware.elmo import open_elmo_arm

    if can_interface is None or can_channel is None:
        raise ValueError("can_interface and can_channel are required for the 'can' backend")
    kwargs: dict[str, Any] = {"bitrate": can_bitrate, "sync_rate_hz": rate, "log_path": can_log}
    return open_elmo_arm(can_interface, can_channel, joints=desc.joints, **kwargs)


def sim_world(arm: Arm) -> WorldTarget | None:
    """The simulated world behind ``arm`` (sim: the arm; can-sim: its emulator's sim), None on real hardware."""
    if hasattr(arm, "set_world"):
        return arm  # type: ignore[return-value]
    target = getattr(arm, "world_target", None)  # can-sim: the sim's world and the emulated drives' faults
    if target is not None:
        return target  # type: ignore[no-any-return]
    emulator = getattr(arm, "emulator", None)
    sim = getattr(emulator, "sim", None)
    if sim is not None and hasattr(sim, "set_world"):
        return sim  # type: ignore[no-any-return]
    return None
