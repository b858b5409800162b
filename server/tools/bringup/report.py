"""The bring-up report: every check with its status and values, as ``bringup.json`` and ``bringup.md``, and
``check_required(settings)``, which lets ``serve --require-bringup FILE`` refuse to start without a passing one.

A check's status is ``pass``, ``fail`` or ``skip`` (could not be checked here, with the reason: e.g. a joint
that gravity does not load cannot show its direction in its current). The report passes when no check failed.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

from server.settings import Settings

Status = Literal["pass", "fail", "skip"]
REPORT_VERSION = 1


@dataclass(frozen=True)
class Check:
    """One check: stage (``scan``, ``configuration``, ``jog``), node id (0: the whole bus), name, status,
    the values read (JSON-friendly, units in the keys) and a sentence for the operator."""

    stage: str
    node: int
    name: str
    status: Status
    message: str
    values: dict[str, Any] = field(default_factory=dict)


@dataclass
class Report:
    """What one bring-up run found. ``jogged``: node ids whose jog ran to its end."""

    backend: str
    arm: str
    node_ids: tuple[int, ...]
    interface: str | None = None
    channel: str | None = None
    sim_fault: str | None = None
    checks: list[Check] = field(default_factory=list)
    jogged: list[int] = field(default_factory=list)
    jog_requested: bool = False

    def add(self, check: Check) -> Check:
        self.checks.append(check)
        return check

    @property
    def passed(self) -> bool:
        return bool(self.checks) and not any(c.status == "fail" for c in self.checks)

    def failures(self) -> list[Check]:
        return [c for c in self.checks if c.status == "fail"]

    def to_json(self) -> dict[str, Any]:
        return {
            "version": REPORT_VERSION,
            "passed": self.passed,
            "backend": self.backend,
            "arm": self.arm,
            "node_ids": list(self.node_ids),
            "interface": self.interface,
            "channel": self.channel,
            "sim_fault": self.sim_fault,
            "jog_requested": self.jog_requested,
            "jogged": self.jogged,
            "checks": [asdict(c) for c in self.checks],
        }

    def to_markdown(self) -> str:
        verdict = "PASSED" if self.passed else "FAILED"
        lines = [
            f"# Bring-up report: {verdict}",
            "",
            f"- backend `{self.backend}`, arm `{self.arm}`, node ids {', '.join(map(str, self.node_ids))}"
            + (f", interface `{self.interface}` channel `{self.channel}`" if self.interface else ""),
            f"- jog: {'joints ' + ', '.join(f'node {n}' for n in self.jogged) if self.jogged else 'none'}"
            + ("" if self.jog_requested else " (not requested: nothing moved)"),
        ]
        if self.sim_fault:
            lines.append(f"- simulated fault: `{self.sim_fault}`")
        for c in self.failures():
            lines.append(f"- **FAIL** {c.stage}, {f'node {c.node}' if c.node else 'bus'}, {c.name}: {c.message}")
        lines += ["", "| stage | node | check | status | values | note |", "| --- | --- | --- | --- | --- | --- |"]
        for c in self.checks:
            values = ", ".join(f"{k} = {_fmt(v)}" for k, v in c.values.items())
            lines.append(f"| {c.stage} | {c.node or 'bus'} | {c.name} | {c.status.upper()} | {values} | {c.message} |")
        return "\n".join(lines) + "\n"

    def write(self, out: Path) -> tuple[Path, Path]:
        out.mkdir(parents=True, exist_ok=True)
        js, md = out / "bringup.json", out / "bringup.md"
        js.write_text(json.dumps(self.to_json(), indent=2) + "\n")
        md.write_text(self.to_markdown())
        return js, md


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else str(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def check_required(settings: Settings) -> None:
    """``serve --require-bringup FILE``: ValueError (serve exits 2) unless FILE is a passing bring-up report of
    the same backend, arm and node ids whose jog covered every joint. No-op when not asked for."""
    if settings.require_bringup is None:
        return
    path = Path(settings.require_bringup)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"--require-bringup: cannot read a bring-up report from {path}: {exc}") from None
    if not isinstance(data, dict) or data.get("version") != REPORT_VERSION:
        raise ValueError(f"--require-bringup: {path} is not a bring-up report (version {REPORT_VERSION})")
    from hardware.backends import description_by_name

    nq = description_by_name(settings.arm).nq
    node_ids = list(range(1, nq + 1))  # the node ids the served backend uses
    problems = []
    if not data.get("passed"):
        failed = [f"{c['name']} (node {c['node']})" for c in data.get("checks", []) if c.get("status") == "fail"]
        problems.append("it did not pass: " + (", ".join(failed) or "no checks"))
    if data.get("backend") != settings.backend:
        problems.append(f"it was run on backend {data.get('backend')!r}, not {settings.backend!r}")
    if data.get("arm") != settings.arm:
        problems.append(f"it was run for arm {data.get('arm')!r}, not {settings.arm!r}")
    if data.get("node_ids") != node_ids:
        problems.append(f"its node ids {data.get('node_ids')} are not {node_ids}")
    elif sorted(data.get("jogged", [])) != node_ids:
        problems.append(f"its jog covered nodes {data.get('jogged', [])}, not all of {node_ids} (run bringup --jog)")
    if problems:
        raise ValueError(f"--require-bringup {path}: refusing to start: " + "; ".join(problems))
