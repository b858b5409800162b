"""Each bound and name is defined once; settings, the CLI and the REST schemas take theirs from there."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from controller.collision_values import SENSITIVITY_BOUNDS, THRESHOLD_BOUNDS_NM
from controller.config import CONFIG_BOUNDS, ControllerConfig
from hardware.backends import BACKENDS, CAN_RATE_BOUNDS_HZ, RATE_BOUNDS_HZ, open_backend
from hardware.world import MAX_PAYLOAD_KG, WALL_STIFFNESS_BOUNDS, Payload, Wall
from server.console.schemas import PayloadBody, WallBody
from server.serve import add_serve_parser
from server.settings import Settings, controller_config, load_settings


def test_settings_refuse_what_the_controller_refuses() -> None:
    lo, hi = CONFIG_BOUNDS["force_limit_n"]
    with pytest.raises(ValueError, match="force_limit_n"):
        ControllerConfig(force_limit_n=0.5 * lo)
    with pytest.raises(ValidationError, match="force_limit_n"):
        load_settings(force_limit_n=0.5 * lo)  # the settings used to accept it (> 0), then the start-up failed
    assert load_settings(force_limit_n=hi).force_limit_n == hi
    for name in ("deadband_n", "current_observer_per_s", "current_cutoff_hz"):
        lo, hi = CONFIG_BOUNDS[name]
        with pytest.raises(ValidationError, match=name):
            load_settings(**{name: hi * 1.01 + 1e-6})


def test_rate_bounds_are_the_backends_own() -> None:
    with pytest.raises(ValidationError, match="CAN"):
        load_settings(backend="can-sim", rate_hz=CAN_RATE_BOUNDS_HZ[1] + 1.0)
    with pytest.raises(ValueError, match="CAN"):
        open_backend("can-sim", rate_hz=CAN_RATE_BOUNDS_HZ[1] + 1.0)
    assert load_settings(backend="sim", rate_hz=CAN_RATE_BOUNDS_HZ[1] + 1.0).rate_hz == CAN_RATE_BOUNDS_HZ[1] + 1.0
    with pytest.raises(ValidationError, match="rate_hz"):
        load_settings(rate_hz=RATE_BOUNDS_HZ[1] * 2)


def test_backend_names_come_from_hardware_backends() -> None:
    import argparse

    p = argparse.ArgumentParser()
    add_serve_parser(p.add_subparsers(dest="cmd"))
    for b in BACKENDS:
        assert Settings(backend=b).backend == b
        assert p.parse_args(["serve", "--backend", b]).backend == b
    with pytest.raises(SystemExit) as info:
        p.parse_args(["serve", "--backend", "nope"])
    assert info.value.code == 2


def test_rest_world_bounds_are_the_worlds_own() -> None:
    PayloadBody(mass_kg=MAX_PAYLOAD_KG).to_world()
    Payload(MAX_PAYLOAD_KG)
    with pytest.raises(ValidationError):
        PayloadBody(mass_kg=MAX_PAYLOAD_KG + 0.1)
    with pytest.raises(ValueError):
        Payload(MAX_PAYLOAD_KG + 0.1)
    assert WallBody().to_world() == Wall(enabled=True)  # the same defaults
    with pytest.raises(ValidationError):
        WallBody(stiffness_n_per_m=WALL_STIFFNESS_BOUNDS[1] * 2)


def test_the_collision_thresholds_are_one_per_joint_and_within_their_bounds() -> None:
    lo, hi = THRESHOLD_BOUNDS_NM
    with pytest.raises(ValidationError, match="collision_threshold_nm must be 5 thresholds"):
        load_settings(collision_threshold_nm=(10.0, 10.0))
    with pytest.raises(ValidationError, match="collision_threshold_nm"):
        load_settings(collision_threshold_nm=(10.0, 10.0, 10.0, 10.0, 2 * hi))
    assert load_settings(arm="simpartner", collision_threshold_nm=(lo, hi)).collision_threshold_nm == (lo, hi)
    assert controller_config(load_settings(collision_threshold_nm=(9.0,) * 5)).collision_threshold_nm == (9.0,) * 5
    with pytest.raises(ValidationError, match="collision_sensitivity"):
        load_settings(collision_sensitivity=0.5 * SENSITIVITY_BOUNDS[0])
