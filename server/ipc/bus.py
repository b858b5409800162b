"""The iceoryx2 services between the console's processes, by name and size (one source for both ends).

An instance (one ``wpconsole serve``) has five services under ``wpconsole/<instance>/``:
- ``state``: publish-subscribe of ``StateSample``, one per tick from the control process. Safe overflow:
  a slow reader loses its oldest samples, the publisher never blocks. Viewers read with a buffer of 2
  (latest wins); the recorder with ``RECORDER_BUFFER`` (seconds of ticks) and counts any gap it sees.
- ``command``: request-response, ``CommandSample`` -> ``Reply``; the control thread polls it once per tick
  and answers every request after the tick that applied it.
- ``console``: publish-subscribe of ``Heartbeat`` from the console's event loop; the control process
  faults ``console_lost`` when it stops.
- ``recorder``: request-response between the console and the recorder (``RecorderRequest``/``RecorderReply``).

``open_node()`` first removes what dead processes left behind (a SIGKILLed process cannot clean up).
"""

from __future__ import annotations

import ctypes
import logging
from typing import Any

import iceoryx2 as iox2

from server.ipc.state import StateSample

log = logging.getLogger("wpconsole.ipc")

#: The recorder's state buffer [samples]: 10 s at 1 kHz rides out a long stall of the recorder.
RECORDER_BUFFER = 10_000
#: Requests one recorder client may have waiting for their answers at once.
RECORDER_ACTIVE_REQUESTS = 8
#: Readers of the state stream at most: console, recorder, supervisor, and one for tools and tests.
MAX_STATE_READERS = 4
#: Numbers a command carries at most (see server.ipc.codec).
COMMAND_NUMBERS = 48
REASON_BYTES = 512
#: A recorder's stop waits this long at most for the writer to write its backlog and close the file [s]
#: (``server.recorder.writer``); its client waits that much longer for the answer to a ``stop``.
STOP_TIMEOUT_S = 10.0
#: JSON text of a recorder request or reply (the console <-> recorder path; never the loop's).
RECORDER_TEXT_BYTES = 64 * 1024


class CommandSample(ctypes.Structure):
    """A command for the loop: ``kind`` indexes ``server.ipc.commands.COMMAND_TYPES``."""

    _fields_ = [
        ("kind", ctypes.c_int32),
        ("n", ctypes.c_int32),
        ("numbers", ctypes.c_double * COMMAND_NUMBERS),
    ]


class Reply(ctypes.Structure):
    """The loop's answer: ok 1 = applied, 0 = refused with ``reason``."""

    _fields_ = [("ok", ctypes.c_int32), ("reason", ctypes.c_char * REASON_BYTES)]


class Heartbeat(ctypes.Structure):
    """The console's sign of life: its pid and a counter."""

    _fields_ = [("pid", ctypes.c_int64), ("seq", ctypes.c_uint64)]


class RecorderRequest(ctypes.Structure):
    _fields_ = [("len", ctypes.c_int32), ("text", ctypes.c_char * RECORDER_TEXT_BYTES)]


class RecorderReply(ctypes.Structure):
    _fields_ = [("ok", ctypes.c_int32), ("len", ctypes.c_int32), ("text", ctypes.c_char * RECORDER_TEXT_BYTES)]


def service_name(instance: str, service: str) -> Any:
    return iox2.ServiceName.new(f"wpconsole/{instance}/{service}")


def open_node() -> Any:
    """A node of this process (signals stay Python's), after removing dead nodes' stale resources."""
    iox2.set_log_level(iox2.LogLevel.Error)
    cleanup_dead_nodes()
    return iox2.NodeBuilder.new().signal_handling_mode(iox2.SignalHandlingMode.Disabled).create(iox2.ServiceType.Ipc)


def cleanup_dead_nodes() -> int:
    """Remove the shared-memory resources of every dead node; returns how many dead nodes were seen."""
    cfg = iox2.config.global_config()
    dead = [s for s in iox2.Node.list(iox2.ServiceType.Ipc, cfg) if isinstance(s, iox2.NodeState.Dead)]
    for state in dead:
        try:
            state[0].try_remove_stale_resources()
        except Exception as exc:  # another process may clean the same node at the same time
            log.debug("stale node cleanup: %s", exc)
    return len(dead)


def dead_node_count() -> int:
    cfg = iox2.config.global_config()
    return sum(1 for s in iox2.Node.list(iox2.ServiceType.Ipc, cfg) if isinstance(s, iox2.NodeState.Dead))


def state_service(node: Any, instance: str) -> Any:
    return (
        node.service_builder(service_name(instance, "state"))
        .publish_subscribe(StateSample)
        .max_publishers(1)
        .max_subscribers(MAX_STATE_READERS)
        .subscriber_max_buffer_size(RECORDER_BUFFER)
        .history_size(1)
        .enable_safe_overflow(True)
        .open_or_create()
    )


def command_service(node: Any, instance: str) -> Any:
    return (
        node.service_builder(service_name(instance, "command"))
        .request_response(CommandSample, Reply)
        .max_servers(1)
        .max_clients(4)
        .max_active_requests_per_client(64)
        .enable_safe_overflow_for_requests(True)
        .enable_safe_overflow_for_responses(True)
        .open_or_create()
    )


def heartbeat_service(node: Any, instance: str) -> Any:
    return (
        node.service_builder(service_name(instance, "console"))
        .publish_subscribe(Heartbeat)
        .max_publishers(2)
        .max_subscribers(MAX_STATE_READERS)
        .subscriber_max_buffer_size(4)
        .enable_safe_overflow(True)
        .open_or_create()
    )


def recorder_service(node: Any, instance: str) -> Any:
    return (
        node.service_builder(service_name(instance, "recorder"))
        .request_response(RecorderRequest, RecorderReply)
        .max_servers(1)
        .max_clients(4)
        .max_active_requests_per_client(RECORDER_ACTIVE_REQUESTS)
        .open_or_create()
    )
