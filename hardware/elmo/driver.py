"""``ElmoArm``: Elmo (SimplIQ Whistle) CiA 402 drives on a CAN bus behind ``hardware.Arm``.

Start-up (``open_elmo_arm``): NMT reset communication to each node and wait for its boot-up frame; the
console's heartbeat 0x700 + 127 starts (``link.MasterHeartbeat``); each drive is configured by SDO
(``startup.configure_drive``: identity, modes, PDO mapping, heartbeats); NMT start; one SYNC to read the
first sample. Any SDO abort/timeout fails start-up with ``ArmError`` naming node and object; no drive is
ever enabled during start-up and the nodes are put back to pre-operational.

After start-up nothing blocks and no SDO goes out (except to re-configure a rebooted drive, in a worker,
and to read an EMCY's details, in a worker): ``enable()``, ``disable()``, ``stop()``, ``reset()`` record a
request (``states.StateWalk``) and return; each tick (``command``) sends one RPDO1 per drive (controlword
toward the request + set-point) and the SYNC (``cyclic.Exchange``); the statuswords come back in TPDO1.
``read().enabled`` turns True when every drive is in OPERATION ENABLED. Timeouts (1 s on the SYNC clock):
``enable_timeout`` (then all drives are disabled), ``reset_failed``. ``read`` waits at most one period for the
TPDOs answering the last SYNC; ``t_s`` is SYNC count x period; ``dq_rad_s`` the drives' velocity actual 0x606C.

Faults: ``supervision`` (latched; each quick-stops all drives except ``enable_timeout``; ``reset()`` clears
them when the cause is gone and never enables). A drive that rebooted (boot-up frame, e.g. its power was
cut by an e-stop) is a ``reboot`` fault; ``reset()`` re-configures it with the start-up SDO sequence.

Wrench: a real bus carries no F/T sensor (``wrench`` None). ``wrench_source`` (used by can-sim only) is a
simulated-sensor side channel: a callable returning the simulated wrist wrench of the last SYNC.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable

import can
import canopen
import numpy as np

from hardware.base import ArmError, ArmState, frozen_array
from hardware.description import ArmDescription
from hardware.elmo import cia402
from hardware.elmo import objects as ob
from hardware.elmo.cia402 import State
from hardware.elmo.cyclic import Exchange
from hardware.elmo.link import MasterHeartbeat, Network, SdoAccess, Worker
from hardware.elmo.startup import DriveConfig, DriveInfo, configure_drive
from hardware.elmo.states import Outcome, StateWalk
from hardware.elmo.supervision import DISABLING_CODES, FaultBook, Supervisor
from hardware.elmo.units import JointUnits

__all__ = ["DriveInfo", "ElmoArm"]


class ElmoArm:
    """Elmo drives on CAN as a ``hardware.Arm``. Build with ``open_elmo_arm`` (or ``open_can_sim``).

    Call ``read``/``command`` and the state changes from one thread (the loop).
    """

    def __init__(
        self,
        desc: ArmDescription,
        network: Network,
        node_ids: tuple[int, ...],
        sync_rate_hz: float,
        *,
        heartbeat_ms: int,
        master_heartbeat_ms: int,
        sdo_timeout_s: float,
        boot_timeout_s: float,
        wrench_source: Callable[[], np.ndarray | None] | None = None,
        on_close: Callable[[], None] | None = None,
        pace: bool = True,
        answer_wait_s: float | None = None,
    ) -> None:
        self._desc = desc
        self.network = network
        self.node_ids = node_ids
        self.period_s = 1.0 / sync_rate_hz
        self.config = DriveConfig(self.period_s, heartbeat_ms, master_heartbeat_ms)
        self.sdo_timeout_s = sdo_timeout_s
        self.boot_timeout_s = boot_timeout_s
        self._wrench_source = wrench_source
        self._on_close = on_close
        self.names = tuple(f"node {nid} ({j.name})" for nid, j in zip(node_ids, desc.joints, strict=True))
        self.units = [JointUnits.from_joint(j) for j in desc.joints]
        self.drive_info: tuple[DriveInfo, ...] = ()
        self.mode = cia402.MODE_INTERPOLATED_POSITION
        self.x = Exchange(network, node_ids, self.period_s, pace, answer_wait_s or self.period_s)
        self.faults = FaultBook(lambda: self.x.sync_count * self.period_s)
        self.walk = StateWalk(len(node_ids), self.period_s)
        self.supervisor = Supervisor(self.x, self.names, heartbeat_ms, self._fault)
        self.supervisor.on_emcy = self._on_emcy
        self.master_heartbeat = MasterHeartbeat(network, master_heartbeat_ms)
        self.sdo = SdoAccess([], self.names)
        self._hold = [0] * len(node_ids)
        #: SDO work after start-up (re-configuration, EMCY details) runs here, beside the ticks.
        self._worker = Worker("elmo-sdo-worker")
        self._started = False
        self._closed = False

    # --- hardware.Arm --------------------------------------------------------------------------------

    @property
    def description(self) -> ArmDescription:
        return self._desc

    def read(self) -> ArmState:
        """Latest drive data; waits at most one SYNC period for the TPDOs answering the last SYNC."""
        x = self.x
        if not self._closed and self._started:
            x.wait_answers(short=bool(self.faults))
            self._supervise()
        q = [u.counts_to_rad(c) for u, c in zip(self.units, x.pos, strict=True)]
        cur = [u.permille_to_a(r) for u, r in zip(self.units, x.cur, strict=True)]
        dq = [u.counts_s_to_rad_s(v) for u, v in zip(self.units, x.vel, strict=True)]
        wrench = self._wrench_source() if self._wrench_source is not None else None
        return ArmState(
            t_s=(min(x.seen) if x.seen else 0) * self.period_s,
            q_rad=frozen_array(q),
            dq_rad_s=frozen_array(dq),
            current_a=frozen_array(cur),
            wrench=None if wrench is None else frozen_array(wrench),
            enabled=self._is_enabled(),
            stopped=self.walk.stopped,
            faults=self.faults.snapshot,
        )

    def command(self, q_rad: np.ndarray) -> None:
        """RPDO1 (controlword toward the request + set-point) to every drive, then SYNC. Set-points are used
        only while enabled (clipped to the joint limits); otherwise each drive holds its actual position."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (len(self.node_ids),) or not np.all(np.isfinite(q)):
            raise ValueError(f"q_rad must be {len(self.node_ids)} finite joint positions [rad], got {q_rad!r}")
        if self._closed or not self._started:
            return
        x = self.x
        x.wait_answers(short=bool(self.faults))
        x.pace()
        self._supervise()
        following = self._is_enabled()
        cws, sps = [], []
        for i in range(len(self.node_ids)):
            state = cia402.decode(x.sw[i])
            if following and self.walk.targets(i):
                j = self._desc.joints[i]
                sp = self.units[i].rad_to_counts(min(max(q[i], j.q_min_rad), j.q_max_rad))
            else:
                sp = x.pos[i] if state is not State.OPERATION_ENABLED else self._hold[i]
            self._hold[i] = sp
            cws.append(self._controlword(i, state))
            sps.append(sp)
        try:
            x.send(cws, sps)
        except can.CanError as exc:
            self._fault("bus_error", f"CAN send failed on the bus ({exc}): drives not commanded")

    def enable(self) -> None:
        """Request OPERATION ENABLED on every drive, holding its actual position; returns at once.
        ``read().enabled`` turns True when all are there; not within 1 s: ``enable_timeout``.
        ArmError when closed, stopped or faulted."""
        self._request_enable(None)

    def enable_joint(self, i: int) -> None:
        """Like ``enable()`` for joint ``i`` alone (bring-up): the other drives are disabled (brakes hold) and
        ``read().enabled`` means joint ``i`` follows; set-points of the other joints are ignored."""
        if not 0 <= i < len(self.node_ids):
            raise ValueError(f"joint index must be within [0, {len(self.node_ids) - 1}], got {i!r}")
        self._request_enable(i)

    def _request_enable(self, only: int | None) -> None:
        if self._closed:
            raise ArmError("enable refused: the CAN arm is closed")
        if self.walk.stopped:
            raise ArmError("enable refused: stop latched (reset first)" + (" [reset under way]" * self.walk.resetting))
        snap = self.faults.snapshot
        if snap:
            raise ArmError(f"enable refused: faulted ({snap[0].code}: {snap[0].message})")
        if not self._is_enabled() or only != self.walk.only:
            self._hold = list(self.x.pos)
        self.walk.request_enable(self.x.sync_count, only)

    def disable(self) -> None:
        """Disable operation (drives switched on, drive function off: brakes / gears hold); RPDO1 at once."""
        self.walk.request_disable()
        self._send_now()

    def stop(self) -> None:
        """Quick stop on every drive (RPDO1 at once), latched until a ``reset()`` completes."""
        self.walk.request_stop()
        self._send_now()

    def reset(self) -> None:
        """Request a reset; returns at once. Faulted drives get a fault reset, quick-stopped drives disable
        voltage, rebooted drives are re-configured (worker thread, start-up SDO sequence); when every drive
        is out of FAULT and QUICK STOP the stop latch and the faults clear (causes still present latch again).
        Not done within 1 s: ``reset_failed`` names the drives. Never enables."""
        if self._closed or not self._started or self.walk.resetting:
            return
        rebooted = set(self.supervisor.rebooted)
        self.walk.request_reset(self.x.sync_count, rebooted)
        if rebooted:
            self._worker.put(lambda: self._reconfigure(sorted(rebooted)))

    def close(self) -> None:
        """Disable the drives, stop the master heartbeat, NMT pre-operational, release the bus. Idempotent."""
        if self._closed:
            return
        if self._started:
            self.walk.request_disable()
            with contextlib.suppress(can.CanError, RuntimeError):
                for i in range(len(self.node_ids)):
                    self.x.send_rpdo(i, cia402.CW_SHUTDOWN, self.x.pos[i])
            self._release_nodes()
        self._closed = True
        self._shutdown()

    # --- start-up ------------------------------------------------------------------------------------

    def start(self) -> None:
        """The start-up sequence of the module docstring; ArmError (and the bus released) on failure."""
        try:
            self._start()
        except Exception as exc:
            self._release_nodes()
            self._closed = True
            self._shutdown()
            if isinstance(exc, ArmError):
                raise
            raise ArmError(f"CAN start-up failed: {exc}") from exc

    def _start(self) -> None:
        net, od = self.network, ob.eds_path()
        for i, nid in enumerate(self.node_ids):
            node = canopen.RemoteNode(nid, canopen.import_od(od, nid))
            node.sdo.RESPONSE_TIMEOUT = self.sdo_timeout_s
            net.add_node(node)
            self.supervisor.attach(i, node)
            self.sdo.nodes.append(node)
        self.x.subscribe()
        for nid in self.node_ids:
            net.send_message(ob.NMT_COB, bytes([ob.NMT_RESET_COMMUNICATION, nid]))
        for i, ev in enumerate(self.supervisor.booted):
            if not ev.wait(self.boot_timeout_s):
                raise ArmError(
                    f"{self.names[i]}: no boot-up frame (0x{ob.HEARTBEAT_BASE + self.node_ids[i]:03X}) within "
                    f"{self.boot_timeout_s:.1f} s after NMT reset communication"
                )
        self.master_heartbeat.start()
        self._worker.start()
        infos = [self._configure(i) for i in range(len(self.node_ids))]
        if len({d.mode for d in infos}) != 1:
            raise ArmError(
                "drives disagree on the operating mode: " + ", ".join(f"node {d.node_id}: {d.mode}" for d in infos)
            )
        self.mode = infos[0].mode
        self.drive_info = tuple(infos)
        self.supervisor.restart_clock()
        for nid in self.node_ids:
            net.send_message(ob.NMT_COB, bytes([ob.NMT_START, nid]))
        self._started = self.supervisor.started = True
        first = cia402.next_controlword(State.SWITCH_ON_DISABLED, cia402.Goal.DISABLED)
        self.x.send([first] * len(self.node_ids), list(self.x.pos))
        if not self.x.wait_answers(timeout_s=max(0.5, 20 * self.period_s)):
            missing = [f"{self.names[i]} ({what})" for i, what in self.x.missing()]
            raise ArmError("no TPDO after NMT start and SYNC from " + ", ".join(missing))

    def _configure(self, i: int) -> DriveInfo:
        info = configure_drive(self.sdo, i, self.node_ids[i], self._desc.joints[i], self.config)
        self.units[i] = JointUnits.from_joint(self._desc.joints[i], info.rated_current_ma)
        self.x.pos[i] = self._hold[i] = info.position_counts
        return info

    def _reconfigure(self, indices: list[int]) -> None:
        """Worker: the start-up SDO sequence on drives that rebooted, then NMT start (ticks go on meanwhile)."""
        sup = self.supervisor
        for i in indices:
            sup.configuring.add(i)
            try:
                info = self._configure(i)
                if info.mode != self.mode:
                    raise ArmError(f"{self.names[i]}: mode {info.mode} after re-configuration, not {self.mode}")
                self.drive_info = tuple(info if k == i else d for k, d in enumerate(self.drive_info))
                sup.restart_clock(i)
                self.x.seen[i] = self.x.vel_seen[i] = self.x.sync_count  # its TPDOs count from now
                self.network.send_message(ob.NMT_COB, bytes([ob.NMT_START, self.node_ids[i]]))
                sup.rebooted.discard(i)
                self.walk.reconfigured(i)
            except (ArmError, can.CanError) as exc:
                self._fault(f"reset_failed:{self.node_ids[i]}", f"{self.names[i]}: re-configuration failed: {exc}")
            finally:
                sup.configuring.discard(i)

    def _release_nodes(self) -> None:
        """NMT pre-operational to every node, best effort (the bus may already be gone)."""
        with contextlib.suppress(can.CanError, RuntimeError):
            for nid in self.node_ids:
                self.network.send_message(ob.NMT_COB, bytes([ob.NMT_PRE_OPERATIONAL, nid]))

    # --- the tick's pieces ---------------------------------------------------------------------------

    def _controlword(self, i: int, state: State) -> int:
        cw = self.walk.controlword(i, state, bool(self.faults))
        if cw == cia402.CW_ENABLE_OPERATION:
            if self.mode == cia402.MODE_INTERPOLATED_POSITION:
                cw |= cia402.CW_BIT4
            else:
                cw |= cia402.CW_CHANGE_IMMEDIATELY
                if state is State.OPERATION_ENABLED and not self.x.sw[i] & cia402.SW_BIT12:
                    cw |= cia402.CW_BIT4
        return cw

    def _send_now(self) -> None:
        if not self._started or self._closed:
            return
        try:
            for i in range(len(self.node_ids)):
                self.x.send_rpdo(i, self._controlword(i, cia402.decode(self.x.sw[i])), self._hold[i])
        except can.CanError as exc:
            self._fault("bus_error", f"CAN send failed on the bus ({exc})")

    def _is_enabled(self) -> bool:
        w = self.walk
        if w.goal is not cia402.Goal.ENABLED or w.stopped or self.faults or not self._started:
            return False
        sws = self.x.sw
        return all(cia402.decode(sws[i]) is State.OPERATION_ENABLED for i in range(len(sws)) if w.targets(i))

    def _supervise(self) -> None:
        """Per tick: supervision checks, then the progress of a pending enable or reset."""
        if not self._started or self._closed:
            return
        x, walk = self.x, self.walk
        self.supervisor.check(self.faults)
        if walk.reset is None and walk.enable_deadline is None:
            return  # nothing under way
        p = walk.progress([cia402.decode(sw) for sw in x.sw], x.seen, x.sync_count)
        if p.outcome is Outcome.RESET_DONE:
            self.faults.clear()
            x.refresh_seen()
            self.supervisor.check(self.faults)  # causes still present latch again
        elif p.outcome is Outcome.ENABLE_TIMEOUT:
            where = ", ".join(f"{self.names[i]} in {s.value}" for i, s in p.drives)
            self._fault(
                "enable_timeout",
                f"enable not done within {self.walk.timeout_syncs * self.period_s:.1f} s: {where}; all disabled",
            )
        elif p.outcome is Outcome.RESET_TIMEOUT:
            for i, s in p.drives:
                why = "not re-configured" if i in self.supervisor.rebooted else f"still in {s.value}"
                self._fault(
                    f"reset_failed:{self.node_ids[i]}",
                    f"{self.names[i]}: {why} {self.walk.timeout_syncs * self.period_s:.1f} s after reset "
                    f"(statusword 0x{x.sw[i]:04X})",
                )

    def _fault(self, key: str, message: str) -> None:
        """Latch a fault; every fault but ``enable_timeout`` quick-stops (that one disables all)."""
        if not self.faults.add(key, message):
            return
        if key.split(":")[0] in DISABLING_CODES:
            self.walk.request_disable()
        else:
            self.walk.request_stop()

    def _on_emcy(self, i: int, key: str) -> None:
        """Notifier thread: quick stop to all drives at once, then the error details from a worker."""
        with contextlib.suppress(can.CanError):
            for k in range(len(self.node_ids)):
                self.x.send_rpdo(k, cia402.CW_QUICK_STOP, self.x.pos[k])
        self._worker.put(lambda: self.supervisor.explain_emcy(self.sdo, self.faults, i, key))

    def on_error_frame(self, msg: can.Message) -> None:
        self.supervisor.on_error_frame(msg, getattr(self.network.bus, "channel_info", "?"))

    def _shutdown(self) -> None:
        self.master_heartbeat.stop()
        self._worker.stop()
        self.x.release()
        with contextlib.suppress(Exception):
            self.network.disconnect()
        log = self.network.tx_log
        if log is not None:
            self.network.tx_log = None
            log.stop()
        if self._on_close is not None:
            cb, self._on_close = self._on_close, None
            cb()
