"""Daylight: the sky, the ground and the sun seen through glazing, as lights of the one protocol.

A window is a glazing patch (``[[patch]] transmittance = ...``) on a face of
the room.  From a point p inside, the window's polygon is the set of
directions through which p sees outside; cut by the horizontal plane through
p it splits exactly into the sky above and the ground below (an infinite
ground plane fills the lower hemisphere).  So every daylight source here is
the window polygon, cut per point by planes through p, with a luminance that
is a polynomial in direction on each cut:

* `SkyLight`: the sky's pieces (`nishita_jax.sky.SkyModel.pieces`: great-
  circle cones, one polynomial each) and the ground (uniform luminance
  rho_g (E_h,sky + E_h,sun) / pi), times the glazing's transmittance;
* `SunLight`: the sun's disk (0.533 degrees) as a regular 32-gon cone about
  the sun's direction, of the uniform luminance that gives the stated normal
  illuminance through the 32-gon exactly.

The unshadowed values are the contour integrals of the cut polygons
(`sky.polynomial_edge_terms`, Lambert's form for uniform luminance); shadows
are the exact penumbra of `nishita_jax.penumbra` with the same cuts and form:
solids inside the room through their shadow volumes (`shadows.triage`, on the
whole window: what hides the whole window hides each cut of it), and
obstructions outside (`obstructions`: convex solids beyond the window's
plane, black) on the exact path for every cut whose part of the window a
plane of the obstruction's cone does not leave outside (`_cones_meet`).
`PatchLight` is one region of sky of unit luminance, the basis light of
daylight coefficients (`nishita_jax.coefficients`).

The ``[sky]`` table that makes these lights, and the daylight factors, are
`nishita_jax.skysettings`'s.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, Mapping, Sequence

import numpy as np

from ._polyclip import clip_halfspaces, padded_edges
from ._tolerance import TOL
from ._types import Bool, Float, Int, NDArray
from .direct import lambert_edge_terms
from .errors import ArgumentError
from .geometry import ConvexPolyhedron, polygon_area, polygon_normal
from .lights import Light
from .penumbra import CutPolygons, EdgeTerms, visible_polygon_illuminance
from .rules import LightTable, Rule
from .shadows import Shadowed, triage
from .volumes import VolumeStore, cone_planes
from .sky import SkyModel, SkyPiece, polynomial_edge_terms

__all__ = [
    "Window",
    "SkyLight",
    "SunLight",
    "PatchLight",
    "SUN_DIAMETER",
    "SUN_SIDES",
]

#: the sun's mean angular diameter (radians): 0.533 degrees
SUN_DIAMETER = np.radians(0.533)
#: sides of the polygon that stands for the sun's disk (its solid angle is 0.64 % less than the disk's;
#: the luminance is set so that the polygon gives the normal illuminance exactly)
SUN_SIDES = 32


@dataclasses.dataclass(frozen=True, eq=False)
class Window:
    """A glazing polygon, counter-clockwise seen from inside the room (its normal points in)."""

    vertices: Float[NDArray, "m 3"]
    transmittance: float

    @property
    def normal(self) -> Float[NDArray, " 3"]:
        return polygon_normal(self.vertices)


@dataclasses.dataclass(frozen=True, eq=False)
class _Cut:
    """One luminance region of a window source: its cone (planes through the point,
    w . m >= 0 for each row m) and the contour form of its luminance."""

    planes: Float[NDArray, "k 3"]
    terms: EdgeTerms
    #: a cone that holds the region: its unit axis and half-angle (pi: no bound)
    axis: Float[NDArray, " 3"] = dataclasses.field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    radius: float = np.pi
    #: a bounded region's corner directions, counter-clockwise seen from the apex (None: unbounded),
    #: and the illuminance of the whole region on a unit normal n is n . whole (the form is linear
    #: in n and, the region being at infinity, the same at every point)
    corners: Float[NDArray, "k 3"] | None = None
    whole: Float[NDArray, " 3"] | None = None


def _bounded_cut(planes: NDArray, terms: EdgeTerms, axis: NDArray | None = None, radius: float | None = None,
                 whole: bool = True) -> _Cut:
    """The cut of a convex cone of three or more planes, with its bounding cone (unless given) and,
    where `whole`, its corners (`_cut_free` then takes it whole where the window does not cut it)."""
    corners = np.cross(np.roll(planes, 1, axis=0), planes)
    corners /= np.linalg.norm(corners, axis=1, keepdims=True)
    if axis is None:
        axis = corners.sum(axis=0) / np.linalg.norm(corners.sum(axis=0))
        radius = float(np.arccos(np.clip(corners @ axis, -1.0, 1.0)).max()) * (1.0 + 1e-9) + 1e-12
    # the window's clipped polygon runs counter-clockwise seen from the point: so must the region's
    if axis @ np.cross(corners[0], corners[1]) > 0.0:
        corners = corners[::-1].copy()
    if not whole:
        return _Cut(planes, terms, axis, radius)
    a = np.broadcast_to(corners, (3,) + corners.shape)
    vector = terms(np.zeros((3, 3)), np.eye(3), a, np.roll(a, -1, axis=1)).sum(axis=1)
    return _Cut(planes, terms, axis, radius, corners, vector)


def _clip_planes(points: NDArray, planes: NDArray) -> NDArray:
    # keep (x - p) . m >= 0, i.e. -m . x + m . p <= 0, for each row m, at each point
    return np.concatenate([np.broadcast_to(-planes, (len(points),) + planes.shape),
                           (points @ planes.T)[..., None]], axis=-1)


def _horizon(points: NDArray, normals: NDArray) -> NDArray:
    return np.concatenate([-normals, np.einsum("nc,nc->n", normals, points)[:, None]], axis=1)[:, None, :]


def _window_cones(points: NDArray, window: Window) -> tuple[NDArray, NDArray]:
    """Per point, the axis (N, 3) and half-angle (N,) of a cone holding the window's directions."""
    v = window.vertices
    d = v[None] - points[:, None]
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    axis = d.sum(axis=1)
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return axis, np.arccos(np.clip(np.einsum("nvc,nc->nv", d, axis).min(axis=1), -1.0, 1.0))


