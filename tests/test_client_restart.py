"""The Python client across a killed console: ``wpconsole serve``'s supervisor promotes its standby on the same
port; the client's stream reconnects and reports the gap, and a script in control learns with ``LeaseLost``.

The real 0.5 s ``console_lost`` timeout and the real 5 s lease (the new console's lock starts free).
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator

import pytest
from client_support import console
from serve_process import ServeProcess
from wpconsole_client import LeaseLost


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServeProcess]:
    p = ServeProcess(
        tmp_path_factory.mktemp("restart"), "--watchdog-s", "5", console_timeout_s=None, lease_timeout_s=None
    )
    yield p
    p.kill()


def test_a_killed_console_the_stream_reconnects_and_reports_the_gap(served: ServeProcess) -> None:
    holder, watcher = console(served), console(served)
    ctl = holder.control(owner="through-a-restart")
    with pytest.raises(LeaseLost) as lost, ctl as arm:
        arm.reset()
        assert arm.enable().enabled
        old = arm.health()
        with watcher.stream(rate_hz=50) as states:
            samples = iter(states)
            before = next(samples)
            os.kill(old.console_pid, signal.SIGKILL)
            t_kill = time.monotonic()
            after = next(samples)
            while not states.gaps:  # samples the old console still had on its way
                after = next(samples)
            resumed_s = time.monotonic() - t_kill
            gap, reconnects = states.gaps[0], states.reconnects
        assert ctl.keeper is not None
        assert ctl.keeper.lost.wait(10.0), "the keep-alive did not see the new console's free lock"
        arm.state()  # the next call in the script's thread raises
    assert "control lock not held" in str(lost.value)
    new = watcher.health()
    print(f"resumed {resumed_s:.2f} s after the kill: {gap}")
    assert new.console_pid != old.console_pid and new.control.pid == old.control.pid  # the same loop ticked on
    assert reconnects == 1 and len(states.gaps) == 1
    assert gap.after_tick >= before.tick and gap.resumed_tick == after.tick
    assert gap.lost_ticks == gap.resumed_tick - gap.after_tick - 1 and gap.lost_ticks > 0
    assert gap.lost_s is not None and abs(gap.lost_s * 1000.0 - (gap.lost_ticks + 1)) < 0.05 * (gap.lost_ticks + 1)
    assert 0.0 < gap.wall_s < resumed_s + 0.1
    state = watcher.state()
    assert "console_lost" in state.fault_codes and not state.enabled  # the loop stopped the arm, as promised
