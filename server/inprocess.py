"""What one served console runs: the backend arm, the controller, the loop thread, the hub, the recordings.

``build_runtime(settings, token)`` opens everything (nothing runs yet); ``start()`` starts the loop and
the lease watcher; ``shutdown()`` holds and disables the arm, finalises every recording, stops the
threads and closes the arm. Used by the app's lifespan (tests) and by ``wpconsole serve``.
"""

from __future__ import annotations

import gc
import logging
import os
import sys
from dataclasses import dataclass

from controller.commands import ArmCommand
from controller.kinematics import ArmModel
from hardware.base import Arm
from server.console.auth import generate_token
from server.console.hub import Hub
from server.console.live.start import LiveServers, start_live
from server.console.seams import ControlProcessStatus
from server.console.teach_service import TeachService, teach_service
from server.control.build import build_loop, open_arm
from server.control.loop import ControlLoop
from server.formats.foxglove import ArmFrames
from server.formats.provenance import provenance
from server.recorder.recordings import Recordings
from server.settings import Settings, controller_model

log = logging.getLogger("wpconsole.server")


@dataclass
class Runtime:
    settings: Settings
    token: str
    arm: Arm
    model: ArmModel
    loop: ControlLoop
    hub: Hub
    recordings: Recordings
    teach: TeachService
    started: bool = False
    live: LiveServers | None = None

    def start(self) -> None:
        if self.started:
            return
        sys.setswitchinterval(self.settings.switch_interval_s)  # FIELD-NOTES: 5 ms GIL hand-over is too coarse
        # Everything built so far lives for the whole run: move it out of the collector's sight, so that
        # a full collection (which holds the GIL, tens of ms with the app loaded) never stalls the loop.
        gc.collect()
        gc.freeze()
        self.loop.start()
        self.hub.start()
        try:
            self.live = start_live(self.hub, self.settings)
        except Exception:
            self.hub.stop()
            self.loop.stop()
            raise
        self.started = True

    def serving(self) -> None:
        """Nothing to run beside the app: the loop shares this process (``Served.serving``)."""
        return None

    def process_status(self) -> ControlProcessStatus:
        """The loop runs in this process: its pid is ours."""
        snap = self.loop.latest()
        return ControlProcessStatus(pid=os.getpid(), alive=self.loop.running, ticks=snap.tick if snap else 0)

    def shutdown(self) -> None:
        """Safe stop: arm disabled (holding), recordings finalised, threads stopped, arm closed. Idempotent."""
        if not self.started:
            self.arm.close()
            return
        self.started = False
        try:
            try:
                self.loop.submit(ArmCommand("disable")).exception(timeout=2.0)
                snap = self.loop.latest()
                self.loop.wait_tick(snap.tick + 2 if snap else 2, timeout_s=1.0)  # recorded: enabled False
                self.recordings.log("/events", {"event": "shutdown", "arm": "disabled"})
            except Exception as exc:  # the loop is gone: still finalise the files and close the arm
                log.error("shutdown: the control loop did not disable the arm: %s", exc)
                self.recordings.log("/events", {"event": "shutdown", "arm": f"disable failed: {exc}"})
            self.recordings.stop_all()
        finally:
            if self.live is not None:
                self.live.stop()
            self.hub.stop()
            self.loop.stop()
            self.arm.close()


def build_runtime(settings: Settings, token: str | None = None) -> Runtime:
    """Open the backend named in ``settings`` and wire the loop, hub and recordings (not started)."""
    token = token or (settings.token.get_secret_value() if settings.token else None) or generate_token()
    arm = open_arm(settings)
    try:
        model = controller_model(settings, arm.description)
        loop = build_loop(settings, arm)
        hub = Hub(
            loop,
            ArmModel.from_description(model.description),  # its own data (not the loop's), the same numbers
            token=token,
            force_source=settings.force_source,
            lease_timeout_s=settings.lease_timeout_s,
            read_requires_token=settings.read_requires_token,
            settings_dir=settings.settings_path(),
        )
        frames, metadata = ArmFrames(hub.arm), provenance(settings)
        recordings = Recordings(settings.recordings_dir, loop, hub.control_status, frames=frames, metadata=metadata)
        hub.recordings = recordings
        teach = teach_service(hub, settings)
    except Exception:
        arm.close()
        raise
    return Runtime(settings, token, arm, model, loop, hub, recordings, teach)
