"""The Python client (``client/``, ``wpconsole_client``) against a real ``wpconsole serve`` on the simulated arm.

One served console for the module, with the real 5 s lease: a script that only reads keeps the lock through
30 s of a replay (the keep-alive thread), loses it with ``LeaseLost`` when another client forces it, meets
each error class from its real cause, records and reads the recording back as tables; the asyncio console
has the same methods and runs the same calls; the typed answers match the served ``/openapi.json`` field for
field (``tests/client_schema.py``), and a field added on either side fails that check.
"""

from __future__ import annotations

import asyncio
import copy
import dataclasses
import inspect
import json
import socket
import typing
from collections.abc import Iterator
from pathlib import Path

import httpx
import pandas as pd
import pytest
from client_schema import mismatches
from client_support import after_loop_s, console, served_console, teach_three_pushes
from mcap.reader import make_reader
from serve_process import ServeProcess
from server_support import TOKEN
from websockets.sync.client import connect
from wpconsole_client import (
    AsyncConsole,
    Console,
    ConsoleError,
    ConsoleUnreachable,
    Invalid,
    LeaseLost,
    NotFound,
    Refused,
    Unauthorized,
    read_recording,
)
from wpconsole_client.columns import state_columns
from wpconsole_client.types import ANSWERS, ControlStatus, State

REPLAY_SPEED = 0.1  # the slowest replay: a path taught over 3.2 s lasts 32 s
TAUGHT_S = 3.2


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServeProcess]:
    yield from served_console(tmp_path_factory.mktemp("client"))


@pytest.mark.timeout(240)
def test_a_script_holds_the_lock_through_30_s_of_watching_a_replay_with_reads_only(served: ServeProcess) -> None:
    c = console(served)
    lease_timeout_s = c.config().lease_timeout_s
    assert lease_timeout_s == 5.0  # the real lease: without a request for 5 s the lock falls back
    with c.control(owner="watcher") as arm:
        arm.reset()
        assert arm.enable().enabled
        path = teach_three_pushes(arm, "watched", min_duration_s=TAUGHT_S)
        arm.mode("hold")
        started = arm.replay(path.id, speed=REPLAY_SPEED)
        assert started.mode == "replay" and started.t_s is not None
        renewals_before = arm.keeper.renewals  # type: ignore[union-attr]
        # From here on, reads only: the state stream and GET /api/state.
        watched: list[State] = []
        with arm.stream(rate_hz=20) as states:
            for st in states:
                watched.append(st)
                if st.mode != "replay" or not st.enabled:
                    break
        ended = arm.state()
        held = arm.control_status()
        renewals = arm.keeper.renewals - renewals_before  # type: ignore[union-attr]
    assert ended.t_s is not None
    watched_s = ended.t_s - started.t_s
    print(f"watched {watched_s:.1f} s of loop time, {len(watched)} samples, {renewals} renewals")
    assert watched_s >= 30.0, watched_s
    assert held == ControlStatus(held=True, owner="watcher")  # never lost: no one else's, never expired
    assert {s.control.owner for s in watched} == {"watcher"}
    assert all(s.enabled for s in watched[:-1]) and ended.enabled and ended.faults == ()
    assert ended.mode == "hold"  # the replay ran to its end: the arm holds its last point
    progress = [s.replay.progress for s in watched if s.replay is not None and s.replay.phase == "path"]
    assert progress and max(progress) > 0.95, progress[-5:]
    assert renewals >= int(watched_s / lease_timeout_s)  # the keep-alive, not the reads, held the lease
    after = c.state()  # the block's end released the lock, and the console disabled the arm
    assert after.control == ControlStatus(held=False, owner=None) and not after.enabled


