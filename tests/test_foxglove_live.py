"""Foxglove live over the in-process runtime: a protocol-level client sees the channels advertised with
Foxglove's schemas, /state at >= 45 Hz of loop time, frame transforms whose chain is the controller's
end-effector position, the hand force of /state, the URDF; a recording carries the same schemas."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from foxglove_client import rate_from_t_s, receive
from mcap.reader import NonSeekingReader
from server_support import serve

from server.formats.foxglove import ArmFrames
from server.formats.recording import read_messages
from server.recorder.writer import FRAMES_PERIOD_S
from server.settings import Settings

TOPICS = ("/state", "/tf", "/hand_force", "/robot_description", "/events")


def _chain_position(message: dict) -> np.ndarray:  # type: ignore[type-arg]
    """The ee origin in base, composing the transforms base -> ... -> ee of one FrameTransforms message."""
    import pinocchio as pin

    M = pin.SE3.Identity()
    for tf in message["transforms"]:
        t, r = tf["translation"], tf["rotation"]
        M = M * pin.XYZQUATToSE3(np.array([t["x"], t["y"], t["z"], r["x"], r["y"], r["z"], r["w"]]))
    return np.asarray(M.translation)


def test_a_foxglove_client_sees_state_frames_force_and_urdf(tmp_path: Path) -> None:
    with serve(recordings_dir=str(tmp_path)) as srv:
        live = srv.runtime.live
        assert live is not None and live.foxglove is not None and live.foxglove.port not in (0, 8765)
        lease = srv.acquire()
        assert srv.client.post("/api/enable", headers=srv.auth(lease)).status_code == 200
        r = srv.client.put("/api/sim/external_force", json={"force_n": [0.0, 0.0, 8.0]}, headers=srv.auth(lease))
        assert r.status_code == 200, r.text
        got = receive(live.foxglove.url, TOPICS, duration_s=2.0)
    ch = got.channels
    assert ch["/tf"]["schemaName"] == "foxglove.FrameTransforms"
    assert ch["/hand_force"]["schemaName"] == "foxglove.Vector3"
    assert ch["/state"]["schemaName"] == "wpconsole.State" and all(c["encoding"] == "json" for c in ch.values())
    states = got.messages["/state"]
    rate = rate_from_t_s(states)
    print(f"/state over Foxglove: {len(states)} samples, {rate:.1f} Hz of loop time")
    assert rate >= 45.0
    # one publication = one snapshot on every channel, with the same log time: pair them by it
    by_time = {t: m for t, m in states}
    tfs = [(t, m) for t, m in got.messages["/tf"] if t in by_time]
    assert len(tfs) >= 0.9 * len(states)
    names = [(tf["parent_frame_id"], tf["child_frame_id"]) for tf in tfs[0][1]["transforms"]]
    assert names == [("base", "link1"), ("link1", "link2"), ("link2", "link3"), ("link3", "link4"),
                     ("link4", "link5"), ("link5", "ee")]  # fmt: skip
    for t, tf in tfs:
        assert _chain_position(tf) == pytest.approx(by_time[t]["ee_position_m"], abs=1e-9)
        assert tf["transforms"][0]["timestamp"]["sec"] * 10**9 + tf["transforms"][0]["timestamp"]["nsec"] == t
    forces = [(t, m) for t, m in got.messages["/hand_force"] if t in by_time]
    assert len(forces) >= 0.9 * len(states)
    for t, f in forces:
        assert [f["x"], f["y"], f["z"]] == pytest.approx(by_time[t]["wrench_n"], abs=1e-12)
    assert max(abs(f["z"]) for _, f in forces) > 4.0  # the 8 N push is there
    urdf = got.messages["/robot_description"]
    assert urdf and '<link name="ee"' in urdf[0][1]["data"] and '<robot name="workpartner">' in urdf[0][1]["data"]
    _layout_reads_what_is_served(got.channels, by_time[tfs[-1][0]], forces[-1][1], names)


def _layout_reads_what_is_served(channels: dict, state: dict, force: dict, links: list) -> None:  # type: ignore[type-arg]
    """docs/foxglove-layout.json: its 3D panel follows a served frame and loads the URDF from the served
    topic; every plotted path is a served topic's number."""
    import json
    import re

    layout = json.loads((Path(__file__).resolve().parents[1] / "docs" / "foxglove-layout.json").read_text())
    three_d = layout["configById"]["3D!arm"]
    assert three_d["followTf"] in {p for p, _ in links} | {c for _, c in links}
    urdf = three_d["layers"]["arm"]
    assert (urdf["layerId"], urdf["sourceType"], urdf["topic"]) == ("foxglove.Urdf", "topic", "/robot_description")
    assert channels["/robot_description"]["schemaName"] == "std_msgs/String"
    messages = {"/state": state, "/hand_force": force}
    plotted = [p["value"] for k, v in layout["configById"].items() if k.startswith("Plot!") for p in v["paths"]]
    assert len(plotted) == 8
    for value in plotted:
        m = re.fullmatch(r"(/\w+)\.(\w+)(?:\[(\d)\])?", value)
        assert m and m.group(1) in channels, value
        field = messages[m.group(1)][m.group(2)]
        number = field[int(m.group(3))] if m.group(3) else field
        assert isinstance(number, float), value


