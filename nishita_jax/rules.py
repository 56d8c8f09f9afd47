"""The rules a scene obeys, each written once.

The scene reader (`nishita_jax.scenefile`) applies them to what it reads from
a TOML file, and the scene's parts (`nishita_jax.scene`) to themselves when a
`Scene` is built in Python, so both refuse the same things with the same
message.  Each rule takes the value and ``err``, which turns a message into
the `SceneError` to raise and names the part: ``at("sensor[0].normal")``
gives ``sensor[0].normal: must not be the zero vector``.

A rule returns the value it checked in the form the scene keeps (a float, an
int, a float64 array), so that a caller can check and convert in one step.

The second part of this module holds the rules of a light's fields and the
table a light's reader reads (`LightTable`).  Each field of a light class has
one rule (`nishita_jax.lights.Light.RULES`):
rule(value, field, err, earlier) returns the value to keep (float64 arrays,
floats) or raises err(field, why).  A light built in Python applies its rules
with an `err` that names its class (``AreaLight.vertices: ...``); the scene
reader applies the same rules to the values it reads, with an `err` that names
the table and key (``light[1].vertices: ...``), so no rule is written twice.
Both raise `SceneError`.
"""

from __future__ import annotations

import numbers
from typing import Callable, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np

from ._tolerance import TOL
from ._types import Float, NDArray
from .errors import GeometryError, SceneError
from .geometry import ConvexPolyhedron, polygon_area, polygon_is_convex, polygon_normal, polygon_plane_deviation
from .ies import c0_across_aim

__all__ = [
    "Err",
    "at",
    "kind",
    "is_number",
    "shown",
    "as_float",
    "number",
    "integer",
    "string",
    "boolean",
    "finite",
    "MAX_COORDINATE",
    "nonzero",
    "known_material",
    "reflectance",
    "polygon",
    "length",
    "FieldError",
    "Rule",
    "LightTable",
    "FieldChecks",
    "named_by",
    "non_negative",
    "point",
    "direction",
    "tube_end",
    "ies_c0",
    "convex_polygon",
    "instance_of",
]

Err = Callable[[str], SceneError]
"""Turns a message into the exception that names the offending part."""


def at(where: str) -> Err:
    """The `Err` of the part called `where` (``"patch[1].vertices"``)."""
    return lambda message: SceneError(f"{where}: {message}")


def kind(value: object) -> str:
    """What a value is, in the words of a scene file (``an integer``, ``a table``)."""
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "an array", dict: "a table"}.get(
        type(value), type(value).__name__
    )


def is_number(value: object) -> bool:
    """A real number (Python's or NumPy's, a 0-d array); a bool is not one."""
    if isinstance(value, (bool, np.bool_)):
        return False
    if isinstance(value, numbers.Real):
        return True
    return isinstance(value, np.ndarray) and value.shape == () and np.issubdtype(value.dtype, np.number)


def shown(value: object) -> str:
    """A value for a message: an integer of hundreds of digits shortened to its first ones and its length."""
    text = str(value)
    return text if len(text) <= 20 else f"{text[:12]}... ({len(text)} digits)"


def as_float(value: object, err: Err) -> float:
    """A number as a float; an integer beyond float range (TOML's 10^400) is refused, not overflowed."""
    try:
        return float(value)  # type: ignore[arg-type]
    except OverflowError:
        raise err(f"{shown(value)} is beyond the range of a float (about 1.8e308)") from None


def number(value: object, err: Err, *, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False, hi_open: bool = False) -> float:
    """A finite number within [lo, hi] (open at an end where asked), as a float."""
    if not is_number(value):
        raise err(f"must be a number, not {kind(value)}")
    x = as_float(value, err)
    if not np.isfinite(x):
        raise err(f"must be finite (got {x})")
    if lo is not None and (x < lo or (lo_open and x == lo)):
        raise err(f"must be {'above' if lo_open else 'at least'} {lo:g} (got {x:g})")
    if hi is not None and (x > hi or (hi_open and x == hi)):
        raise err(f"must be {'below' if hi_open else 'at most'} {hi:g} (got {x:g})")
    return x


