"""Schemas: the files a user writes and the bus's messages as declared pydantic models.

A model says what a value may be (its fields, types, ranges and defaults); this module makes its
errors read as shokunin's own. A field's type carries its words (:func:`worded`: "'radius' must be
a number >= 0, got -1"), and an error's path in the plain data (``faults[2].when.count``) leads
back through the file's located Items (:mod:`shokunin.runtime.document`) to the line and column
it was written at (:func:`place`). What a file's loader still words itself are the errors no field
owns: a key missing or unknown, a tag (a fault's ``driver``) that names no model.
"""

from __future__ import annotations

from typing import Annotated, Any, TypeVar, Union, get_args

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, WrapValidator
from pydantic_core import ErrorDetails, PydanticCustomError

from shokunin.runtime.document import Item
from shokunin.runtime.errors import Location

Model = TypeVar("Model", bound=BaseModel)
KEY_ERRORS = ("extra_forbidden", "invalid_key")  # a key no field has: placed at the key, not its value


class Schema(BaseModel):
    """A mapping whose every key is a field: an unknown one is an error, not ignored."""

    model_config = ConfigDict(extra="forbid")


def worded(kind: Any, message: str, whole: bool = True) -> Any:
    """``kind`` whose errors read ``message``, formatted with ``{name}`` (the field's) and
    ``{got}`` (the value's repr): one sentence per field, as a person wrote the value, rather
    than pydantic's one per failed constraint. An inner type's words are kept (a positive number's
    "expected a number" where it is none). ``whole``: every other error inside the value reads
    so (a vector of 3 numbers); else only those of the value itself, not being a mapping or a
    list, and its fields' and items' errors are their own."""

    def check(value: Any, handler: Any, info: Any) -> Any:
        try:
            return handler(value)
        except ValidationError as exc:
            errors = exc.errors()
            if all(error["type"] == "worded" for error in errors) or (not whole and any(e["loc"] for e in errors)):
                raise
            raise PydanticCustomError("worded", message, {"name": info.field_name, "got": repr(value)}) from None

    return Annotated[kind, WrapValidator(check)]


def refused(message: str) -> Any:
    """A field that may not be given: any value of it is an error reading ``message``."""

    def refuse(value: Any) -> Any:
        raise PydanticCustomError("worded", message)

    return Annotated[Any, BeforeValidator(refuse)]


def tagged(tag: str, *members: Any) -> Any:
    """One of ``members``, the one whose field ``tag`` (a Literal) the value's ``tag`` names."""
    return Annotated[Union[members], Field(discriminator=tag)]  # noqa: UP007 - X | Y has no form for a tuple


def error_at(field: str, message: str) -> ValidationError:
    """An error at ``field`` of the value a model validator checks: a rule over several fields
    (a part's file, read at its scale) that one of them breaks."""
    error = {"type": PydanticCustomError("worded", message), "loc": (field,), "input": None}
    return ValidationError.from_exception_data("rule", [error])


def check(model: type[Model], item: Item, context: Any = None) -> tuple[Model | None, list[ErrorDetails]]:
    """``item`` as an instance of ``model``, or None and every error found; ``context`` is the
    validators' (``info.context``: a file's folder)."""
    try:
        return model.model_validate(item.plain(), context=context), []
    except ValidationError as exc:
        return None, exc.errors()


def walk(item: Item, loc: tuple[Any, ...]) -> Item:
    """The Item an error's path leads to, or the nearest one the file has (the mapping that
    lacks a missing key). A step that is no key or index is a union's tag, which pydantic puts in
    the path (``faults[0]``'s ``arm``, then its ``stall``), and is passed over."""
    for step in loc:
        value = item.value
        if isinstance(value, dict) and step in value:
            item = value[step]
        elif isinstance(value, list) and isinstance(step, int) and 0 <= step < len(value):
            item = value[step]
    return item


def place(item: Item, error: ErrorDetails) -> Location:
    """Where in the file ``error`` is: at its value, at its key for an unknown key, at the
    tag's value (a fault's ``driver: amr``) for a tag that names no model, and at the field its
    ``at`` names for an error of a whole mapping about one of its fields (a mesh's file)."""
    loc = tuple(error["loc"])
    if error["type"] in KEY_ERRORS:
        return walk(item, loc[:-1]).key_loc(loc[-1])
    found = walk(item, (*loc, *error.get("ctx", {}).get("at", ())))
    if error["type"] == "union_tag_invalid" and isinstance(found.value, dict):
        found = found.value.get(error["ctx"]["discriminator"].strip("'"), found)
    return found.loc


def fields_of(model: type[BaseModel], loc: tuple[Any, ...]) -> tuple[str, ...]:
    """The fields of the mapping at ``loc`` in a ``model`` (what may be written there, for a hint)."""
    kind: Any = model
    for step in loc:
        if isinstance(kind, type) and issubclass(kind, BaseModel):
            kind = kind.model_fields[step].annotation
        else:
            kind = get_args(kind)[-1]  # list[X], tuple[X, ...], dict[K, X]: an item's type
    return tuple(kind.model_fields)
