"""State changes on the virtual bus, frame by frame: enable/disable/stop/reset return at once and are walked
in the cyclic exchange (controlwords in RPDO1 every SYNC, statuswords from TPDO1); SYNC never pauses and no
SDO goes out after start-up; a drive that will not enable or not clear its fault says so within 1.2 s; a
drive that reboots is a fault naming it, is re-configured on reset and nothing enables by itself."""

from __future__ import annotations

import contextlib
import os
import struct
import threading
import time
from collections.abc import Callable, Iterator

import can
import numpy as np
import pytest

from hardware.base import ArmState
from hardware.description import workpartner_description
from hardware.elmo import ElmoArm, open_elmo_arm
from hardware.elmo.cansim import new_channel_name
from hardware.elmo.cia402 import State
from hardware.elmo.emulator import DriveEmulator
from hardware.sim import SimArm

NODES = (1, 2, 3, 4, 5)
PERIOD_S = 0.004
#: One call that "returns at once" [s], where waiting would take the 1 s state-change timeout: far above a
#: preempted call on a loaded machine (5.6 ms seen), far below a waiting one. Their <= 1 ms is best-of-N in
#: test_sync_never_pauses_during_enable_and_reset_and_no_sdo_after_start.
RETURNS_AT_ONCE_S = 0.1
#: Frames only the master sends (what a state change could put on the bus by itself).
MASTER_IDS = {0x000, 0x080} | {0x200 + n for n in NODES} | {0x600 + n for n in NODES}


