"""Lights and points where the scene cannot hold them.

The room is a closed convex enclosure and the solids are opaque; the direct
stage lets light through neither the room's walls (they never occlude: a
source is assumed inside) nor, from inside, a solid.  So:

* a light with any part outside a closed room, or inside a solid, is refused
  (`check_lights`, called when a `Scene` is built): it would light the room
  through its walls (a desk read 14 lux from a lamp outside);
* a sensor or grid point that cannot be measured as given gets a warning
  naming it and what its value means (`point_warnings`): inside a solid
  (no light reaches it), on a solid's face with its normal lying along the
  face (it would read both sides: twice a path tracer's value), outside the
  room (lit through the walls);
* coordinates far from the origin against the scene's size lose digits to
  rounding (`far_from_origin`): float64 carries about 16 digits, so at 1e9 m
  a 5 m room keeps about 7 of them, less than the tolerances need.

Tolerances are the scene's (`TOL.on_face` of the length scale): a light on
the ceiling's plane, a luminaire flush with a cabinet's top, is inside.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ._lazy import linprog
from ._tolerance import TOL
from ._types import Float, NDArray
from .errors import SceneError
from .geometry import ConvexPolyhedron, inside_polygon

__all__ = ["check_lights", "point_warnings", "far_from_origin", "FAR_DIGITS"]

#: warn when fewer than this many digits of the scene's size survive in its
#: coordinates (16 less log10 of the farthest coordinate over the size).
#: Measured on a 3 m room moved along x: results agree with the room at the
#: origin to 1e-13 at 1e6 m and 1e-11 at 1e8 m (ratio 3e7), but only to 7e-4
#: (one point) at 1e9 m, and issue 18 found a point on a face line 22 % off
#: there: the warning starts at a ratio of 1e7
FAR_DIGITS = 9


def _depth_inside(points: Float[NDArray, "m 3"], planes: Float[NDArray, "F 4"]) -> float:
    """How deep the convex hull of `points` reaches into the solid of `planes` (<= 0: it stays outside).

    The largest t with a convex combination x of the points such that every
    plane has n . x + d <= -t: a small linear program.
    """
    m = len(points)
    a = planes[:, :3] @ points.T  # (F, m)
    # variables: lambda (m), t; maximise t
    c = np.zeros(m + 1)
    c[-1] = -1.0
    a_ub = np.concatenate([a, np.ones((len(planes), 1))], axis=1)
    b_ub = -planes[:, 3]
    a_eq = np.concatenate([np.ones((1, m)), np.zeros((1, 1))], axis=1)
    res = linprog(c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=[1.0], bounds=[(0, None)] * m + [(None, None)], method="highs")
    return float(-res.fun) if res.status == 0 else -np.inf


def check_lights(room: ConvexPolyhedron | None, solids: Sequence[tuple[str, ConvexPolyhedron]],
                 lights: Sequence[Float[NDArray, "_m 3"]], length_scale: float) -> None:
    """Refuse (`SceneError` naming ``light[k]``) a light outside the room or inside a solid.

    lights: each light's corners (`Light.corners`): the source is their convex hull.
    """
    tol = TOL.on_face * length_scale
    # the solids' boxes once, each light's against all of them at once: a floor of 112 lights and
    # 532 solids spent 1.3 s in a loop over the pairs, each time a scene was made
    boxes = np.array([poly.bounds for _, poly in solids]).reshape(-1, 2, 3)
    for k, corners in enumerate(lights):
        corners = np.asarray(corners, dtype=np.float64).reshape(-1, 3)
        if room is not None:
            out = corners @ room.planes[:, :3].T + room.planes[:, 3]
            worst = np.unravel_index(np.argmax(out), out.shape)
            if out[worst] > tol:
                raise SceneError(f"light[{k}]: lies outside the room ({out[worst]:.3g} m beyond its face {worst[1]} at "
                                 f"{np.round(corners[worst[0]], 6).tolist()}); its light would come through the wall")
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        # where the boxes do not overlap, no linear program
        overlap = ~(np.any(lo >= boxes[:, 1] - tol, axis=1) | np.any(hi <= boxes[:, 0] + tol, axis=1))
        for s in np.flatnonzero(overlap):
            name, poly = solids[s]
            depth = _depth_inside(corners, poly.planes)
            if depth > tol:
                raise SceneError(f"light[{k}]: lies inside solid '{name}' (up to {depth:.3g} m deep); the solid would hide it")


def _first(mask: NDArray) -> int:
    return int(np.flatnonzero(mask)[0])


def point_warnings(names: Sequence[str], labels: Sequence[str], points: Float[NDArray, "T 3"], normals: Float[NDArray, "T 3"],
                   room: ConvexPolyhedron | None, solids: Sequence[tuple[str, ConvexPolyhedron]], length_scale: float,
                   groups: Sequence[tuple[str, slice]] = ()) -> list[str]:
    """One warning per sensor, or per grid (`groups`: (label, rows)), that cannot be measured as given.

    labels[t] names target t in a message (``sensor[0] 'desk top'``); the
    rows of a group are reported once, with their count and the first.
    """
    tol = TOL.on_face * length_scale
    problems: list[tuple[NDArray, str]] = []
    if room is not None:
        outside = np.any(points @ room.planes[:, :3].T + room.planes[:, 3] > tol, axis=1)
        problems.append((outside, "outside the room: lit through the walls, its value means nothing"))
    for name, poly in solids:
        f = points @ poly.planes[:, :3].T + poly.planes[:, 3]
        problems.append((np.all(f < -tol, axis=1), f"inside solid '{name}': no light reaches it, it reads what the solid's inside would"))
        along = np.zeros(len(points), dtype=bool)
        for k in range(len(poly.faces)):
            nf = poly.planes[k, :3]
            cand = (np.abs(f[:, k]) <= tol) & (np.abs(normals @ nf) <= TOL.same_side)
            if cand.any():
                along |= cand & inside_polygon(points, poly.face_polygon(k), nf, tol)
        problems.append((along, f"on a face of solid '{name}' with its normal along the face: it would read both sides; "
                                "turn its normal off the face or move it off"))
    grouped = np.zeros(len(points), dtype=bool)
    out: list[str] = []
    for label, rows in groups:
        grouped[rows] = True
        for mask, what in problems:
            sub = mask[rows]
            if sub.any():
                first = rows.start + _first(sub)
                out.append(f"{label}: {int(sub.sum())} points {what} (the first: {names[first]} at {np.round(points[first], 6).tolist()})")
    for mask, what in problems:
        for t in np.flatnonzero(mask & ~grouped):
            out.append(f"{labels[t]} at {np.round(points[t], 6).tolist()}: {what}")
    return out


def far_from_origin(coordinates: Float[NDArray, "n 3"], length_scale: float) -> str | None:
    """A warning when coordinates are so far from the origin that rounding eats the tolerances, else None."""
    if not len(coordinates):
        return None
    reach = float(np.abs(coordinates).max())
    if reach <= length_scale * 10.0 ** (16 - FAR_DIGITS):
        return None
    digits = max(0.0, 16.0 - np.log10(reach / length_scale))
    return (f"coordinates reach {reach:.3g} m from the origin in a scene {length_scale:.3g} m across: positions keep about "
            f"{digits:.0f} significant digits of the scene's size (rounding {2.2e-16 * reach:.2g} m); points on faces, edges and "
            "shadow boundaries may be misplaced by that much and read wrongly (up to tens of %); move the scene near the origin")