def _bounded_sides(points: NDArray, normals: NDArray, window: Window, cut: _Cut) -> tuple[Bool[NDArray, " N"], Bool[NDArray, " N"], NDArray]:
    """A bounded cut against the window's cone from each point (in front of it): (apart, whole,
    the cone's unit inner planes (N, m, 3), w . g >= 0 inside).  Whole: inside the window's cone
    and above the horizon, so not cut at all (the sun's disk at almost every point it reaches,
    most sky patches); apart: outside a plane of the window's cone.  The cut's bounding cone
    decides most points at four products each, its corners the rest."""
    d = window.vertices[None] - points[:, None]
    inner = np.cross(np.roll(d, -1, axis=1), d)
    inner /= np.linalg.norm(inner, axis=2, keepdims=True)
    nn = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    margin = np.sin(min(cut.radius, 0.5 * np.pi))
    to_axis = inner @ cut.axis
    apart = np.any(to_axis < -margin, axis=1)
    whole = np.all(to_axis > margin, axis=1) & (nn @ cut.axis > margin)
    open_ = np.flatnonzero(~apart & ~whole)
    side = np.einsum("nvc,kc->nvk", inner[open_], cut.corners)
    apart[open_] = np.any(np.all(side < 0.0, axis=2), axis=1)
    whole[open_] = np.all(side >= 0.0, axis=(1, 2)) & np.all(nn[open_] @ cut.corners.T >= 0.0, axis=1)
    return apart, whole & ~apart, inner


