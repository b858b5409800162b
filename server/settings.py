"""Server settings: defaults < TOML file (``--config``) < environment (``WPCONSOLE_*``) < command line.

``load_settings(config_path, **overrides)`` builds them; a bad value raises ``pydantic.ValidationError``
(``serve`` prints it and exits with code 2). What the settings make of the arm for every process (the loop's
rate, the controller's configuration, the model the controller believes) is derived here too, once. The one
configuration source: this module imports nothing else from ``server``.
"""

from __future__ import annotations

import contextvars
import ipaddress
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, SecretStr, model_validator
from pydantic_settings import (
    BaseSettings,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    TomlConfigSettingsSource,
)

from controller.collision_values import THRESHOLD_BOUNDS_NM, CollisionReaction
from controller.config import CONFIG_BOUNDS, ControllerConfig
from controller.kinematics import ArmModel
from controller.types import ForceSource
from hardware.backends import DEFAULT_RATE_HZ, RATE_BOUNDS_HZ, ArmName, Backend, check_rate, description_by_name
from hardware.calibration import Calibration, calibrated_description
from hardware.description import ArmDescription

#: Consecutive ticks that overran their period before the loop faults (``overrun``), by default.
OVERRUN_FAULT_AFTER = 100
#: The console's caps (``server.console.limits``): a request body [bytes] (a full taught path is ~200 kB) and the
#: telemetry WebSockets served at once.
MAX_BODY_BYTES = 1024 * 1024
MAX_VIEWERS = 50
#: Bounds of a live publisher's rate [Hz] (settings ``foxglove_rate_hz``, ``zenoh_rate_hz``).
LIVE_RATE_BOUNDS_HZ = (1.0, 200.0)
#: A Zenoh endpoint as the settings accept it: ``<protocol>/<host>:<port>`` (e.g. ``tcp/127.0.0.1:7447``).
ENDPOINT_PATTERN = r"^(tcp|udp|tls|quic|ws)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):\d{1,5}$"

#: Wrong tokens per minute one client address may send off loopback, by default (``auth_failures_per_min``).
OFF_LOOPBACK_FAILURES_PER_MIN = 5
#: Host names that always mean this machine's loopback interface (``is_loopback``).
LOOPBACK_NAMES = frozenset({"localhost", "localhost.localdomain", "ip6-localhost", "ip6-loopback"})


def is_loopback(host: str) -> bool:
    """True when binding ``host`` exposes nothing beyond this machine: an address in 127.0.0.0/8 or ::1, or a
    name in ``LOOPBACK_NAMES``. Everything else (``0.0.0.0``, ``::``, ``""``, another name, a LAN address) is off
    loopback. The one source of this fact for every listener (REST/WS, page, Foxglove, Zenoh endpoints)."""
    name = host.strip().strip("[]").lower()
    if name in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(name.split("%", 1)[0]).is_loopback
    except ValueError:
        return False


def endpoint_host(endpoint: str) -> str:
    """The host of a Zenoh endpoint ``<protocol>/<host>:<port>``: ``tcp/[::1]:7447`` -> ``::1``."""
    address = endpoint.split("/", 1)[-1].split("#", 1)[0]
    return address.rsplit(":", 1)[0].strip("[]")


_CONFIG_PATH: contextvars.ContextVar[Path | None] = contextvars.ContextVar("wpconsole_config", default=None)


def _config_bounds(name: str) -> Any:
    lo, hi = CONFIG_BOUNDS[name]
    return Field(ge=lo, le=hi)


