"""The operator page's new pure parts (issue 25), no browser: the status strip, the fault history on the wall clock,
push mode's free-space warning, the number checks, the fixtures edits, the plots' axes, and the hub's page port."""

from __future__ import annotations

import re
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from controller.commands import SensorRebias
from controller.modes import PRESETS, preset_gains
from controller.types import ControlRequest, LoopStats, ModeCommand, ReplayStatus, Snapshot, Step
from hardware.base import ArmState, Fault, frozen_array
from web.fault_log import FaultLog, wall_clock
from web.feedback import with_faults
from web.layout import STALE_AFTER_S, STATE_COLORS, page_css
from web.plots import Y_INCRS, axes, y_scale
from web.port import RecordingRun
from web.push_watch import NO_CONTACT_S, PushWatch
from web.status import arm_not_ready, fault_markdown
from web.strip import StripFacts, elapsed_text, size_text, strip_html

FORCE_LIMIT = Fault("force_limit", "force 160 N over the limit 150 N", 2.5, "controller")
HOLD = ModeCommand("hold")


def _snap(
    t_s: float = 10.0,
    force: tuple[float, float, float] = (0.0, 0.0, 0.0),
    mode: ModeCommand = HOLD,
    wrench: bool = True,
    **kw: Any,
) -> Snapshot:
    z = frozen_array(np.zeros(3))
    step = Step(
        q_cmd_rad=frozen_array((0.0, 0.5)), setpoint_m=z, anchor_m=z, ee_position_m=z, force_n=frozen_array(force),
        force_detectable=True, mode=mode, gains=preset_gains(mode),
    )  # fmt: skip
    arm = ArmState(t_s, frozen_array((0.0, 0.5)), frozen_array(np.zeros(2)), frozen_array(np.zeros(2)),
                   frozen_array(np.zeros(6)) if wrench else None, True, False)  # fmt: skip
    fields: dict[str, Any] = {"enabled": True, "stopped": False, "faults": ()} | kw
    loop = LoopStats(1000.0, 998.0, period_p99_ms=1.25, budget_used=0.23)
    return Snapshot(7, t_s, "sim", arm, step, loop=loop, **fields)


def _facts(**kw: Any) -> StripFacts:
    base: dict[str, Any] = {
        "owner": None, "faults": (), "recordings": (), "push_warning": None, "loop_silent_s": 0.0,
        "now_wall_s": 1_700_000_000.0, "seq": 1,
    }  # fmt: skip
    return StripFacts(**(base | kw))


def test_the_strip_colours_the_state_word_and_names_mode_owner_and_budget() -> None:
    html = strip_html(_snap(), _facts(owner="Alice Tester"))
    assert f'background:{STATE_COLORS["ENABLED"]}">ENABLED<' in html and STATE_COLORS["ENABLED"] == "#2b8a3e"
    assert "mode <b>hold</b>" in html and "control: <b>Alice Tester</b>" in html and "loop budget <b" in html
    assert ">23 %</b>" in html
    faulted = strip_html(_snap(faults=(FORCE_LIMIT,), enabled=False), _facts())
    assert f'background:{STATE_COLORS["FAULT"]}">FAULT<' in faulted and STATE_COLORS["FAULT"] == "#c92a2a"
    stopped = strip_html(_snap(stopped=True, enabled=False), _facts())
    assert f'background:{STATE_COLORS["STOPPED"]}">STOPPED<' in stopped
    assert 'data-state="STOPPED"' in stopped and "control: free" in stopped


def test_the_strip_escapes_what_front_ends_typed() -> None:
    evil = Fault("x", "<img src=x onerror=alert(1)>", 1.0, "arm")
    log = FaultLog()
    log.update(_snap(faults=(evil,)), 1_700_000_000.0)
    html = strip_html(_snap(faults=(evil,)), _facts(owner="<b>me</b>", faults=tuple(log.active())))
    assert "<img" not in html and "&lt;img src=x onerror=alert(1)&gt;" in html and "&lt;b&gt;me&lt;/b&gt;" in html


def test_the_strip_says_how_old_it_is_on_both_sides() -> None:
    """The browser's side: an age counter and an overlay the CSS shows STALE_AFTER_S after the strip arrived; the
    console's side: a silent loop is named from 0.5 s; a new sequence number every pass (a new element)."""
    html = strip_html(_snap(), _facts(seq=41))
    assert 'data-seq="41"' in html and html.count('class="wp-age"') == 2 and 'class="wp-stale"' in html
    assert "NOT UPDATING" in html and "tick 7" in html
    css = page_css("stop-id", "reset-id", ["k-id"])
    assert f"animation: wp-show 0s linear {STALE_AFTER_S}s forwards" in css and STALE_AFTER_S == 0.5
    assert 'button[id="stop-id"]' in css and "position: sticky" in css and '[id="k-id"] ~ *' in css
    assert "No new tick" not in strip_html(_snap(), _facts(loop_silent_s=0.4))
    assert "No new tick from the control loop for 0.7 s" in strip_html(_snap(), _facts(loop_silent_s=0.7))


