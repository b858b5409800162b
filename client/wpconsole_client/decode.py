"""JSON answers into frozen dataclasses, by their type hints (one decoder per class, built once).

Keys the class does not know are ignored (a newer console may say more); a missing key without a default
is a ``ProtocolMismatch`` naming it. Numbers become ``float`` where the hint says so (JSON ``1`` for ``1.0``),
lists become tuples, ``None`` stays ``None`` only where the hint allows it.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from collections.abc import Callable
from typing import Any, Literal, TypeVar, Union

from wpconsole_client.errors import ProtocolMismatch

T = TypeVar("T")
Decoder = Callable[[Any, str], Any]


def decode(cls: type[T], data: Any) -> T:
    """``data`` (decoded JSON) as a ``cls``; ProtocolMismatch naming the first field that does not fit."""
    return _decoder(cls)(data, cls.__name__)  # type: ignore[no-any-return, arg-type]


def decoder(cls: type[T]) -> Callable[[Any], T]:
    """``decode`` bound to ``cls`` (for a request's answer)."""
    return functools.partial(decode, cls)


def list_of(cls: type[T]) -> Callable[[Any], tuple[T, ...]]:
    """A decoder of a JSON list of ``cls``."""
    inner = _for_hint(cls)

    def run(data: Any) -> tuple[T, ...]:
        if not isinstance(data, list):
            raise ProtocolMismatch(f"expected a list of {cls.__name__}, got {type(data).__name__}")
        return tuple(inner(v, f"{cls.__name__}[{i}]") for i, v in enumerate(data))

    return run


@functools.cache
def _decoder(cls: type) -> Decoder:
    hints = typing.get_type_hints(cls)
    fields = [(f.name, _for_hint(hints[f.name]), _has_default(f)) for f in dataclasses.fields(cls)]

    def run(data: Any, where: str) -> Any:
        if not isinstance(data, dict):
            raise ProtocolMismatch(f"{where}: expected an object, got {type(data).__name__}")
        kw = {}
        for name, dec, optional in fields:
            if name in data:
                kw[name] = dec(data[name], f"{where}.{name}")
            elif not optional:
                raise ProtocolMismatch(f"{where}: the console's answer has no {name!r} (client and console differ)")
        return cls(**kw)

    return run


def _has_default(f: dataclasses.Field[Any]) -> bool:
    return f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING


def _for_hint(hint: Any) -> Decoder:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        return _decoder(hint)  # type: ignore[arg-type]
    if origin in (Union, types.UnionType):
        return _union(typing.get_args(hint))
    if origin is tuple:
        return _tuple(typing.get_args(hint))
    if origin is dict:
        value = _for_hint(typing.get_args(hint)[1])
        return lambda d, w: {str(k): value(v, f"{w}.{k}") for k, v in _checked(d, dict, w).items()}
    if origin is Literal:
        return lambda v, w: _checked(v, str, w)  # a newer console may name a new mode: kept as it is
    if hint is float:
        return _float
    if hint in (int, str, bool):
        return lambda v, w: _checked(v, hint, w)
    if hint is Any:
        return lambda v, w: v
    raise TypeError(f"no decoder for {hint!r}")


def _checked(value: Any, kind: type, where: str) -> Any:
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise ProtocolMismatch(f"{where}: expected {kind.__name__}, got {value!r}")
    return value


def _float(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise ProtocolMismatch(f"{where}: expected a number, got {value!r}")
    return float(value)  # a non-finite number travels as text ("nan", "inf")


def _union(args: tuple[Any, ...]) -> Decoder:
    nullable = type(None) in args
    rest = [a for a in args if a is not type(None)]
    if len(rest) != 1:
        raise TypeError(f"unions of several types are not decoded: {args!r}")
    inner = _for_hint(rest[0])
    return lambda v, w: None if v is None and nullable else inner(v, w)


def _tuple(args: tuple[Any, ...]) -> Decoder:
    if len(args) == 2 and args[1] is Ellipsis:
        item = _for_hint(args[0])
        return lambda v, w: tuple(item(x, f"{w}[{i}]") for i, x in enumerate(_checked(v, list, w)))
    items = [_for_hint(a) for a in args]

    def run(v: Any, w: str) -> tuple[Any, ...]:
        seq = _checked(v, list, w)
        if len(seq) != len(items):
            raise ProtocolMismatch(f"{w}: expected {len(items)} values, got {len(seq)}")
        return tuple(dec(x, f"{w}[{i}]") for i, (dec, x) in enumerate(zip(items, seq, strict=True)))

    return run
