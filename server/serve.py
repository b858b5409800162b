"""``wpconsole serve``: one process with uvicorn (REST + WebSocket), the control loop thread over the
chosen backend, and the viser operator page.

Settings: defaults < ``--config FILE`` (TOML) < ``WPCONSOLE_*`` environment < command-line options.
Prints the URLs and the operator token once (generated unless ``WPCONSOLE_TOKEN`` is set). Ctrl-C and
SIGTERM shut down cleanly: uvicorn stops serving, then the arm is held and disabled, recordings are
finalised and the arm is closed. Bad input: a message on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any

from pydantic import ValidationError

from server.settings import Settings, load_settings

log = logging.getLogger("wpconsole.server")


def add_serve_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``serve`` to a ``wpconsole`` subparsers object; dispatches to ``run_serve``."""
    p: argparse.ArgumentParser = subparsers.add_parser("serve", help="serve the console (REST, WebSocket, viser page)")
    add_serve_arguments(p)
    p.set_defaults(func=run_serve)
    return p


def add_serve_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", choices=("sim", "can-sim", "can", "ideal"), default=None, help="default: sim")
    p.add_argument("--arm", choices=("workpartner", "simpartner"), default=None, help="default: workpartner")
    p.add_argument("--host", default=None, help="bind address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="REST/WebSocket port (default 8000, 0 = ephemeral)")
    p.add_argument("--viser-port", type=int, default=None, help="viser page port (default 8080, 0 = ephemeral)")
    p.add_argument("--no-viser", action="store_true", help="do not serve the viser page")
    p.add_argument("--rate-hz", type=float, default=None, help="control rate (default: sim 1000, CAN 250)")
    p.add_argument("--force-source", choices=("sensor", "current"), default=None)
    p.add_argument("--recordings-dir", default=None, help="where recordings go (default ./recordings)")
    p.add_argument("--lease-timeout-s", type=float, default=None)
    p.add_argument("--watchdog-s", type=float, default=None, help="loop stall fault (default max(0.25 s, 50 periods))")
    p.add_argument("--config", default=None, help="TOML settings file")
    p.add_argument("--can-interface", default=None, help="python-can interface (can backend), e.g. socketcan")
    p.add_argument("--can-channel", default=None, help="python-can channel (can backend), e.g. can0")
    p.add_argument("--can-bitrate", type=int, default=None)
    p.add_argument(
        "--sim-perturb", type=int, default=None, metavar="SEED", help="simulate an arm unlike its description"
    )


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
        "lease_timeout_s": args.lease_timeout_s,
        "watchdog_s": args.watchdog_s,
        "can_interface": args.can_interface,
        "can_channel": args.can_channel,
        "can_bitrate": args.can_bitrate,
        "sim_perturb": args.sim_perturb,
    }
    if args.no_viser:
        overrides["viser"] = False
    return load_settings(args.config, **overrides)


def _bad_input(msg: str) -> int:
    print(f"wpconsole serve: error: {msg}", file=sys.stderr)
    return 2


def _start_page(runtime: Any, settings: Settings) -> Any:
    """The viser page (``web.console.ConsolePage``) when it is available, else None."""
    if not settings.viser:
        return None
    try:
        from web.console import ConsolePage
    except ImportError:
        return None
    api_url = f"http://{settings.host}:{settings.port}" if settings.port else None
    page = ConsolePage(runtime.hub, host=settings.host, port_num=settings.viser_port, api_url=api_url)
    page.start()
    return page


def run_serve(args: argparse.Namespace) -> int:
    """Serve until Ctrl-C / SIGTERM; 0 on a clean shutdown, 2 on bad input, 1 when start-up failed."""
    import uvicorn

    from server.app import create_app
    from server.runtime import build_runtime

    try:
        settings = settings_from_args(args)
    except ValidationError as exc:
        errs = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors())
        return _bad_input(errs)
    except (ValueError, OSError) as exc:
        return _bad_input(str(exc))
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    sys.setswitchinterval(settings.switch_interval_s)
    try:
        runtime = build_runtime(settings)
    except ValueError as exc:
        return _bad_input(str(exc))
    except Exception as exc:
        print(f"wpconsole serve: could not open the {settings.backend!r} backend: {exc}", file=sys.stderr)
        return 1
    page = None
    try:
        runtime.start()
        _below_the_loop(runtime)
        page = _start_page(runtime, settings)
        app = create_app(runtime)
        config = uvicorn.Config(app, host=settings.host, port=settings.port, log_level="warning", lifespan="on")
        server = _ConsoleServer(config)
        _announce_when_up(server, runtime, page, settings)
        server.run()
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second SIGTERM must not cut the safe shutdown short
        if page is not None:
            page.stop()
        runtime.shutdown()
        print("wpconsole serve: arm disabled, recordings finalised, bye", flush=True)
    return 0


def _below_the_loop(runtime: Any) -> None:
    """Under a real-time control thread, run the serving threads (this one and the threads it starts:
    uvicorn's worker pool, viser) just below it: a server thread preempted by other processes while it
    holds the GIL would stall the control thread for a whole OS time slice (priority inversion)."""
    loop = runtime.loop
    if loop.rt_priority is None or loop.rt_error is not None:
        return
    with contextlib.suppress(AttributeError, OSError, ValueError):
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(max(1, loop.rt_priority - 2)))


def _console_server_class() -> type:
    import uvicorn

    class ConsoleServer(uvicorn.Server):
        """uvicorn's server, but a SIGTERM/SIGINT is not re-raised after its graceful stop: the console
        still has to disable the arm and finalise recordings (uvicorn would kill the process first)."""

        @contextlib.contextmanager
        def capture_signals(self) -> Iterator[None]:
            if threading.current_thread() is not threading.main_thread():
                yield
                return
            original = {sig: signal.signal(sig, self.handle_exit) for sig in (signal.SIGINT, signal.SIGTERM)}
            try:
                yield
            finally:
                for sig, handler in original.items():
                    signal.signal(sig, handler)

    return ConsoleServer


def _ConsoleServer(config: Any) -> Any:  # a factory standing in for the class
    return _console_server_class()(config)


def _announce_when_up(server: Any, runtime: Any, page: Any, settings: Settings) -> None:
    """Print the URLs and the token once uvicorn is listening (the port may be ephemeral)."""
    import time

    def announce() -> None:
        while not server.started:
            if server.should_exit:
                return
            time.sleep(0.02)
        port = settings.port
        servers = getattr(server, "servers", None) or []
        for s in servers:
            for sock in s.sockets:
                port = sock.getsockname()[1]
                break
        lines = [
            f"wpconsole serve: {settings.backend} backend, {settings.arm} arm, {runtime.loop.rate_hz:g} Hz",
            f"  REST + WebSocket: http://{settings.host}:{port}/api  (docs: http://{settings.host}:{port}/docs)",
        ]
        if page is not None:
            lines.append(f"  operator page:    http://{settings.host}:{page.viser_port}")
        if runtime.loop.rt_error:
            lines.append(f"  note: control thread without real-time priority ({runtime.loop.rt_error})")
        lines.append(f"  operator token:   {runtime.token}")
        print("\n".join(lines), flush=True)

    threading.Thread(target=announce, name="announce", daemon=True).start()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="wpconsole serve")
    add_serve_arguments(parser)
    return run_serve(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
