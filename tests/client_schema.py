"""Test support: the client's typed answers (``wpconsole_client.types``) against the console's OpenAPI schemas.

``mismatches(cls, schemas)`` compares a frozen dataclass with the component its ``SCHEMA`` names: the same
field names, and for each the same shape (number, integer, text, bool, enum values, array and its fixed
length, map, a nested component, nullability); a field the schema does not require must have a default.
Nested dataclasses are compared where they are referenced, so one call covers ``State`` and all it holds.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, Literal, Union

Shape = tuple[Any, ...]
OUTPUT = "-Output"  # FastAPI's suffix when a model's output schema differs from its input schema


def component(schemas: dict[str, Any], name: str) -> dict[str, Any] | None:
    return schemas.get(name) or schemas.get(name + OUTPUT)


def hint_shape(hint: Any) -> Shape:
    """The JSON shape a Python type hint of the client reads."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if dataclasses.is_dataclass(hint):
        return ("ref", hint.SCHEMA)  # type: ignore[union-attr]
    if origin in (Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        assert len(rest) == 1, hint
        inner = hint_shape(rest[0])
        return ("nullable", inner) if type(None) in args else inner
    if origin is Literal:
        return ("enum", frozenset(args))
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return ("array", None, hint_shape(args[0]))
        shapes = {hint_shape(a) for a in args}
        assert len(shapes) == 1, hint
        return ("array", len(args), shapes.pop())
    if origin is dict:
        return ("map", hint_shape(args[1]))
    names = {int: "integer", float: "number", str: "string", bool: "boolean"}
    return (names[hint],)


def schema_shape(s: dict[str, Any]) -> Shape:
    """The JSON shape a property's schema describes (``$ref``, ``anyOf`` with null, enum, array, map)."""
    if "$ref" in s:
        return ("ref", s["$ref"].rsplit("/", 1)[-1].removesuffix(OUTPUT))
    if "anyOf" in s:
        parts = s["anyOf"]
        rest = [p for p in parts if p.get("type") != "null"]
        assert len(rest) == 1, s
        inner = schema_shape(rest[0])
        return ("nullable", inner) if len(rest) < len(parts) else inner
    if "enum" in s:
        return ("enum", frozenset(s["enum"]))
    if "const" in s:
        return ("enum", frozenset([s["const"]]))
    kind = s.get("type")
    if kind == "array":
        fixed = s.get("minItems") if s.get("minItems") == s.get("maxItems") else None
        return ("array", fixed, schema_shape(s["items"]))
    if kind == "object" and isinstance(s.get("additionalProperties"), dict):
        return ("map", schema_shape(s["additionalProperties"]))
    return (kind,)


def mismatches(cls: type, schemas: dict[str, Any]) -> list[str]:
    """What differs between ``cls`` and the component ``cls.SCHEMA`` of ``schemas`` (empty: nothing)."""
    name = cls.SCHEMA  # type: ignore[attr-defined]
    comp = component(schemas, name)
    if comp is None:
        return [f"{cls.__name__}: the console's OpenAPI document has no component {name!r}"]
    props: dict[str, Any] = comp.get("properties", {})
    required = set(comp.get("required", ()))
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    out = [f"{cls.__name__}.{n}: in the console's {name} only" for n in sorted(set(props) - set(fields))]
    out += [f"{cls.__name__}.{n}: in the client only (not in {name})" for n in sorted(set(fields) - set(props))]
    for n in sorted(set(props) & set(fields)):
        ours, theirs = hint_shape(hints[n]), schema_shape(props[n])
        if ours != theirs:
            out.append(f"{cls.__name__}.{n}: the client reads {ours}, the console says {theirs}")
        f = fields[n]
        has_default = f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
        if n not in required and not has_default:
            out.append(f"{cls.__name__}.{n}: optional in {name}, required by the client (give it a default)")
    return out