def test_lease_lost_when_another_client_forces_the_lock(served: ServeProcess) -> None:
    first, second = console(served), console(served)
    # A write right after the takeover: the console's answer names the new holder.
    with pytest.raises(LeaseLost) as lost, first.control(owner="first") as arm:
        arm.reset()
        with second.control(owner="second", force=True):
            arm.enable()
    assert "control lock held by 'second'" in lost.value.detail and lost.value.status == 409, lost.value
    # Reads only: the keep-alive sees the loss, and the next call in the script's thread raises it.
    ctl = first.control(owner="first")
    with pytest.raises(LeaseLost) as lost, ctl as arm, second.control(owner="second", force=True) as other:
        assert other.control_status() == ControlStatus(held=True, owner="second")
        assert ctl.keeper.lost.wait(3 * ctl.keeper.period_s), "the keep-alive did not see the takeover"
        stopped = arm.stop()  # STOP still goes out: it needs the token, not the lock
        assert stopped.stopped
        arm.state()
    assert "control lock held by 'second'" in str(lost.value)
    assert first.lease is None and first.keeper is None
    with second.control(owner="second") as arm:
        assert not arm.reset().stopped


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_each_error_from_its_real_cause(served: ServeProcess) -> None:
    c = console(served)
    with pytest.raises(Unauthorized) as e:
        Console(served.url, token="").stop()
    assert e.value.status == 401 and "missing operator token" in e.value.detail
    with pytest.raises(Unauthorized) as e, Console(served.url, token="not-the-token").control():
        pass
    assert e.value.status == 401 and e.value.detail == "wrong operator token"
    with pytest.raises(Refused) as e:
        c.enable()  # outside control(): no lease
    assert "control lock not held" in e.value.detail and not isinstance(e.value, LeaseLost)
    with c.control(owner="errors") as arm:
        arm.stop()
        with pytest.raises(Refused) as e:
            arm.enable()
        assert e.value.detail == "enable refused: the arm is stopped; reset first" and e.value.status == 409
        assert not isinstance(e.value, LeaseLost)
        arm.reset()
        with pytest.raises(Invalid) as e:
            arm.gains(stiffness_n_per_m=(-1.0, 100.0, 100.0))
        assert e.value.field == "stiffness_n_per_m.0" and e.value.status == 422, e.value
        with pytest.raises(Invalid) as e:
            arm.mode("dance")  # type: ignore[arg-type]
        assert e.value.field == "mode"
        with pytest.raises(NotFound) as e:
            arm.taught_path("0badc0de")
        assert e.value.status == 404 and "0badc0de" in e.value.detail
        with pytest.raises(Invalid) as e:
            next(iter(arm.stream(rate_hz=1000)))
        assert e.value.field == "rate_hz" and "rate_hz must be within [1, 100]" in e.value.detail
    nobody = f"http://127.0.0.1:{_free_port()}"
    with pytest.raises(ConsoleUnreachable) as e:
        Console(nobody).state()
    assert e.value.url == nobody and nobody in str(e.value)
    with pytest.raises(ConsoleUnreachable) as e:
        next(iter(Console(nobody).stream(reconnect_s=0.3)))
    assert nobody.replace("http", "ws") in str(e.value)
    for cls in (Refused, Unauthorized, Invalid, NotFound, ConsoleUnreachable, LeaseLost):
        assert issubclass(cls, ConsoleError)


