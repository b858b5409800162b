"""Emulated Elmo-like CiA 402 drives on a python-can bus, backed by ONE simulated arm.

One ``canopen.LocalNode`` per joint gives the SDO server (objects of our EDS), the NMT slave and the
heartbeat producer; this module adds what LocalNode lacks (FIELD-NOTES): PDO mapping writes honoured,
TPDOs sent on SYNC, received RPDOs applied, the 402 state machine, IP (7) and PP (1) motion, the
master-heartbeat consumer and EMCY.

Timing: RPDO1 is asynchronous (transmission type 255): a controlword acts at once, a set-point is
used at the next SYNC. On each SYNC the emulator commands the sim with every drive's set-point
(``sim.command(q)``, one control period of physics), reads it back (``sim.read()``) and sends each
drive's TPDO1 (position actual counts, current actual per-mille, statusword) and TPDO3 (velocity actual
counts/s, the sim's velocity readout at the SYNC instant) when the master mapped them.

Power mapping onto the one sim (``hardware.Arm`` protocol only): any drive in QUICK STOP ACTIVE or
FAULT -> ``sim.stop()``; all drives out of those again -> ``sim.reset()``; any drive OPERATION ENABLED ->
``sim.enable()``, the joints of the other drives held where their brakes engaged (current 0); otherwise ->
``sim.disable()`` (brakes hold). A sim fault (e.g. its
following-error monitor) puts every drive in FAULT with EMCY 0x8611 / 0x1000.

Fault injection (for tests and ``bringup --sim-fault``): ``inject_emcy`` (optionally persisting through fault
resets until ``clear_cause``), ``stop_heartbeat``, ``abort_sdo``, ``timeout_sdo``, ``drop_tpdo``, ``bus_off`` /
``recover_bus``, ``refuse_enable``, ``reboot`` (power cycle: defaults, boot-up), ``reverse_direction``; ``inject``
takes a ``hardware.world.DriveFault`` (what a served console sends: ``PUT /api/sim/drive_fault``).
``sync_times_s`` keeps the reception time of each SYNC (the emulated drives' clock). The virtual bus has no
error states, so bus-off is simulated as a real controller would show it: one error frame carrying the
SocketCAN bus-off class (``CAN_ERR_BUSOFF`` = 0x40 in the id) goes out, then the emulated drives fall silent
(no heartbeat, SDO, TPDO or EMCY) until ``recover_bus()``.
"""

from __future__ import annotations

import collections
import dataclasses
import struct
import threading
import time
from collections.abc import Callable

import can
import canopen
import numpy as np
from canopen.sdo import SdoAbortedError

from hardware.base import Arm
from hardware.description import ArmDescription
from hardware.elmo import objects as ob
from hardware.elmo.cia402 import MODE_INTERPOLATED_POSITION, MODE_PROFILE_POSITION, State
from hardware.elmo.emulated_drive import CAN_ERR_BUSOFF, MODES_NO_IP, MODES_SIMPLIQ, EmulatedDrive
from hardware.elmo.units import JointUnits
from hardware.world import HEARTBEAT_LOSS_S, DriveFault

#: How many SYNC reception times ``sync_times_s`` keeps.
SYNC_TIMES_KEPT = 20_000


