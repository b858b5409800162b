"""``open_elmo_arm``: open Elmo drives on a python-can bus (real or virtual) and run the driver's start-up."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import can
import numpy as np

from hardware.description import ArmDescription, JointSpec, workpartner_description
from hardware.elmo.cyclic import VIRTUAL_ANSWER_WAIT_S
from hardware.elmo.driver import ElmoArm
from hardware.elmo.link import ErrorFrames, LockedLogger, Network


def open_elmo_arm(
    interface: str,
    channel: str | int,
    bitrate: int = 1_000_000,
    node_ids: tuple[int, ...] = (1, 2, 3, 4, 5),
    joints: tuple[JointSpec, ...] | None = None,
    sync_rate_hz: float = 250.0,
    log_path: str | None = None,
    *,
    heartbeat_ms: int = 100,
    master_heartbeat_ms: int = 100,
    sdo_timeout_s: float = 0.3,
    boot_timeout_s: float = 2.0,
    wrench_source: Callable[[], np.ndarray | None] | None = None,
    on_close: Callable[[], None] | None = None,
    description: ArmDescription | None = None,
    pace: bool | None = None,
) -> ElmoArm:
    """Open Elmo drives on python-can ``interface``/``channel`` (kvaser, socketcan, pcan, virtual, ...)
    and run the start-up sequence; ``ArmError`` when it fails. ``joints`` default to WorkPartner's
    (``description`` overrides both); ``log_path``: optional log of all traffic, both directions, the
    console's heartbeat included, via ``can.Logger`` (BLF, ASC, ... by suffix).
    ``pace``: ``command()`` never sends SYNCs closer than one period (default: on, except on the
    in-process ``virtual`` interface, where the emulated drives' time is virtual)."""
    if not (isinstance(sync_rate_hz, (int, float)) and 20.0 <= sync_rate_hz <= 500.0):
        raise ValueError(f"sync_rate_hz must be within [20, 500] Hz, got {sync_rate_hz!r}")
    description = _description(description, joints)
    if len(node_ids) != description.nq or len(set(node_ids)) != len(node_ids):
        raise ValueError(f"node_ids must be {description.nq} distinct ids, got {node_ids!r}")
    if not all(1 <= n <= 126 for n in node_ids):
        raise ValueError(f"node_ids must be within [1, 126], got {node_ids!r}")
    for name, ms in (("heartbeat_ms", heartbeat_ms), ("master_heartbeat_ms", master_heartbeat_ms)):
        if not (isinstance(ms, int) and 10 <= ms <= 10_000):
            raise ValueError(f"{name} must be an integer within [10, 10000] ms, got {ms!r}")
    if not (math.isfinite(sdo_timeout_s) and 0.01 <= sdo_timeout_s <= 10.0):
        raise ValueError(f"sdo_timeout_s must be within [0.01, 10] s, got {sdo_timeout_s!r}")
    kwargs: dict[str, object] = {"interface": interface, "channel": channel}
    if interface != "virtual":
        kwargs["bitrate"] = bitrate
    log = LockedLogger(log_path) if log_path is not None else None  # a bad path fails before the bus opens
    bus = can.Bus(**kwargs)  # type: ignore[arg-type]
    net = Network(bus)
    net.NOTIFIER_SHUTDOWN_TIMEOUT = 1.0
    net.NOTIFIER_CYCLE = 0.05  # close() waits for the notifier: keep it short
    if log is not None:
        net.tx_log = log
        net.listeners.append(log)  # type: ignore[arg-type]
    arm = ElmoArm(
        description,
        net,
        tuple(node_ids),
        float(sync_rate_hz),
        heartbeat_ms=heartbeat_ms,
        master_heartbeat_ms=master_heartbeat_ms,
        sdo_timeout_s=sdo_timeout_s,
        boot_timeout_s=boot_timeout_s,
        wrench_source=wrench_source,
        on_close=on_close,
        pace=interface != "virtual" if pace is None else pace,
        answer_wait_s=max(1.0 / sync_rate_hz, VIRTUAL_ANSWER_WAIT_S) if interface == "virtual" else None,
    )
    net.listeners.append(ErrorFrames(arm.on_error_frame))  # type: ignore[arg-type]
    net.connect()
    arm.start()
    return arm


def _description(description: ArmDescription | None, joints: tuple[JointSpec, ...] | None) -> ArmDescription:
    if description is not None:
        return description
    base = workpartner_description()
    if joints is not None and tuple(joints) != base.joints:
        home = tuple(min(max(0.0, j.q_min_rad), j.q_max_rad) for j in joints)
        base = ArmDescription("elmo", tuple(joints), base.gravity_m_s2, home, base.task_axes)
    return base


def other_master_heard(interface: str, channel: str | int, bitrate: int = 1_000_000, listen_s: float = 0.35) -> bool:
    """Whether another console already drives this bus: its master heartbeat (0x700 + 127, every 100 ms) is
    heard within ``listen_s``. A second master would fight the first one's SYNC and controlwords."""
    from hardware.elmo import objects as ob

    master = ob.HEARTBEAT_BASE + ob.MASTER_NODE_ID
    with can.Bus(interface=interface, channel=channel, bitrate=bitrate) as bus:
        deadline = time.monotonic() + listen_s
        while (left := deadline - time.monotonic()) > 0:
            msg = bus.recv(timeout=left)
            if msg is not None and msg.arbitration_id == master and not msg.is_extended_id:
                return True
    return False