def test_foxglove_events_carry_the_hub_events_and_fault_changes(tmp_path: Path) -> None:
    import threading

    with serve(recordings_dir=str(tmp_path)) as srv:
        live = srv.runtime.live
        assert live is not None and live.foxglove is not None
        box: dict = {}  # type: ignore[type-arg]
        t = threading.Thread(target=lambda: box.update(got=receive(live.foxglove.url, ("/events", "/state"), 2.5)))
        t.start()
        # wait until the client subscribed (its /state samples flow), then make events
        from server_support import wait_for

        assert wait_for(lambda: live.foxglove._events.has_sinks(), 10.0)
        lease = srv.acquire(owner="fox")
        assert srv.client.post("/api/stop", headers=srv.auth(lease)).status_code == 200
        t.join(10.0)
    events = [m for _, m in box["got"].messages["/events"]]
    kinds = [e["event"] for e in events]
    assert "lock_forced" in kinds or "lock_acquired" in kinds, kinds
    faults = [e for e in events if e["event"] == "faults"]
    assert [e["stopped"] for e in faults] == [True], events


def test_a_recording_has_the_frames_and_force_with_the_live_schemas(tmp_path: Path) -> None:
    with serve(recordings_dir=str(tmp_path)) as srv:
        live = srv.runtime.live
        assert live is not None and live.foxglove is not None
        got = receive(live.foxglove.url, ("/tf", "/hand_force", "/robot_description"), 0.3)
        later = receive(live.foxglove.url, ("/robot_description",), 0.3)  # a second client gets the URDF at once
        assert len(got.messages["/robot_description"]) == len(later.messages["/robot_description"]) == 1
        lease = srv.acquire()
        rec = srv.client.post("/api/recordings", json={"name": "fox"}, headers=srv.auth(lease)).json()["id"]
        t0 = srv.state()["t_s"]
        from server_support import wait_for

        assert wait_for(lambda: srv.state()["t_s"] > t0 + 0.5, 10.0)
        assert srv.client.post(f"/api/recordings/{rec}/stop", headers=srv.auth(lease)).status_code == 200
    path = tmp_path / f"{rec}.mcap"
    schemas = {}
    with open(path, "rb") as f:
        for schema, channel, _ in NonSeekingReader(f).iter_messages(log_time_order=False):
            schemas[channel.topic] = (schema.name, schema.encoding, schema.data.decode(), channel.message_encoding)
    for topic in ("/tf", "/hand_force", "/robot_description"):
        advertised = got.channels[topic]
        assert schemas[topic] == (advertised["schemaName"], "jsonschema", advertised["schema"], "json"), topic
    states = [m for _, m in read_messages(path, "/state")]
    tfs = [m for _, m in read_messages(path, "/tf")]
    span_s = states[-1]["t_s"] - states[0]["t_s"]
    assert span_s > 0.5 and len(tfs) == pytest.approx(span_s / FRAMES_PERIOD_S, rel=0.1)  # 50 Hz of loop time
    frames = ArmFrames(srv.runtime.hub.arm)
    last = states[-1]
    assert _chain_position(frames.message(last["q_rad"], 0)) == pytest.approx(last["ee_position_m"], abs=1e-9)
    assert len([m for _, m in read_messages(path, "/robot_description")]) == 1