def test_the_strip_shows_active_faults_banners_rec_and_the_push_warning() -> None:
    now = 1_700_000_000.0
    log = FaultLog()
    log.update(_snap(t_s=10.0, faults=(FORCE_LIMIT,)), now)  # raised at loop time 2.5: 7.5 s before now
    rec = RecordingRun("0a1b2c3d", "console", now - 83.0, 41_000, 2_345_678)
    drifting = replace(_snap(faults=(FORCE_LIMIT,)), step=replace(_snap().step, force_drift=True))
    html = strip_html(drifting, _facts(faults=tuple(log.active()), recordings=(rec,), push_warning="push +x 10 N"))
    assert (
        f'force_limit: force 160 N over the limit 150 N <span class="wp-dim">(controller, {wall_clock(now - 7.5)})'
        in html
    )
    assert "Reset faults</b> once the cause is gone" in html
    assert '<span class="wp-rec">● REC</span> console <code>0a1b2c3d</code> 1:23 · 2.3 MB' in html
    assert '<div class="wp-warn">⚠ Force estimates disagree' in html and "Re-bias the wrist sensor" in html
    assert '<div class="wp-warn">⚠ push +x 10 N</div>' in html
    assert size_text(512) == "512 B" and size_text(34_500) == "34.5 kB" and elapsed_text(3725.0) == "1:02:05"


def test_the_fault_log_keeps_wall_clock_times_and_active_faults_apart() -> None:
    log = FaultLog(maxlen=3)
    now = 1_700_000_000.0
    new = log.update(_snap(t_s=10.0, faults=(FORCE_LIMIT,)), now)
    assert [e.fault for e in new] == [FORCE_LIMIT] and new[0].raised_wall_s == pytest.approx(now - 7.5)
    assert log.update(_snap(t_s=10.2, faults=(FORCE_LIMIT,)), now + 0.2) == []  # seen: no second toast
    assert log.update(_snap(t_s=11.0), now + 1.0) == [] and log.active() == []
    [cleared] = log.history()
    assert cleared.cleared_wall_s == now + 1.0
    md = fault_markdown(log.history())
    assert md == (
        f"- {wall_clock(now - 7.5)} to {wall_clock(now + 1.0)}: **force_limit** (controller, loop 2.500 s):"
        " force 160 N over the limit 150 N"
    )
    assert re.fullmatch(r"\d\d:\d\d:\d\d\.\d\d\d", wall_clock(now + 0.123)) and wall_clock(now + 0.123).endswith(".123")
    for i in range(5):  # the oldest go first
        log.update(_snap(t_s=20.0 + i, faults=(Fault(f"f{i}", "m", 20.0 + i),)), now + 2 + i)
    assert [e.fault.code for e in log.history()] == ["f2", "f3", "f4"]
    assert [e.fault.code for e in log.active()] == ["f4"]


def test_push_warns_after_a_second_without_contact_and_not_in_contact() -> None:
    push = ModeCommand("push", "x", 10.0)
    watch = PushWatch()
    assert watch.update(_snap(t_s=5.0, mode=push)) == (None, False)
    assert watch.update(_snap(t_s=5.0 + NO_CONTACT_S - 0.01, mode=push)) == (None, False)
    text, new = watch.update(_snap(t_s=5.0 + NO_CONTACT_S, mode=push))
    assert new and text is not None and text.startswith("push +x 10 N: no contact for 1.0 s")
    assert "at about 5 cm/s toward the reach limit" in text  # F/D: 10 N / 200 N s/m
    assert watch.update(_snap(t_s=6.5, mode=push))[1] is False  # said once
    assert watch.update(_snap(t_s=7.0, mode=push, force=(-8.0, 0.0, 0.0))) == (None, False)  # the contact pushes back
    assert watch.update(_snap(t_s=7.9, mode=push)) == (None, False)
    assert watch.update(_snap(t_s=8.1, mode=push))[1] is True  # contact lost for a second: said again
    assert watch.update(_snap(t_s=9.0, mode=ModeCommand("hold"))) == (None, False)
    assert watch.update(_snap(t_s=20.0, mode=push, enabled=False)) == (None, False)


