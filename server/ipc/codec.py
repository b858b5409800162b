"""Frozen dataclass values <-> a flat run of float64, for fixed-layout shared-memory samples.

No JSON and no pickle cross the process boundary: a command or a world value is written as numbers
by walking its dataclass fields (their type hints say how), and read back by calling the dataclass
itself, so every value that arrives is validated by the same ``__post_init__`` as one built in-process
(bad bytes from any process become a ``ValueError``, never a half-built value).

Field kinds: ``float`` / ``int`` / ``bool`` (1 number), ``tuple[float, float, float]`` (3), a
``Literal[...]`` (the index of the value), ``Literal[...] | None`` (one number: 0 for None, else the index + 1, so the
value's length does not depend on it), ``X | None`` (a presence flag, then X), ``tuple[X, ...]`` (the count, then
each X), and nested frozen dataclasses (their fields, in order).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from collections.abc import Callable, Iterator
from typing import Any

Encoder = Callable[[Any, list[float]], None]
#: Most items a ``tuple[X, ...]`` field may carry (a sample holds 48 numbers anyway).
MAX_ITEMS = 48
Decoder = Callable[[Iterator[float]], Any]


def _plan(tp: Any) -> tuple[Encoder, Decoder]:
    """Encoder and decoder for one type hint."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is float or tp is int:
        conv = float if tp is float else int
        return (lambda v, out: out.append(float(v))), (lambda it: conv(next(it)))
    if tp is bool:
        return (lambda v, out: out.append(1.0 if v else 0.0)), (lambda it: next(it) != 0.0)
    if origin is typing.Literal:
        choices = args
        return (lambda v, out: out.append(float(choices.index(v)))), (lambda it: _choice(choices, next(it)))
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        return _variable(*_plan(args[0]))
    if origin is tuple and args and all(a is float for a in args):
        n = len(args)
        return (lambda v, out: out.extend(float(x) for x in v)), (lambda it: tuple(next(it) for _ in range(n)))
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        inner = [a for a in args if a is not type(None)]
        if len(inner) != 1:
            raise TypeError(f"only X | None is supported, got {tp!r}")
        if typing.get_origin(inner[0]) is typing.Literal:
            return _optional_choice((None, *typing.get_args(inner[0])))
        enc, dec = _plan(inner[0])
        return _optional(enc, dec)
    if dataclasses.is_dataclass(tp):
        return dataclass_codec(tp)  # type: ignore[arg-type]
    raise TypeError(f"no fixed-layout encoding for {tp!r}")


def _choice(choices: tuple[Any, ...], x: float) -> Any:
    i = int(x) if math.isfinite(x) else -1
    if not 0 <= i < len(choices) or i != x:
        raise ValueError(f"index {x!r} is not one of {choices}")
    return choices[i]


def _optional_choice(choices: tuple[Any, ...]) -> tuple[Encoder, Decoder]:
    """``Literal[...] | None``: one number, the index in (None, *the choices)."""
    return (lambda v, out: out.append(float(choices.index(v)))), (lambda it: _choice(choices, next(it)))


def _variable(enc: Encoder, dec: Decoder) -> tuple[Encoder, Decoder]:
    """``tuple[X, ...]``: the count, then each X (the value's own ``__post_init__`` bounds the count)."""

    def encode(v: Any, out: list[float]) -> None:
        out.append(float(len(v)))
        for item in v:
            enc(item, out)

    def decode(it: Iterator[float]) -> Any:
        n = next(it)
        if not (math.isfinite(n) and n == int(n) and 0 <= n <= MAX_ITEMS):
            raise ValueError(f"bad item count {n!r}")
        return tuple(dec(it) for _ in range(int(n)))

    return encode, decode


def _optional(enc: Encoder, dec: Decoder) -> tuple[Encoder, Decoder]:
    def encode(v: Any, out: list[float]) -> None:
        out.append(0.0 if v is None else 1.0)
        if v is not None:
            enc(v, out)

    def decode(it: Iterator[float]) -> Any:
        return dec(it) if next(it) != 0.0 else None

    return encode, decode


@functools.cache
def dataclass_codec(cls: Any) -> tuple[Encoder, Decoder]:
    """Encoder and decoder of a frozen dataclass (its fields in declaration order)."""
    hints = typing.get_type_hints(cls)
    plans = [(f.name, *_plan(hints[f.name])) for f in dataclasses.fields(cls)]

    def encode(v: Any, out: list[float]) -> None:
        for name, enc, _ in plans:
            enc(getattr(v, name), out)

    def decode(it: Iterator[float]) -> Any:
        return cls(**{name: dec(it) for name, _, dec in plans})

    return encode, decode


def encode(value: Any) -> list[float]:
    """The numbers of a dataclass value."""
    out: list[float] = []
    kind: Any = type(value)
    dataclass_codec(kind)[0](value, out)
    return out


def decode(cls: type, numbers: Any) -> Any:
    """The ``cls`` value of ``numbers`` (ValueError on a bad or short run: never a partial value)."""
    it = iter(numbers)
    try:
        kind: Any = cls
        return dataclass_codec(kind)[1](it)
    except StopIteration:
        raise ValueError(f"too few numbers for a {cls.__name__}") from None
    except TypeError as exc:
        raise ValueError(f"bad {cls.__name__}: {exc}") from None