def test_the_messages_carry_the_foxglove_sdk_fields() -> None:
    """Each JSON message builds the SDK's own typed message field for field (a misspelt field would not)."""
    from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3

    from controller.kinematics import workpartner_arm
    from server.formats.foxglove import FORCE_TOPIC, FRAMES_TOPIC, SCHEMAS, force_message

    msg = ArmFrames(workpartner_arm()).message((0.1, -0.4, -1.0, 0.3, 0.2), 1_700_000_000_123_456_789)
    typed = FrameTransforms(
        transforms=[
            FrameTransform(
                timestamp=Timestamp(**tf["timestamp"]),
                parent_frame_id=tf["parent_frame_id"],
                child_frame_id=tf["child_frame_id"],
                translation=Vector3(**tf["translation"]),
                rotation=Quaternion(**tf["rotation"]),
            )
            for tf in msg["transforms"]
        ]
    )
    assert len(typed.encode()) > 6 * 40
    assert msg["transforms"][0]["timestamp"] == {"sec": 1_700_000_000, "nsec": 123_456_789}
    item = SCHEMAS[FRAMES_TOPIC][1]["properties"]["transforms"]["items"]
    assert all(set(tf) == set(item["required"]) == set(item["properties"]) for tf in msg["transforms"])
    force = force_message((1.0, float("nan"), -2.5))
    assert Vector3(**force).encode() and force == {"x": 1.0, "y": 0.0, "z": -2.5}
    assert set(SCHEMAS[FORCE_TOPIC][1]["properties"]) == set(force)


def test_live_settings_are_bounded() -> None:
    from pydantic import ValidationError

    assert Settings.model_fields["foxglove_port"].default == 8765 and Settings.model_fields["foxglove"].default
    assert not Settings.model_fields["zenoh"].default
    bad_values = (
        {"zenoh_rate_hz": 0.5}, {"zenoh_rate_hz": 201}, {"foxglove_rate_hz": 0}, {"foxglove_port": 70000},
        {"zenoh": True, "zenoh_listen": "127.0.0.1:7447"}, {"zenoh_connect": "tcp/127.0.0.1:7447"},
    )  # fmt: skip
    for bad in bad_values:
        with pytest.raises(ValidationError):
            Settings(**bad)  # type: ignore[arg-type]
    ok = Settings(zenoh=True, zenoh_listen="tcp/127.0.0.1:7447", zenoh_connect="tcp/[::1]:7448", zenoh_rate_hz=200)
    assert ok.zenoh_listen == "tcp/127.0.0.1:7447"


def test_the_in_process_runtime_refuses_a_foxglove_port_in_use(tmp_path: Path) -> None:
    import socket

    from server.console.live.start import LiveUnavailable
    from server.inprocess import build_runtime

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        rt = build_runtime(Settings(recordings_dir=tmp_path, viser=False, foxglove_port=port, watchdog_s=5.0))
        with pytest.raises(LiveUnavailable, match=f"Foxglove server on 127.0.0.1:{port}: .*Address already in use"):
            rt.start()
        assert not rt.loop.running and not rt.started
        rt.shutdown()
