"""Typed settings: one frozen dataclass per config section, its checks generated from it.

A section class (a subclass of :class:`Section`) declares each key of its config
section as a field made by :func:`setting`: the type (its annotation), the default,
and the key's documentation, unit, choices and range. From that one declaration come

* the check of a user's file (:meth:`Section.check`, which :mod:`ursafe.configcheck`
  runs on every section): the value's type, its choices and range, unknown keys with
  the closest known name;
* the typed object the stages receive (:meth:`Section.from_mapping`), built once from
  the merged config (:class:`ursafe.settings.Settings`) and passed down;
* the JSON Schema of the config for editors (:meth:`Section.json_schema`).

Types a field may have: ``bool``, ``int``, ``float``, ``str``, ``tuple[T, ...]`` of
those (a TOML list), ``float | tuple[float, ...]`` (a number or a per-joint list),
``dict[str, T]`` (a table of free keys) and another :class:`Section` (a sub-table).
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

from ursafe.errors import InputError

__all__ = ["Spec", "Section", "setting", "fields_of"]

S = TypeVar("S", bound="Section")


@dataclass(frozen=True)
class Spec:
    """What a config key may hold, beside its type and default.

    Attributes
    ----------
    doc : one line for the reference and the schema
    unit : the unit of a number ("" when none)
    choices : the allowed strings (or numbers); None = any of the type
    ge, gt, le, lt : bounds of a number (each element of a list); None = unbounded
    finite : numbers must be finite (default True)
    nonempty : a list must not be empty
    eq : the paper's equation or section the key belongs to ("" when none)
    check : an extra predicate of the value and its text for the message
    """

    doc: str = ""
    unit: str = ""
    choices: tuple[Any, ...] | None = None
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    finite: bool = True
    nonempty: bool = False
    eq: str = ""
    check: tuple[typing.Callable[[Any], bool], str] | None = None

    def bounds_text(self) -> str:
        """The range in words: ``"> 0"``, ``"in [0, 1)"``, ``"one of 'a', 'b'"``."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.check is not None:
            return self.check[1]
        lo = (f"[{self.ge:g}", self.ge) if self.ge is not None else None
        lo = (f"({self.gt:g}", self.gt) if self.gt is not None else lo
        hi = (f"{self.le:g}]", self.le) if self.le is not None else None
        hi = (f"{self.lt:g})", self.lt) if self.lt is not None else hi
        if self.ge is not None and self.le is not None:
            return f"between {self.ge:g} and {self.le:g}"
        if lo and hi:
            return f"in {lo[0]}, {hi[0]}"
        if lo:
            return (">= " if self.ge is not None else "> ") + f"{lo[1]:g}"
        if hi:
            return ("<= " if self.le is not None else "< ") + f"{hi[1]:g}"
        return ""

    def accepts(self, x: Any) -> bool:
        """Whether one scalar value meets the choices and the range."""
        if self.choices is not None and x not in self.choices:
            return False
        if self.check is not None and not self.check[0](x):
            return False
        if isinstance(x, int | float) and not isinstance(x, bool):
            if self.finite and not math.isfinite(x):
                return False
            if self.ge is not None and not x >= self.ge:
                return False
            if self.gt is not None and not x > self.gt:
                return False
            if self.le is not None and not x <= self.le:
                return False
            if self.lt is not None and not x < self.lt:
                return False
        return True