def test_a_recording_reads_back_as_tables(served: ServeProcess, tmp_path: Path) -> None:
    c = console(served)
    with c.control(owner="recorder") as arm:
        arm.reset()
        arm.enable()
        arm.mode("hold")
        with arm.record("tables") as rec:
            arm.sim_force((0.0, 0.0, -10.0), duration_s=0.3)
            after_loop_s(arm, 0.8)
        info = rec.info
    assert info is not None and not info.running and info.drops == 0
    path = rec.download(tmp_path)
    assert path == tmp_path / f"{info.id}.mcap"
    tables = read_recording(path)
    st = tables.state
    ticks = st["tick"].tolist()
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks))) and len(ticks) == info.samples  # every tick
    assert list(st.columns) == state_columns(5) and st.index.name == "t_s"  # the documented columns
    assert st.index.is_monotonic_increasing and st.index[-1] - st.index[0] > 0.8
    with open(path, "rb") as f:
        raw = [json.loads(m.data) for _, ch, m in make_reader(f).iter_messages(topics=["/state"])]
    for i in (0, len(raw) // 2, len(raw) - 1):
        row, msg = st.iloc[i], raw[i]
        assert row["tick"] == msg["tick"] and st.index[i] == msg["t_s"]
        assert row["ee_x_m"] == msg["ee_position_m"][0] and row["setpoint_z_m"] == msg["setpoint_m"][2]
        assert row["q_0_rad"] == msg["q_rad"][0] and row["current_4_a"] == msg["current_a"][4]
        assert row["force_z_n"] == msg["wrench_n"][2]
        assert row["stiffness_y_n_per_m"] == msg["gains"]["stiffness_n_per_m"][1]
        assert row["control_owner"] == "recorder" and row["mode"] == "hold"
    assert st["force_z_n"].min() < -9.0  # the 10 N push shows
    assert tables.timing["tick"].tolist() == ticks and list(tables.timing.index) == list(st.index)
    assert set(tables.timing.columns) == {"tick", "period_s", "compute_s"}
    events = tables.events["event"].tolist()
    assert events[0] == "recording_started" and events[-1] == "recording_stopped"
    commands = tables.events[tables.events["event"] == "command"]
    pushes = commands[commands["kind"] == "ExternalForce"]
    assert pushes["owner"].tolist() == ["recorder"] and pushes["outcome"].tolist() == ["accepted"], commands
    assert tables.faults["count"].iloc[0] == 0
    written = tables.to_parquet(tmp_path / "parquet")
    back = pd.read_parquet(written["state"])
    pd.testing.assert_frame_equal(back, st)
    assert set(written) == {"state", "timing", "events", "faults", "command"}


def _public(cls: type) -> dict[str, inspect.Signature]:
    return {n: inspect.signature(m) for n, m in inspect.getmembers(cls, callable) if not n.startswith("_")}


def test_the_async_console_has_the_same_methods_and_runs_them(served: ServeProcess) -> None:
    sync, aio = _public(Console), _public(AsyncConsole)
    assert set(sync) == set(aio)
    differ = [n for n in sync if list(sync[n].parameters) != list(aio[n].parameters)]
    assert differ == [], differ

    async def script() -> tuple[State, ControlStatus, int | None]:
        async with AsyncConsole(served.url, TOKEN) as c:
            async with c.control(owner="async") as arm:
                await arm.reset()
                assert (await arm.enable()).enabled
                await arm.mode("hold")
                await arm.gains(stiffness_n_per_m=2000.0)
                st = await arm.wait_until(lambda s: s.gains.stiffness_n_per_m == (2000.0,) * 3, 10.0)
                await arm.settle()
                async with arm.stream(rate_hz=50) as states:
                    n = 0
                    async for _ in states:
                        n += 1
                        if n == 5:
                            break
                    seq = states.seq
                held = await arm.control_status()
            after = await c.state()
            assert after.control.held is False and not after.enabled
            return st, held, seq

    st, held, seq = asyncio.run(script())
    assert st.mode == "hold" and held == ControlStatus(held=True, owner="async") and seq == 5


def _answer_classes(cls: type, seen: dict[str, type]) -> dict[str, type]:
    """``cls`` and every dataclass its fields hold, by their ``SCHEMA`` name."""
    seen[cls.SCHEMA] = cls  # type: ignore[attr-defined]
    for hint in typing.get_type_hints(cls).values():
        for t in (hint, *typing.get_args(hint), *(a for x in typing.get_args(hint) for a in typing.get_args(x))):
            if dataclasses.is_dataclass(t) and t.SCHEMA not in seen:  # type: ignore[union-attr]
                _answer_classes(t, seen)  # type: ignore[arg-type]
    return seen


def test_the_typed_answers_match_the_consoles_schema(served: ServeProcess) -> None:
    schemas = httpx.get(f"{served.url}/openapi.json", timeout=10.0).json()["components"]["schemas"]
    problems = [p for cls in ANSWERS for p in mismatches(cls, schemas)]
    assert problems == [], "\n".join(problems)
    covered: dict[str, type] = {}
    for cls in ANSWERS:
        _answer_classes(cls, covered)
    assert set(covered) == {c.SCHEMA for c in ANSWERS}  # type: ignore[attr-defined]  # every nested one checked
    # The stream's samples are the state's fields plus their number and stamp.
    with connect(f"{served.url.replace('http', 'ws')}/api/ws?rate_hz=50") as ws:
        sample = json.loads(ws.recv(timeout=10.0))
    assert set(sample) == {f.name for f in dataclasses.fields(State)} | {"seq", "stamp_s"}


def test_a_field_added_on_either_side_fails_the_schema_check(served: ServeProcess) -> None:
    schemas = httpx.get(f"{served.url}/openapi.json", timeout=10.0).json()["components"]["schemas"]
    served_side = copy.deepcopy(schemas)
    served_side["StateOut"]["properties"]["grip_force_n"] = {"type": "number"}
    assert mismatches(State, served_side) == ["State.grip_force_n: in the console's StateOut only"]
    hints = typing.get_type_hints(State)
    fields = [(f.name, hints[f.name], dataclasses.field(default=f.default)) for f in dataclasses.fields(State)]
    client_side = dataclasses.make_dataclass(
        "State", [*fields, ("grip_force_n", float, dataclasses.field(default=0.0))]
    )
    client_side.SCHEMA = "StateOut"  # type: ignore[attr-defined]
    assert mismatches(client_side, schemas) == ["State.grip_force_n: in the client only (not in StateOut)"]
    changed = copy.deepcopy(schemas)
    changed["StateOut"]["properties"]["tick"] = {"type": "number"}
    assert mismatches(State, changed) == ["State.tick: the client reads ('integer',), the console says ('number',)"]
    changed["StateOut"]["properties"]["mode"]["enum"].append("wave")
    assert any(p.startswith("State.mode:") for p in mismatches(State, changed))