def _cut_window(points: NDArray, normals: NDArray, window: Window, cut: _Cut, whole: NDArray | None = None,
                inner: NDArray | None = None) -> tuple[Float[NDArray, "N M 3"], Int[NDArray, " N"]]:
    """The window cut by the cut and each point's horizon, as padded polygons on the window's plane.

    Where `whole` (`_bounded_sides`; `inner` its planes), the cut's own corners; elsewhere the
    window clipped by the cut's planes, or, where the cut has more corners than the window
    has sides (the sun's 32), its corners clipped by the window's planes: the two cones meet
    in the same cone whichever clips the other.  Corners are carried along their directions
    from the point onto the window's plane."""
    v = window.vertices
    n = len(points)
    whole = np.zeros(n, dtype=bool) if whole is None else whole
    rest = np.flatnonzero(~whole)
    p, nn = points[rest], normals[rest]
    by_window = cut.corners is not None and len(cut.corners) > len(v)
    if by_window:
        if inner is None:
            inner = _bounded_sides(points, normals, window, cut)[2]
        g = inner[rest]
        planes = np.concatenate([_horizon(p, nn), np.concatenate([-g, np.einsum("nvc,nc->nv", g, p)[..., None]], axis=-1)], axis=1)
        k = len(cut.corners)
        part, part_count = clip_halfspaces(p[:, None] + cut.corners[None], np.full(len(rest), k), planes)
    else:
        planes = np.concatenate([_horizon(p, nn), _clip_planes(p, cut.planes)], axis=1)
        part, part_count = clip_halfspaces(np.broadcast_to(v, (len(rest),) + v.shape), np.full(len(rest), len(v)), planes)
    k = 0 if cut.corners is None or not whole.any() else len(cut.corners)
    poly = np.zeros((n, max(part.shape[1], k), 3))
    count = np.zeros(n, dtype=np.int64)
    poly[rest, : part.shape[1]] = part
    poly[rest, part.shape[1]:] = part[:, :1]
    count[rest] = part_count
    w = np.flatnonzero(whole)
    if k:
        poly[w, :k] = points[w, None] + cut.corners[None]
        poly[w, k:] = poly[w, :1]
    count[w] = k
    # onto the window's plane (its normal points in: a direction out through it has d . normal < 0)
    carry = np.flatnonzero((whole | by_window) & (count > 0))
    if len(carry):
        d = poly[carry] - points[carry, None]
        depth = (v[0] - points[carry]) @ window.normal
        poly[carry] = points[carry, None] + d * (depth[:, None] / np.minimum(d @ window.normal, -1e-300))[..., None]
    return poly, count


def _cut_free(points: NDArray, normals: NDArray, window: Window, cut: _Cut, cones: tuple[NDArray, NDArray]) -> Float[NDArray, " N"]:
    """The unshadowed illuminance of one cut of a window (before the transmittance)."""
    v = window.vertices
    out = np.zeros(len(points))
    front = (points - v.mean(axis=0)) @ window.normal > 0.0
    # cheap tests first: the window's cone and the cut's apart leave nothing; then, for an
    # unbounded cut, a plane of it with every corner of the window outside it (most of a
    # fitted sky's small pieces, at most points), for a bounded one `_bounded_sides`
    axis, radius = cones
    front &= (radius + cut.radius >= np.pi) | (axis @ cut.axis >= np.cos(np.minimum(radius + cut.radius, np.pi)))
    rows = np.flatnonzero(front)
    inner = None
    if cut.corners is None:
        side = np.einsum("nvc,kc->nkv", v[None] - points[rows, None], cut.planes)
        rows = rows[np.all(side.max(axis=2) > 0.0, axis=1)]
    elif len(rows):
        # taken whole: n . whole, the same vector at every point
        apart, whole, inner = _bounded_sides(points[rows], normals[rows], window, cut)
        n = normals[rows[whole]]
        out[rows[whole]] = np.maximum((n @ cut.whole) / np.linalg.norm(n, axis=1), 0.0)
        keep = ~apart & ~whole
        rows, inner = rows[keep], inner[keep]
    if not len(rows):
        return out
    p, nn = points[rows], normals[rows]
    poly, count = _cut_window(p, nn, window, cut, inner=inner)
    a, b, valid = padded_edges(poly, count)
    out[rows] = np.maximum(np.where(valid, cut.terms(p, nn, a, b), 0.0).sum(axis=1), 0.0)
    return out