def setting(
    default: Any,
    doc: str = "",
    *,
    unit: str = "",
    choices: tuple[Any, ...] | None = None,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    finite: bool = True,
    nonempty: bool = False,
    eq: str = "",
    check: tuple[typing.Callable[[Any], bool], str] | None = None,
) -> Any:
    """A section field: its default and :class:`Spec` (lists are stored as tuples)."""
    spec = Spec(doc, unit, choices, ge, gt, le, lt, finite, nonempty, eq, check)
    meta = {"ursafe": spec}
    if isinstance(default, list):
        default = tuple(default)
    if isinstance(default, dict):
        frozen = dict(default)
        return dataclasses.field(default_factory=lambda: dict(frozen), metadata=meta)
    if isinstance(default, type) and issubclass(default, Section):
        return dataclasses.field(default_factory=default, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """The resolved field types of a section class (read once per class)."""
    return typing.get_type_hints(cls)


def fields_of(cls: type[Section]) -> dict[str, tuple[Any, Spec, Any]]:
    """``name -> (type, spec, default)`` of a section class's fields (resolved types)."""
    hints = _hints(cls)  # type: ignore[arg-type]  # a class is hashable; its instances need not be
    out = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        spec = f.metadata.get("ursafe", Spec())
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:  # pragma: no cover - every field has a default
            raise TypeError(f"{cls.__name__}.{f.name} has no default")
        out[f.name] = (hints[f.name], spec, default)
    return out


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _args(tp: Any) -> tuple[Any, ...]:
    return typing.get_args(tp)


def _is_union(tp: Any) -> bool:
    return typing.get_origin(tp) in (typing.Union, types.UnionType)


def _is_section(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, Section)


_WORDS = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def _want(tp: Any) -> str:
    """The type in words, for messages."""
    if tp in _WORDS:
        return _WORDS[tp]
    if _is_union(tp):
        return " or ".join(_want(a) for a in _args(tp) if a is not type(None))
    origin = typing.get_origin(tp)
    if origin is tuple:
        elem = _args(tp)[0]
        return {int: "a list of integers", float: "a list of numbers", str: "a list of strings"}[
            elem
        ]
    if origin is dict or _is_section(tp):
        return "a table"
    return str(tp)  # pragma: no cover


def _of_type(value: Any, tp: Any) -> bool:
    if tp is bool:
        return isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if tp is float:
        return _is_number(value)
    if tp is str:
        return isinstance(value, str)
    if tp is type(None):
        return value is None
    if _is_union(tp):
        return any(_of_type(value, a) for a in _args(tp))
    origin = typing.get_origin(tp)
    if origin is tuple:
        return isinstance(value, list | tuple) and all(_of_type(x, _args(tp)[0]) for x in value)
    if origin is dict:
        return isinstance(value, Mapping)
    if _is_section(tp):
        return isinstance(value, Mapping)
    raise TypeError(f"unsupported settings type {tp!r}")  # pragma: no cover


def _scalars(value: Any) -> list[Any]:
    return list(value) if isinstance(value, list | tuple) else [value]


def _convert(value: Any, tp: Any) -> Any:
    """A checked TOML value as the field stores it (lists as tuples, ints of float fields
    as floats)."""
    if tp is float and _is_number(value):
        return float(value)
    if _is_union(tp):
        for a in _args(tp):
            if _of_type(value, a):
                return _convert(value, a)
    origin = typing.get_origin(tp)
    if origin is tuple:
        return tuple(_convert(x, _args(tp)[0]) for x in value)
    if origin is dict:
        vt = _args(tp)[1]
        return {str(k): (v if vt is Any else _convert(v, vt)) for k, v in value.items()}
    return value


class Section:
    """Base of the section classes (frozen dataclasses whose fields come from :func:`setting`).

    Class attributes
    ----------------
    NAME : the dotted section name (``"estimation"``, ``"estimation.drive_gain_prior"``)
    DOC : what the section configures (the schema's description)
    OPEN : free keys besides the fields are allowed (checked by their stage)
    """

    NAME: ClassVar[str] = ""
    DOC: ClassVar[str] = ""
    OPEN: ClassVar[bool] = False

    @classmethod
    def label(cls, key: str) -> str:
        """``[section] key`` as messages write it."""
        return f"[{cls.NAME}] {key}"

    @classmethod
    def check(cls, table: Mapping[str, Any], where: str) -> None:
        """Check a (partial) table of a user's file: types, choices, ranges, unknown keys.

        Raises
        ------
        InputError
            ``"{where}: [section] key = value: expected ..."`` (or ``must be ...``,
            ``unknown key ... (did you mean ...?)``).
        """
        fields = fields_of(cls)
        for key, value in table.items():
            if key not in fields:
                if cls.OPEN:
                    continue
                close = difflib.get_close_matches(key, sorted(fields), n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                what = "key" if cls.NAME else "section"
                raise InputError(f"{where}: unknown {what} {cls.label(key)}{hint}")
            tp, spec, default = fields[key]
            if _is_section(tp):
                if not isinstance(value, Mapping):
                    raise InputError(f"{where}: [{tp.NAME}] must be a table, got {value!r}")
                tp.check(value, where)
                continue
            cls._check_value(key, value, tp, spec, default, where)

    @classmethod
    def _check_value(
        cls, key: str, value: Any, tp: Any, spec: Spec, default: Any, where: str
    ) -> None:
        label = cls.label(key)
        table = typing.get_origin(tp) is dict or (
            _is_union(tp) and any(typing.get_origin(a) is dict for a in _args(tp))
        )
        if table and not _of_type(value, tp) and not isinstance(value, list):
            name = f"{cls.NAME}.{key}" if cls.NAME else key
            raise InputError(f"{where}: [{name}] must be a table, got {value!r}")
        is_list = typing.get_origin(tp) is tuple
        numeric_list = is_list and _args(tp)[0] in (int, float)
        if is_list and not isinstance(value, list | tuple):
            raise InputError(f"{where}: {label} = {value!r}: expected a list")
        if numeric_list and spec.nonempty and not value:
            raise InputError(f"{where}: {label} = {value!r}: expected a non-empty list of numbers")
        if not _of_type(value, tp):
            raise InputError(f"{where}: {label} = {value!r}: expected {_want(tp)}")
        if spec.nonempty and isinstance(value, list | tuple) and not value:
            raise InputError(f"{where}: {label} = {value!r}: expected a non-empty list")
        if isinstance(value, Mapping):
            vals: list[Any] = list(value.values())
        else:
            vals = _scalars(value)
        for x in vals:
            if _is_number(x) and spec.finite and not math.isfinite(x):
                raise InputError(f"{where}: {label} = {value!r}: expected finite numbers")
            if not spec.accepts(x):
                raise InputError(f"{where}: {label} = {value!r}: must be {spec.bounds_text()}")

    @classmethod
    def from_mapping(cls: type[S], table: Mapping[str, Any] | None, where: str = "config") -> S:
        """The section object of a (merged) table; missing keys take their defaults.

        The table is checked first (:meth:`check`); keys outside the fields of an
        :attr:`OPEN` section are kept (:meth:`open_keys`).
        """
        table = dict(table or {})
        cls.check(table, where)
        fields = fields_of(cls)
        kwargs: dict[str, Any] = {}
        for key, (tp, _spec, _default) in fields.items():
            if key not in table:
                continue
            if _is_section(tp):
                kwargs[key] = tp.from_mapping(table[key], where)
            else:
                kwargs[key] = _convert(table[key], tp)
        obj = cls(**kwargs)
        extra = {k: v for k, v in table.items() if k not in fields}
        if extra:
            object.__setattr__(obj, "_extra", extra)
        return obj

    def open_keys(self) -> dict[str, Any]:
        """The free keys of an :attr:`OPEN` section (empty otherwise)."""
        return dict(getattr(self, "_extra", {}))

    def to_mapping(self) -> dict[str, Any]:
        """The section as a TOML-like table (tuples as lists, sub-sections as tables)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            if isinstance(v, Section):
                out[f.name] = v.to_mapping()
            elif isinstance(v, tuple):
                out[f.name] = list(v)
            elif isinstance(v, dict):
                out[f.name] = dict(v)
            else:
                out[f.name] = v
        out.update(self.open_keys())
        return out

    def replace(self: S, **changes: Any) -> S:
        """A copy with some fields changed, checked like a user's table."""
        type(self).check(changes, f"[{self.NAME}] replace")
        fields = fields_of(type(self))
        conv = {
            k: _convert(v, fields[k][0]) if not isinstance(v, Section) else v
            for k, v in changes.items()
        }
        new = dataclasses.replace(self, **conv)  # type: ignore[type-var]
        if self.open_keys():
            object.__setattr__(new, "_extra", self.open_keys())
        return new

    @classmethod
    def json_schema(cls) -> dict[str, Any]:
        """The JSON Schema (draft 2020-12) of the section's table."""
        props: dict[str, Any] = {}
        for key, (tp, spec, default) in fields_of(cls).items():
            if _is_section(tp):
                props[key] = tp.json_schema()
                continue
            node = _schema_type(tp, spec)
            desc = spec.doc + (f" [{spec.unit}]" if spec.unit else "")
            if spec.eq:
                desc += f" (paper {spec.eq})"
            if desc:
                node["description"] = desc
            node["default"] = _jsonable(default)
            props[key] = node
        out: dict[str, Any] = {"type": "object", "properties": props}
        if cls.DOC:
            out["description"] = cls.DOC
        if not cls.OPEN:
            out["additionalProperties"] = False
        return out


def _jsonable(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return v


def _scalar_schema(tp: Any, spec: Spec) -> dict[str, Any]:
    base = {bool: "boolean", int: "integer", float: "number", str: "string"}
    if tp is Any:
        return {}
    node: dict[str, Any] = {"type": base[tp]}
    if spec.choices is not None and tp is not bool:
        node["enum"] = list(spec.choices)
    if tp in (int, float):
        for key, val in (
            ("minimum", spec.ge),
            ("exclusiveMinimum", spec.gt),
            ("maximum", spec.le),
            ("exclusiveMaximum", spec.lt),
        ):
            if val is not None:
                node[key] = val
    return node


def _schema_type(tp: Any, spec: Spec) -> dict[str, Any]:
    if _is_union(tp):
        return {"anyOf": [_schema_type(a, spec) for a in _args(tp) if a is not type(None)]}
    origin = typing.get_origin(tp)
    if origin is tuple:
        node: dict[str, Any] = {"type": "array", "items": _scalar_schema(_args(tp)[0], spec)}
        if spec.nonempty:
            node["minItems"] = 1
        return node
    if origin is dict:
        vt = _args(tp)[1]
        return {
            "type": "object",
            "additionalProperties": _schema_type(vt, spec) if vt is not Any else True,
        }
    return _scalar_schema(tp, spec)
