"""The supervisor's recorder behind by a backlog of ticks (it was starved, or stopped and continued) answers
the console within one batch of samples, not after the whole backlog; a recording it stops still ends with
every tick published before the stop; and a stop that waits for its recording's writer holds up no other
request. In-process, over real shared memory: a publisher of our own stands
for the control process, a ``RecorderClient`` for the console.

A CI run on a loaded 2-core machine: the console's requests timed out ('the recorder did not answer in time')
while the recorder drained a backlog before it looked at them."""

from __future__ import annotations

import ctypes
import os
import threading
from dataclasses import replace
from pathlib import Path

from serve_process import wait_until

from controller.types import Snapshot
from hardware.backends import open_backend
from server.console.recorder_client import RecorderClient
from server.control.build import build_loop
from server.formats.recording import RecordingInfo
from server.ipc import bus
from server.ipc.state import StatePacker, StateSample
from server.ipc.subscriptions import Subscription
from server.recorder.service import RecorderService
from server.settings import Settings

#: Ticks published while the recorder is held: within the recorder's shared-memory buffer.
BACKLOG = 9000


def _samples(n: int) -> list[StateSample]:
    """``n`` state samples of consecutive ticks 1..n, as the control process publishes them."""
    arm = open_backend("ideal", "simpartner", 1000.0)
    loop = build_loop(Settings(backend="ideal", arm="simpartner", realtime=False), arm)
    loop.paced = False
    snap = loop.run_ticks(1)
    arm.close()
    assert snap is not None
    packer = StatePacker(pid=os.getpid())
    size = ctypes.sizeof(StateSample)
    out = []
    for k in range(1, n + 1):
        packed = packer.pack(replace(snap, tick=k))
        out.append(StateSample.from_buffer_copy(ctypes.string_at(ctypes.addressof(packed), size)))
    return out


class _Gate(Subscription):
    """A reader of the recorder's feed that holds the recorder's thread in its first sample until opened:
    the recorder starved while the control process goes on publishing."""

    def __init__(self) -> None:
        super().__init__(BACKLOG)
        self.entered = threading.Event()
        self.opened = threading.Event()

    def put(self, snap: Snapshot) -> None:
        self.entered.set()
        assert self.opened.wait(30.0)
        super().put(snap)


def test_a_recorder_behind_answers_within_a_batch_and_stops_after_the_whole_backlog(tmp_path: Path) -> None:
    instance = f"test{os.getpid()}backlog"
    samples = _samples(BACKLOG)
    node = bus.open_node()
    pub = bus.state_service(node, instance).publisher_builder().create()
    service = RecorderService(instance, tmp_path, "ideal")
    service.start()
    client = RecorderClient(instance, tmp_path)
    gate = _Gate()
    try:
        rec = client.start("backlog")
        service._feed._subs = [*service._feed._subs, gate]
        pub.send_copy(samples[0])
        assert gate.entered.wait(10.0)  # the recorder's thread holds tick 1
        for s in samples[1:]:
            pub.send_copy(s)  # a backlog of BACKLOG - 1 ticks in shared memory
        request = bus.RecorderRequest()
        request.text = b'{"op": "list"}'
        request.len = len(request.text)
        pending = bus.recorder_service(node, instance).client_builder().create().send_copy(request)
        gate.opened.set()
        answered, _ = wait_until(pending.receive, 10.0, poll_s=0.0005)
        at_answer = service.last_tick
        assert answered, "no answer"
        answered.delete()
        print(f"'list' answered at tick {at_answer} of {BACKLOG} published")
        # answered after a batch (the whole backlog drained first answers at the last tick), the rest drains on
        assert at_answer < BACKLOG // 2, at_answer
        info = client.stop(rec.id)
        assert info is not None and not info.running
        assert service.last_tick == BACKLOG and service.gaps == 0
        assert (info.samples, info.drops) == (BACKLOG, 0), info  # every tick before the stop, in the file
    finally:
        gate.opened.set()
        service.stop()


def test_a_stop_that_waits_for_its_writer_holds_up_no_other_request(tmp_path: Path) -> None:
    """The recording's writer is held (fallen behind): its stop waits for it, the console's other requests and
    the recorder's drain do not (a CI run: 'the recorder did not answer' everything behind a slow 'stop')."""
    instance = f"test{os.getpid()}slowstop"
    samples = _samples(200)
    pub = bus.state_service(bus.open_node(), instance).publisher_builder().create()
    service = RecorderService(instance, tmp_path, "ideal")
    service.start()
    client = RecorderClient(instance, tmp_path)
    entered, opened = threading.Event(), threading.Event()
    try:
        info = client.start("slow")
        rec = service.recordings._recs[info.id]
        drain = rec._sub.drain

        def held_drain() -> list[Snapshot]:
            entered.set()
            assert opened.wait(30.0)
            return drain()

        rec._sub.drain = held_drain  # type: ignore[method-assign]
        for s in samples:
            pub.send_copy(s)
        assert entered.wait(10.0)  # the writer is held
        stopped: list[RecordingInfo | None] = []
        stopper = threading.Thread(target=lambda: stopped.append(client.stop(info.id)))
        stopper.start()
        assert wait_until(rec._stop.is_set, 10.0)[0]  # the stop reached the recording and waits for its writer
        listed: list[list[RecordingInfo]] = []
        lister = threading.Thread(target=lambda: listed.append(client.list()))
        lister.start()
        lister.join(3.0)
        assert listed and [i.running for i in listed[0]] == [True], "a request waited behind the slow stop"
        assert stopper.is_alive() and not stopped
        opened.set()
        stopper.join(20.0)
        assert stopped and stopped[0] is not None and not stopped[0].running
        assert stopped[0].samples == len(samples)
    finally:
        opened.set()
        service.stop()
