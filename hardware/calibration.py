"""The calibration file: what ``calibrate identify`` measured, loadable by every command's ``--config``.

``calibration.toml`` holds one ``[calibration]`` table (a ``Calibration``); ``Settings.calibration``
references this schema, so ``serve --config DIR/calibration.toml`` takes it like any other setting, and
``demo`` / ``experiment`` read it with ``load_calibration``. ``apply_calibration`` replaces the description's
assumed values (friction, torque per ampere, current offset, link masses and centres of mass) in what the
controller's model is built from; the simulated arm is never changed by it.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from hardware.description import ArmDescription, JointSpec

Finite = Annotated[float, Field(allow_inf_nan=False)]


class JointCalibration(BaseModel):
    """One joint's identified values (``k_identified`` False: torque_per_amp_nm is the description's)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    name: str
    coulomb_nm: Annotated[float, Field(ge=0.0, le=1000.0, allow_inf_nan=False)]
    viscous_nm_s_per_rad: Annotated[float, Field(ge=0.0, le=10000.0, allow_inf_nan=False)]
    torque_per_amp_nm: Annotated[float, Field(gt=0.0, le=10000.0, allow_inf_nan=False)]
    current_offset_a: Annotated[float, Field(ge=-10.0, le=10.0, allow_inf_nan=False)] = 0.0
    rotor_inertia_kg_m2: Annotated[float | None, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = None
    k_identified: bool = True


class LinkCalibration(BaseModel):
    """One link's mass [kg] and centre of mass [m] in its joint frame."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    mass_kg: Annotated[float, Field(gt=0.0, le=1000.0, allow_inf_nan=False)]
    com_m: tuple[Finite, Finite, Finite]


class ToolCalibration(BaseModel):
    """What the hand holds (``calibrate payload``): mass [kg], centre of mass [m] in end-effector axes."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    mass_kg: Annotated[float, Field(ge=0.0, le=100.0, allow_inf_nan=False)]
    com_m: tuple[Finite, Finite, Finite] = (0.0, 0.0, 0.0)


class Calibration(BaseModel):
    """The whole calibration of one arm (joints in the description's order, or none; links and tool optional)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    arm: str
    joints: tuple[JointCalibration, ...] = ()
    links: tuple[LinkCalibration, ...] = ()
    tool: ToolCalibration | None = None


def apply_calibration(desc: ArmDescription, cal: Calibration) -> ArmDescription:
    """``desc`` with the calibrated values in place of the assumed ones; ValueError when they do not match."""
    names = [j.name for j in desc.joints]
    if cal.tool is not None:
        desc = replace(desc, tool=replace(desc.tool, mass_kg=cal.tool.mass_kg, com_m=cal.tool.com_m))
    if cal.arm == desc.name and not cal.joints:
        return desc
    if cal.arm != desc.name or [j.name for j in cal.joints] != names:
        raise ValueError(f"calibration is for {cal.arm} {[j.name for j in cal.joints]}, not {desc.name} {names}")
    if cal.links and len(cal.links) != desc.nq:
        raise ValueError(f"calibration links: {len(cal.links)} given, {desc.nq} expected")
    joints = []
    for i, (j, c) in enumerate(zip(desc.joints, cal.joints, strict=True)):
        ratio = j.static_friction_nm / j.coulomb_friction_nm if j.coulomb_friction_nm > 0 else 1.0
        new: JointSpec = replace(
            j,
            coulomb_friction_nm=c.coulomb_nm,
            breakaway_friction_nm=ratio * c.coulomb_nm,  # not excited by sliding: the description's ratio
            viscous_friction_nm_s_per_rad=c.viscous_nm_s_per_rad,
            torque_constant_nm_per_a=c.torque_per_amp_nm / (j.gear_ratio * j.efficiency),
            current_offset_a=c.current_offset_a,
            rotor_inertia_kg_m2=j.rotor_inertia_kg_m2 if c.rotor_inertia_kg_m2 is None else c.rotor_inertia_kg_m2,
        )
        if cal.links:
            link = cal.links[i]
            new = replace(new, link=replace(j.link, mass_kg=link.mass_kg, com_m=link.com_m))
        joints.append(new)
    return replace(desc, joints=tuple(joints))


def calibrated_description(desc: ArmDescription, cal: Calibration | None) -> ArmDescription:
    """``desc`` with the calibration applied (or as it is when there is none)."""
    return desc if cal is None else apply_calibration(desc, cal)


def load_calibration(path: str | Path) -> Calibration:
    """The ``[calibration]`` table of a TOML file; ValueError with the reason when it is missing or bad."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{p}: {exc}") from None
    if "calibration" not in data:
        raise ValueError(f"{p}: no [calibration] table")
    try:
        return Calibration.model_validate(data["calibration"])
    except ValidationError as exc:
        raise ValueError(f"{p}: {exc}") from None


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"not a finite number: {v!r}")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ValueError(f"cannot write {v!r} to TOML")


def dump_calibration(cal: Calibration, header: str = "") -> str:
    """The TOML text of ``cal`` (one ``[calibration]`` table, joints and links as arrays of tables)."""
    lines = [f"# {line}" for line in header.splitlines()] + ["[calibration]", f"arm = {_toml_value(cal.arm)}"]
    for j in cal.joints:
        lines += ["", "[[calibration.joints]]"] + [
            f"{k} = {_toml_value(v)}" for k, v in j.model_dump().items() if v is not None
        ]
    for link in cal.links:
        lines += ["", "[[calibration.links]]"] + [f"{k} = {_toml_value(v)}" for k, v in link.model_dump().items()]
    if cal.tool is not None:
        lines += ["", "[calibration.tool]"] + [f"{k} = {_toml_value(v)}" for k, v in cal.tool.model_dump().items()]
    return "\n".join(lines) + "\n"
