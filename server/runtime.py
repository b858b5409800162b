"""What one served console runs: the backend arm, the controller, the loop thread, the hub, the recordings.

``build_runtime(settings, token)`` opens everything (nothing runs yet); ``start()`` starts the loop and
the lease watcher; ``shutdown()`` holds and disables the arm, finalises every recording, stops the
threads and closes the arm. Used by the app's lifespan (tests) and by ``wpconsole serve``.
"""

from __future__ import annotations

import gc
import logging
import sys
from dataclasses import dataclass

from controller.kinematics import ArmModel
from hardware.backends import DEFAULT_RATE_HZ, open_backend, sim_world
from hardware.base import Arm
from server.auth import generate_token
from server.calibrate.schema import calibrated_description
from server.hub import Hub
from server.loop import ControlLoop
from server.recorder import Recordings
from server.settings import Settings
from web.port import ArmCommand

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
    started: bool = False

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
        self.started = True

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
            self.hub.stop()
            self.loop.stop()
            self.arm.close()


def build_runtime(settings: Settings, token: str | None = None) -> Runtime:
    """Open the backend named in ``settings`` and wire the loop, hub and recordings (not started)."""
    from controller import Controller, ControllerConfig

    token = token or (settings.token.get_secret_value() if settings.token else None) or generate_token()
    rate = settings.rate_hz or DEFAULT_RATE_HZ[settings.backend]
    arm = open_backend(
        settings.backend,
        settings.arm,
        rate,
        settings.seed,
        can_interface=settings.can_interface,
        can_channel=settings.can_channel,
        can_bitrate=settings.can_bitrate,
        sim_perturb=settings.sim_perturb,
    )
    try:
        model = ArmModel.from_description(calibrated_description(arm.description, settings.calibration))
        overrides = {
            k: getattr(settings, k)
            for k in ("deadband_n", "force_limit_n", "current_observer_per_s", "current_cutoff_hz")
            if getattr(settings, k) is not None
        }
        controller = Controller(model, ControllerConfig(force_source=settings.force_source, **overrides))
        loop = ControlLoop(
            arm,
            controller,
            rate_hz=rate,
            backend=settings.backend,
            rt_priority=settings.rt_priority,
            watchdog_s=settings.watchdog_s,
        )
        hub = Hub(
            loop,
            ArmModel.from_description(arm.description),
            token=token,
            world=sim_world(arm),
            lease_timeout_s=settings.lease_timeout_s,
            read_requires_token=settings.read_requires_token,
        )
        recordings = Recordings(settings.recordings_dir, loop, hub.control_status)
        hub.recordings = recordings
    except Exception:
        arm.close()
        raise
    return Runtime(settings, token, arm, model, loop, hub, recordings)