def _cuts_free(points: NDArray, normals: NDArray, window: Window, cuts: Sequence[_Cut]) -> Float[NDArray, "C N"]:
    """Each cut's unshadowed illuminance, times the window's transmittance."""
    cones = _window_cones(points, window)
    return window.transmittance * np.stack([_cut_free(points, normals, window, c, cones) for c in cuts] or [np.zeros(len(points))])


def _window_free(points: NDArray, normals: NDArray, window: Window, cuts: Sequence[_Cut]) -> Float[NDArray, " N"]:
    return _cuts_free(points, normals, window, cuts).sum(axis=0)


def _plane_illuminance(window: Window, cuts: Sequence[_Cut]) -> float:
    """The illuminance of the window's plane from outside, unobstructed: the same at every
    point of the plane (the sky is at infinity, the ground fills what is below the
    horizon), taken at 1 m inside through the plane as a square of half-size 1e6 m
    (the directions it misses hold 1e-12 of the hemisphere)."""
    n = window.normal
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    c = window.vertices.mean(axis=0)
    big = c + 1e6 * np.array([e1 + e2, -e1 + e2, -e1 - e2, e1 - e2]) @ np.eye(3)
    if polygon_normal(big) @ n < 0.0:
        big = big[::-1]
    return float(_window_free((c + n)[None], -n[None], Window(big, 1.0), cuts)[0])


def _outside_parts(window: Window, obstructions: Sequence[ConvexPolyhedron]) -> list[ConvexPolyhedron | None]:
    # only what lies beyond the window's plane can hide the outside from a point inside
    # the (convex) room; the rest stands behind a wall
    n = window.normal
    return [o.clipped(np.concatenate([n, [-n @ window.vertices.mean(axis=0)]])) for o in obstructions]


def _part_cones(points: NDArray, parts: Sequence[ConvexPolyhedron | None], eps: float) -> list[tuple[NDArray, NDArray, NDArray]]:
    """Per obstruction part, the half-spaces of its cone from each point (`volumes.cone_planes`)."""
    return [cone_planes(points, part, eps) for part in parts if part is not None]


def _cones_meet(cones: Sequence[tuple[NDArray, NDArray, NDArray]], rows: NDArray, poly: NDArray, count: NDArray) -> Bool[NDArray, " k"]:
    """(k,) bool: some obstruction's cone from point rows[i] may meet what it sees of the cut
    through the window (`_cut_window`'s poly, count): False only where a plane of the
    obstruction's cone has every corner of that part outside it (both are convex cones from
    the point)."""
    used = np.arange(poly.shape[1])[None, :] < count[:, None]
    meet = np.zeros(len(rows), dtype=bool)
    for normal, offset, valid in cones:
        side = np.einsum("kmc,ksc->ksm", poly, normal[rows]) + offset[rows][..., None]
        outside = np.all((side > 0.0) | ~used[:, None, :], axis=2) & valid[rows]
        meet |= ~outside.any(axis=1)
    return meet & (count > 0)


