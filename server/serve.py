"""``wpconsole serve``: the supervisor of a control process (the arm and the loop) and a console process
(uvicorn with REST + WebSocket, and the viser operator page), see ``server.supervisor``.

Settings: defaults < ``--config FILE`` (TOML) < ``WPCONSOLE_*`` environment < command-line options.
Prints the URLs, the operator token and the viewer token once (each generated unless ``WPCONSOLE_TOKEN`` /
``WPCONSOLE_VIEWER_TOKEN`` is set; the viewer's reads only: ``server.console.access``). Ctrl-C and
SIGTERM shut down cleanly: the console stops serving, then the arm is held and disabled and closed,
then recordings are finalised. Bad input: a message on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from typing import TYPE_CHECKING, Any

from pydantic import SecretStr, ValidationError

from controller.types import FORCE_SOURCES
from hardware.backends import ARMS, BACKENDS
from server.console.tls_policy import check_exposure, resolve_tls, tls_banner_lines
from server.formats import fixtures as fixtures_store
from server.settings import Settings, load_settings

if TYPE_CHECKING:
    from server.supervisor import Supervisor

log = logging.getLogger("wpconsole.server")


def add_serve_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``serve`` to a ``wpconsole`` subparsers object; dispatches to ``run_serve``."""
    p: argparse.ArgumentParser = subparsers.add_parser("serve", help="serve the console (REST, WebSocket, viser page)")
    add_serve_arguments(p)
    p.set_defaults(func=run_serve)
    return p


