"""Teach and replay on the console side: the taught paths (``server.console.teach``) and sending one to the loop.

A replay: the taught path resampled at ``REPLAY_RATE_HZ`` (413 beyond ``MAX_REPLAY_POINTS``), checked as a
whole by the controller's own IK, workspace and speed limits from the arm's present joints
(``controller.replay.path_problem``, 422 with the reason), sent as ``ReplayChunk`` commands in batches of
``CHUNK_BATCH`` (each batch applied before the next: the command service holds 64 requests in flight),
then ``ReplayStart``, which the loop refuses (409) unless every chunk arrived and the arm is enabled.
Implements ``web.teach_port.TeachPort`` for the page, with the hub's token and lease checks.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from controller.commands import CHUNK_POINTS, MAX_REPLAY_POINTS, ReplayChunk, ReplayStart, ReplayStop
from controller.config import ControllerConfig
from controller.kinematics import ArmModel
from controller.replay import path_problem
from hardware.values import Vec3
from server.console.hub import Hub
from server.console.seams import wait_applied
from server.console.teach import TaughtPath, Teacher, TeachStore, resample
from server.errors import NotAvailable, Refused, TooLarge, Unprocessable
from server.settings import Settings, controller_config
from web.teach_port import PathInfo

#: Chunks sent before waiting for the loop to apply them.
CHUNK_BATCH = 32


def chunks(key: int, xyz_m: np.ndarray) -> list[ReplayChunk]:
    """The path (N, 3) [m] as ``ReplayChunk`` commands of ``CHUNK_POINTS`` points."""
    out = []
    for index, at in enumerate(range(0, len(xyz_m), CHUNK_POINTS)):
        part = xyz_m[at : at + CHUNK_POINTS]
        flat = np.zeros(3 * CHUNK_POINTS)
        flat[: part.size] = part.ravel()
        out.append(ReplayChunk(key, index, len(part), tuple(flat.tolist())))
    return out


class TeachService:
    """Teach (``Teacher`` into ``TeachStore`` at ``directory``) and replay through ``hub``."""

    def __init__(self, hub: Hub, directory: Path, config: ControllerConfig) -> None:
        self.hub = hub
        self.store = TeachStore(directory)
        self.teacher = Teacher(self.store, hub)
        self.config = config
        self._model: ArmModel | None = None  # its own data (checks run in any thread), built at the first replay
        self._send = threading.Lock()

    # --- already checked (REST) ---------------------------------------------------------------------
    def path(self, path_id: str) -> TaughtPath:
        path = self.store.get(path_id)
        if path is None:
            raise NotAvailable(f"no taught path {path_id!r}")
        return path

    def start_replay(
        self, owner: str, path_id: str, speed: float, stiffness_n_per_m: Vec3 | None = None
    ) -> ReplayStart:
        """Check the path and hand it to the loop (module doc); the ``ReplayStart`` the loop took."""
        path = self.path(path_id)
        xyz = resample(path.t_s, path.position_m)
        if len(xyz) > MAX_REPLAY_POINTS:
            raise TooLarge(f"the path resamples to {len(xyz)} points: at most {MAX_REPLAY_POINTS} can be replayed")
        key = int(path_id, 16)
        start = ReplayStart(key, len(xyz), speed, stiffness_n_per_m)  # ValueError: the caller's 422
        snap = self.hub.latest()
        if snap is None or not snap.enabled:
            raise Refused("replay refused: the arm is not enabled")
        with self._send:
            if self._model is None:
                self._model = ArmModel.from_description(self.hub.arm.description)
            why = path_problem(self._model, self.config, xyz, snap.arm.q_rad, start.speed)
            if why is not None:
                raise Unprocessable(f"replay refused: {why}")
            todo = chunks(key, xyz)
            for at in range(0, len(todo), CHUNK_BATCH):
                for fut in [self.hub.dispatch(c, owner) for c in todo[at : at + CHUNK_BATCH]]:
                    wait_applied(fut)
            wait_applied(self.hub.dispatch(start, owner))
        return start

    def end_replay(self, owner: str) -> None:
        wait_applied(self.hub.dispatch(ReplayStop(), owner))

    # --- web.teach_port.TeachPort (token and lease checked here) -------------------------------------
    @property
    def teaching(self) -> str | None:
        return self.teacher.teaching

    def paths(self) -> list[PathInfo]:
        return self.store.list()

    def positions(self, path_id: str) -> np.ndarray | None:
        path = self.store.get(path_id)
        return None if path is None else path.position_m

    def start_teach(self, token: str | None, lease: str | None, name: str) -> str:
        self.hub.authorize(token, lease)
        try:
            return self.teacher.start(name)
        except ValueError as exc:
            raise Unprocessable(str(exc)) from None

    def stop_teach(self, token: str | None, lease: str | None) -> PathInfo:
        self.hub.authorize(token, lease)
        return self.teacher.stop()

    def replay(self, token: str | None, lease: str | None, path_id: str, speed: float) -> None:
        owner = self.hub.authorize(token, lease)
        try:
            self.start_replay(owner, path_id, speed)
        except ValueError as exc:
            raise Unprocessable(str(exc)) from None

    def stop_replay(self, token: str | None, lease: str | None) -> None:
        self.end_replay(self.hub.authorize(token, lease))


def teach_service(hub: Hub, settings: Settings) -> TeachService:
    """The service of ``settings`` (``teach_dir``, default ``<recordings_dir>/teach``) over ``hub``."""
    directory = settings.teach_path()
    return TeachService(hub, directory, controller_config(settings))