def _recv_all(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (msg := bus.recv(timeout=0)) is not None:
        out.append(msg)
    return out


def _from_master(frames: list[can.Message]) -> list[can.Message]:
    return [m for m in frames if m.arbitration_id in MASTER_IDS]


class Bench:
    def __init__(self, pace: bool) -> None:
        desc = workpartner_description()
        chan = new_channel_name()
        self.observer = can.Bus(interface="virtual", channel=chan)
        self.emu = DriveEmulator(desc, SimArm(desc, control_period_s=PERIOD_S), chan, node_ids=NODES)
        self.arm: ElmoArm = open_elmo_arm("virtual", chan, node_ids=NODES, description=desc, pace=pace)
        self.arm.read()
        _recv_all(self.observer)
        #: Every frame seen since start-up ended.
        self.log: list[can.Message] = []

    def drain(self) -> list[can.Message]:
        new = _recv_all(self.observer)
        self.log += new
        return new

    def tick(self, n: int = 1) -> ArmState:
        for _ in range(n):
            s = self.arm.read()
            self.arm.command(s.q_rad)
        return self.arm.read()

    def until(self, cond: Callable[[ArmState], bool], max_ticks: int) -> tuple[int, ArmState]:
        for k in range(1, max_ticks + 1):
            s = self.tick()
            if cond(s):
                return k, s
        raise AssertionError(f"not reached in {max_ticks} ticks: {self.arm.read()}")

    def timed(self, call: Callable[[], None]) -> tuple[float, list[can.Message]]:
        """(seconds the call took, frames the master put on the bus during it)."""
        self.drain()
        t0 = time.perf_counter()
        call()
        took = time.perf_counter() - t0
        return took, _from_master(self.drain())

    def close(self) -> None:
        self.arm.close()
        self.observer.shutdown()
        self.emu.close()


@pytest.fixture
def bench() -> Iterator[Bench]:
    b = Bench(pace=False)
    yield b
    b.close()


def _has(code: str) -> Callable[[ArmState], bool]:
    return lambda s: any(f.code == code for f in s.faults)


def _as_the_loop_runs(body: Callable[[], None]) -> None:
    """``body`` in a thread of its own under SCHED_FIFO 10 where the OS allows it, as the served control loop
    ticks the arm (its errors re-raised here). The virtual bus stamps each frame in the sending thread, so the
    SYNC intervals are the pacing thread's: run at normal priority beside a loaded suite, one soak run saw the
    steady median at 7.4 ms for the 4 ms period."""
    error: list[BaseException] = []

    def run() -> None:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        try:
            body()
        except BaseException as exc:  # re-raised in the test's thread
            error.append(exc)

    thread = threading.Thread(target=run, name="paced-ticks")
    thread.start()
    thread.join()
    if error:
        raise error[0]


def test_sync_never_pauses_during_enable_and_reset_and_no_sdo_after_start() -> None:
    """Paced at 250 Hz on the wall clock as on a real bus; SYNC intervals on the emulated drives' clock (the
    reception times of SYNC), during state changes beside steady blocks of the same run (the VM is noisy)."""
    _as_the_loop_runs(_sync_during_walks)


def _sync_during_walks() -> None:
    b = Bench(pace=True)
    try:
        calls: dict[str, list[float]] = {"enable": [], "stop": [], "reset": [], "disable": []}
        rounds: list[tuple[range, range]] = []  # per round: the steady block's intervals, the walk's
        for _ in range(5):
            n0 = len(b.emu.sync_times_s)
            b.tick(25)  # a steady block: the baseline
            n1 = len(b.emu.sync_times_s) - 1
            took, frames = b.timed(b.arm.enable)
            calls["enable"].append(took)
            assert frames == [], "enable() itself sent frames"
            assert not b.arm.read().enabled  # the request is walked in the next SYNCs
            k, _s = b.until(lambda s: s.enabled, 10)
            assert k <= 3  # (shutdown, switch on,) enable operation: one step per SYNC
            b.tick(5)
            took, frames = b.timed(b.arm.stop)
            calls["stop"].append(took)
            assert [m.arbitration_id for m in frames] == [0x200 + n for n in NODES]  # quick stop at once
            assert all(struct.unpack_from("<H", m.data)[0] == 0x02 for m in frames)
            b.tick(5)
            took, frames = b.timed(b.arm.reset)
            calls["reset"].append(took)
            assert frames == [], "reset() itself sent frames"
            k, s = b.until(lambda s: not s.stopped, 10)
            assert not s.enabled and s.faults == ()
            b.tick(3)
            took, _frames = b.timed(b.arm.disable)
            calls["disable"].append(took)
            rounds.append((range(n0, n1), range(n1, len(b.emu.sync_times_s) - 1)))
        b.drain()
        sdo = [m for m in b.log if 0x600 < m.arbitration_id < 0x680]
        assert sdo == [], f"{len(sdo)} SDO requests after start-up"
        # Every tick sent one SYNC after its RPDO1s; stop() and disable() each sent one extra RPDO1 round.
        syncs = sum(1 for m in b.log if m.arbitration_id == 0x080)
        assert syncs == sum(1 for m in b.log if m.arbitration_id == 0x201) - 2 * 5
        dt_ms = np.diff(np.array(b.emu.sync_times_s)) * 1e3
        steady_idx = [i for steady_r, _ in rounds for i in steady_r]
        steady = dt_ms[steady_idx]
        walking = np.delete(dt_ms, steady_idx)
        ok_steady = float(np.mean(np.abs(steady - 4.0) <= 1.0))
        ok_walking = float(np.mean(np.abs(walking - 4.0) <= 1.0))
        print(
            f"SYNC interval [ms] steady median {np.median(steady):.3f} p99 {np.percentile(steady, 99):.3f}, "
            f"{100 * ok_steady:.0f} % within 4 +- 1 ms; during enable/stop/reset median {np.median(walking):.3f} "
            f"p99 {np.percentile(walking, 99):.3f} max {walking.max():.3f}, {100 * ok_walking:.0f} % within; "
            f"calls max [ms] { {k: round(1e3 * max(v), 3) for k, v in calls.items()} }"
        )
        # Judged against the steady blocks of this run (this shared VM reaches load 10 on 2 cores): the typical
        # interval within 1 ms of the steady one, and in the median round about as few pauses (an interval over
        # two periods: a SYNC slot missed) during the walk as in the steady block just before it. A walk that waited
        # one period at each state step would pause 3-4 of its 15 intervals in every round (over 0.2); under two
        # hogs the median round read 0.00 in eight runs (single rounds up to 0.07). Not the fraction within
        # 4 +- 1 ms: under load the paced median itself moves towards 5 ms (81 % steady against 59 % walking in a
        # soak run). The frame record above (no SDO, no frame from enable()/reset() themselves) is the guard that
        # does not depend on the machine.
        assert abs(np.median(walking) - np.median(steady)) <= 1.0

        def paused(idx: range) -> float:
            return float(np.mean(dt_ms[idx] > 2 * 4.0))

        worse = float(np.median([paused(walk_r) - paused(steady_r) for steady_r, walk_r in rounds]))
        assert worse <= 0.10, f"state changes paused SYNC more often than steady ticks ({worse:.2f} of the walk)"
        # (No bound on single intervals: this shared VM stalls whole processes for tens of ms, steady or not, and
        # a thread preempted between pacing and the frame's timestamp makes the next interval look short.)
        for name, took_s in calls.items():
            assert min(took_s) <= 1e-3, f"{name}() took {[round(1e3 * t, 3) for t in took_s]} ms"
    finally:
        b.close()


def test_enable_timeout_names_the_drive_and_disables_all(bench: Bench) -> None:
    bench.emu.refuse_enable(3)
    took, frames = bench.timed(bench.arm.enable)
    assert took <= RETURNS_AT_ONCE_S and frames == []
    t0 = bench.arm.read().t_s
    _k, s = bench.until(_has("enable_timeout"), 400)
    f = next(f for f in s.faults if f.code == "enable_timeout")
    assert f.t_s - t0 <= 1.2, f.t_s - t0  # on the drives' (SYNC) clock
    assert "node 3 (elbow) in switched on" in f.message
    assert all(f"node {n} " not in f.message for n in (1, 2, 4, 5)), f.message
    s = bench.tick(2)
    assert not s.enabled
    assert [bench.emu.drive_state(n) for n in NODES] == [State.SWITCHED_ON] * 5  # disabled, not quick-stopped
    assert not bench.emu.sim.read().enabled
    # Reset clears it; nothing enables; with the cause gone, enable works.
    bench.arm.reset()
    _k, s = bench.until(lambda s: s.faults == () and not s.stopped, 250)
    s = bench.tick(20)
    assert not s.enabled and all(bench.emu.drive_state(n) is not State.OPERATION_ENABLED for n in NODES)
    bench.emu.refuse_enable(3, False)
    bench.arm.enable()
    k, s = bench.until(lambda s: s.enabled, 10)
    assert k <= 3 and s.faults == ()


def test_reset_that_cannot_clear_a_fault_says_so(bench: Bench) -> None:
    bench.arm.enable()
    bench.until(lambda s: s.enabled, 10)
    bench.emu.inject_emcy(2, code=0x2310, persists=True)
    bench.until(_has("emcy"), 5)
    bench.tick(5)
    took, frames = bench.timed(bench.arm.reset)
    assert took <= RETURNS_AT_ONCE_S and frames == []
    t0 = bench.arm.read().t_s
    _k, s = bench.until(_has("reset_failed"), 400)
    f = next(f for f in s.faults if f.code == "reset_failed")
    assert f.t_s - t0 <= 1.2 and "node 2 (shoulder_pitch): still in fault 1.0 s after reset" in f.message
    assert s.stopped and not s.enabled
    # The fault reset was tried as a rising edge of bit 7, again and again: 0x80 after 0x00.
    bench.emu.clear_cause(2)
    bench.drain()
    bench.arm.reset()
    _k, s = bench.until(lambda s: not s.stopped, 10)
    cws = [struct.unpack_from("<H", m.data)[0] for m in bench.drain() if m.arbitration_id == 0x202]
    assert cws[0] == 0x80 and s.faults == () and not s.enabled


def test_drive_reboot_is_a_fault_and_reset_reconfigures_it(bench: Bench) -> None:
    bench.arm.enable()
    bench.until(lambda s: s.enabled, 10)
    bench.tick(10)
    bench.emu.reboot(3)  # power cut on drive 3: boot-up frame, defaults, pre-operational
    _k, s = bench.until(_has("reboot"), 5)
    f = next(f for f in s.faults if f.code == "reboot")
    assert "node 3 (elbow)" in f.message and "0x703" in f.message and "rebooted" in f.message
    assert s.stopped and not s.enabled
    s = bench.tick(20)
    assert all(bench.emu.drive_state(n) is not State.OPERATION_ENABLED for n in NODES)
    bench.drain()
    # reset() only queues the re-configuration (some 30 SDO round trips) for the SDO worker and returns: the
    # drive is still unconfigured when it does. Proven by that state, not by the call's duration: its <= 1 ms
    # return is measured best-of-N in the test above and in the Arm contract (one call here, preempted on a
    # loaded machine, took 5.6 ms in a soak run).
    _took, during = bench.timed(bench.arm.reset)
    assert 2 in bench.arm.supervisor.rebooted, "reset() waited for the re-configuration"
    for _ in range(250):  # the re-configuration runs beside the ticks; nothing enables meanwhile
        s = bench.tick()
        assert not s.enabled and all(bench.emu.drive_state(n) is not State.OPERATION_ENABLED for n in NODES)
        if not s.stopped:
            break
    assert not s.stopped and s.faults == (), s.faults
    # with the frames sent while reset() returned: the SDO worker starts at once, and a reset() preempted on a
    # loaded machine saw the first 5 of the 26 writes go out (a soak run counted 21 after it)
    frames = during + bench.drain()
    writes = {n: sum(1 for m in frames if m.arbitration_id == 0x600 + n and m.data[0] & 0xE0 == 0x20) for n in NODES}
    assert writes == {1: 0, 2: 0, 3: 26, 4: 0, 5: 0}  # the start-up configuration, on the rebooted drive only
    assert any(m.arbitration_id == 0 and bytes(m.data) == b"\x01\x03" for m in frames)  # NMT start node 3
    # The frame is on the bus; the emulated drive takes it on its own notifier thread, which on a loaded machine
    # may be a few ticks later (a soak run read it too early): tick until it has, bounded.
    for _ in range(500):
        if bench.emu.drives[3].operational:
            break
        bench.tick()
    assert bench.emu.drives[3].operational and bench.emu.drives[3].mode == 7
    s = bench.tick(50)
    assert not s.enabled and s.faults == ()
    bench.arm.enable()
    q0 = bench.until(lambda s: s.enabled, 10)[1].q_rad.copy()
    target = q0 + np.array([0.0, 0.0, 0.02, 0.0, 0.0])
    for k in range(1, 51):
        bench.arm.command(q0 + (target - q0) * k / 50)
        bench.arm.read()
    s = bench.tick(0)
    for _ in range(50):
        bench.arm.command(target)
        s = bench.arm.read()
    assert abs(s.q_rad[2] - target[2]) < 2e-3 and s.faults == ()


def test_master_heartbeat_loss_faults_the_drives(bench: Bench) -> None:
    bench.arm.enable()
    bench.until(lambda s: s.enabled, 10)
    bench.until(lambda s: bench.emu.last_master_heartbeat_s > 0.0, 100)  # the drives' check has started
    bench.arm.master_heartbeat.stop()  # the console's 0x77F falls silent; the drives consume it (0x1016)
    t0 = time.monotonic()
    _k, s = bench.until(_has("emcy"), 1000)
    dt = time.monotonic() - t0
    # 0x1016 tolerates 3 master periods (300 ms) after the last heartbeat, sent up to 100 ms before the stop.
    assert 0.2 <= dt <= 0.6, dt
    f = next(f for f in s.faults if f.code == "emcy")
    assert "0x8130 (life guard / heartbeat error)" in f.message
    assert s.stopped and not s.enabled
    bench.tick(2)
    assert all(bench.emu.drive_state(n) is State.FAULT for n in NODES)


def test_control_loop_sees_enable_later_and_enable_timeout_as_a_fault() -> None:
    """The served loop's tick calls arm.enable() and moves on; the snapshots show enabled a few ticks later.
    A drive that will not enable: the loop's snapshot carries enable_timeout and the arm ends stopped."""
    from controller.commands import ArmCommand
    from server.tools.experiments.rig import Rig

    with Rig(backend="can-sim", progress=False) as rig:
        rig.send(ArmCommand("enable"))  # the tick that applied it
        assert not rig.last.enabled
        ticks = 0
        while not rig.last.enabled:
            rig.last = rig.loop.tick()
            ticks += 1
        assert ticks <= 3 and rig.last.faults == ()
        rig.send(ArmCommand("disable"))
        rig.arm.emulator.refuse_enable(4)  # type: ignore[attr-defined]
        rig.send(ArmCommand("enable"))
        t0 = rig.last.t_s
        while not rig.last.faults:
            rig.last = rig.loop.tick()
            assert rig.last.t_s - t0 <= 1.2, "no enable_timeout within 1.2 s"
        assert [f.code for f in rig.last.faults] == ["enable_timeout"]
        assert "node 4 (wrist_pitch)" in rig.last.faults[0].message
        rig.last = rig.loop.tick()
        assert rig.last.stopped and not rig.last.enabled