def test_refusals_name_the_faults_and_why_the_arm_cannot_move() -> None:
    faulted = _snap(faults=(FORCE_LIMIT,), enabled=False)
    assert with_faults("enable refused: faults are active; reset first", faulted) == (
        "enable refused: faults are active; reset first (force_limit: force 160 N over the limit 150 N)"
    )
    assert with_faults("enable refused: the arm is stopped; reset first", faulted).endswith("reset first")
    assert arm_not_ready(faulted) == (
        "the arm is faulted (force_limit: force 160 N over the limit 150 N); reset faults, then enable"
    )
    assert arm_not_ready(_snap(stopped=True, enabled=False)) is not None and arm_not_ready(_snap()) is None
    assert arm_not_ready(_snap(enabled=False)) == "the arm is not enabled; enable it first"


def test_the_plots_label_both_axes_and_never_tick_finer_than_their_labels() -> None:
    x, y = axes("offset [mm]")
    assert x["label"] == "time [s] (0 = now)" and y["label"] == "offset [mm]"
    assert min(Y_INCRS) == pytest.approx(0.001) and y["incrs"] == Y_INCRS
    assert sorted(Y_INCRS) == list(Y_INCRS)
    limits = y_scale(1.0)["range"]
    assert limits == {"min": {"pad": 0.1, "soft": -1.0, "mode": 2}, "max": {"pad": 0.1, "soft": 1.0, "mode": 2}}


class _Refusals:
    """The page's Feedback, recording what it was asked to show."""

    def __init__(self) -> None:
        self.refused: list[str] = []

    def refuse(self, client_id: int, s: object, reason: str) -> None:
        self.refused.append(reason)

    def expect(self, client_id: int, what: str, fut: object) -> None:
        pass


def _actions(tmp_path: Any) -> tuple[Any, Any, _Refusals, int]:
    """Page actions over a real hub (ideal backend, not started), one session holding the lock."""
    from types import SimpleNamespace

    from server.inprocess import build_runtime
    from server.settings import load_settings
    from web.actions import PanelActions
    from web.session import Session, Sessions
    from web.world_shown import WorldShown

    rt = build_runtime(load_settings(None, backend="ideal", recordings_dir=str(tmp_path)), token="unit-test-token")
    sessions = Sessions()
    panel = SimpleNamespace(token=SimpleNamespace(value=""), clear_token=lambda: None, set_owned=lambda owned: None)
    client = SimpleNamespace(client_id=3, add_notification=lambda *a, **k: None)
    sessions.add(Session(client, panel, owner="browser-3"))  # type: ignore[arg-type]
    refusals = _Refusals()
    actions = PanelActions(rt.hub, sessions, refusals, WorldShown(), None)  # type: ignore[arg-type]
    return rt, actions, refusals, 3


def test_bad_numbers_are_refused_with_their_bounds_and_nothing_is_sent(tmp_path: Any) -> None:
    rt, actions, refusals, cid = _actions(tmp_path)
    sent: list[object] = []
    try:
        actions.take_control(cid, "unit-test-token", "Alice Tester")
        assert rt.hub.control_status().owner == "Alice Tester"
        snap = _snap()
        actions.port = type("P", (), {"latest": lambda self: snap, "send": lambda self, t, le, c: sent.append(c)})()
        actions.set_stiffness(cid, 0, 500000.0)
        actions.set_stiffness(cid, 1, -5.0)
        actions.set_gains(cid, "mass_kg", (0.0, 5.0, 5.0), "Virtual mass")
        actions.set_mode(cid, "push", "x", 150.0)
        assert refusals.refused == [
            "Kx: stiffness_n_per_m must be within [0, 100000], got (500000.0, 30000.0, 30000.0); nothing was changed",
            "Ky: stiffness_n_per_m must be within [0, 100000], got (30000.0, -5.0, 30000.0); nothing was changed",
            "Virtual mass: mass_kg must be within [0.1, 100], got (0.0, 5.0, 5.0); nothing was changed",
            "Mode: target_force_n must be finite and within +-100 N, got 150.0; nothing was changed",
        ]
        assert sent == []
        actions.restore_gains(cid)
        actions.rebias(cid)
        assert sent == [ControlRequest(gains=PRESETS["hold"]), SensorRebias()]
        snap = _snap(wrench=False)
        actions.rebias(cid)
        assert refusals.refused[-1] == "Re-bias: no wrist force/torque sensor on this arm" and len(sent) == 2
    finally:
        rt.shutdown()


