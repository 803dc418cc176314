"""Plain data classes that cost nothing to create: :class:`Record` and :class:`FrozenRecord`.

A ``@dataclass`` generates its ``__init__``, ``__repr__`` and ``__eq__`` (a frozen one also ``__setattr__``,
``__delattr__`` and ``__hash__``) as source text and compiles it when its module is imported: 2.3 M
instructions a class, 4.2 M a frozen one, and the ``dataclasses`` import itself 3.5 M. A 10-epoch ``uwb
localize`` created about twenty of them, a third of what the run spent above ``import numpy, click``
(docs/performance.md, "Start-up"). A record is a plain class: its fields are its annotations, in order (a
``ClassVar`` is not one), its ``__init__`` is written out (same parameters, same defaults: both checked when the
class is made), and this base gives
the rest as a dataclass has it: ``repr`` ``Name(field=value, ...)``, ``==`` between records of the same class
comparing their fields in order, ``replace(**changes)`` (``dataclasses.replace``), :func:`field_names`
(``dataclasses.fields``' names). Not hashable, as a dataclass with ``eq`` and without ``frozen`` is not.
"""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar


class NoField(TypeError, KeyError):
    """:meth:`Record.replace` of a name that is not a field: a TypeError, as ``dataclasses.replace`` raises, and
    a KeyError, as ``Tuning.replace`` raised (a name looked up and not found); its text unquoted."""

    __str__ = BaseException.__str__


class Record:
    """Base of a plain data class (see the module): eq, repr and replace from the fields its annotations name."""

    __slots__ = ()
    _record_fields: ClassVar[tuple[str, ...]] = ()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        own = cls.__dict__.get("__annotations__", {})
        cls._record_fields = cls._record_fields + tuple(
            name for name, kind in own.items() if not str(kind).startswith(("ClassVar", "typing.ClassVar")))
        init = cls.__dict__.get("__init__")
        code = getattr(init, "__code__", None)
        params = code.co_varnames[1:code.co_argcount + code.co_kwonlyargcount] if code is not None else ()
        if params != cls._record_fields:  # a field added without its __init__ parameter (or the other way)
            raise TypeError(f"{cls.__qualname__}: __init__ takes {', '.join(params) or 'nothing'}, the fields are "
                            f"{', '.join(cls._record_fields)} (a record's __init__ takes its fields, in order)")
        if code is not None:  # a default written on the field and in __init__: the two must not drift apart
            positional, given = code.co_varnames[1:code.co_argcount], getattr(init, "__defaults__", None) or ()
            defaults = dict(zip(positional[len(positional) - len(given):], given))
            defaults.update(getattr(init, "__kwdefaults__", None) or {})
            for name, value in defaults.items():
                field = cls.__dict__.get(name, value)
                if field is not value and (type(field) is not type(value) or field != value):
                    raise TypeError(f"{cls.__qualname__}.{name}: the field's default {field!r} is not __init__'s "
                                    f"{value!r}")

    def __repr__(self) -> str:
        values = ", ".join(f"{name}={getattr(self, name)!r}" for name in self._record_fields)
        return f"{type(self).__qualname__}({values})"

    def __eq__(self, other: object) -> bool:
        if other.__class__ is not self.__class__:
            return NotImplemented
        return self._values() == other._values()

    __hash__ = None  # type: ignore[assignment]

    def _values(self) -> tuple[Any, ...]:
        return tuple(getattr(self, name) for name in self._record_fields)

    def replace(self: R, **changes: Any) -> R:
        """A copy with ``changes`` (field name -> value; :class:`NoField` for a name that is not a field), made by
        the class's ``__init__`` as ``dataclasses.replace`` makes it."""
        unknown = set(changes).difference(self._record_fields)
        if unknown:
            raise NoField(f"{type(self).__qualname__} has no field {sorted(unknown)[0]!r}")
        values = {name: getattr(self, name) for name in self._record_fields}
        values.update(changes)
        return type(self)(**values)


R = TypeVar("R", bound=Record)  # after the class: a bound given as a string is a ForwardRef compiled at import


def field_names(record: type[Record] | Record) -> tuple[str, ...]:
    """The fields of a record class (or of a record's), in order."""
    return record._record_fields


class FrozenRecord(Record):
    """A record that refuses assignment after ``__init__`` (which sets its fields with :meth:`_init`), hashable
    by its fields, as a frozen dataclass is."""

    __slots__ = ()

    def _init(self, **values: Any) -> None:
        """Set the fields at creation (``__init__`` calls it once, with every field)."""
        self.__dict__.update(values)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"cannot assign to field {name!r}")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"cannot delete field {name!r}")

    def __hash__(self) -> int:  # type: ignore[override]
        return hash(self._values())
