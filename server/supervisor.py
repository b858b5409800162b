"""``wpconsole serve`` as a supervisor: it starts the control process and the console process, hosts the
recorder, and watches them.

- The control process (``python -m server.control``) owns the arm and the loop. If it dies, the console
  shows ``control_lost`` within ``CONTROL_TIMEOUT_S``; the supervisor starts a new one, which comes up
  disabled with ``control_restarted`` latched (the simulated arm dies with its process; on CAN the drives'
  consumer heartbeat stops them when the master heartbeat stops).
- The console process (``python -m server.console``) serves REST, WebSocket and the viser page. If it
  dies or hangs (no heartbeat for ``HANG_AFTER_S``), the control process has already stopped the arm
  (``console_lost``); the supervisor kills what is left and promotes the standby console (started with
  ``--standby``: imports done, waiting for ``go`` on stdin) on the same ports, with the control lock free,
  and starts a new standby. Nothing re-enables by itself. A promoted console is judged only once it serves
  (it beat and its port answers; ``ConsoleWatch``): its start-up (the page, the live servers, on a loaded
  machine seconds) never counts as a hang, and its first ``HANG_AFTER_S`` run from then.
- The recorder (``server.recorder.service``) runs here, so recordings outlive a console crash.
SIGTERM / Ctrl-C: the console stops serving, the control process disables the arm, the recordings are
finalised, in that order. The children run in their own sessions: only the supervisor sees the terminal's
signals, and the kernel sends them SIGTERM if the supervisor dies.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Any

from hardware.backends import description_by_name
from server.formats.foxglove import ArmFrames
from server.formats.provenance import provenance
from server.ipc import bus
from server.lifecycle import SETTINGS_ENV, VIEWER_TOKEN_ENV, settings_env
from server.recorder.service import RecorderService
from server.settings import Settings, control_rate_hz, controller_model

log = logging.getLogger("wpconsole.supervisor")

WATCH_PERIOD_S = 0.1
#: A console process that has not beaten for this long after its first beat is hung [s].
HANG_AFTER_S = 2.0
#: Longest start-up of a process before it counts as failed [s].
START_TIMEOUT_S = 60.0
#: A process that ends this soon after its start died early [s]; ``MAX_EARLY_DEATHS`` in a row end the console.
EARLY_DEATH_S = 10.0
MAX_EARLY_DEATHS = 3
TOKEN_ENV = "WPCONSOLE_TOKEN"


def free_port(host: str) -> int:
    """A port the OS reports free now (for ``--port 0``: a restarted console must reuse the same one)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def check_live_ports(settings: Settings) -> None:
    """RuntimeError naming the port when the Foxglove port or the Zenoh TCP listen port is taken (the console
    process would fail to bind it after the supervisor started everything else)."""
    taken: list[tuple[str, str, int, str]] = []
    if settings.foxglove:
        taken.append(("Foxglove", settings.host, settings.foxglove_port, "--foxglove-port P or --no-foxglove"))
    listen = settings.zenoh_listen if settings.zenoh else None
    if listen is not None and listen.startswith("tcp/"):
        host, _, port_text = listen[4:].rpartition(":")
        taken.append(("Zenoh", host.strip("[]"), int(port_text), "another --zenoh-listen"))
    for what, host, port, hint in taken:
        with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((host, port))
            except OSError as exc:
                raise RuntimeError(f"the {what} port {host}:{port} is not free ({exc.strerror}): {hint}") from None


@dataclass
class ConsoleWatch:
    """When the console process counts as hung [monotonic s]: before it serves, only after ``START_TIMEOUT_S``
    from its promotion; once it serves, after ``HANG_AFTER_S`` without a heartbeat, counted from its last beat or
    from when it began to serve, whichever is later (its first heartbeat's grace)."""

    promoted_s: float
    serving_s: float | None = None
    last_beat_s: float | None = None

    def hung(self, now_s: float) -> bool:
        if self.serving_s is None:
            return now_s - self.promoted_s > START_TIMEOUT_S
        return now_s - max(self.serving_s, self.last_beat_s or 0.0) > HANG_AFTER_S


@dataclass
class Child:
    """One supervised process: what it is, its Popen, when it started and how often in a row it died early."""

    name: str
    module: str
    proc: subprocess.Popen[bytes] | None = None
    started_s: float = 0.0
    early_deaths: int = 0

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid


class Supervisor:
    """Runs one console instance: ``start()``, then ``watch()`` until ``request_stop()``, then ``shutdown()``."""

    def __init__(self, settings: Settings, token: str) -> None:
        port = settings.port or free_port(settings.host)
        viser_port = settings.viser_port or free_port(settings.host)
        foxglove_port = settings.foxglove_port or (free_port(settings.host) if settings.foxglove else 0)
        update = {"port": port, "viser_port": viser_port, "foxglove_port": foxglove_port}
        self.settings = settings.model_copy(update=update)
        self.token = token
        self.instance = f"wp{os.getpid()}"
        self.control = Child("control", "server.control")
        self.console = Child("console", "server.console")
        #: A console process that has done its imports and waits to be promoted (a restart costs no imports).
        self.standby = Child("standby console", "server.console")
        frames = ArmFrames(controller_model(self.settings, description_by_name(self.settings.arm)))
        self.recorder = RecorderService(
            self.instance, self.settings.recordings_dir, self.settings.backend, frames, provenance(self.settings)
        )
        #: Set by ``request_stop`` (a signal handler): a plain flag, never a lock (see ``server.control.process``).
        self._stop_requested = False
        self._beats: Any = None
        self.watch_console = ConsoleWatch(time.monotonic())
        self.rate_hz = control_rate_hz(self.settings)

    # --- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> None:
        """Recorder, control process (until it ticks), console process (until it beats and listens)."""
        check_live_ports(self.settings)
        self._beats = bus.heartbeat_service(bus.open_node(), self.instance).subscriber_builder().buffer_size(4).create()
        self.recorder.start()
        self._spawn(self.control, "--supervisor-pid", str(os.getpid()))
        self._await(lambda: self.recorder.last_tick > 0, self.control, "tick")
        self._spawn_standby()
        self._promote()
        self._await(self._console_ready, self.console, "serve")
        self.watch_console.serving_s = time.monotonic()

    def request_stop(self) -> None:
        self._stop_requested = True

    def watch(self) -> None:
        """Restart what died or hung until ``request_stop()``; RuntimeError when a process keeps dying."""
        while not self._stop_requested:
            time.sleep(WATCH_PERIOD_S)
            if not self._stop_requested:
                self.watch_once()

    def watch_once(self) -> None:
        self._take_beats()
        rc = self._exited(self.control)
        if rc is not None:
            self._count_death(self.control, rc)
            self._restart_control(f"the previous one ended with code {rc}")
        rc = self._exited(self.console)
        if rc is not None:
            self._count_death(self.console, rc)
            self._promote()
        elif self.watch_console.serving_s is None and self._console_ready():
            self.watch_console.serving_s = time.monotonic()  # judged from now on
        elif self.watch_console.hung(time.monotonic()):
            log.error("the console process (pid %s) stopped its heartbeat: killing it", self.console.pid)
            self._kill(self.console)
        rc = self._exited(self.standby)
        if rc is not None:
            self._count_death(self.standby, rc)
            self._spawn_standby()

    def shutdown(self) -> None:
        """Console first (stops serving), then the control process (disables the arm), then the recordings."""
        self._terminate(self.standby)
        self._terminate(self.console)
        rc = self._terminate(self.control)
        arm = "disabled" if rc == 0 else f"the control process ended with code {rc}"
        self.recorder.recordings.log("/events", {"event": "shutdown", "arm": arm})
        self.recorder.stop()

    # --- helpers -----------------------------------------------------------------------------------
    def _count_death(self, child: Child, rc: int) -> None:
        early = time.monotonic() - child.started_s < EARLY_DEATH_S
        child.early_deaths = child.early_deaths + 1 if early else 0
        if child.early_deaths >= MAX_EARLY_DEATHS:
            raise RuntimeError(f"the {child.name} process ended {child.early_deaths} times right after its start")
        log.error("the %s process (pid %s) ended with code %s: starting a new one", child.name, child.pid, rc)

    def _env(self) -> dict[str, str]:
        env = dict(os.environ)
        env[SETTINGS_ENV] = settings_env(self.settings)
        env[TOKEN_ENV] = self.token
        if self.settings.viewer_token is not None:
            env[VIEWER_TOKEN_ENV] = self.settings.viewer_token.get_secret_value()
        return env

    def _spawn(self, child: Child, *extra: str) -> None:
        args = [sys.executable, "-m", child.module, self.instance, *extra]
        stdin = subprocess.PIPE if child is self.standby else None
        child.proc = subprocess.Popen(args, env=self._env(), start_new_session=True, stdin=stdin)
        child.started_s = time.monotonic()

    def _restart_control(self, reason: str) -> None:
        self._spawn(self.control, "--supervisor-pid", str(os.getpid()), "--restarted", reason)

    def _spawn_standby(self) -> None:
        self._spawn(self.standby, "--standby")

    def _promote(self) -> None:
        """The standby console becomes the console (it binds the ports now); a new standby is started."""
        proc = self.standby.proc
        if proc is None or proc.poll() is not None or proc.stdin is None:
            self._spawn_standby()
            proc = self.standby.proc
        assert proc is not None and proc.stdin is not None
        proc.stdin.write(b"go\n")
        proc.stdin.flush()
        self.console.proc, self.console.started_s = proc, time.monotonic()
        self.watch_console = ConsoleWatch(self.console.started_s)
        self._spawn_standby()

    def _await(self, ready: Any, child: Child, what: str) -> None:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not ready():
            rc = self._exited(child)
            if rc is not None:
                raise RuntimeError(f"the {child.name} process ended with code {rc} before it could {what}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"the {child.name} process did not {what} within {START_TIMEOUT_S:g} s")
            self._take_beats()
            time.sleep(0.02)

    def _console_ready(self) -> bool:
        self._take_beats()
        if self.watch_console.last_beat_s is None:
            return False
        try:
            with socket.create_connection((self.settings.host, self.settings.port), timeout=0.5):
                return True
        except OSError:
            return False

    def _take_beats(self) -> None:
        while (beat := self._beats.receive()) is not None:
            pid = int(beat.payload().contents.pid)
            beat.delete()
            if pid == self.console.pid:
                self.watch_console.last_beat_s = time.monotonic()

    @staticmethod
    def _exited(child: Child) -> int | None:
        return None if child.proc is None else child.proc.poll()

    @staticmethod
    def _kill(child: Child) -> None:
        if child.proc is not None and child.proc.poll() is None:
            child.proc.kill()
            child.proc.wait(5.0)

    @staticmethod
    def _terminate(child: Child, timeout_s: float = 10.0) -> int | None:
        """SIGTERM, then SIGKILL after ``timeout_s``; the exit code (None when it never ran)."""
        proc = child.proc
        if proc is None:
            return None
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                log.error("the %s process did not stop in %.0f s: killing it", child.name, timeout_s)
                proc.kill()
                proc.wait(5.0)
        return proc.returncode
