"""The rules a scene obeys, each written once.

The scene reader (`nishita_jax.scenefile`) applies them to what it reads from
a TOML file, and the scene's parts (`nishita_jax.scene`) to themselves when a
`Scene` is built in Python, so both refuse the same things with the same
message.  Each rule takes the value and ``err``, which turns a message into
the `SceneError` to raise and names the part: ``at("sensor[0].normal")``
gives ``sensor[0].normal: must not be the zero vector``.

A rule returns the value it checked in the form the scene keeps (a float, an
int, a float64 array), so that a caller can check and convert in one step.
"""

from __future__ import annotations

import numbers
from typing import Callable, Mapping

import numpy as np

from ._tolerance import TOL
from ._types import Float, NDArray
from .errors import GeometryError, SceneError
from .geometry import polygon_area, polygon_is_convex, polygon_normal, polygon_plane_deviation

__all__ = [
    "Err",
    "at",
    "kind",
    "is_number",
    "number",
    "integer",
    "string",
    "boolean",
    "finite",
    "nonzero",
    "known_material",
    "reflectance",
    "polygon",
    "length",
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


def number(value: object, err: Err, *, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False, hi_open: bool = False) -> float:
    """A finite number within [lo, hi] (open at an end where asked), as a float."""
    if not is_number(value):
        raise err(f"must be a number, not {kind(value)}")
    x = float(value)  # type: ignore[arg-type]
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
        raise err(f"must be at least {lo} (got {n})")
    if hi is not None and n > hi:
        raise err(f"must be at most {hi} (got {n})")
    return n


def string(value: object, err: Err) -> str:
    if not isinstance(value, str):
        raise err(f"must be a string, not {kind(value)}")
    return value


def boolean(value: object, err: Err) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise err(f"must be true or false, not {kind(value)}")
    return bool(value)


def finite(array: object, err: Err) -> Float[NDArray, "..."]:
    """The array as float64, every coordinate finite (the message names the first that is not)."""
    a = np.asarray(array, dtype=np.float64)
    ok = np.isfinite(a)
    if not ok.all():
        where = tuple(np.argwhere(~ok)[0])
        raise err(f"coordinate {where[-1] if where else 0} is not finite ({a[where]})")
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
