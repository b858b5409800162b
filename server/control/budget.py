"""How much of its period the loop uses, stage by stage, and the one warning when it runs short of time.

The loop adds each stage's duration to ``BudgetWatch.stage_s`` every tick (plain float adds, nothing else on
the tick), and calls ``check`` whenever its timing statistics are recomputed. When ``budget_used`` (the last
second's compute p99 over the period) stays above ``BUDGET_WARN`` for ``BUDGET_WARN_S``, ``warning`` is set
once, naming the slowest stage; the control process's main thread logs it (never the loop's own thread).
"""

from __future__ import annotations

from controller.types import LoopStats

#: The loop's stages in tick order (the names of the warning and of ``bench/bench_tick.py``'s loop rows).
STAGES = ("poll", "read", "controller", "guard", "command", "publish")
#: ``budget_used`` above this fraction of the period ...
BUDGET_WARN = 0.5
#: ... for this long [s] logs one warning (again only after it fell below once).
BUDGET_WARN_S = 5.0


class BudgetWatch:
    """Stage times since the last check [s], and the warning of a loop short of time (module doc)."""

    def __init__(self) -> None:
        self.stage_s = [0.0] * len(STAGES)
        #: Set once per episode over budget; whoever logs it clears it.
        self.warning: str | None = None
        self._over_since_s: float | None = None
        self._warned = False

    def check(self, stats: LoopStats, now_s: float) -> None:
        """After the stats were recomputed: watch ``budget_used``, then start the stage sums anew."""
        sums = self.stage_s
        if stats.budget_used <= BUDGET_WARN:
            self._over_since_s, self._warned = None, False
        elif self._over_since_s is None:
            self._over_since_s = now_s
        elif not self._warned and now_s - self._over_since_s >= BUDGET_WARN_S:
            self._warned = True
            slowest = max(range(len(sums)), key=sums.__getitem__)
            share = sums[slowest] / (sum(sums) or 1.0)
            self.warning = (
                f"the control loop has used {stats.budget_used:.0%} of its period (compute p99 "
                f"{stats.compute_p99_ms:.3f} ms) for {BUDGET_WARN_S:g} s; slowest stage: {STAGES[slowest]} "
                f"({share:.0%} of the tick)"
            )
        for i in range(len(sums)):
            sums[i] = 0.0
