"""The operator page's pure parts (no browser): colours, the log stiffness slider, scene change keys, texts."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from controller.modes import PRESETS
from controller.types import LoopStats, ModeCommand, Snapshot, Step
from hardware.base import ArmState, Fault, frozen_array
from web.console import ConsolePage
from web.controls_tab import LOG_K_MAX, LOG_K_MIN, k_from_slider, slider_from_k
from web.scene import force_arrow_points, force_rgb, up_direction
from web.status import arm_state_word, fault_markdown, scene_key, status_markdown


def _snap(
    q: tuple[float, ...] = (0.0, 0.5), force: tuple[float, float, float] = (0.0, 0.0, 0.0), **kw: object
) -> Snapshot:
    z = frozen_array(np.zeros(3))
    step = Step(
        q_cmd_rad=frozen_array(q), setpoint_m=z, anchor_m=z, ee_position_m=z, force_n=frozen_array(force),
        force_detectable=True, mode=ModeCommand("adapt", "y"), gains=PRESETS["hold"],
    )  # fmt: skip
    arm = ArmState(0.0, frozen_array(q), frozen_array(np.zeros(2)), frozen_array(np.zeros(2)), None, True, False)
    fields: dict[str, object] = {"enabled": True, "stopped": False, "faults": ()} | kw
    return Snapshot(1, 0.0, "sim", arm, step, loop=LoopStats(1000.0, 998.0, period_p99_ms=1.25), **fields)  # type: ignore[arg-type]


def test_force_colour_goes_green_yellow_red_with_the_ratio_to_the_limit() -> None:
    assert force_rgb(0.0) == (0, 200, 40)
    assert force_rgb(0.5) == (255, 200, 40)
    assert force_rgb(1.0) == force_rgb(3.0) == (255, 0, 40)
    pts = force_arrow_points(np.array([1.0, 0.0, 0.0]), np.array([0.0, 75.0, 0.0]), 150.0)
    assert pts.shape == (1, 2, 3) and np.allclose(pts[0, 1], [1.0, 0.25, 0.0])  # 0.5 m at the limit


def test_stiffness_slider_is_log10_with_zero_at_the_left_end() -> None:
    assert k_from_slider(LOG_K_MIN) == 0.0
    assert k_from_slider(1.0) == 10.0 and k_from_slider(LOG_K_MAX) == 1e5
    for k in (10.0, 200.0, 30000.0, 1e5):
        assert k_from_slider(slider_from_k(k)) == pytest.approx(k, rel=0.025)
    assert slider_from_k(0.0) == LOG_K_MIN


def test_scene_key_changes_only_with_what_the_scene_shows() -> None:
    a = scene_key(_snap(), None)
    assert scene_key(_snap(q=(0.0, 0.5 + 1e-7)), None) == a  # below a visible change
    assert scene_key(_snap(q=(0.0, 0.501)), None) != a
    assert scene_key(_snap(force=(1.0, 0.0, 0.0)), None) != a
    assert scene_key(_snap(), np.array([0.1, 0.2, 0.3])) != a


def test_status_strip_and_fault_log_texts() -> None:
    md = status_markdown(_snap(), "sim", "browser-3")
    assert "**ENABLED**" in md and "adapt (y)" in md and "998/1000 Hz" in md and "1.25 ms" in md and "browser-3" in md
    f = Fault("force_limit", "force 160 N over the limit 150 N", 2.5, "controller")
    assert arm_state_word(_snap(stopped=True, enabled=False)) == "STOPPED"
    assert arm_state_word(_snap(faults=(f,))) == "FAULT"
    log = fault_markdown([f])
    assert "`force_limit`" in log and "2.500" in log and "over the limit" in log
    assert fault_markdown([]) == "No faults."
    assert up_direction((0.0, 0.0, -9.81)) == "+z" and up_direction((0.0, -9.81, 0.0)) == "+y"


def test_a_lost_control_process_is_a_banner_above_the_status() -> None:
    assert not status_markdown(_snap(), "sim", None).startswith(">")
    lost = Fault("control_lost", "the control process stopped answering after tick 9", 1.0, "server")
    md = status_markdown(_snap(faults=(lost,), enabled=False), "sim", None)
    assert md.startswith("> **⚠ The control process is not running: the arm is stopped.") and "**FAULT**" in md


def test_bad_page_settings_raise_value_error_naming_them() -> None:
    with pytest.raises(ValueError, match="scene_hz"):
        ConsolePage(None, scene_hz=0.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="plot_every"):
        ConsolePage(None, plot_every=0)  # type: ignore[arg-type]


def test_hand_guiding_and_world_commands_are_refused_off_the_simulator(tmp_path: object) -> None:
    """On a backend without a simulated world (here 'ideal'), the gizmo path and the Sim world inputs
    are refused by the page itself, before anything reaches the hub."""
    from server.inprocess import build_runtime
    from server.settings import load_settings

    rt = build_runtime(load_settings(None, backend="ideal", recordings_dir=str(tmp_path)), token="unit-test-token")
    try:
        assert rt.hub.simulated is False
        page = ConsolePage(rt.hub, port_num=0)
        assert page.hand_drag(7, (0.5, 0.0, 0.5)) is False
        page.world(7, "payload", 2.0)
        assert [r for _, r in page.stats.refused] == ["Hand guiding needs the simulated arm", "Simulated world only"]
    finally:
        rt.shutdown()


def test_the_scene_poses_the_arm_like_viser_urdf_update_cfg() -> None:
    """ArmScene.set_q (pinocchio-free numpy, 5 joints) gives the frames ViserUrdf.update_cfg gives."""
    import viser

    from controller.kinematics import workpartner_arm
    from web.scene import ArmScene

    arm = workpartner_arm()
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        scene = ArmScene(server, arm, 150.0)
        assert scene._joints is not None and len(scene._joints) == arm.nq
        q = arm.home_q_rad + np.linspace(0.1, 0.5, arm.nq)
        scene.set_q(q)
        ours = [np.array(f.wxyz) for f, *_ in scene._joints]
        scene.urdf.update_cfg(q)
        theirs = [np.array(f.wxyz) for f, *_ in scene._joints]
        for a, b in zip(ours, theirs, strict=True):
            assert min(np.abs(a - b).max(), np.abs(a + b).max()) < 1e-9  # q and -q: the same rotation
    finally:
        server.stop()


def test_the_drift_alarm_is_a_banner_and_both_estimates_and_the_payload_are_in_the_status() -> None:
    base = _snap(force=(0.0, 0.0, -15.0))
    step = replace(
        base.step,
        force_current_n=frozen_array(np.array([0.0, 0.0, -3.0])),
        force_difference_n=frozen_array(np.array([0.0, 0.0, -12.0])),
        payload_kg=1.5,
    )
    md = status_markdown(replace(base, step=step), "sim", None)
    assert not md.startswith(">") and "|F| 15.0 N (currents 3.0 N) · payload 1.50 kg" in md
    drifting = status_markdown(replace(base, step=replace(step, force_drift=True)), "sim", None)
    assert drifting.startswith("> **⚠ Force estimates disagree") and "**ENABLED**" in drifting  # an alarm, not a stop
