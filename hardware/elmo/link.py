"""The CAN link of the Elmo driver: the canopen network, its traffic log, the master heartbeat, SDO access.

- ``Network``: a ``canopen.Network`` whose sent frames also go to the optional log (received frames reach
  the log as a listener), so the log holds both directions.
- ``MasterHeartbeat``: the console's own heartbeat (0x700 + 127, state operational) from a small thread
  through ``Network.send_message``, so it is in the log too (python-can's periodic tasks bypass it).
- ``SdoAccess``: expedited SDO reads/writes that raise ``ArmError`` naming node, object and reason.
  SDO runs at start-up, and afterwards only in the ``Worker`` thread (re-configuring a rebooted drive,
  reading an EMCY's details), never in a tick.
"""

from __future__ import annotations

import contextlib
import queue
import struct
import threading
import time
from collections.abc import Callable

import can
import canopen
from canopen.sdo.exceptions import SdoError

from hardware.base import ArmError
from hardware.elmo import objects as ob


class LockedLogger(can.Listener):
    """A python-can Logger (BLF, ASC, ... by suffix) fed from the notifier (received frames) and the
    sending threads (sent frames)."""

    def __init__(self, path: str) -> None:
        self._log = can.Logger(path)
        self._lock = threading.Lock()
        self._stopped = False

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            if not self._stopped:
                self._log.on_message_received(msg)

    def stop(self) -> None:
        """Finish the file; idempotent (the notifier stops its listeners too)."""
        with self._lock:
            if not self._stopped:
                self._stopped = True
                self._log.stop()


class ErrorFrames(can.Listener):
    """Calls ``on_frame(msg)`` for CAN error frames (python-can delivers them where the interface does)."""

    def __init__(self, on_frame: Callable[[can.Message], None]) -> None:
        self.on_frame = on_frame

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            self.on_frame(msg)


class Network(canopen.Network):
    """canopen Network whose sent frames also go to the log (when logging)."""

    tx_log: LockedLogger | None = None

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        super().send_message(can_id, data, remote)
        log = self.tx_log
        if log is not None:
            msg = can.Message(arbitration_id=can_id, data=bytes(data), is_extended_id=False, is_rx=False)
            msg.timestamp = time.time()
            log.on_message_received(msg)


class MasterHeartbeat:
    """The console's heartbeat 0x700 + ``ob.MASTER_NODE_ID`` [05] every ``period_ms``, first frame at once."""

    def __init__(self, network: Network, period_ms: int) -> None:
        self.network = network
        self.period_s = period_ms / 1000.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="elmo-master-heartbeat", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        frame = bytes([ob.NMT_OPERATIONAL_STATE])
        next_t = time.monotonic()
        while True:
            # The bus gone or failing: supervision reports it from the tick.
            with contextlib.suppress(can.CanError, RuntimeError, AttributeError):
                self.network.send_message(ob.HEARTBEAT_BASE + ob.MASTER_NODE_ID, frame)
            now = time.monotonic()
            next_t = max(next_t + self.period_s, now)  # absolute deadlines: a late wake-up does not add up
            if self._stop.wait(next_t - now):
                return

    def stop(self) -> None:
        """Stop producing (at close; tests use it to show the drives' consumer reaction)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        self._thread = None


class Worker:
    """One thread running jobs (SDO after start-up: re-configuration, EMCY details) beside the ticks;
    ``put`` never waits. A job reports its own failure (as a fault); an escaping exception is dropped."""

    def __init__(self, name: str) -> None:
        self._jobs: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def put(self, job: Callable[[], None]) -> None:
        self._jobs.put(job)

    def stop(self) -> None:
        self._jobs.put(None)

    def _run(self) -> None:
        while (job := self._jobs.get()) is not None:
            with contextlib.suppress(Exception):
                job()


class SdoAccess:
    """Expedited SDO to the nodes of one arm, one transfer at a time; errors name node and object."""

    def __init__(self, nodes: list[canopen.RemoteNode], names: tuple[str, ...]) -> None:
        self.nodes = nodes
        self.names = names
        self._lock = threading.Lock()

    def read(self, i: int, index: int, subindex: int, fmt: str) -> int:
        """Unpack ``fmt`` (struct, little-endian) from 0x``index`` sub ``subindex`` of drive ``i``."""
        try:
            with self._lock:
                data = self.nodes[i].sdo.upload(index, subindex)
            return int(struct.unpack_from(fmt, data.ljust(struct.calcsize(fmt), b"\x00"))[0])
        except (SdoError, struct.error, can.CanError) as exc:
            raise ArmError(
                f"{self.names[i]}: SDO read of 0x{index:04X} sub{subindex} ({ob.object_name(index)}) failed: {exc}"
            ) from exc

    def read_bytes(self, i: int, index: int, subindex: int) -> bytes:
        try:
            with self._lock:
                return bytes(self.nodes[i].sdo.upload(index, subindex))
        except (SdoError, can.CanError) as exc:
            raise ArmError(
                f"{self.names[i]}: SDO read of 0x{index:04X} sub{subindex} ({ob.object_name(index)}) failed: {exc}"
            ) from exc

    def write(self, i: int, index: int, subindex: int, data: bytes) -> None:
        try:
            with self._lock:
                self.nodes[i].sdo.download(index, subindex, data)
        except (SdoError, can.CanError) as exc:
            raise ArmError(
                f"{self.names[i]}: SDO write of 0x{index:04X} sub{subindex} ({ob.object_name(index)}) failed: {exc}"
            ) from exc