def _window_shadowed(points: NDArray, normals: NDArray, window: Window, cuts: Sequence[_Cut],
                     occluders: Sequence[ConvexPolyhedron], owner: NDArray, obstructions: Sequence[ConvexPolyhedron],
                     length_scale: float, store: VolumeStore | None = None) -> Shadowed:
    """One window's shadow test: the inside solids' shadow volumes on the whole window, then
    the exact penumbra of each cut with the near solids and every outside obstruction."""
    per_cut = _cuts_free(points, normals, window, cuts)
    free = per_cut.sum(axis=0)
    sorted_ = triage(free, points, window.vertices, occluders, owner, length_scale, planar=True, store=store)
    outside = _outside_parts(window, obstructions)
    rows, near = sorted_.rows, sorted_.near
    settled = sorted_.settled
    if any(o is not None for o in outside):
        # a point lit past the inside solids may still face an obstruction: exact
        extra = np.flatnonzero(settled.lit)
        rows = np.concatenate([rows, extra])
        near = np.concatenate([near, np.zeros((len(extra), near.shape[1]), dtype=bool)])
        order = np.argsort(rows, kind="stable")
        rows, near = rows[order], near[order]
        near = np.concatenate([near, np.ones((len(rows), len(outside)), dtype=bool)], axis=1)
        lit = settled.lit.copy()
        lit[extra] = False
        exact = settled.exact.copy()
        exact[extra] = True
        settled = Shadowed(settled.illuminance, lit, settled.umbra, exact)
    if not len(rows):
        return settled
    parts = tuple(sorted_.parts) if sorted_.parts else tuple(None for _ in occluders)
    parts = parts + tuple(outside)
    if near.shape[1] < len(parts):
        near = np.concatenate([near, np.zeros((len(rows), len(parts) - near.shape[1]), dtype=bool)], axis=1)
    inside = near[:, : len(occluders)].any(axis=1)
    cones = _part_cones(points[rows], outside, TOL.apex_on_face * length_scale)
    e = np.zeros(len(rows))
    for cut, cut_free in zip(cuts, per_cut):
        # only where this cut reaches (a fitted sky's pieces reach few points each), and on
        # the exact path only where a solid inside is near or an obstruction's cone meets the cut's
        k = np.flatnonzero(cut_free[rows] > 0.0)
        if not len(k):
            continue
        p, nn = points[rows[k]], normals[rows[k]]
        whole = inner_planes = None
        if cut.corners is not None:
            _, whole, inner_planes = _bounded_sides(p, nn, window, cut)
        poly, count = _cut_window(p, nn, window, cut, whole, inner_planes)
        need = inside[k] | _cones_meet(cones, k, poly, count)
        e[k[~need]] += cut_free[rows[k[~need]]]
        if need.any():
            e[k[need]] += window.transmittance * visible_polygon_illuminance(
                p[need], nn[need], window.vertices, 1.0, parts, near[k[need]], length_scale=length_scale,
                clip=CutPolygons(poly[need], count[need]), edge_terms=cut.terms)
    out = settled.illuminance.copy()
    out[rows] = e
    return dataclasses.replace(settled, illuminance=out)


def _window_corners(windows: Sequence[Window]) -> Float[NDArray, "m 3"]:
    return np.concatenate([w.vertices for w in windows])


def _check_windows(windows: Sequence[Window], who: str) -> tuple[Window, ...]:
    windows = tuple(windows)
    if not windows:
        raise ArgumentError(f"{who}.windows: daylight needs at least one glazing patch (a [[patch]] with transmittance)")
    for k, w in enumerate(windows):
        if not isinstance(w, Window):
            raise ArgumentError(f"{who}.windows[{k}]: a Window, not {type(w).__name__}")
        if not 0.0 <= w.transmittance <= 1.0:
            raise ArgumentError(f"{who}.windows[{k}].transmittance: in [0, 1], not {w.transmittance!r}")
    return windows


class _WindowLight(Light):
    """A source seen only through windows (the sky, the sun): the protocol's answers from its cuts."""

    RULES: ClassVar[Mapping[str, Rule]] = {}

    windows: tuple[Window, ...]
    obstructions: tuple[ConvexPolyhedron, ...]

    def cuts_for(self, window: Window) -> tuple[_Cut, ...]:
        """Its luminance regions as seen through `window`."""
        raise NotImplementedError

    def bounds(self) -> Float[NDArray, "2 3"]:
        c = _window_corners(self.windows)
        return np.stack([c.min(axis=0), c.max(axis=0)])

    def corners(self) -> Float[NDArray, "m 3"]:
        return _window_corners(self.windows)

    def flux(self) -> float:
        """Into the room through the windows, unobstructed: each window's area times
        the illuminance of its plane from outside, times its transmittance."""
        return float(sum(w.transmittance * polygon_area(w.vertices) * _plane_illuminance(w, self.cuts_for(w))
                         for w in self.windows))

    def illuminance(self, points: Float[NDArray, "N 3"], normals: Float[NDArray, "N 3"]) -> Float[NDArray, " N"]:
        """Without the solids inside the room, but with the obstructions outside: they are
        part of what the windows show (so ``[solve] shadows = false`` keeps them)."""
        if not self.obstructions:
            return sum((_window_free(points, normals, w, self.cuts_for(w)) for w in self.windows), np.zeros(len(points)))
        return self.shadowed(points, normals, None, occluders=(), owner=np.full(len(points), -1),
                             length_scale=self._own_scale()).illuminance

    def _own_scale(self) -> float:
        c = np.concatenate([_window_corners(self.windows)] + [o.vertices for o in self.obstructions])
        return float(np.linalg.norm(np.ptp(c, axis=0)))

    def shadowed(self, points, normals, free, *, occluders, owner, length_scale, store=None) -> Shadowed:
        parts = [_window_shadowed(points, normals, w, self.cuts_for(w), occluders, owner, self.obstructions, length_scale, store)
                 for w in self.windows]
        return _merge(parts, len(points))

    @classmethod
    def read(cls, table: LightTable) -> Light:
        raise ArgumentError(f"{table.where}: daylight is read from the [sky] table, not from a [[light]]")

    def to_dict(self) -> dict[str, object]:
        raise ArgumentError(f"{type(self).__name__}.to_dict: daylight is written as the scene's [sky] table (scenefile.scene_to_dict)")


