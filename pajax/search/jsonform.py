"""The JSON form of the search's configs and of their typed parts: one writer, one reader.

Every planner config and every typed part of one (selection rules, score families, next
rules, enums) is a frozen dataclass that inherits :class:`JsonForm`, so it has
``to_dict()`` and ``from_dict(data, field="")``, both computed here from its dataclass
fields, and ``Config.from_dict(c.to_dict()) == c``:

* **written** (:func:`to_json`, what a record's ``settings`` hold): a dataclass as
  ``{"type": class name, field: value, ...}``, an enum by its value, a function by
  ``"module:qualname"``, tuples as lists, a non-finite float as its string (``"inf"``,
  ``"-inf"``, ``"nan"``: strict JSON has no such numbers), NumPy values as lists/numbers;
* **read** (:func:`from_dict`), by each field's annotation: a list for a ``tuple[...]``
  field, ``"inf"`` / ``"-inf"`` / ``"nan"`` for a ``float``, an enum's value
  (:func:`enum_value`, the one enum parser), a part as a tagged dict (a field annotated
  ``Annotated[Protocol, OneOf(...)]``, the built-in parts by name, or a union of part
  classes), ``None`` for an optional field; any other value goes to the constructor as it
  is, which checks it (so a Python caller may pass typed values, e.g. its own rule);
* ``JSON_ALIASES`` of a class: old keys it still reads, ``{old key: (field, {old value:
  value})}`` (committed specs and records use them).

``field`` is the dict's place in a spec (``"planner"``): every ``ValueError`` of a read
names the setting by its path, ``"planner.dynamic.margin must be ..."``, including the
constructors' own (:func:`build`).
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import functools
import math
import types
import typing
from typing import Annotated, Any, ClassVar, Mapping, Union

import numpy as np

__all__ = ["JsonForm", "OneOf", "build", "check_keys", "enum_value", "from_dict", "function_name", "join",
           "to_json"]

_NON_FINITE = ("inf", "-inf", "nan")


def join(field: str, name: str) -> str:
    """The path of ``name`` inside ``field`` (``"planner"``, ``"k"`` -> ``"planner.k"``)."""
    return f"{field}.{name}" if field else name


def function_name(fn: Any) -> str:
    """How a function is written: ``"module:qualname"``."""
    return f"{fn.__module__}:{fn.__qualname__}"


# ---------------------------------------------------------------------- writing
def to_json(value: Any) -> Any:
    """The JSON form of ``value`` (see the module docstring): what ``to_dict`` returns and
    what a record's ``settings`` hold."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out = {"type": type(value).__name__}
        for f in dataclasses.fields(value):
            out[f.name] = to_json(getattr(value, f.name))
        return out
    if isinstance(value, enum.Enum):
        return value.value
    if callable(value):
        return function_name(value)
    if isinstance(value, (tuple, list)):
        return [to_json(v) for v in value]
    if isinstance(value, dict):
        return {str(k): to_json(v) for k, v in value.items()}
    if isinstance(value, (np.generic, np.ndarray)):
        return to_json(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)  # "inf", "-inf", "nan": strict JSON has no such numbers
    return value


# ---------------------------------------------------------------------- reading
def enum_value(kind: type[enum.Enum], value: Any, field: str) -> enum.Enum:
    """``value`` as a member of the enum ``kind`` (the member itself or its value);
    ValueError naming ``field`` otherwise. The one enum parser of the configs."""
    if isinstance(value, kind):
        return value
    for member in kind:
        if type(value) is type(member.value) and value == member.value:
            return member
    article = "an" if kind.__name__[0] in "AEIOU" else "a"
    raise ValueError(f"{field} must be {article} {kind.__name__} or one of {[m.value for m in kind]}, got {value!r}")


def _renamed(err: ValueError, field: str, names: Mapping[str, str] | None) -> ValueError:
    """``err`` with its leading field name renamed (``names``) and placed inside ``field``.
    A message that already names its own field (a LinearScore's ``"score.features ..."``
    at ``planner.score``) is placed inside the parent only."""
    head, sep, rest = str(err).partition(" ")
    head = (names or {}).get(head, head)
    parent, _, last = field.rpartition(".")
    head = join(parent, head) if field and head.startswith(last + ".") else join(field, head)
    try:
        return type(err)(head + sep + rest)
    except TypeError:
        return ValueError(head + sep + rest)


def build(cls: type, kwargs: Mapping[str, Any], field: str = "", names: Mapping[str, str] | None = None) -> Any:
    """``cls(**kwargs)``, a ValueError of its checks naming the setting by its path in
    ``field`` (``names``: ``{field: JSON name}`` where the JSON form names it otherwise)."""
    try:
        return cls(**kwargs)
    except ValueError as err:
        raise _renamed(err, field, names) from None


@functools.cache
def _fields(cls: type) -> dict[str, Any]:
    """``{field: annotation}`` of the dataclass ``cls``'s constructor arguments."""
    hints = typing.get_type_hints(cls, include_extras=True)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if f.init}