class Settings(BaseSettings):
    """Everything ``wpconsole serve`` can be told. rate_hz None = the backend's default (sim 1 kHz, CAN 250 Hz)."""

    model_config = SettingsConfigDict(env_prefix="WPCONSOLE_", extra="forbid")

    backend: Backend = "sim"
    arm: ArmName = "workpartner"
    host: str = "127.0.0.1"
    port: Annotated[int, Field(ge=0, le=65535)] = 8000
    viser_port: Annotated[int, Field(ge=0, le=65535)] = 8080
    #: Within ``hardware.backends.RATE_BOUNDS_HZ``, and ``CAN_RATE_BOUNDS_HZ`` on a CAN backend.
    rate_hz: Annotated[float | None, Field(ge=RATE_BOUNDS_HZ[0], le=RATE_BOUNDS_HZ[1])] = None
    seed: int = 0
    #: Simulate an arm that differs from its description by up to +-30 % (seed; ``hardware.sim.perturb``).
    sim_perturb: Annotated[int | None, Field(ge=0)] = None
    #: Measured values replacing the description's in the controller's model (``calibrate identify`` writes
    #: a ``[calibration]`` table; ``--config DIR/calibration.toml``); schema in ``hardware.calibration``.
    calibration: Calibration | None = None
    force_source: ForceSource = "sensor"
    #: Controller overrides (None = the controller's default; bounds ``controller.config.CONFIG_BOUNDS``):
    #: force deadband [N], force limit [N].
    deadband_n: Annotated[float | None, _config_bounds("deadband_n")] = None
    force_limit_n: Annotated[float | None, _config_bounds("force_limit_n")] = None
    #: Force from currents (None = the controller's default): momentum observer bandwidth [1/s] (lower it when
    #: the drives' velocity 0x606C is noisy) and the low-pass after it [Hz].
    current_observer_per_s: Annotated[float | None, _config_bounds("current_observer_per_s")] = None
    current_cutoff_hz: Annotated[float | None, _config_bounds("current_cutoff_hz")] = None
    #: Estimate the force from currents beside the wrist sensor's, their difference and the drift alarm
    #: (``controller.crosscheck``). None = on whenever the sensor is the force source (a sensor is there).
    cross_check: bool | None = None
    #: Whole-arm contact detection (README "Whole-arm contact"; ``PUT /api/collision`` changes the first three):
    #: per-joint thresholds [N m] replacing the friction band's, the hand threshold [N] (None: the defaults).
    collision: bool = True
    collision_reaction: CollisionReaction = "stop"
    collision_sensitivity: Annotated[float, _config_bounds("collision_sensitivity")] = 1.0
    collision_threshold_nm: (
        tuple[Annotated[float, Field(ge=THRESHOLD_BOUNDS_NM[0], le=THRESHOLD_BOUNDS_NM[1])], ...] | None
    ) = None
    collision_hand_n: Annotated[float | None, _config_bounds("collision_hand_n")] = None
    #: With a payload configured, enable is refused while the sensor measures a mass this far from it [kg].
    payload_tolerance_kg: Annotated[float, _config_bounds("payload_tolerance_kg")] = 0.5
    token: SecretStr | None = None
    #: The viewer token (``WPCONSOLE_VIEWER_TOKEN``): reads and streams, every write 403 (``server.console.access``);
    #: ``serve`` makes one when it is not set.
    viewer_token: SecretStr | None = None
    #: Reads (REST, the WebSocket) need the viewer's or the operator's token. Default: true when ``host`` is off
    #: loopback (``is_loopback``), false on loopback (``_off_loopback_defaults``).
    read_requires_token: bool = False
    #: Wrong tokens one client address may send per minute; beyond, its requests with a token are 429
    #: (``server.console.ratelimit``). Default: 5 off loopback, None (no limit) on loopback.
    auth_failures_per_min: Annotated[int | None, Field(ge=1, le=10_000)] = None
    #: Browser origins allowed to call the API across origins (CORS, ``--cors-origin``); none by default.
    cors_origins: tuple[str, ...] = ()
    lease_timeout_s: Annotated[float, Field(gt=0.0, le=3600.0)] = 5.0
    recordings_dir: Path = Path("recordings")
    #: Taught paths (``server.console.teach``), one JSON file each; None: ``<recordings_dir>/teach``.
    teach_dir: Path | None = None
    #: Where the operator's settings persist (the virtual fixtures: ``server.formats.fixtures``); None:
    #: ``<recordings_dir>/settings`` (``settings_path``).
    settings_dir: Path | None = None
    can_interface: str | None = None
    can_channel: str | None = None
    can_bitrate: Annotated[int, Field(gt=0)] = 1_000_000
    #: CAN traffic log (BLF or ASC by suffix) on the can and can-sim backends; ``wpconsole can-replay`` reads it.
    can_log: Path | None = None
    #: A ``wpconsole bringup`` report (bringup.json) that must have passed for these drives before serving.
    require_bringup: Path | None = None
    switch_interval_s: Annotated[float, Field(gt=0.0, le=0.1)] = 0.0005
    #: The control thread runs under SCHED_FIFO at ``rt_priority`` where the OS allows it (False: normal scheduling).
    realtime: bool = True
    rt_priority: Annotated[int, Field(ge=1, le=99)] = 10
    #: The loop faults when two ticks are further apart than this [s] (None: max(0.25 s, 50 periods)).
    watchdog_s: Annotated[float | None, Field(ge=0.01, le=10.0)] = None
    #: The loop faults (``overrun``) after this many consecutive ticks overran their period.
    overrun_fault_after: Annotated[int, Field(ge=1, le=10_000)] = OVERRUN_FAULT_AFTER
    viser: bool = True
    #: A request body over this is refused with 413 before it is read [bytes]; WebSocket viewers beyond
    #: ``max_viewers`` get 503 (``server.console.limits``).
    max_body_bytes: Annotated[int, Field(ge=1024, le=1024**3)] = MAX_BODY_BYTES
    max_viewers: Annotated[int, Field(ge=1, le=10_000)] = MAX_VIEWERS
    #: The control process stops the arm (fault ``console_lost``) after this long without a console heartbeat [s].
    console_timeout_s: Annotated[float, Field(ge=0.1, le=10.0)] = 0.5
    #: Foxglove live (``server.console.live.foxglove``): its WebSocket server on ``host:foxglove_port`` (0 = ephemeral),
    #: fed at ``foxglove_rate_hz``.
    foxglove: bool = True
    foxglove_port: Annotated[int, Field(ge=0, le=65535)] = 8765
    foxglove_rate_hz: Annotated[float, Field(ge=LIVE_RATE_BOUNDS_HZ[0], le=LIVE_RATE_BOUNDS_HZ[1])] = 50.0
    #: Zenoh live (``server.console.live.zenoh``, off by default): endpoints like ``tcp/127.0.0.1:7447``.
    zenoh: bool = False
    zenoh_listen: Annotated[str | None, Field(pattern=ENDPOINT_PATTERN)] = None
    zenoh_connect: Annotated[str | None, Field(pattern=ENDPOINT_PATTERN)] = None
    zenoh_rate_hz: Annotated[float, Field(ge=LIVE_RATE_BOUNDS_HZ[0], le=LIVE_RATE_BOUNDS_HZ[1])] = 50.0
    #: TLS (``server.console.tls``): a PEM certificate chain and its key, or ``tls_self_signed`` (a local CA and a
    #: server certificate for ``tls_san``, kept in ``<settings_path()>/tls``). Off loopback, serving needs one of
    #: them or ``insecure_http`` (``server.console.tls_policy``). ``tls_ca``: the CA clients trust (PEM; the
    #: self-signed one's, filled in by ``serve``), also Zenoh's ``root_ca_certificate``.
    tls_cert: Path | None = None
    tls_key: Path | None = None
    tls_ca: Path | None = None
    tls_self_signed: bool = False
    #: The self-signed certificate's subject alternative names (host names and addresses); empty: this machine's
    #: host name, localhost, 127.0.0.1, ::1 and the bound address.
    tls_san: tuple[str, ...] = ()
    insecure_http: bool = False
    #: Off loopback, Foxglove and Zenoh stay on loopback unless these are set (then over TLS only).
    foxglove_public: bool = False
    zenoh_public: bool = False
    #: Mutual TLS on Zenoh's ``tls/`` listen endpoint: a subscriber must present a certificate signed by this CA
    #: (PEM). Zenoh's one ``root_ca_certificate`` is then this CA (``server.console.live.zenoh``).
    zenoh_client_ca: Path | None = None

    @model_validator(mode="before")
    @classmethod
    def _off_loopback_defaults(cls, data: Any) -> Any:
        """Off loopback, reads need a token and wrong tokens are limited unless the settings say otherwise."""
        if isinstance(data, dict) and not is_loopback(str(data.get("host", cls.model_fields["host"].default))):
            data = {"read_requires_token": True, "auth_failures_per_min": OFF_LOOPBACK_FAILURES_PER_MIN, **data}
        return data

    @model_validator(mode="after")
    def _rate_fits_the_backend(self) -> Settings:
        if self.rate_hz is not None:
            check_rate(self.backend, self.rate_hz)
        return self

    @model_validator(mode="after")
    def _one_threshold_per_joint(self) -> Settings:
        over = self.collision_threshold_nm
        if over is not None and len(over) != (nq := description_by_name(self.arm).nq):
            raise ValueError(f"collision_threshold_nm must be {nq} thresholds [N m] (one per joint), got {len(over)}")
        return self

    @model_validator(mode="after")
    def _zenoh_endpoints_need_zenoh(self) -> Settings:
        if not self.zenoh and (self.zenoh_listen or self.zenoh_connect):
            raise ValueError("zenoh_listen / zenoh_connect need zenoh on (--zenoh)")
        return self

    @model_validator(mode="after")
    def _tls_is_one_choice(self) -> Settings:
        if (self.tls_cert is None) != (self.tls_key is None):
            raise ValueError("tls_cert and tls_key go together (--tls-cert F --tls-key F)")
        if self.tls_self_signed and self.tls_cert is not None:
            raise ValueError("tls_self_signed makes its own certificate: not with tls_cert / tls_key")
        return self

    @property
    def tls(self) -> bool:
        """True when the console serves over TLS (a certificate given, or a self-signed one asked for)."""
        return self.tls_cert is not None or self.tls_self_signed

    def teach_path(self) -> Path:
        """The directory of the taught paths: ``teach_dir``, default ``<recordings_dir>/teach``."""
        return self.teach_dir if self.teach_dir is not None else Path(self.recordings_dir) / "teach"

    def settings_path(self) -> Path:
        """The directory of the operator's settings: ``settings_dir``, default ``<recordings_dir>/settings``."""
        return self.settings_dir if self.settings_dir is not None else Path(self.recordings_dir) / "settings"

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        path = _CONFIG_PATH.get()
        sources: list[PydanticBaseSettingsSource] = [init_settings, env_settings]
        if path is not None:
            sources.append(TomlConfigSettingsSource(settings_cls, toml_file=path))
        return tuple(sources)