def integer(value: object, err: Err, *, lo: int | None = None, hi: int | None = None) -> int:
    """An integer within [lo, hi], as an int."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise err(f"must be an integer, not {kind(value)}")
    n = int(value)
    if lo is not None and n < lo:
        raise err(f"must be at least {lo} (got {shown(n)})")
    if hi is not None and n > hi:
        raise err(f"must be at most {hi} (got {shown(n)})")
    return n


def string(value: object, err: Err) -> str:
    if not isinstance(value, str):
        raise err(f"must be a string, not {kind(value)}")
    return value


def one_of(value: object, choices: Sequence[str], err: Err) -> str:
    """A string among `choices`."""
    if string(value, err) not in choices:
        raise err(f"must be one of {', '.join(map(repr, choices))} (got {value!r})")
    return str(value)


def boolean(value: object, err: Err) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise err(f"must be true or false, not {kind(value)}")
    return bool(value)


#: the farthest a coordinate may lie from the origin (m): beyond, squares of
#: distances and areas lose range, and a scene there keeps no digits of its size
MAX_COORDINATE = 1e12


def finite(array: object, err: Err) -> Float[NDArray, "..."]:
    """The array as float64, every coordinate finite and within `MAX_COORDINATE` (the message names the first that is not)."""
    a = np.asarray(array, dtype=np.float64)
    ok = np.isfinite(a)
    if not ok.all():
        where = tuple(np.argwhere(~ok)[0])
        raise err(f"coordinate {where[-1] if where else 0} is not finite ({a[where]})")
    far = np.abs(a) > MAX_COORDINATE
    if far.any():
        where = tuple(np.argwhere(far)[0])
        raise err(f"coordinate {where[-1] if where else 0} is {a[where]:g} m: beyond what can be computed (at most {MAX_COORDINATE:g} m from the origin)")
    return a


def nonzero(vector: Float[NDArray, " 3"], err: Err) -> Float[NDArray, " 3"]:
    if not np.linalg.norm(vector) > 0.0:
        raise err("must not be the zero vector")
    return vector


def known_material(name: str, materials: Mapping[str, object], err: Err) -> str:
    """A material the scene's ``[materials]`` gives a reflectance."""
    if name not in materials:
        known = ", ".join(sorted(materials)) or "none: the scene has no [materials]"
        raise err(f"unknown material '{name}' (known: {known})")
    return name


def reflectance(value: object, err: Err) -> float:
    """Every surface is a diffuser with a reflectance in [0, 1)."""
    return number(value, err, lo=0.0, hi=1.0, hi_open=True)


def length(x: float) -> str:
    """A length for a message, in the unit that reads best."""
    if x >= 1.0:
        return f"{x:.3g} m"
    if x >= 1e-3:
        return f"{x * 1e3:.3g} mm"
    return f"{x * 1e6:.3g} µm"


def polygon(vertices: Float[NDArray, "m 3"], err: Err) -> Float[NDArray, "m 3"]:
    """A convex planar polygon with an area: a patch, an area source."""
    if len(vertices) < 3:
        raise err(f"a polygon needs at least 3 vertices (got {len(vertices)})")
    size = float(np.max(np.linalg.norm(vertices - vertices.mean(axis=0), axis=1)))
    try:
        polygon_normal(vertices)
    except GeometryError:
        raise err("polygon has no area (its vertices are collinear or coincide)") from None
    if polygon_area(vertices) <= (TOL.polygon_area * size) ** 2:
        raise err("polygon has no area (its vertices are collinear or coincide)")
    dev = polygon_plane_deviation(vertices)
    # TOL.planar is relative to the diameter, about twice the largest distance from the mean
    if dev > TOL.planar * 2 * size:
        raise err(f"polygon is not planar ({length(dev)} off its plane)")
    if not polygon_is_convex(vertices):
        raise err("polygon is not convex (or has repeated vertices); split it into convex pieces")
    return vertices


# ----------------------------------------------------------------------------- a light's fields


FieldError = Callable[[str, str], SceneError]
"""err(field, message): the error naming a light's field (``light[2].vertices: ...``
from the scene reader, ``AreaLight.vertices: ...`` from Python)."""

Rule = Callable[[object, str, FieldError, Mapping[str, object]], object]
"""rule(value, field, err, earlier): the value to keep, or raise err(field, why).

`earlier` holds the fields already checked (for rules across fields: a
tube's end against its start)."""