def check_keys(cls: type, data: Mapping[str, Any], field: str = "", extra: tuple[str, ...] = ()) -> None:
    """ValueError naming ``field.key`` for a key of ``data`` that is none of ``cls``'s
    fields, its ``JSON_ALIASES``, ``"type"`` and ``extra``."""
    known = [*_fields(cls), *cls.JSON_ALIASES, "type", *extra]
    for key in data:
        if key not in known:
            close = difflib.get_close_matches(str(key), known, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(f"{join(field, str(key))}: unknown setting for {cls.__name__}{hint}")


def _unaliased(cls: type, data: dict[str, Any], field: str) -> dict[str, Any]:
    """``data`` with each old key of ``cls.JSON_ALIASES`` replaced by its field."""
    for old, (new, values) in cls.JSON_ALIASES.items():
        if old not in data:
            continue
        value = data.pop(old)
        if new in data:
            raise ValueError(f"{join(field, old)}: the old name of {new}; give {new} alone")
        matches = [v for k, v in values.items() if type(k) is type(value) and k == value]
        if not matches:
            raise ValueError(f"{join(field, old)} must be one of {list(values)}, got {value!r}")
        data[new] = matches[0]
    return data


def from_dict(cls: type, data: Any, field: str = "") -> Any:
    """The ``cls`` (a :class:`JsonForm`) of its JSON form ``data`` (see the module docstring); a ``"type"`` key,
    if present, must name ``cls``. ValueError naming the setting by its path in
    ``field``."""
    if not isinstance(data, Mapping):
        raise ValueError(f"{field or cls.__name__}: expected a dict of {cls.__name__}'s settings, got {data!r}")
    data = dict(data)
    tag = data.pop("type", cls.__name__)
    if tag != cls.__name__:
        raise ValueError(f"{join(field, 'type')}: expected {cls.__name__!r}, got {tag!r}")
    check_keys(cls, data, field)
    data = _unaliased(cls, data, field)
    hints = _fields(cls)
    return build(cls, {k: _read(hints[k], v, join(field, k)) for k, v in data.items()}, field)


def _is_form(hint: Any) -> bool:
    return isinstance(hint, type) and issubclass(hint, JsonForm)


def _read(hint: Any, value: Any, field: str) -> Any:
    """The value of a field annotated ``hint`` from its JSON form ``value``."""
    origin = typing.get_origin(hint)
    if origin is Annotated:
        base, *extras = typing.get_args(hint)
        parts = [e for e in extras if isinstance(e, OneOf)]
        return parts[0].read(value, field) if parts else _read(base, value, field)
    if origin in (Union, types.UnionType):
        if value is None:
            return None
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return _read(args[0], value, field)
        if all(_is_form(a) for a in args):
            return OneOf({a.__name__: a for a in args}).read(value, field)
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            return value
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],) * len(value)
        if len(args) != len(value):
            return tuple(value)  # the constructor names the wrong length
        return tuple(_read(a, v, f"{field}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if isinstance(hint, type):
        if issubclass(hint, enum.Enum):
            return enum_value(hint, value, field)
        if _is_form(hint) and isinstance(value, Mapping):
            return from_dict(hint, value, field)
        if hint is float and isinstance(value, str) and value in _NON_FINITE:
            return float(value)
    return value


class OneOf:
    """A tagged union: the built-in parts a field may hold, by name (``{"paper":
    PaperScore, "linear": LinearScore}``; functions too: ``{"best": next_best}``).

    A part class is read from its name (its defaults), ``{"name": name, setting: value,
    ...}`` or ``{"type": class name, ...}`` (its written form); a function from its name
    or ``"module:qualname"`` (its written form). Any other value (a part object) is left
    to the constructor's checks.
    """

    def __init__(self, members: Mapping[str, Any]):
        self.members = dict(members)

    def __repr__(self) -> str:
        return f"OneOf({list(self.members)})"

    def register(self, name: str, member: Any) -> None:
        """Add ``member`` (a part class or a function) under ``name``, so a spec can name
        it: the one line a new selection rule, score family or Next rule needs. A name
        already taken raises ValueError naming it."""
        if not isinstance(name, str) or not name:
            raise ValueError(f"name: expected a non-empty string, got {name!r}")
        if name in self.members:
            raise ValueError(f"name: {name!r} is already registered ({self.members[name]!r})")
        self.members[name] = member

    def _member(self, tag: Any) -> Any:
        if not isinstance(tag, str):
            return None
        if tag in self.members:
            return self.members[tag]
        for member in self.members.values():
            if tag == (member.__name__ if isinstance(member, type) else function_name(member)):
                return member
        return None

    def _error(self, value: Any, field: str) -> ValueError:
        names = " or ".join(repr(n) for n in self.members)
        if all(isinstance(m, type) for m in self.members.values()):
            form = "a name, or a dict {'name': name, setting: value, ...} or {'type': class name, ...}"
        else:
            form = "a name, or 'module:function'"
        return ValueError(f"{field}: expected {names} ({form}), got {value!r}")

    def read(self, value: Any, field: str) -> Any:
        """The part of the JSON form ``value``; ValueError naming ``field``."""
        if isinstance(value, str):
            member = self._member(value)
            if member is None:
                raise self._error(value, field)
            return build(member, {}, field) if isinstance(member, type) else member
        if isinstance(value, Mapping):
            data = dict(value)
            member = self._member(data.pop("name") if "name" in data else data.get("type"))
            if not isinstance(member, type):
                raise self._error(value, field)
            return from_dict(member, data, field)
        return value


class JsonForm:
    """``from_dict`` / ``to_dict`` of a frozen dataclass (a config or a part of one), both
    by this module's one reader and writer. A subclass may list old keys it still reads
    in ``JSON_ALIASES`` (``{old key: (field, {old value: value})}``)."""

    JSON_ALIASES: ClassVar[Mapping[str, tuple[str, Mapping[Any, Any]]]] = {}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], field: str = ""):
        """The config (part) of its JSON form ``data``; ValueError naming the setting by its
        path in ``field`` (e.g. ``"planner"``)."""
        return from_dict(cls, data, field)

    def to_dict(self) -> dict[str, Any]:
        """The JSON form: ``{"type": class name, field: JSON value, ...}``."""
        return to_json(self)