def load_settings(config_path: str | Path | None = None, **overrides: object) -> Settings:
    """Settings from defaults, the TOML file, the environment and ``overrides`` (None values ignored).

    ValueError when the TOML file does not exist; pydantic.ValidationError on a bad value."""
    path = None if config_path is None else Path(config_path)
    if path is not None and not path.is_file():
        raise ValueError(f"config file not found: {path}")
    token = _CONFIG_PATH.set(path)
    try:
        return Settings(**{k: v for k, v in overrides.items() if v is not None})  # type: ignore[arg-type]
    finally:
        _CONFIG_PATH.reset(token)


#: Controller settings that ``Settings`` may override (None there = the controller's default).
CONTROLLER_OVERRIDES = (
    "deadband_n",
    "force_limit_n",
    "current_observer_per_s",
    "current_cutoff_hz",
    "collision_threshold_nm",
    "collision_hand_n",
)


def control_rate_hz(settings: Settings) -> float:
    """The loop's rate: the setting, or the backend's default."""
    return settings.rate_hz or DEFAULT_RATE_HZ[settings.backend]


def controller_config(settings: Settings) -> ControllerConfig:
    """The controller's configuration: its defaults, with what ``settings`` override."""
    overrides = {k: getattr(settings, k) for k in CONTROLLER_OVERRIDES if getattr(settings, k) is not None}
    cross = settings.cross_check if settings.cross_check is not None else settings.force_source == "sensor"
    return ControllerConfig(
        force_source=settings.force_source,
        cross_check=cross,
        payload_tolerance_kg=settings.payload_tolerance_kg,
        collision=settings.collision,
        collision_reaction=settings.collision_reaction,
        collision_sensitivity=settings.collision_sensitivity,
        **overrides,
    )


def controller_model(settings: Settings, description: ArmDescription) -> ArmModel:
    """The model the controller (and the page) believe: the description, with the calibration's measured
    values where ``settings`` carry one (``calibrate identify``)."""
    return ArmModel.from_description(calibrated_description(description, settings.calibration))
