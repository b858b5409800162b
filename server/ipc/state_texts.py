"""The state sample's texts (``server.ipc.state``): the faults, the notes and the contact detector's hit link, as
one run of UTF-8 bytes, encoded by the control process when they change and decoded once per change.

Items are joined by ``SEP_ITEM``, an item's fields by ``SEP_FIELD``: ``c`` + link (the link the last detected
contact was on, ``Step.collision.link``); ``f<tags>`` + code, message, t_s, source (a fault of the snapshot, tagged
``a`` when the arm's, ``s`` when the step's); ``n`` + text (a note). Whole items only, as many as fit in
``TEXT_BYTES``; a message, note or link is cut to ``MESSAGE_CHARS`` characters.
"""

from __future__ import annotations

from dataclasses import dataclass

from hardware.base import Fault

TEXT_BYTES = 2048
#: A fault message or note is cut to this many characters in the sample (codes and sources never are).
MESSAGE_CHARS = 300
SEP_FIELD, SEP_ITEM = "\x1e", "\x1f"


@dataclass(frozen=True)
class Texts:
    """The decoded texts: the snapshot's faults (``every``), those of the arm and of the step among them, the step's
    notes and the contact detector's hit link (None: none)."""

    arm: tuple[Fault, ...] = ()
    step: tuple[Fault, ...] = ()
    every: tuple[Fault, ...] = ()
    notes: tuple[str, ...] = ()
    link: str | None = None


def encode_texts(
    arm: tuple[Fault, ...],
    step: tuple[Fault, ...],
    every: tuple[Fault, ...],
    notes: tuple[str, ...],
    link: str | None = None,
) -> bytes:
    """The hit link (first, when there is one), each fault of ``every`` once with its tags, then the notes."""
    items = [] if link is None else [SEP_FIELD.join(("c", link[:MESSAGE_CHARS]))]
    items += [
        SEP_FIELD.join(
            ("f" + "a" * (f in arm) + "s" * (f in step), f.code, f.message[:MESSAGE_CHARS], repr(f.t_s), f.source)
        )
        for f in every
    ]
    items += [SEP_FIELD.join(("n", note[:MESSAGE_CHARS])) for note in notes]
    out, size = [], 0
    for item in items:
        data = item.encode("utf-8", "replace")
        if size + len(data) + 1 > TEXT_BYTES:
            break
        out.append(data)
        size += len(data) + 1
    return SEP_ITEM.encode().join(out)


def decode_texts(data: bytes) -> Texts:
    """``encode_texts``'s bytes back (an item of another shape is skipped)."""
    faults: dict[str, list[Fault]] = {"a": [], "s": [], "l": []}
    notes: list[str] = []
    link: str | None = None
    for item in data.decode("utf-8", "replace").split(SEP_ITEM) if data else ():
        parts = item.split(SEP_FIELD)
        if parts[0] == "n" and len(parts) == 2:
            notes.append(parts[1])
        elif parts[0] == "c" and len(parts) == 2:
            link = parts[1]
        elif parts[0].startswith("f") and len(parts) == 5:
            fault = Fault(parts[1], parts[2], float(parts[3]), parts[4])
            faults["l"].append(fault)
            for tag in parts[0][1:]:
                faults[tag].append(fault)
    return Texts(tuple(faults["a"]), tuple(faults["s"]), tuple(faults["l"]), tuple(notes), link)