def _uniform(luminance: float) -> EdgeTerms:
    def terms(p, n, a, b):
        return luminance * lambert_edge_terms(p, n, a, b)

    return terms


def _cut_of(piece: SkyPiece, reference: NDArray) -> _Cut:
    uniform = not np.any(piece.c) and not np.any(piece.q)
    terms = _uniform(piece.c0) if uniform else polynomial_edge_terms(reference, piece.c0, piece.c, piece.q)
    # a polynomial piece taken whole reads up to 4e-8 of the window's light away from its clipped
    # value (the form's cancellations differ between the two contours): it keeps the one path
    return _bounded_cut(piece.planes, terms, whole=uniform) if len(piece.planes) == 3 else _Cut(piece.planes, terms)


@dataclasses.dataclass(frozen=True, eq=False)
class SkyLight(_WindowLight):
    """The sky above the horizon and the ground below it, seen through `windows`.

    ground_luminance: cd/m^2 (rho_g E_h,out / pi, with the sun's horizontal
    illuminance in E_h,out when there is a sun); obstructions: convex solids
    outside the room that hide sky, ground and sun (black).
    """

    windows: tuple[Window, ...]
    sky: SkyModel
    ground_luminance: float = 0.0
    obstructions: tuple[ConvexPolyhedron, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "windows", _check_windows(self.windows, "SkyLight"))
        object.__setattr__(self, "obstructions", tuple(self.obstructions))
        if not isinstance(self.sky, SkyModel):
            raise ArgumentError(f"SkyLight.sky: a SkyModel, not {type(self.sky).__name__}")
        if not (np.isfinite(self.ground_luminance) and self.ground_luminance >= 0.0):
            raise ArgumentError(f"SkyLight.ground_luminance: a number >= 0, not {self.ground_luminance!r}")

    def cuts_for(self, window: Window) -> tuple[_Cut, ...]:
        # made once per window (a fitted sky has hundreds of pieces, and the stages ask often)
        cache = self.__dict__.setdefault("_cuts", {})
        key = window.vertices.tobytes()
        if key not in cache:
            # every direction through a window lies within 90 degrees of its outward normal:
            # the reference of the solid angle's triangles
            ref = -window.normal
            # a sky of no luminance (the ground apart, `skysettings`) has no pieces to cut
            cuts = [_cut_of(p, ref) for p in self.sky.pieces()] if self.sky.zenith_luminance > 0.0 else []
            if self.ground_luminance > 0.0:
                cuts.append(_Cut(np.array([[0.0, 0.0, -1.0]]), _uniform(self.ground_luminance)))
            cache[key] = tuple(cuts)
        return cache[key]


