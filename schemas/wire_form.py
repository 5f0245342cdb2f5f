"""A message type's msgpack form for decoding, compiled once per type.

Every array map of a received message is converted to a numpy array (and checked: keys, dtype, shape,
byte count, finiteness) in one pass over the unpacked map, the places of the arrays known from the
type; then the whole message is validated by one pydantic-core call against the type's own schema, in
which an array field accepts exactly those converted arrays instead of calling back into Python for
each. Everything else (field types and bounds, unknown and missing fields, the model validators such as
unit quaternions and equal joint-vector lengths) is the type's own validation, unchanged.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
from pydantic import BaseModel
from pydantic_core import CoreSchema, PydanticCustomError, SchemaValidator, core_schema

from schemas.arrays import ArraySpec

# How a sub-structure holding arrays sits in its parent field.
ONE = "one"  # a model (or None)
VALUES = "values"  # the values of a dict of models
ITEMS = "items"  # the elements of a list or variadic tuple of models
# Schemas between a field and the model or array it holds. Not a before or wrap validator: it would
# see arrays where it expects array maps.
_PASS_THROUGH = ("model-field", "default", "nullable", "function-after")
_COMPILING = threading.Lock()


class WireArrayError(Exception):
    """An array map of a received message is wrong: ``loc`` is its field path, ``error`` says how."""

    def __init__(self, loc: tuple[str | int, ...], error: PydanticCustomError) -> None:
        self.loc = loc
        self.error = error
        super().__init__(f"{loc}: {error.message()}")


@dataclass(frozen=True)
class ArrayPlan:
    """Where a model's arrays are: its own array fields, and its fields holding models with arrays."""

    arrays: tuple[tuple[str, ArraySpec], ...]
    children: tuple[tuple[str, str, ArrayPlan], ...]  # (field, ONE | VALUES | ITEMS, plan of that model)

    def convert(self, data: dict[str, Any]) -> None:
        """Replace every array map under ``data`` (an unpacked message or part of one) by its checked
        numpy array, in place. A value of the wrong kind where a model belongs is left as it is: the
        type's validator rejects it with its own message."""
        for key, spec in self.arrays:
            if key in data:
                try:
                    data[key] = spec.from_wire_value(data[key])
                except PydanticCustomError as error:
                    raise WireArrayError((key,), error) from None
        for key, kind, plan in self.children:
            value = data.get(key)
            try:
                if kind == ONE:
                    if type(value) is dict:
                        plan.convert(value)
                elif kind == VALUES:
                    if type(value) is dict:
                        for name, item in value.items():
                            _convert_item(plan, name, item)
                elif type(value) is list:
                    for index, item in enumerate(value):
                        _convert_item(plan, index, item)
            except WireArrayError as error:
                error.loc = (key,) + error.loc
                raise


def _convert_item(plan: ArrayPlan, where: str | int, item: Any) -> None:
    if type(item) is dict:
        try:
            plan.convert(item)
        except WireArrayError as error:
            error.loc = (where,) + error.loc
            raise


@dataclass(frozen=True)
class WireForm:
    """One message type's compiled msgpack form."""

    arrays: ArrayPlan
    validator: SchemaValidator  # the type's schema, array fields taking converted arrays


@cache
def wire_form(cls: type[BaseModel]) -> WireForm:
    schema = cls.__pydantic_core_schema__
    definitions = {d["ref"]: d for d in _definitions(schema)}
    wire_schema = _without_array_functions(schema)
    with _COMPILING, _own_schemas_used(_models_with_arrays(schema, definitions)):
        validator = SchemaValidator(wire_schema)
    return WireForm(_plan(schema, definitions, cls.__name__) or ArrayPlan((), ()), validator)


@contextmanager
def _own_schemas_used(classes: set[type]) -> Iterator[None]:
    """pydantic-core takes a nested model's validator ready-made from its class when the class is
    complete, which would bring back the array functions; marked incomplete for the moment (as
    ``model_rebuild`` does), each is compiled from the wire schema given."""
    for model in classes:
        model.__pydantic_complete__ = False
    try:
        yield
    finally:
        for model in classes:
            model.__pydantic_complete__ = True