class DriveEmulator:
    """Emulated drives for every joint of ``desc`` on python-can bus ``channel`` (``interface``).

    sim: the one simulated arm (``hardware.Arm``) that moves; node_ids: one per joint;
    profile_position_only: the drives offer no IP mode (0x6502 without bit 6).
    """

    def __init__(
        self,
        desc: ArmDescription,
        sim: Arm,
        channel: str,
        *,
        interface: str = "virtual",
        node_ids: tuple[int, ...] | None = None,
        profile_position_only: bool = False,
        wrench_side_channel: bool = True,
    ) -> None:
        ids = tuple(range(1, desc.nq + 1)) if node_ids is None else tuple(node_ids)
        if len(ids) != desc.nq:
            raise ValueError(f"node_ids: one per joint ({desc.nq}), got {ids!r}")
        self.sim = sim
        self.desc = desc
        self.lock = threading.RLock()
        self.silent = False
        self.sync_count = 0
        self.last_wrench: np.ndarray | None = None
        self._wrench = wrench_side_channel
        self._sim_mode = "disabled"
        self._sim_faults_seen = 0
        #: Monotonic time of the last master heartbeat received (0: none yet; the consumer check starts with it).
        self.last_master_heartbeat_s = 0.0
        #: Reception times of the last SYNC frames [s, the bus's timestamps]: the emulated drives' clock.
        self.sync_times_s: collections.deque[float] = collections.deque(maxlen=SYNC_TIMES_KEPT)
        self._bus = can.Bus(interface=interface, channel=channel)
        self.network = canopen.Network(self._bus)
        self.network.NOTIFIER_SHUTDOWN_TIMEOUT = 1.0
        self.network.NOTIFIER_CYCLE = 0.05
        self.network.connect()
        eds = ob.eds_path()
        modes = MODES_NO_IP if profile_position_only else MODES_SIMPLIQ
        self.drives: dict[int, EmulatedDrive] = {}
        st = sim.read()
        for nid, joint in zip(ids, desc.joints, strict=True):
            node = canopen.LocalNode(nid, canopen.import_od(eds, nid))
            self.network.add_node(node)
            units = JointUnits.from_joint(joint)
            drive = EmulatedDrive(self, node, units, modes)
            node.data_store.setdefault(ob.SUPPORTED_MODES, {})[0] = struct.pack("<I", modes)
            node.data_store.setdefault(ob.RATED_CURRENT, {})[0] = struct.pack("<I", units.rated_current_ma)
            node.data_store.setdefault(ob.IDENTITY, {}).update(
                {2: struct.pack("<I", 0x57484935), 4: struct.pack("<I", 0x00E70000 + nid)}
            )
            drive.pos_counts = drive.brake_counts = units.rad_to_counts(float(st.q_rad[len(self.drives)]))
            node.add_read_callback(self._reader(drive))
            node.add_write_callback(self._writer(drive))
            self.network.unsubscribe(node.sdo.rx_cobid, node.sdo.on_request)
            self.network.subscribe(node.sdo.rx_cobid, self._sdo_gate(drive))
            self.drives[nid] = drive
        self.network.subscribe(ob.NMT_COB, self.on_nmt)
        self.network.subscribe(ob.SYNC_COB, self.on_sync)
        self._stop = threading.Event()
        self._watchdog = threading.Thread(target=self._watch, name="elmo-emulator-watchdog", daemon=True)
        self._watchdog.start()
        with self.lock:
            for d in self.drives.values():
                self._boot(d)

    # --- network callbacks (notifier thread): short -------------------------------------------------------

    def _sdo_gate(self, drive: EmulatedDrive) -> Callable[[int, bytearray, float], None]:
        def gate(can_id: int, data: bytearray, ts: float) -> None:
            if drive.sdo_silent or self.silent:
                return
            with self.lock:
                drive.node.sdo.on_request(can_id, data, ts)

        return gate

    def _reader(self, drive: EmulatedDrive) -> Callable[..., int | None]:
        def read(index: int, subindex: int, od: object) -> int | None:
            code = drive.sdo_aborts.get((index, subindex), drive.sdo_aborts.get((index, None)))
            if code is not None:
                raise SdoAbortedError(code)
            return drive.value(index, subindex)

        return read

    def _writer(self, drive: EmulatedDrive) -> Callable[..., None]:
        def write(index: int, subindex: int, od: object, data: bytes) -> None:
            code = drive.sdo_aborts.get((index, subindex), drive.sdo_aborts.get((index, None)))
            if code is not None:
                raise SdoAbortedError(code)
            value = int.from_bytes(data, "little", signed=index == ob.MODES_OF_OPERATION)
            if index == ob.MODES_OF_OPERATION:
                if (
                    value not in (MODE_PROFILE_POSITION, MODE_INTERPOLATED_POSITION)
                    or not drive.modes >> (value - 1) & 1
                ):
                    raise SdoAbortedError(0x06090030)  # value range of parameter exceeded
                drive.mode = value
            elif index == ob.ERROR_HISTORY and subindex == 0 and value == 0:
                drive.error_history = []
            elif index == ob.CONTROLWORD:
                drive.apply_controlword(value)
                self._update_sim_power()
            elif index == ob.CONSUMER_HEARTBEAT and subindex == 1:
                drive.consumer_ms, drive.master_id = value & 0xFFFF, (value >> 16) & 0x7F
                self.network.subscribe(ob.HEARTBEAT_BASE + drive.master_id, self.on_master_heartbeat)
            elif 0x1400 <= index <= 0x1BFF:
                drive.dirty = True

        return write

    def on_nmt(self, can_id: int, data: bytearray, ts: float) -> None:
        cmd, nid = data[0], data[1]
        with self.lock:
            for d in self.drives.values():
                if nid in (0, d.nid) and cmd in (ob.NMT_RESET_NODE, ob.NMT_RESET_COMMUNICATION):
                    self._boot(d, full=cmd == ob.NMT_RESET_NODE)

    def _boot(self, d: EmulatedDrive, full: bool = False) -> None:
        """Reset communication (and the 402 side on reset node), send boot-up, enter pre-operational."""
        keep = (ob.SUPPORTED_MODES, ob.RATED_CURRENT, ob.IDENTITY)
        for index in list(d.node.data_store):
            if (0x1000 <= index <= 0x1FFF or full) and index not in keep:
                del d.node.data_store[index]
        d.node.nmt.stop_heartbeat()
        d.consumer_ms = 0
        d.dirty = True
        if full or d.state is not State.FAULT:
            d.state, d.cw, d.mode = State.SWITCH_ON_DISABLED, 0, 0
        if self.silent:
            return
        d.node.nmt.send_command(ob.NMT_RESET_COMMUNICATION)  # state 0: sends the boot-up frame
        d.node.nmt.send_command(ob.NMT_PRE_OPERATIONAL)

    def on_master_heartbeat(self, can_id: int, data: bytearray, ts: float) -> None:
        self.last_master_heartbeat_s = time.monotonic()

    def on_rpdo(self, can_id: int, data: bytearray, ts: float) -> None:
        with self.lock:
            for d in self.drives.values():
                if d.rpdo_cob & 0x7FF == can_id and d.operational:
                    if d.dirty:
                        d.rebuild()
                    d.apply_rpdo(data)
            self._update_sim_power()

    def on_sync(self, can_id: int, data: bytearray, ts: float) -> None:
        with self.lock:
            if self.silent:
                return
            self.sync_count += 1
            self.sync_times_s.append(ts)
            drives = list(self.drives.values())
            for d in drives:
                if d.dirty:
                    d.rebuild()
            q = np.array([d.units.counts_to_rad(d.target_counts()) for d in drives])
            self.sim.command(q)
            st = self.sim.read()
            if len(st.faults) > self._sim_faults_seen:
                code = 0x8611 if st.faults[-1].code == "following_error" else 0x1000
                for d in drives:
                    if d.state is not State.FAULT:
                        d.fault(code)
                self._update_sim_power()
            self._sim_faults_seen = len(st.faults)
            for i, d in enumerate(drives):
                d.pos_counts = d.units.rad_to_counts(float(st.q_rad[i]))
                driven = d.state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE)
                d.current_raw = d.units.a_to_permille(float(st.current_a[i])) if driven else 0
                if not self.sim_driven and d.state is not State.OPERATION_ENABLED:
                    d.brake_counts = d.pos_counts
                d.vel_counts_s = d.units.rad_s_to_counts_s(float(st.dq_rad_s[i]))
            self.last_wrench = st.wrench if self._wrench else None
            for d in drives:
                if not d.operational:
                    continue
                if d.drop_tpdos:  # the drive's whole SYNC answer is lost
                    d.drop_tpdos -= 1 if d.drop_tpdos > 0 else 0
                    continue
                for cob, payload in d.pack_tpdos():
                    self.network.send_message(cob, payload)

    def _update_sim_power(self) -> None:
        states = [d.state for d in self.drives.values()]
        halted = any(s in (State.FAULT, State.FAULT_REACTION, State.QUICK_STOP_ACTIVE) for s in states)
        if halted:
            if self._sim_mode != "stopped":
                self.sim.stop()
                self._sim_mode = "stopped"
            return
        if self._sim_mode == "stopped":
            self.sim.reset()
            self._sim_faults_seen = 0
            self._sim_mode = "disabled"
        if any(s is State.OPERATION_ENABLED for s in states):  # the others hold at their brake_counts
            if self._sim_mode != "enabled":
                self.sim.enable()
                self._sim_mode = "enabled"
        elif self._sim_mode == "enabled":
            self.sim.disable()
            self._sim_mode = "disabled"

    @property
    def sim_driven(self) -> bool:
        """The sim is enabled (some drive in operation enabled): undriven joints hold at their brakes."""
        return self._sim_mode == "enabled"

    def _watch(self) -> None:
        """Master-heartbeat consumer (0x1016): a drive whose master heartbeat stops faults (EMCY 0x8130)."""
        while not self._stop.wait(0.02):
            with self.lock:
                now = time.monotonic()
                for d in self.drives.values():
                    late = self.last_master_heartbeat_s and now - self.last_master_heartbeat_s > d.consumer_ms / 1000.0
                    if d.consumer_ms and late and d.operational and d.state is not State.FAULT:
                        d.fault(0x8130)
                        self._update_sim_power()

    # --- fault injection -----------------------------------------------------------------------------

    def inject_emcy(self, node_id: int, code: int = 0x7300, reason: int = 0x08, persists: bool = False) -> None:
        """Drive ``node_id`` faults: 0x603F = ``code``, 0x2081 sub5 = ``reason``, EMCY sent. ``persists``: fault
        resets do not clear it until ``clear_cause(node_id)``."""
        with self.lock:
            self.drives[node_id].fault_persists = persists
            self.drives[node_id].fault(code, reason)
            self._update_sim_power()

    def clear_cause(self, node_id: int) -> None:
        """The cause of a persistent fault of ``node_id`` is gone: the next fault reset clears it."""
        self.drives[node_id].fault_persists = False

    def stop_heartbeat(self, node_id: int) -> None:
        """Drive ``node_id`` stops producing its heartbeat (everything else keeps working)."""
        self.drives[node_id].node.nmt.stop_heartbeat()

    def abort_sdo(self, node_id: int, index: int, subindex: int | None = None, code: int = 0x08000020) -> None:
        """SDO access to ``index`` (``subindex``, None = any) of ``node_id`` is aborted with ``code``
        (default 0x08000020: data cannot be transferred or stored)."""
        self.drives[node_id].sdo_aborts[(index, subindex)] = code

    def timeout_sdo(self, node_id: int, silent: bool = True) -> None:
        """The SDO server of ``node_id`` stops answering (the client times out)."""
        self.drives[node_id].sdo_silent = silent

    def drop_tpdo(self, node_id: int, count: int = -1) -> None:
        """Drop the next ``count`` SYNC answers (TPDOs) of ``node_id`` (-1: all until called with 0)."""
        self.drives[node_id].drop_tpdos = count

    def bus_off(self) -> None:
        """The emulated drives' controller goes bus-off: one error frame, then silence."""
        with self.lock:
            self._bus.send(
                can.Message(
                    arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, dlc=8, data=bytes(8), is_extended_id=False
                )
            )
            self.silent = True
            for d in self.drives.values():
                d.node.nmt.stop_heartbeat()

    def recover_bus(self) -> None:
        """Back from bus-off: the drives talk again (heartbeat restarted, EMCY 0x8140 recovered)."""
        with self.lock:
            self.silent = False
            for d in self.drives.values():
                ms = int.from_bytes(d.node.get_data(ob.PRODUCER_HEARTBEAT, 0), "little")
                d.node.nmt.start_heartbeat(ms)

    def refuse_enable(self, node_id: int, refuse: bool = True) -> None:
        """Drive ``node_id`` will not enter OPERATION ENABLED (enable operation acts as switch on)."""
        self.drives[node_id].refuse_enable = refuse

    def reboot(self, node_id: int) -> None:
        """Drive ``node_id`` loses power and boots again: 402 state and object dictionary back to their
        defaults (no PDO mapping, no heartbeat), boot-up frame, pre-operational."""
        with self.lock:
            self._boot(self.drives[node_id], full=True)
            self._update_sim_power()

    def reverse_direction(self, node_id: int) -> None:
        """Drive ``node_id`` counts the other way than the arm's description says (motor and encoder, e.g. a
        wrong polarity, its zero set at the present pose): the present pose still reads right, but the joint
        moves opposite to its set-points and its current has the other sign."""
        with self.lock:
            d = self.drives[node_id]
            u = d.units
            q = u.counts_to_rad(d.pos_counts)
            zero = round(u.zero_offset_counts + 2 * u.direction * q * u.counts_per_rad)
            d.units = dataclasses.replace(u, direction=-u.direction, zero_offset_counts=zero)
            d.pos_counts = d.brake_counts = d.units.rad_to_counts(q)

    def inject(self, fault: DriveFault) -> None:
        """A ``hardware.world.DriveFault`` from a served console (``PUT /api/sim/drive_fault``): ``emcy`` as
        ``inject_emcy`` (0x7300, cleared by a fault reset), ``reboot``, or ``heartbeat_loss``: the heartbeat stops
        for ``HEARTBEAT_LOSS_S`` and then comes back (a glitch the master sees; reset recovers after it).
        ValueError for a node the bus does not have."""
        if fault.node not in self.drives:
            raise ValueError(f"node must be one of the drives {sorted(self.drives)}, got {fault.node}")
        if fault.kind == "emcy":
            self.inject_emcy(fault.node)
        elif fault.kind == "reboot":
            self.reboot(fault.node)
        else:
            node = self.drives[fault.node].node
            self.stop_heartbeat(fault.node)
            ms = int.from_bytes(node.get_data(ob.PRODUCER_HEARTBEAT, 0), "little")
            back = threading.Timer(HEARTBEAT_LOSS_S, lambda: None if self.silent else node.nmt.start_heartbeat(ms))
            back.daemon = True
            back.start()

    def drive_state(self, node_id: int) -> State:
        return self.drives[node_id].state

    def close(self) -> None:
        """Stop the drives (heartbeats, watchdog) and release the bus. Idempotent."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._watchdog.join(timeout=1.0)
        for d in self.drives.values():
            d.node.nmt.stop_heartbeat()
        self.network.disconnect()
        self.sim.close()