@dataclasses.dataclass(frozen=True, eq=False)
class SunLight(_WindowLight):
    """The sun toward unit `direction`, giving `illuminance` (lux) on a plane normal to it,
    seen through `windows`; its disk (`SUN_DIAMETER`) as a `SUN_SIDES`-gon cone.
    A sun at or below the horizon gives nothing."""

    windows: tuple[Window, ...]
    direction: Float[NDArray, " 3"]
    illuminance_normal: float
    obstructions: tuple[ConvexPolyhedron, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "windows", _check_windows(self.windows, "SunLight"))
        object.__setattr__(self, "obstructions", tuple(self.obstructions))
        d = np.asarray(self.direction, dtype=np.float64)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or not np.linalg.norm(d) > 0.0:
            raise ArgumentError(f"SunLight.direction: a non-zero finite 3-vector, not {self.direction!r}")
        object.__setattr__(self, "direction", d / np.linalg.norm(d))
        if not (np.isfinite(self.illuminance_normal) and self.illuminance_normal >= 0.0):
            raise ArgumentError(f"SunLight.illuminance_normal: a number >= 0, not {self.illuminance_normal!r}")

    def disk(self) -> Float[NDArray, "k 3"]:
        """The unit directions of the disk polygon's corners, counter-clockwise about the sun."""
        s = self.direction
        e1 = np.cross(s, [1.0, 0.0, 0.0] if abs(s[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(s, e1)
        phi = 2.0 * np.pi * np.arange(SUN_SIDES) / SUN_SIDES
        r = 0.5 * SUN_DIAMETER
        return np.cos(r) * s + np.sin(r) * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)

    def luminance(self) -> float:
        """cd/m^2 of the disk polygon: the normal illuminance over its cone's cosine-weighted solid angle."""
        d = self.disk()
        # the cone as a polygon on the plane one unit along the sun, seen from the origin
        q = d / (d @ self.direction)[:, None]
        terms = lambert_edge_terms(np.zeros((1, 3)), self.direction[None], q[None], np.roll(q, -1, axis=0)[None])
        return self.illuminance_normal / abs(float(terms.sum()))

    def cuts_for(self, window: Window) -> tuple[_Cut, ...]:
        if self.direction[2] <= 0.0 or self.illuminance_normal == 0.0:
            return ()
        d = self.disk()
        planes = np.cross(d, np.roll(d, -1, axis=0))
        planes /= np.linalg.norm(planes, axis=1, keepdims=True)
        return (_bounded_cut(planes, _uniform(self.luminance()), self.direction, 0.5 * SUN_DIAMETER * (1.0 + 1e-6)),)


def _merge(parts: Sequence[Shadowed], n: int) -> Shadowed:
    total = np.zeros(n)
    all_lit = np.ones(n, dtype=bool)
    all_dark = np.ones(n, dtype=bool)
    exact = np.zeros(n, dtype=bool)
    active = np.zeros(n, dtype=bool)
    for w in parts:
        reached = w.lit | w.umbra | w.exact
        total += w.illuminance
        all_lit &= w.lit | ~reached
        all_dark &= w.umbra | ~reached
        exact |= w.exact
        active |= reached
    all_lit &= active
    all_dark &= active & ~all_lit
    return Shadowed(total, all_lit, all_dark, active & ~all_lit & ~all_dark)


@dataclasses.dataclass(frozen=True, eq=False)
class PatchLight(_WindowLight):
    """A region of sky (or the ground) of unit luminance seen through `windows`: w . m >= 0 for
    each row m of `planes` (great circles: a spherical triangle of the sky, or [0, 0, -1] for the
    ground).  The basis lights of daylight coefficients (`nishita_jax.coefficients`)."""

    windows: tuple[Window, ...]
    planes: Float[NDArray, "k 3"]
    obstructions: tuple[ConvexPolyhedron, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "windows", _check_windows(self.windows, "PatchLight"))
        object.__setattr__(self, "obstructions", tuple(self.obstructions))
        planes = np.asarray(self.planes, dtype=np.float64).reshape(-1, 3)
        object.__setattr__(self, "planes", planes / np.linalg.norm(planes, axis=1, keepdims=True))

    def cuts_for(self, window: Window) -> tuple[_Cut, ...]:
        if len(self.planes) != 3:
            return (_Cut(self.planes, _uniform(1.0)),)
        return (_bounded_cut(self.planes, _uniform(1.0)),)
