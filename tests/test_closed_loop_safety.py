"""Closed-loop safety on the simulated arm (issue 3): workspace boundary, force limit, reset semantics."""

from __future__ import annotations

import numpy as np
import pytest

from controller.commands import ArmCommand
from hardware.world import ExternalForce
from server.tools.experiments.rig import Rig, RigError


def test_pushing_to_full_stretch_stops_at_the_workspace_boundary() -> None:
    with Rig("workpartner", progress=False) as rig:
        rig.enable()
        rig.mode("follow")
        rig.run(0.2)
        rig.set_world(ExternalForce((40.0, 0.0, 0.0), start_s=rig.sim_time_s))
        notes: list[str] = []
        cmd_ratio, arm_ratio = 0.0, 0.0
        limits = rig.model.max_speed_rad_s
        q_prev = rig.last.step.q_cmd_rad.copy()

        def watch(snap) -> None:  # type: ignore[no-untyped-def]
            nonlocal cmd_ratio, arm_ratio
            notes.extend(snap.step.notes)
            assert np.all(np.isfinite(snap.step.q_cmd_rad))
            assert np.all(np.isfinite(snap.step.setpoint_m))
            cmd_speed = np.abs(snap.step.q_cmd_rad - q_prev) / rig.dt_s
            q_prev[:] = snap.step.q_cmd_rad
            cmd_ratio = max(cmd_ratio, float(np.max(cmd_speed / limits)))
            arm_ratio = max(arm_ratio, float(np.max(np.abs(snap.arm.dq_rad_s) / limits)))

        rig.run(4.0, on_tick=watch)
        reach = float(np.linalg.norm(rig.last.step.setpoint_m))
        assert reach <= rig.model.description.max_reach_m + 1e-6
        assert reach > 0.55, "the hand should have been pushed out toward full stretch"
        assert notes, "the controller must say why it refused to go further"
        assert cmd_ratio < 1.0, "commanded joint speeds stay under the limits"
        # The drives' own velocity limit holds the joints within a few per cent of it under a 40 N push.
        assert arm_ratio < 1.1


def test_force_over_the_limit_faults_holds_and_needs_an_explicit_reset() -> None:
    with Rig("workpartner", progress=False) as rig:
        rig.enable()
        rig.mode("hold")
        rig.run(0.2)
        rig.set_world(ExternalForce((0.0, 0.0, -200.0), start_s=rig.sim_time_s, duration_s=0.2))
        with pytest.raises(RigError, match="force_limit"):
            rig.run(0.5)
        snap = rig.last
        assert not snap.enabled and snap.stopped
        assert any(f.code == "force_limit" for f in snap.faults)
        q_fault = snap.arm.q_rad.copy()
        for _ in range(500):  # the force is gone; nothing re-enables by itself
            snap = rig.loop.tick()
        assert not snap.enabled and snap.faults
        assert np.max(np.abs(snap.arm.q_rad - q_fault)) < 0.01
        rig.send(ArmCommand("reset"))
        snap = rig.loop.tick()
        assert snap.faults == () and not snap.stopped
        assert not snap.enabled, "reset never enables"
        rig.enable()
        assert rig.loop.tick().enabled
