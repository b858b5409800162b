"""Mutation testing of the safety-critical code with mutmut; writes build/mutation/score.json.

    python tools/mutation_score.py [--module controller/safety.py ...] [--no-run]

Runs ``mutmut run --max-children 1`` (two workers made mutmut segfault here; configured in pyproject.toml's
[tool.mutmut]: the files, the targeted tests, the mutants directory) on the functions in SCOPE, then counts
every mutant mutmut has a result for: killed (a test failed, timed out or crashed) against survived (every
covering test passed, or no test ran it). Mutants not yet checked (a run cut short, a module not run) are
counted apart. Results accumulate in build/mutation/results.json (``--resume`` runs only the mutants not
killed yet; delete the file for a fresh count). Survivors are listed in the JSON; docs/mutation.md says why
each one left is equivalent or harmless.
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MUTANTS = ROOT / "build" / "mutation" / "mutants"
OUT = ROOT / "build" / "mutation" / "score.json"
ARCHIVE = ROOT / "build" / "mutation" / "results.json"
_TICK = "server.control.tick.xǁLoopTickǁ"
#: The safety-critical functions of each module, as mutmut mutant-name patterns.
SCOPE: dict[str, list[str]] = {
    "controller/safety.py": ["controller.safety.*"],
    # Whole-arm contact (issue 23): the detector, the retract reflex and the controller's use of both.
    "controller/collision.py": ["controller.collision.*"],
    "controller/retract.py": ["controller.retract.*"],
    "controller/controller.py": [
        f"controller.controller.xǁControllerǁ{name}__mutmut_*" for name in ("_collide", "_retract_step", "step")
    ],
    # The guard's use, the fault and latch handling, enable/stop/reset (the tick, split out of the loop).
    "server/control/tick.py": [
        *(
            f"{_TICK}{name}__mutmut_*"
            for name in (
                "submit",
                "tick",
                "_step",
                "_publish",
                "_apply_action",
                "_enable",
                "_add_fault",
                "_watch_staleness",
                "_guard",
                "_safe_q",
                "_hold_step",
            )
        ),
    ],
    # The inbox that merges requests and applies settings and world values in order (split out of the loop).
    "server/control/inbox.py": ["server.control.inbox.xǁInboxǁ*"],
    # The set-point checks themselves, the non-finite state check and the hold step (split out of the loop).
    "server/control/guard.py": ["server.control.guard.*"],
    "server/console/auth.py": ["server.console.auth.*"],
    # The data path of a recording (every tick written, drops counted and logged, a cut file readable) and the
    # cap on running recordings; not the CSV export nor the real-time priority (needs CAP_SYS_NICE).
    "server/recorder/writer.py": [
        *(
            f"server.recorder.writer.xǁRecordingǁ{name}__mutmut_*"
            for name in ("__init__", "log", "stop", "_run", "_write_batch", "_write_snapshot", "_add", "_finish")
        ),
        "server.recorder.writer.xǁ_FlushingFileǁ*",
    ],
    "server/recorder/recordings.py": [
        *(f"server.recorder.recordings.xǁRecordingsǁ{name}__mutmut_*" for name in ("start", "log", "stop", "stop_all")),
    ],
    "server/formats/recording.py": ["server.formats.recording.x_read_messages__mutmut_*"],
    # The bounded queues a recording drains (moved out of the loop): drops counted, never blocking.
    "server/ipc/subscriptions.py": ["server.ipc.subscriptions.*"],
}
#: The archive's key for the source hash of every function, per module, that its results belong to.
HASHES = "function_hashes"
KILLED = {"killed", "timeout", "segfault", "caught by type check"}
NOT_CHECKED = {"not checked", "check was interrupted by user", "skipped"}


def in_scope(module: str, name: str) -> bool:
    return any(fnmatch.fnmatchcase(name, p) for p in SCOPE[module])


def _function(mutant: str) -> str:
    """``server.recorder.writer.xǁRecordingǁlog__mutmut_3`` -> ``xǁRecordingǁlog`` (mutmut's function key)."""
    return mutant.rpartition("__mutmut_")[0].rpartition(".")[2]


def results(module: str) -> dict[str, str]:
    """mutant name -> mutmut status, for the mutants of ``module`` in SCOPE: mutmut's last results, over
    the archive of earlier runs (a mutant killed before stays killed when only survivors are re-run)."""
    from mutmut.stats import status_by_exit_code

    meta = MUTANTS / f"{module}.meta"
    archive = json.loads(ARCHIVE.read_text()) if ARCHIVE.exists() else {}
    res = {k: v for k, v in archive.get(module, {}).items() if in_scope(module, k)}
    hashes = archive.setdefault(HASHES, {})
    if meta.exists():
        data = json.loads(meta.read_text())
        codes, now = data["exit_code_by_key"], data["hash_by_function_name"]
        old = hashes.get(module, now)
        changed = {f for f, h in now.items() if old.get(f) != h}  # a function edited since its archived results
        res = {k: v for k, v in res.items() if k in codes and _function(k) not in changed}  # removed or edited
        for k, v in codes.items():
            status = status_by_exit_code[v]
            if in_scope(module, k) and (status not in NOT_CHECKED or k not in res):
                res[k] = status
        hashes[module] = now
    archive[module] = res
    ARCHIVE.parent.mkdir(parents=True, exist_ok=True)
    ARCHIVE.write_text(json.dumps(archive, indent=1, ensure_ascii=False) + "\n")
    return res


def score(modules: list[str]) -> dict[str, object]:
    out: dict[str, object] = {}
    per: dict[str, dict[str, object]] = {}
    for module in modules:
        res = results(module)
        checked = {k: v for k, v in res.items() if v not in NOT_CHECKED}
        killed = sum(1 for v in checked.values() if v in KILLED)
        survivors = sorted(k for k, v in checked.items() if v not in KILLED)
        per[module] = {
            "killed": killed,
            "survived": len(survivors),
            "total": len(checked),
            "not_checked": len(res) - len(checked),
            "survivors": survivors,
        }
    out["modules"] = per
    out["killed"] = sum(int(m["killed"]) for m in per.values())  # type: ignore[call-overload]
    out["total"] = sum(int(m["total"]) for m in per.values())  # type: ignore[call-overload]
    out["score"] = round(out["killed"] / out["total"], 4) if out["total"] else None  # type: ignore[operator]
    return out


def _mutmut(names: list[str]) -> int:
    """Run mutmut on ``names`` (names or patterns); 0, or its exit code when it failed."""
    mutmut = Path(sys.executable).with_name("mutmut")
    r = subprocess.run(["nice", "-n", "19", str(mutmut), "run", "--max-children", "1", *names], cwd=ROOT)
    if r.returncode not in (0, 1):  # 1: some mutants survived
        print(f"mutmut run exited {r.returncode}", file=sys.stderr)
        return r.returncode
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--module", action="append", choices=sorted(SCOPE), help="only these (default: all)")
    p.add_argument("--no-run", action="store_true", help="only rebuild score.json from the last results")
    p.add_argument("--resume", action="store_true", help="run only the mutants not killed in earlier runs")
    args = p.parse_args(argv)
    modules = args.module or sorted(SCOPE)
    if args.resume and not args.no_run:
        ran: set[str] = set()
        # Again while mutmut's run reset more results: a function edited since the archive (its names are
        # only known once mutmut has regenerated the mutants).
        while todo := [k for m in modules for k, v in results(m).items() if v not in KILLED and k not in ran]:
            if rc := _mutmut(todo):
                return rc
            ran.update(todo)
        if not ran:  # mutmut would take no names as "every mutant"
            print("every mutant of these modules is killed already: nothing to run")
    elif not args.no_run and (rc := _mutmut([pat for m in modules for pat in SCOPE[m]])):
        return rc
    result = score(sorted(SCOPE))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=2, ensure_ascii=False) + "\n")
    for module, m in result["modules"].items():  # type: ignore[attr-defined]
        print(f"{module:24} killed {m['killed']:4} / {m['total']:4}  (not checked {m['not_checked']})")
    print(f"{'all':24} killed {result['killed']:4} / {result['total']:4}  score {result['score']}  -> {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
