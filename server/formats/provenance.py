"""What made a recording: MCAP metadata records with the served settings, the arm and the calibration (issue 21).

Each recording carries, right after its header, three metadata records (``METADATA``), each a map of text:

- ``wpconsole.settings``: ``text`` the effective settings as TOML (defaults, ``--config`` file, ``WPCONSOLE_*``
  and the options merged, as ``serve`` ran with them; the token left out), ``format`` ``toml``;
- ``wpconsole.arm``: ``text`` the arm's description (``hardware.description.ArmDescription``) as JSON, ``name``;
- ``wpconsole.calibration``: ``text`` the ``[calibration]`` table in force (``hardware.calibration``), empty
  without one;

and ``sha256`` of each ``text`` (hex), so two recordings made with the same settings say so. ``wpconsole
retune`` loads the settings from here unless ``--config`` overrides them; ``wpconsole_client.read_recording``
reads them too. ``read_metadata`` finds the records without reading the messages (they precede the chunks).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import struct
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.records import Chunk, Message, Metadata
from mcap.stream_reader import StreamReader

from hardware.backends import description_by_name
from hardware.calibration import dump_calibration
from server.settings import Settings, load_settings

SETTINGS = "wpconsole.settings"
ARM = "wpconsole.arm"
CALIBRATION = "wpconsole.calibration"
#: The metadata records of every recording, in the order written.
METADATA = (SETTINGS, ARM, CALIBRATION)
#: Settings never written into a recording.
SECRET = frozenset({"token", "viewer_token"})


def sha256(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def _toml(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"not a finite number: {v!r}")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string is a JSON string for these values (no control characters)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    raise ValueError(f"cannot write {v!r} to TOML")


def settings_toml(settings: Settings) -> str:
    """``settings`` as a TOML file that ``load_settings`` reads back to the same values (the token left out)."""
    data = settings.model_dump(mode="json", exclude=set(SECRET) | {"calibration"}, exclude_none=True)
    lines = ["# the settings wpconsole serve ran with (defaults < TOML < WPCONSOLE_* < options), without the token"]
    lines += [f"{k} = {_toml(v)}" for k, v in data.items()]
    text = "\n".join(lines) + "\n"
    if settings.calibration is not None:
        text += "\n" + dump_calibration(settings.calibration)
    return text


def provenance(settings: Settings) -> dict[str, dict[str, str]]:
    """The metadata records of a recording served with ``settings`` (name -> map of text)."""
    arm = json.dumps(dataclasses.asdict(description_by_name(settings.arm)), sort_keys=True)
    cal = "" if settings.calibration is None else dump_calibration(settings.calibration)
    texts = {
        SETTINGS: ({"format": "toml"}, settings_toml(settings)),
        ARM: ({"format": "json", "name": settings.arm}, arm),
        CALIBRATION: ({"format": "toml"}, cal),
    }
    return {name: {**extra, "text": text, "sha256": sha256(text)} for name, (extra, text) in texts.items()}


def read_metadata(path: Path) -> dict[str, dict[str, str]]:
    """The metadata records of the MCAP file at ``path`` by name (empty for a recording made before them)."""
    out: dict[str, dict[str, str]] = {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, emit_chunks=True).records:
                if isinstance(record, Metadata):
                    out[record.name] = dict(record.metadata)
                elif isinstance(record, Chunk | Message):
                    break  # written before the first chunk
        except (McapError, EOFError, ValueError, struct.error):
            pass  # a file cut short before its first chunk: what was read
    return out


def checked_text(records: Mapping[str, Mapping[str, str]], name: str) -> str | None:
    """The ``text`` of record ``name`` (None without it); ValueError when it does not match its ``sha256``."""
    rec = records.get(name)
    if rec is None or "text" not in rec:
        return None
    if sha256(rec["text"]) != rec.get("sha256"):
        raise ValueError(f"the recording's {name} does not match its sha256: the file was changed")
    return rec["text"]


def recorded_settings(path: Path) -> tuple[Settings, str] | None:
    """The settings the recording at ``path`` was served with, and their sha256 (None: it carries none).
    ValueError when its record does not match its hash or does not load (naming the file)."""
    text = checked_text(read_metadata(path), SETTINGS)
    if text is None:
        return None
    with tempfile.TemporaryDirectory(prefix="wpconsole-recorded-") as scratch:
        toml = Path(scratch) / "settings.toml"
        toml.write_text(text)
        try:
            return load_settings(toml), sha256(text)
        except ValueError as exc:  # pydantic's ValidationError is a ValueError
            raise ValueError(f"{path}: the settings it was served with do not load: {exc}") from None
