"""The hub as the web page sees it (web.port.ConsolePort), and the settings layering."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pydantic import ValidationError

from controller import Controller
from controller.commands import ArmCommand
from controller.kinematics import ArmModel
from controller.types import ControlRequest, ModeCommand
from hardware.sim import SimArm
from hardware.world import HandSpring, Payload
from server.console.auth import ControlLock, bearer_token
from server.console.hub import Hub
from server.control.loop import ControlLoop
from server.errors import LockConflict, Refused, Unauthorized, WrongToken
from server.settings import load_settings
from web.port import ConsolePort

TOKEN = "hub-test-token-123"


@pytest.fixture()
def hub() -> Iterator[Hub]:
    from hardware.description import simpartner_description

    arm = SimArm(simpartner_description(), control_period_s=0.002)
    model = ArmModel.from_description(arm.description)
    loop = ControlLoop(arm, Controller(model), rate_hz=500.0, backend="sim", world=arm, watchdog_s=5.0)
    # A lease no loaded machine lets lapse by accident; the expiry test moves the lock's clock instead.
    h = Hub(loop, model, token=TOKEN, lease_timeout_s=60.0)
    loop.start()
    h.start()
    yield h
    h.stop()
    loop.stop()
    arm.close()


def test_hub_is_a_console_port_and_checks_token_then_lease(hub: Hub) -> None:
    port: ConsolePort = hub
    assert port.simulated and port.backend == "sim" and port.arm.nq == 2
    with pytest.raises(Unauthorized):
        port.acquire(None, "web")
    with pytest.raises(WrongToken):
        port.acquire("not-it", "web")
    lease = port.acquire(TOKEN, "web")
    assert port.control_status().owner == "web"
    with pytest.raises(LockConflict, match="web"):
        port.send(TOKEN, None, ArmCommand("enable"))
    with pytest.raises(WrongToken):
        port.send("not-it", lease, ArmCommand("enable"))
    assert port.send(TOKEN, lease, HandSpring(target_m=(0.4, 0.1, 0.0))).result(timeout=2.0) is None
    assert port.world().spring.target_m == (0.4, 0.1, 0.0)  # type: ignore[union-attr]
    hub.apply(TOKEN, lease, Payload(1.0))
    assert port.world().payload == Payload(1.0) and port.force_limit_n == 150.0  # type: ignore[union-attr]
    hub.apply(TOKEN, lease, ControlRequest(mode=ModeCommand("follow")))
    assert port.latest().step.mode.mode == "follow"  # type: ignore[union-attr]
    hub.apply(TOKEN, lease, ArmCommand("stop"))
    with pytest.raises(Refused, match="stopped"):
        hub.apply(TOKEN, lease, ArmCommand("enable"))
    port.release(TOKEN, lease)
    assert not port.control_status().held


def test_an_idle_lease_expires_and_the_arm_is_disabled(hub: Hub) -> None:
    lease = hub.acquire(TOKEN, "idle")
    hub.apply(TOKEN, lease, ArmCommand("enable"))
    assert hub.latest().enabled  # type: ignore[union-attr]
    hub.lock.check(lease)  # active now
    real = hub.lock.clock
    hub.lock.clock = lambda: real() + 59.0  # 59 s of silence: still held
    snap = hub.wait_tick(hub.latest().tick + 150, timeout_s=5.0)  # type: ignore[union-attr]  # > 2 watcher rounds
    assert snap is not None and snap.enabled and hub.control_status().owner == "idle"
    hub.lock.clock = lambda: real() + 61.0  # 61 s: the watcher (every 0.1 s) expires it
    deadline = time.monotonic() + 5.0
    while hub.control_status().held:
        assert time.monotonic() < deadline, "the lease did not expire"
        time.sleep(0.01)
    snap = hub.wait_tick(hub.latest().tick + 5, timeout_s=5.0)  # type: ignore[union-attr]  # disable applied
    assert snap is not None and not snap.enabled
    with pytest.raises(LockConflict, match="acquire"):
        hub.send(TOKEN, lease, ArmCommand("enable"))


def test_lock_and_bearer_parsing() -> None:
    t = [0.0]
    lock = ControlLock(5.0, clock=lambda: t[0])
    lease, _ = lock.acquire("a")
    t[0] = 4.9
    lock.check(lease.id)  # refreshes
    t[0] = 9.8
    assert lock.expire() is None
    t[0] = 10.0
    assert lock.expire() == lease
    assert bearer_token("Bearer abc") == "abc" and bearer_token("bearer  abc ") == "abc"
    assert bearer_token("Basic abc") is None and bearer_token("Bearer ") is None and bearer_token(None) is None


def test_settings_defaults_toml_env_and_cli_layering(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    s = load_settings()
    assert (s.backend, s.host, s.port, s.viser_port, s.lease_timeout_s) == ("sim", "127.0.0.1", 8000, 8080, 5.0)
    cfg = tmp_path / "console.toml"
    cfg.write_text('arm = "simpartner"\nport = 9000\nrate_hz = 500.0\nread_requires_token = true\n')
    s = load_settings(cfg)
    assert (s.arm, s.port, s.rate_hz, s.read_requires_token) == ("simpartner", 9000, 500.0, True)
    monkeypatch.setenv("WPCONSOLE_PORT", "9100")
    monkeypatch.setenv("WPCONSOLE_TOKEN", "from-the-environment")
    s = load_settings(cfg)
    assert s.port == 9100 and s.token is not None and s.token.get_secret_value() == "from-the-environment"
    assert "from-the-environment" not in repr(s)  # a secret: never printed with the settings
    s = load_settings(cfg, port=9200, host=None)
    assert s.port == 9200 and s.host == "127.0.0.1"
    with pytest.raises(ValidationError, match="port"):
        load_settings(port=70000)
    with pytest.raises(ValueError, match="config file not found"):
        load_settings(tmp_path / "missing.toml")
    cfg.write_text("unknown_option = 1\n")
    with pytest.raises(ValidationError, match="unknown_option"):
        load_settings(cfg)


def test_the_watchdog_settings_reach_the_loop_and_absurd_values_are_refused(tmp_path: Path) -> None:
    from server.inprocess import build_runtime

    settings = load_settings(watchdog_s=2.0, overrun_fault_after=7, recordings_dir=str(tmp_path), arm="simpartner")
    runtime = build_runtime(settings)
    try:
        assert (runtime.loop.watchdog_s, runtime.loop.overrun_fault_after) == (2.0, 7)
    finally:
        runtime.shutdown()
    default = build_runtime(load_settings(recordings_dir=str(tmp_path), arm="simpartner"))
    try:
        assert default.loop.watchdog_s == 0.25  # max(0.25 s, 50 periods at 1 kHz)
        assert default.loop.overrun_fault_after == 100
    finally:
        default.shutdown()
    for bad in (0.0, -1.0, float("nan"), float("inf"), 60.0):
        with pytest.raises(ValidationError, match="watchdog_s"):
            load_settings(watchdog_s=bad)
    for bad_count in (0, -1, 10_001, 2.5):
        with pytest.raises(ValidationError, match="overrun_fault_after"):
            load_settings(overrun_fault_after=bad_count)


def test_current_force_settings_reach_the_controller(tmp_path: Path) -> None:
    from server.inprocess import build_runtime

    cfg = tmp_path / "console.toml"
    cfg.write_text('force_source = "current"\ncurrent_observer_per_s = 40.0\ncurrent_cutoff_hz = 12.5\n')
    runtime = build_runtime(load_settings(cfg, recordings_dir=str(tmp_path), arm="simpartner"))
    try:
        c = runtime.loop.controller.config  # type: ignore[attr-defined]
        assert (c.force_source, c.current_observer_per_s, c.current_cutoff_hz) == ("current", 40.0, 12.5)
    finally:
        runtime.shutdown()
    for key, bad in (("current_observer_per_s", 0.0), ("current_cutoff_hz", float("nan")), ("current_cutoff_hz", 1e4)):
        with pytest.raises(ValidationError, match=key):
            load_settings(**{key: bad})
