"""The virtual fixtures as the operator named them, persisted in ``<settings_dir>/fixtures.json``.

The one source of the fixtures across restarts. A ``PUT /api/fixtures`` persists first: the new file is
``stage``d (a temporary file beside it, fsynced: the step a full disk fails, before the loop is told), then the
loop applies the fixtures, then the rename commits the file (``server.formats.durable``); so the API, the loop
and the file agree whether the disk is full or the loop refuses. Every control loop built from the
settings (in-process or the control process, a restarted one too) installs it before its first tick, and the
console serves it (names included: the loop only gets the geometry, ``FixturesConfig``). ``wpconsole serve``
keeps them in ``Settings.settings_path()`` (``<recordings_dir>/settings`` unless ``settings_dir`` is set); a hub
built without a directory keeps them as long as the process.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from controller.commands import FixtureBox, FixturePlane, FixturesConfig
from server.formats.durable import Staged, stage, write_atomic

FILE_NAME = "fixtures.json"


@dataclass(frozen=True)
class NamedFixtures:
    """A ``FixturesConfig`` and the name of each of its planes (same order)."""

    config: FixturesConfig = field(default_factory=FixturesConfig)
    names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if len(self.names) != len(self.config.planes):
            raise ValueError(f"names must name each of the {len(self.config.planes)} planes, got {len(self.names)}")

    def to_json(self) -> dict[str, Any]:
        box = self.config.box
        return {
            "planes": [
                {"name": n, "point_m": list(p.point_m), "normal": list(p.normal)}
                for n, p in zip(self.names, self.config.planes, strict=True)
            ],
            "box": None if box is None else {"min_m": list(box.min_m), "max_m": list(box.max_m)},
        }


def from_json(data: Any) -> NamedFixtures:
    """The fixtures of a ``to_json`` dict (or the API's body); ValueError naming what is wrong."""
    if not isinstance(data, dict):
        raise ValueError("fixtures must be an object with planes and box")
    planes = data.get("planes", [])
    if not isinstance(planes, list):
        raise ValueError("planes must be a list")
    names, values = [], []
    for i, p in enumerate(planes):
        try:
            names.append(str(p["name"]))
            values.append(FixturePlane(tuple(p["point_m"]), tuple(p["normal"])))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"planes[{i}] must have name, point_m and normal: {exc}") from None
    box = data.get("box")
    try:
        fbox = None if box is None else FixtureBox(tuple(box["min_m"]), tuple(box["max_m"]))
    except (KeyError, TypeError) as exc:
        raise ValueError(f"box must have min_m and max_m: {exc}") from None
    return NamedFixtures(FixturesConfig(tuple(values), fbox), tuple(names))


def load(directory: Path | None) -> NamedFixtures | None:
    """The persisted fixtures, None without a settings directory or file; ValueError naming the file when bad."""
    if directory is None:
        return None
    path = Path(directory) / FILE_NAME
    if not path.is_file():
        return None
    try:
        return from_json(json.loads(path.read_text()))
    except (OSError, ValueError) as exc:
        raise ValueError(f"fixtures file {path}: {exc}") from None


def _data(fixtures: NamedFixtures) -> bytes:
    return json.dumps(fixtures.to_json(), indent=2).encode()


def staged(directory: Path | None, fixtures: NamedFixtures) -> Staged | None:
    """``fixtures`` written to a fsynced temporary file, to be committed (``Staged.commit``) once applied; None
    without a settings directory. OSError naming the directory, nothing left, when it cannot be written."""
    return None if directory is None else stage(Path(directory) / FILE_NAME, _data(fixtures))


def save(directory: Path | None, fixtures: NamedFixtures) -> None:
    """Persist ``fixtures`` at once (nothing without a settings directory); OSError when the disk refuses."""
    if directory is not None:
        write_atomic(Path(directory) / FILE_NAME, _data(fixtures))
