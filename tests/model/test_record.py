"""Records (model/record.py) behave as the dataclasses they replaced: repr, eq, hash, replace, frozen fields."""

from __future__ import annotations

import copy
import dataclasses
import pickle
from typing import ClassVar

import pytest

from uwbcli.algorithms.base import Tuning
from uwbcli.algorithms.integrity import IntegrityLimits
from uwbcli.model import Epoch, RangeTable, Site, Track
from uwbcli.model.record import FrozenRecord, Record, field_names


class Point(Record):
    KIND: ClassVar[str] = "point"
    x: float
    y: float = 0.0
    tags: list[str]

    def __init__(self, x: float, y: float = 0.0, tags: list[str] | None = None) -> None:
        self.x = x
        self.y = y
        self.tags = [] if tags is None else tags


class Frozen(FrozenRecord):
    a: int
    b: str = ""

    def __init__(self, a: int, b: str = "") -> None:
        self._init(a=a, b=b)


@dataclasses.dataclass
class PointDC:  # the dataclass each record stands for
    x: float
    y: float = 0.0
    tags: list[str] = dataclasses.field(default_factory=list)


@dataclasses.dataclass(frozen=True)
class FrozenDC:
    a: int
    b: str = ""


def test_fields_are_the_annotations_in_order_without_classvars():
    assert field_names(Point) == tuple(f.name for f in dataclasses.fields(PointDC))
    assert field_names(Frozen(1)) == ("a", "b")


def test_repr_and_eq_as_a_dataclass():
    p, q = Point(1.0, tags=["t"]), PointDC(1.0, tags=["t"])
    assert repr(p).replace("Point", "PointDC", 1) == repr(q)
    assert p == Point(1.0, 0.0, ["t"]) and p != Point(1.0, 0.5, ["t"])
    assert (p == q) is False  # another class: NotImplemented both ways, as between two dataclasses
    assert Point(2.0).tags is not Point(2.0).tags  # a fresh default each time
    with pytest.raises(TypeError):
        hash(p)
    assert repr(Frozen(3, "x")).replace("Frozen", "FrozenDC", 1) == repr(FrozenDC(3, "x"))


def test_frozen_refuses_assignment_and_hashes_its_fields():
    f = Frozen(1, "b")
    with pytest.raises(AttributeError):
        f.a = 2  # type: ignore[misc]
    with pytest.raises(AttributeError):
        del f.b
    assert hash(f) == hash(Frozen(1, "b")) and {f: 1}[Frozen(1, "b")] == 1
    assert f.a == 1 and f.b == "b"


def test_replace_copy_and_pickle():
    p = Point(1.0, 2.0, ["t"])
    assert p.replace(y=3.0) == Point(1.0, 3.0, ["t"]) and p.y == 2.0
    with pytest.raises(TypeError, match="no field 'z'"):
        p.replace(z=1.0)
    f = Frozen(1, "b")
    assert f.replace(b="c") == Frozen(1, "c")
    for value in (p, f):
        assert pickle.loads(pickle.dumps(value)) == value
        assert copy.copy(value) == value and copy.deepcopy(value) == value


def test_the_project_records_keep_their_dataclass_defaults():
    assert Tuning().integrity == IntegrityLimits() and Tuning().range_sigma_m == 0.10
    assert Tuning().replace(accel_psd=1.0).accel_psd == 1.0
    with pytest.raises(KeyError, match="^Tuning has no field 'nope'$"):  # a KeyError, as it was; also a TypeError
        Tuning().replace(nope=1)
    site = Site({"A0": (0.0, 0.0)})
    assert site.reference_points == {} and site.extra == {} and site.tag_height is None
    assert Epoch(1.0, "T0", {"A0": 2.0}).replace(point="P1").point == "P1"
    assert Track(["t"], {"t": []}).notes == []
    table = RangeTable([0.0], ["T0"], ["A0"], [[1.0]], [None])  # type: ignore[arg-type]
    assert table.replace(points=["P"]).points == ["P"] and table.seq is None


def test_a_field_without_its_init_parameter_is_refused_when_the_class_is_made():
    """A field added to a record's annotations but not to its written-out __init__ (as a dataclass would take
    it) is a TypeError at import, naming both lists, not a failure at the first replace()."""
    with pytest.raises(TypeError, match="__init__ takes x, the fields are x, y"):
        class Half(Record):
            x: int
            y: int = 0

            def __init__(self, x: int) -> None:
                self.x = x
    with pytest.raises(TypeError, match="__init__ takes nothing, the fields are x"):
        class NoInit(Record):
            x: int


def test_a_default_on_the_field_and_in_init_must_agree():
    """A record's default is written twice (on the field, as a dataclass reads it, and in __init__, which runs):
    the two differing is a TypeError when the class is made, so they cannot drift apart unseen."""
    with pytest.raises(TypeError, match=r"Drift.y: the field's default 0 is not __init__'s 1"):
        class Drift(Record):
            x: int
            y: int = 0

            def __init__(self, x: int, y: int = 1) -> None:
                self.x, self.y = x, y
    with pytest.raises(TypeError, match=r"KwDrift.y: the field's default 0.5 is not __init__'s 0.25"):
        class KwDrift(Record):
            y: float = 0.5

            def __init__(self, *, y: float = 0.25) -> None:
                self.y = y

    class Agree(Record):
        x: int
        y: float = 0.5
        z: str | None = None

        def __init__(self, x: int, y: float = 0.5, z: str | None = None) -> None:
            self.x, self.y, self.z = x, y, z
    assert Agree(1) == Agree(1, 0.5, None)