def test_names_and_stop_words(tmp_path: Any) -> None:
    rt, actions, refusals, cid = _actions(tmp_path)
    try:
        actions.take_control(cid, "unit-test-token", "<script>")
        assert refusals.refused == ["Take control: a name is 1-64 of A-Z a-z 0-9 space _ . -"]
        assert not rt.hub.control_status().held
        actions.arm_action(cid, "stop")  # no token typed
        assert refusals.refused[-1] == "STOP: type the operator token to arm STOP (taking control is not needed)"
        actions.sessions.get(cid).panel.token.value = "wrong-token"
        actions.arm_action(cid, "stop")
        assert refusals.refused[-1] == "STOP: wrong operator token: type the operator token to arm STOP"
        assert "Bearer" not in " ".join(refusals.refused)
    finally:
        rt.shutdown()


def test_fixtures_edits_follow_the_apis_rules_and_reach_the_hub(tmp_path: Any) -> None:
    from web.fixture_edits import FixtureEdits

    rt, actions, refusals, cid = _actions(tmp_path)
    rt.start()
    try:
        actions.take_control(cid, "unit-test-token", "")
        edits = FixtureEdits(rt.hub, actions.sessions, refusals)  # type: ignore[arg-type]
        edits.sessions.get(cid).client.add_notification = lambda *a, **k: None
        p = rt.loop.latest().step.ee_position_m
        edits.add_plane(cid, "table", (float(p[0]), float(p[1]), float(p[2]) - 0.05), (0.0, 0.0, 2.0))
        assert refusals.refused[-1].startswith("Add plane: normal must be within [-1, 1]")
        edits.add_plane(cid, "", (0.5, 0.0, 0.0), (0.0, 0.0, 1.0))
        assert refusals.refused[-1] == "Add plane: name must be 1-32 characters, got 0; nothing was changed"
        edits.add_plane(cid, "table", (float(p[0]), float(p[1]), float(p[2]) - 0.05), (0.0, 0.0, 1.0))
        assert rt.hub.fixture_names() == ("table",) and rt.hub.fixtures().planes[0].normal == (0.0, 0.0, 1.0)
        edits.add_plane(cid, "table", (0.5, 0.0, 0.0), (1.0, 0.0, 0.0))
        assert "is taken" in refusals.refused[-1]
        edits.add_plane(cid, "wall", (float(p[0]) - 0.01, 0.0, 0.0), (-1.0, 0.0, 0.0))  # the set-point behind it
        assert refusals.refused[-1].startswith("Add plane 'wall': fixtures refused: the present set-point would lie")
        assert rt.hub.fixture_names() == ("table",)
        edits.set_box(cid, ((0.0, 0.0, 0.0), (0.0, 1.0, 1.0)))
        assert refusals.refused[-1].startswith("Set box: max_m must exceed min_m on every axis: x has 0 >= 0")
        edits.remove_plane(cid, "table")
        assert rt.hub.fixture_names() == () and rt.hub.fixtures().planes == ()
        assert rt.hub.named_fixtures.config.box is None
    finally:
        rt.shutdown()


def test_the_hub_counts_pages_it_resynchronised_and_lists_running_recordings(tmp_path: Any) -> None:
    from server.console.hub import Hub

    rt, _, _, _ = _actions(tmp_path)
    try:
        hub: Hub = rt.hub
        assert hub.pages_resynced == 0 and hub.recordings_running() == ()
        hub.page_resynced("Alice Tester", 1.04, closed=True)
        hub.page_resynced("browser-7", 1.2, closed=False)
        assert hub.pages_resynced == 2
        rec = hub.recordings.start("console")
        [run] = hub.recordings_running()
        assert (run.id, run.name, run.started_s) == (rec.id, "console", rec.started_s) and run.size_bytes >= 0
        hub.recordings.stop(rec.id)
        assert hub.recordings_running() == ()
    finally:
        rt.shutdown()


def test_a_replay_status_says_a_fault_ended_it() -> None:
    from types import SimpleNamespace

    from web.teach_panel import TeachPanel

    teach = SimpleNamespace(paths=lambda: [], teaching=None)
    panel = TeachPanel(teach, lambda cid: None, lambda: None)  # type: ignore[arg-type]
    shown = SimpleNamespace(status=SimpleNamespace(content=""), progress=SimpleNamespace(value=0.0), labels={})
    panel._panels[1] = shown  # type: ignore[assignment]
    running = replace(_snap().step, replay=ReplayStatus(0xABC, "path", 0.4))
    panel.update(replace(_snap(faults=(FORCE_LIMIT,), enabled=False), step=running))
    assert (
        shown.status.content
        == "Replay `00000abc`: path, 40 % (stopped: ended by force_limit: force 160 N over the limit 150 N)"
    )
    panel.update(_snap(faults=(FORCE_LIMIT,), enabled=False))
    assert shown.status.content == "The last replay ended by force_limit: force 160 N over the limit 150 N."