@runtime_checkable
class LightTable(Protocol):
    """What a light's reader needs of its ``[[light]]`` table (`nishita_jax.scenefile` provides it).

    Each accessor reads one key, checks its TOML type (a number, [x, y, z]
    of finite numbers, ...) and raises `err` naming the table and key.
    """

    def err(self, key: str | None, message: str) -> SceneError: ...

    def check_keys(self, allowed: set[str]) -> None: ...

    def has(self, key: str) -> bool: ...

    def string(self, key: str, default: str | None = None) -> str: ...

    def number(self, key: str, default: float | None = None) -> float: ...

    def vector(self, key: str, default: Sequence[float] | None = None) -> Float[NDArray, " 3"]: ...

    def points(self, key: str, *, min_count: int) -> Float[NDArray, "m 3"]: ...

    def polyhedron(self) -> ConvexPolyhedron:
        """The solid given by min/max or vertices, as for a ``[[solid]]`` (no mesh file)."""
        ...

    def file(self, key: str) -> tuple[str, str]:
        """(the name as written, its path) of an existing file named relative to the scene."""
        ...


def _number(value: object, key: str, err: FieldError) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise err(key, f"must be a number, not {type(value).__name__}")
    return as_float(value, lambda message: err(key, message))


def non_negative(value: object, key: str, err: FieldError, earlier: Mapping[str, object]) -> float:
    """A finite number >= 0 (intensity, luminance, an IES multiplier)."""
    value = _number(value, key, err)
    if not np.isfinite(value):
        raise err(key, f"must be finite (got {value})")
    if value < 0.0:
        raise err(key, f"must be at least {0.0:g} (got {value:g})")
    return value


def _array(value: object, key: str, err: FieldError, ndim: int) -> NDArray:
    """Finite float64 numbers as a point (ndim 1) or an array of points (ndim 2)."""
    try:
        out = np.asarray(value, dtype=np.float64)
    except OverflowError:
        raise err(key, "a coordinate is beyond the range of a float (about 1.8e308)") from None
    except (TypeError, ValueError):
        out = None
    if out is None or out.ndim != ndim or out.shape[-1] != 3:
        raise err(key, "must be [x, y, z]" if ndim == 1 else "must be an array of [x, y, z] points")
    return finite(out, lambda message: err(key, message))


def point(value: object, key: str, err: FieldError, earlier: Mapping[str, object]) -> Float[NDArray, " 3"]:
    """A finite [x, y, z]."""
    return _array(value, key, err, 1)


def direction(value: object, key: str, err: FieldError, earlier: Mapping[str, object]) -> Float[NDArray, " 3"]:
    """A finite, non-zero [x, y, z]."""
    out = point(value, key, err, earlier)
    if not np.linalg.norm(out) > 0.0:
        raise err(key, "must not be the zero vector")
    return out


def tube_end(value: object, key: str, err: FieldError, earlier: Mapping[str, object]) -> Float[NDArray, " 3"]:
    """A tube's end: a finite [x, y, z] away from its start."""
    out = point(value, key, err, earlier)
    if not np.linalg.norm(out - np.asarray(earlier["start"])) > 0.0:
        raise err(key, "must differ from start: the tube has no length")
    return out


def ies_c0(value: object, key: str, err: FieldError, earlier: Mapping[str, object]) -> Float[NDArray, " 3"]:
    """An IES light's c0: a direction not parallel to its aim (`ies.c0_across_aim`)."""
    out = direction(value, key, err, earlier)
    aim = np.asarray(earlier["aim"], dtype=np.float64)
    if c0_across_aim(aim / np.linalg.norm(aim), out) is None:
        raise err(key, "must not be parallel to aim")
    return out


def convex_polygon(value: object, key: str, err: FieldError, earlier: Mapping[str, object]) -> Float[NDArray, "m 3"]:
    """A planar convex polygon with an area (`rules.polygon`, as for a patch)."""
    return polygon(_array(value, key, err, 2), lambda message: err(key, message))


def instance_of(kind: type, what: str) -> Rule:
    """The rule: an instance of `kind` (`what` in the message)."""

    def rule(value: object, key: str, err: FieldError, earlier: Mapping[str, object]) -> object:
        if not isinstance(value, kind):
            raise err(key, f"must be {what}, not {type(value).__name__}")
        return value

    return rule


class FieldChecks:
    """The rules of one light class applied field by field, as the values come.

    ``check(name, value)`` applies the rule of field `name` and keeps the
    result in `fields`, which later rules see as `earlier`.
    """

    def __init__(self, rules: Mapping[str, Rule], err: FieldError):
        self.rules = rules
        self.err = err
        self.fields: dict[str, object] = {}

    def __call__(self, name: str, value: object) -> object:
        kept = self.rules[name](value, name, self.err, self.fields)
        self.fields[name] = kept
        return kept


def named_by(owner: str) -> FieldError:
    """The `FieldError` of a light built in Python: ``Owner.field: message``."""
    return lambda key, message: SceneError(f"{owner}.{key}: {message}")