def add_serve_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", choices=BACKENDS, default=None, help="default: sim")
    p.add_argument("--arm", choices=ARMS, default=None, help="default: workpartner")
    p.add_argument("--host", default=None, help="bind address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="REST/WebSocket port (default 8000, 0 = ephemeral)")
    p.add_argument("--viser-port", type=int, default=None, help="viser page port (default 8080, 0 = ephemeral)")
    p.add_argument("--no-viser", action="store_true", help="do not serve the viser page")
    p.add_argument("--rate-hz", type=float, default=None, help="control rate (default: sim 1000, CAN 250)")
    p.add_argument("--force-source", choices=FORCE_SOURCES, default=None)
    p.add_argument("--recordings-dir", default=None, help="where recordings go (default ./recordings)")
    p.add_argument("--teach-dir", default=None, help="where taught paths go (default RECORDINGS_DIR/teach)")
    p.add_argument("--settings-dir", default=None, help="where fixtures persist (default RECORDINGS_DIR/settings)")
    p.add_argument("--lease-timeout-s", type=float, default=None)
    p.add_argument("--rt-priority", type=int, default=None, help="SCHED_FIFO priority of the loop (default 10, 1-99)")
    p.add_argument("--no-rt", action="store_true", help="run the loop under normal scheduling, not SCHED_FIFO")
    p.add_argument("--watchdog-s", type=float, default=None, help="loop stall fault (default max(0.25 s, 50 periods))")
    p.add_argument("--config", default=None, help="TOML settings file")
    p.add_argument("--can-interface", default=None, help="python-can interface (can backend), e.g. socketcan")
    p.add_argument("--can-channel", default=None, help="python-can channel (can backend), e.g. can0")
    p.add_argument("--can-bitrate", type=int, default=None)
    p.add_argument("--can-log", default=None, help="CAN traffic log, BLF or ASC by suffix (can, can-sim backends)")
    p.add_argument("--require-bringup", default=None, help="refuse to start without this passing bringup.json")
    p.add_argument(
        "--sim-perturb", type=int, default=None, metavar="SEED", help="simulate an arm unlike its description"
    )
    p.add_argument("--foxglove-port", type=int, default=None, help="Foxglove port (default 8765, 0 = ephemeral)")
    p.add_argument("--no-foxglove", action="store_true", help="do not serve Foxglove live")
    p.add_argument("--foxglove-rate-hz", type=float, default=None, help="Foxglove feed rate (default 50, 1-200)")
    p.add_argument("--zenoh", action="store_true", help="publish state and events on Zenoh (read-only)")
    p.add_argument("--zenoh-listen", default=None, metavar="ENDPOINT", help="e.g. tcp/127.0.0.1:7447")
    p.add_argument("--zenoh-connect", default=None, metavar="ENDPOINT", help="e.g. tcp/192.168.1.10:7447")
    add_tls_arguments(p)
    p.add_argument("--zenoh-rate-hz", type=float, default=None, help="Zenoh state rate (default 50, 1-200)")


def add_tls_arguments(p: argparse.ArgumentParser) -> None:
    """Transport security (``server.console.tls_policy``): off loopback, TLS or ``--insecure-http``."""
    p.add_argument("--tls-cert", default=None, metavar="FILE", help="PEM certificate (chain): serve over TLS")
    p.add_argument("--tls-key", default=None, metavar="FILE", help="PEM private key of --tls-cert")
    p.add_argument("--tls-ca", default=None, metavar="FILE", help="the CA clients trust (Zenoh's root CA)")
    p.add_argument(
        "--tls-self-signed", action="store_true", help="make (or reuse) a local CA and certificate in the settings dir"
    )
    p.add_argument(
        "--tls-san", action="append", default=None, metavar="NAME", help="a name or address for --tls-self-signed"
    )
    p.add_argument("--insecure-http", action="store_true", help="allow plain HTTP off loopback (token in clear)")
    p.add_argument(
        "--cors-origin",
        action="append",
        default=None,
        metavar="ORIGIN",
        help="a browser origin allowed to call the API",
    )
    p.add_argument("--foxglove-public", action="store_true", help="Foxglove off loopback too (TLS only)")
    p.add_argument("--zenoh-public", action="store_true", help="Zenoh endpoints off loopback (tls/ only)")
    p.add_argument(
        "--zenoh-client-ca", default=None, metavar="FILE", help="mutual TLS: Zenoh subscribers need a cert of this CA"
    )


_TLS_FLAGS = ("tls_self_signed", "insecure_http", "foxglove_public", "zenoh_public")


def settings_from_args(args: argparse.Namespace) -> Settings:
    """Settings from the parsed options (ValueError / ValidationError on bad values)."""
    overrides: dict[str, Any] = {
        "backend": args.backend,
        "arm": args.arm,
        "host": args.host,
        "port": args.port,
        "viser_port": args.viser_port,
        "rate_hz": args.rate_hz,
        "force_source": args.force_source,
        "recordings_dir": args.recordings_dir,
        "teach_dir": args.teach_dir,
        "settings_dir": args.settings_dir,
        "lease_timeout_s": args.lease_timeout_s,
        "watchdog_s": args.watchdog_s,
        "rt_priority": args.rt_priority,
        "can_interface": args.can_interface,
        "can_channel": args.can_channel,
        "can_bitrate": args.can_bitrate,
        "can_log": args.can_log,
        "require_bringup": args.require_bringup,
        "sim_perturb": args.sim_perturb,
        "foxglove_port": args.foxglove_port,
        "foxglove_rate_hz": args.foxglove_rate_hz,
        "zenoh_listen": args.zenoh_listen,
        "zenoh_connect": args.zenoh_connect,
        "zenoh_rate_hz": args.zenoh_rate_hz,
        "tls_cert": args.tls_cert,
        "tls_key": args.tls_key,
        "tls_ca": args.tls_ca,
        "zenoh_client_ca": args.zenoh_client_ca,
        "tls_san": tuple(args.tls_san) if args.tls_san else None,
        "cors_origins": tuple(args.cors_origin) if args.cors_origin else None,
    }
    overrides |= {flag: True for flag in _TLS_FLAGS if getattr(args, flag)}
    if args.no_viser:
        overrides["viser"] = False
    if args.no_rt:
        overrides["realtime"] = False
    if args.no_foxglove:
        overrides["foxglove"] = False
    if args.zenoh:
        overrides["zenoh"] = True
    settings = load_settings(args.config, **overrides)
    fixtures_store.load(settings.settings_path())  # a bad fixtures file: ValueError naming it (exit 2)
    check_exposure(settings)  # off loopback without TLS: ValueError naming the risk (exit 2)
    return settings


def _bad_input(msg: str) -> int:
    print(f"wpconsole serve: error: {msg}", file=sys.stderr)
    return 2


def run_serve(args: argparse.Namespace) -> int:
    """Supervise the control and console processes until Ctrl-C / SIGTERM; 0 on a clean shutdown, 2 on bad
    input, 1 when start-up failed."""
    from server.console.auth import TokenCheck, generate_token
    from server.supervisor import Supervisor

    try:
        settings = settings_from_args(args)
    except ValidationError as exc:
        errs = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors())
        return _bad_input(errs)
    except (ValueError, OSError) as exc:
        return _bad_input(str(exc))
    try:
        settings, material = resolve_tls(settings)
    except (ValueError, OSError) as exc:
        return _bad_input(str(exc))
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    token = (settings.token.get_secret_value() if settings.token else None) or generate_token()
    viewer = (settings.viewer_token.get_secret_value() if settings.viewer_token else None) or generate_token()
    for name, value in (("WPCONSOLE_TOKEN", token), ("WPCONSOLE_VIEWER_TOKEN", viewer)):
        try:
            TokenCheck(value)
        except ValueError as exc:
            return _bad_input(f"{name}: {exc}")
    if viewer == token:
        return _bad_input("WPCONSOLE_VIEWER_TOKEN: must differ from the operator token (WPCONSOLE_TOKEN)")
    settings = settings.model_copy(update={"viewer_token": SecretStr(viewer)})
    try:
        from server.tools.bringup.report import check_required

        check_required(settings)  # a passing bring-up report for these drives, when asked for
    except ValueError as exc:
        return _bad_input(str(exc))
    supervisor = Supervisor(settings, token)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: supervisor.request_stop())
    try:
        try:
            supervisor.start()
        except RuntimeError as exc:
            print(f"wpconsole serve: could not start: {exc}", file=sys.stderr)
            return 1
        _announce(supervisor, tls_banner_lines(settings, material))
        try:
            supervisor.watch()
        except RuntimeError as exc:
            print(f"wpconsole serve: giving up: {exc}", file=sys.stderr)
            return 1
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second SIGTERM must not cut the safe shutdown short
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        supervisor.shutdown()
        print("wpconsole serve: arm disabled, recordings finalised, bye", flush=True)
    return 0


def _announce(supervisor: Supervisor, tls_lines: list[str]) -> None:
    s = supervisor.settings
    base = f"{'https' if s.tls else 'http'}://{s.host}:{s.port}"
    lines = [
        f"wpconsole serve: {s.backend} backend, {s.arm} arm, {supervisor.rate_hz:g} Hz",
        f"  REST + WebSocket: {base}/api  (docs: {base}/docs)",
    ]
    if s.viser:
        lines.append(f"  operator page:    {base}/" if s.tls else f"  operator page:    http://{s.host}:{s.viser_port}")
    lines += tls_lines
    from server.console.live.start import banner_lines

    lines += banner_lines(s)
    lines.append(f"  processes:        control pid {supervisor.control.pid}, console pid {supervisor.console.pid}")
    if s.viewer_token is not None:  # before the operator's: the last line of the banner (tests wait for it)
        lines.append(f"  viewer token:     {s.viewer_token.get_secret_value()}  (reads only)")
    lines.append(f"  operator token:   {supervisor.token}")
    print("\n".join(lines), flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="wpconsole serve")
    add_serve_arguments(parser)
    return run_serve(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
