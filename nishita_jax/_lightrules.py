"""The rules of a light's fields, shared by a light built in Python and the scene reader,
and the table a light's reader reads (`LightTable`).

Each field of a light class has one rule (`nishita_jax.lights.Light.RULES`):
rule(value, field, err, earlier) returns the value to keep (float64 arrays,
floats) or raises err(field, why).  A light built in Python applies its rules
with an `err` that names its class (``AreaLight.vertices: ...``); the scene
reader applies the same rules to the values it reads, with an `err` that names
the table and key (``light[1].vertices: ...``), so no rule is written twice.
Both raise `SceneError`.
"""

from __future__ import annotations

import numbers
from typing import Callable, Mapping, Protocol, Sequence

import numpy as np

from ._types import Float, NDArray
from .errors import SceneError
from . import rules
from .geometry import ConvexPolyhedron
from .ies import c0_across_aim

__all__ = [
    "FieldError",
    "Rule",
    "LightTable",
    "FieldChecks",
    "named_by",
    "non_negative",
    "not_negative",
    "point",
    "direction",
    "tube_end",
    "ies_c0",
    "convex_polygon",
    "instance_of",
]

FieldError = Callable[[str, str], SceneError]
"""err(field, message): the error naming a light's field (``light[2].vertices: ...``
from the scene reader, ``AreaLight.vertices: ...`` from Python)."""

Rule = Callable[[object, str, FieldError, Mapping[str, object]], object]
"""rule(value, field, err, earlier): the value to keep, or raise err(field, why).

`earlier` holds the fields already checked (for rules across fields: a
tube's end against its start)."""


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
    return float(value)


def non_negative(value: object, key: str, err: FieldError, earlier: Mapping[str, object]) -> float:
    """A finite number >= 0 (intensity, luminance, an IES multiplier)."""
    value = _number(value, key, err)
    if not np.isfinite(value):
        raise err(key, f"must be finite (got {value})")
    if value < 0.0:
        raise err(key, f"must be at least {0.0:g} (got {value:g})")
    return value


def not_negative(value: object, key: str, err: FieldError, earlier: Mapping[str, object]) -> float:
    """A number not below 0: an IES light's scale (a file's non-finite factor passes, as it always has)."""
    value = _number(value, key, err)
    if value < 0.0:
        raise err(key, f"must be at least {0.0:g} (got {value:g})")
    return value


def _array(value: object, key: str, err: FieldError, ndim: int) -> NDArray:
    """Finite float64 numbers as a point (ndim 1) or an array of points (ndim 2)."""
    try:
        out = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        out = None
    if out is None or out.ndim != ndim or out.shape[-1] != 3:
        raise err(key, "must be [x, y, z]" if ndim == 1 else "must be an array of [x, y, z] points")
    bad = np.argwhere(~np.isfinite(out))
    if len(bad):
        raise err(key, f"coordinate {bad[0][-1]} is not finite ({out[tuple(bad[0])]})")
    return out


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
    return rules.polygon(_array(value, key, err, 2), lambda message: err(key, message))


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
