"""The suite's environment and order: the longest files first (``LONGEST_FILES_FIRST``); under ``make mutate``
(mutmut sets MUTANT_UNDER_TEST) a mutant's tests fastest first, by the durations mutmut measured in its stats
run: most mutants are killed by the first test that fails (-x)."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import pytest

# Foxglove live is on by default on 8765: every server a test starts (in-process or `wpconsole serve`, which
# inherits the environment) takes an ephemeral port instead, so tests never collide with each other or with a
# console running on this machine. A test that wants a fixed port passes it explicitly.
os.environ["WPCONSOLE_FOXGLOVE_PORT"] = "0"
# The loops of the tests run under normal scheduling, not SCHED_FIFO: on a 2-core machine the two workers'
# real-time loops (80 % of a core each for the simulated arm at 1 kHz) and the in-process recorders that match
# their priority starved every other thread of the suite, the supervisors' recorders most (a CI run: 'the
# recorder did not answer in time' four times). tests/test_realtime.py keeps the default and proves it.
os.environ["WPCONSOLE_REALTIME"] = "false"
# Under mutmut (which sets MUTANT_UNDER_TEST) no Foxglove server at all: mutmut runs each mutant's tests in a
# child forked from the process that ran the clean tests, and foxglove-sdk's Rust runtime does not survive a
# fork (a client's handshake then times out), so every mutant a Foxglove test covered was counted as killed.
if "MUTANT_UNDER_TEST" in os.environ:
    os.environ["WPCONSOLE_FOXGLOVE"] = "false"
# Recordings, taught paths and persisted fixtures default to ./recordings: a test that builds Settings without
# a directory gets a scratch one instead, so it neither reads the fixtures of a console run here nor leaves any.
os.environ["WPCONSOLE_RECORDINGS_DIR"] = tempfile.mkdtemp(prefix="wpconsole-tests-")


#: The files that take a minute or more of a worker (a fresh-clone CI run, 2 cores), longest first: `make test`
#: starts them first (files run a file at a time on two workers, in collection order), so that neither worker
#: ends the run alone on a long file that happened to sort last. Within a file the order stays as written.
LONGEST_FILES_FIRST = (
    "test_browser_page_console.py",
    "test_web_console.py",
    "test_tls_browser.py",
    "test_browser_teach.py",
    "test_roles_page_gate.py",
    "test_client_console.py",
    "test_processes.py",
    "test_golden_tick.py",
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    rank = {name: i for i, name in enumerate(LONGEST_FILES_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: the rest keep their order
    stats = Path("mutmut-stats.json")
    if not os.environ.get("MUTANT_UNDER_TEST") or not stats.is_file():
        return
    try:
        durations: dict[str, float] = json.loads(stats.read_text())["duration_by_test"]
    except (OSError, ValueError, KeyError):
        return
    items.sort(key=lambda item: durations.get(item.nodeid, 1e9))