def _models_with_arrays(schema: Any, definitions: dict[str, Any]) -> set[type]:
    found = set()
    if isinstance(schema, dict):
        if schema.get("type") == "model" and _holds_arrays(schema, definitions):
            found.add(schema["cls"])
        for value in schema.values():
            found |= _models_with_arrays(value, definitions)
    elif isinstance(schema, list):
        for value in schema:
            found |= _models_with_arrays(value, definitions)
    return found


def _array_spec_of(schema: dict[str, Any]) -> ArraySpec | None:
    """The ArraySpec of an array field's core schema (see ArraySpec.__get_pydantic_core_schema__)."""
    if schema.get("type") != "function-plain":
        return None
    owner = getattr(schema["function"]["function"], "__self__", None)
    return owner if isinstance(owner, ArraySpec) else None


def _without_array_functions(schema: Any) -> Any:
    """A copy of a core schema in which each array field takes a numpy array as it is (converted and
    checked before validation)."""
    if isinstance(schema, dict):
        if _array_spec_of(schema) is not None:
            return core_schema.is_instance_schema(np.ndarray)
        return {key: _without_array_functions(value) for key, value in schema.items()}
    if isinstance(schema, list):
        return [_without_array_functions(value) for value in schema]
    return schema


def _definitions(schema: Any) -> list[dict[str, Any]]:
    found = []
    if isinstance(schema, dict):
        if schema.get("type") == "definitions":
            found.extend(schema["definitions"])
        for value in schema.values():
            found.extend(_definitions(value))
    elif isinstance(schema, list):
        for value in schema:
            found.extend(_definitions(value))
    return found


def _plan(schema: CoreSchema, definitions: dict[str, Any], where: str) -> ArrayPlan | None:
    """The ArrayPlan of a model's schema; None when nothing under it is an array."""
    while schema["type"] in ("definitions", "definition-ref", *_PASS_THROUGH):
        schema = definitions[schema["schema_ref"]] if schema["type"] == "definition-ref" else schema["schema"]
    if schema["type"] != "model":
        raise TypeError(f"{where}: expected a model schema, got {schema['type']}")
    arrays: list[tuple[str, ArraySpec]] = []
    children: list[tuple[str, str, ArrayPlan]] = []
    for name, field in schema["schema"]["fields"].items():
        if field.get("validation_alias") is not None:
            raise TypeError(f"{where}.{name}: aliased fields are not supported on the wire")
        value = field["schema"]
        while value["type"] in ("definition-ref", *_PASS_THROUGH) and _array_spec_of(value) is None:
            value = definitions[value["schema_ref"]] if value["type"] == "definition-ref" else value["schema"]
        spec = _array_spec_of(value)
        if spec is not None:
            arrays.append((name, spec))
            continue
        child = _child(value, definitions, f"{where}.{name}")
        if child is not None:
            children.append((name, *child))
    if not arrays and not children:
        return None
    return ArrayPlan(tuple(arrays), tuple(children))


def _child(schema: dict[str, Any], definitions: dict[str, Any], where: str) -> tuple[str, ArrayPlan] | None:
    kind = schema["type"]
    if kind == "model":
        plan = _plan(schema, definitions, where)
        return (ONE, plan) if plan is not None else None
    if kind == "dict":
        inner, how = schema.get("values_schema"), VALUES
    elif kind == "list" or (kind == "tuple" and schema.get("variadic_item_index") == 0 and len(schema["items_schema"]) == 1):
        inner, how = schema.get("items_schema"), ITEMS
        inner = inner[0] if isinstance(inner, list) else inner
    else:
        if _holds_arrays(schema, definitions):
            raise TypeError(f"{where}: arrays inside a {kind} schema are not supported on the wire")
        return None
    if inner is None or not _holds_arrays(inner, definitions):
        return None
    if _array_spec_of(inner) is not None:
        raise TypeError(f"{where}: containers of arrays are not supported on the wire")
    return how, _plan(inner, definitions, where)


def _holds_arrays(schema: Any, definitions: dict[str, Any], seen: frozenset[str] = frozenset()) -> bool:
    if isinstance(schema, dict):
        if _array_spec_of(schema) is not None:
            return True
        if schema.get("type") == "definition-ref":
            ref = schema["schema_ref"]
            return ref not in seen and _holds_arrays(definitions[ref], definitions, seen | {ref})
        return any(_holds_arrays(value, definitions, seen) for value in schema.values())
    if isinstance(schema, list):
        return any(_holds_arrays(value, definitions, seen) for value in schema)
    return False
