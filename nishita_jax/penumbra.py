# long: the two routes to one integral (inclusion-exclusion and the line arrangement) share the
# frame, the half-planes and the blocked regions; apart, each would import the other's private types
"""The exact penumbra of a polygon source: the part of the source each point sees.

Paper, Appendix (2), Fig. 8.  At a point p in some penumbra volume
(`nishita_jax.shadows`), the visible part of the source is the source S_h,
already clipped to p's horizon, minus the union of the blocked regions C_k =
{q in the source plane : segment p -> q meets occluder k}.  C_k is the plane's
section of the cone from p over the (pre-clipped) occluder, so it is convex
and is held as half-planes: the planes through p and the silhouette edges of
the occluder seen from p (or, for p on the occluder's surface, the planes of
the faces through p), restricted to the source plane.  An occluder that
reaches to or behind p's depth gives an unbounded C_k, which half-planes hold
without trouble; parts of an occluder behind p's horizon project outside S_h
and need no clipping.  The illuminance is L times the contour integral (eq.
(14)) over the boundary of the visible region, a sum of
`direct.lambert_edge_terms` over directed pieces of lines: the pieces of S_h's
edges outside every C_k run counter-clockwise, the pieces of the C_k's edges
inside S_h and outside the other C_j clockwise.

A point with at most `INCLUSION_MAX` near occluders (nearly all: a desk, a
desk and its monitor) takes a shorter route to the same integral:
inclusion-exclusion, E(S_h minus the union of the C_k) = sum over subsets T
of (-1)^|T| E(S_h n (n_{k in T} C_k)), each intersection a convex polygon
(S_h clipped by the C_k's half-planes, `_inclusion_chunk`): a few polygon
clips and edge sums per point.  Beyond it, the line arrangement:

The stages, one function each, for a chunk of points at once:

1. `_horizon_source`: the source clipped to each point's horizon, as
   half-planes of the source plane (and its edges' ends);
2. `_blocked_region`: each occluder's blocked region C_k, as half-planes;
3. `_stack_lines`: all the sets' lines side by side;
4. `_merge_coincident`: lines that coincide within `TOL.line_snap` over the
   source are made identical, so that a shared boundary is counted once;
5. `_line_spans`: where each line lies inside each set, and the stretch of it
   that can carry boundary (its edge for the source, its set within the
   source otherwise);
6. `_cut_pieces`: each line cut where it enters or leaves any set;
7. `_visible_sides`: a piece belongs to the boundary if the visible region
   lies on exactly one side of it, decided at the piece's midpoint for an
   infinitesimal step to each side (a line through the midpoint decides by
   its direction, so coincident boundaries - a lamp's edge in line with a
   desk's edge, seen from a point on that line - are decided exactly); a
   piece already covered by a lower-numbered identical line is dropped;
8. `_contour_sum`: eq. (14) over the kept pieces, each run with the visible
   side on its left.

Tolerances, relative to the length scale: a point within `TOL.apex_on_face` of a
face's plane lies on it, lines within `TOL.line_snap` of each other over the
source are one line, a midpoint within `TOL.on_line` of a line lies on it;
nothing else is rounded, so the exact path agrees with quadrature to about
1e-14 wherever the geometry is not degenerate.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Callable, Sequence

import numpy as np

from ._polyclip import clip_by_values, clip_halfspace, clip_halfspaces, padded_edges
from ._tolerance import TOL
from ._types import Bool, Float, Int, NDArray
from .direct import lambert_edge_terms
from .geometry import ConvexPolyhedron, plane_basis, polygon_normal
from .shadows import Shadowed, dot_rows, triage
from .volumes import VolumeStore, cone_planes_each

__all__ = ["visible_polygon_illuminance", "polygon_source_shadowed", "CutPolygons"]

#: the contour integral's 1-form over directed edges: (p (n, 3), normals (n, 3), a (n, K, 3), b (n, K, 3)) -> (n, K)
EdgeTerms = Callable[[NDArray, NDArray, NDArray, NDArray], NDArray]

#: elements of the largest temporary of the exact path, per chunk (a memory
#: bound, not a tolerance).
_CHUNK_ELEMENTS = 2_000_000


@dataclasses.dataclass(frozen=True, eq=False)
class CutPolygons:
    """Each point's own part of the source, already cut to its horizon and its planes: padded
    polygons (n, M, 3) in the source's plane and their counts (n,) (`_polyclip`'s convention).
    Given as `visible_polygon_illuminance`'s ``clip`` by a caller that cuts more cheaply than
    the clipper (the sun's 32-gon, taken whole where the window holds it: `nishita_jax.daylight`)."""

    poly: Float[NDArray, "n M 3"]
    count: Int[NDArray, " n"]

    def __getitem__(self, rows: NDArray) -> "CutPolygons":
        return CutPolygons(self.poly[rows], self.count[rows])


def _point_source(p: NDArray, n_p: NDArray, vertices: NDArray, clip: "NDArray | CutPolygons | None"
                  ) -> tuple[Float[NDArray, "n M 3"], Int[NDArray, " n"]]:
    """The source as each point sees it: clipped to its horizon and to `clip`'s planes (n, P, 4), or `clip`'s own polygons."""
    if isinstance(clip, CutPolygons):
        return clip.poly, clip.count
    n, m = len(p), len(vertices)
    horizon = np.concatenate([-n_p, np.einsum("nc,nc->n", n_p, p)[:, None]], axis=1)
    poly, count = clip_halfspace(np.broadcast_to(vertices, (n, m, 3)), np.full(n, m), horizon)
    if clip is not None:
        poly, count = clip_halfspaces(poly, count, clip)
    return poly, count


@dataclasses.dataclass(frozen=True)
class _Frame:
    """The source plane: origin (the source's centroid), in-plane axes, normal."""

    origin: Float[NDArray, " 3"]
    axes: Float[NDArray, "2 3"]  # e1, e2 with (e1, e2, normal) right-handed
    normal: Float[NDArray, " 3"]


def _source_frame(vertices: NDArray) -> _Frame:
    ns = polygon_normal(vertices)
    e1, e2 = plane_basis(ns)
    return _Frame(vertices.mean(axis=0), np.stack([e1, e2]), ns)


@dataclasses.dataclass(frozen=True, eq=False)
class _HalfPlanes:
    """One convex set of the source plane per point, as half-planes.

    lines: (n, S, 3) unit lines (a, b, c), a u + b v + c <= 0 inside
    valid: (n, S) bool, the slots that are constraints
    ok:    (n,) bool, the set exists (an occluder is there and no plane
           parallel to the source plane empties its region; for the source,
           its clipped polygon has an area)
    """

    lines: Float[NDArray, "n S 3"]
    valid: Bool[NDArray, "n S"]
    ok: Bool[NDArray, " n"]


@dataclasses.dataclass(frozen=True, eq=False)
class _Source:
    """The source clipped to each point's horizon, in the plane's coordinates.

    a, b:   (n, m, 2) the ends of its edges (padded, see `valid` of `planes`)
    planes: its half-planes, one per edge
    radius: (n,) the largest distance of a corner from the frame's origin
    """

    a: Float[NDArray, "n m 2"]
    b: Float[NDArray, "n m 2"]
    planes: _HalfPlanes
    radius: Float[NDArray, " n"]


@dataclasses.dataclass(frozen=True, eq=False)
class _Lines:
    """The lines of every set, side by side: set 0 is the source, set j > 0 occluder slot j - 1.

    nu, c:    (n, L, 2), (n, L) unit normal and offset of each line
    valid:    (n, L) bool, the line is a constraint of an existing set
    set_ok:   (n, S) bool, the set exists
    starts:   (S,) int, the first line of each set
    own:      (L,) int, the set of each line
    n_src:    number of the source's lines (the first ones)
    coincide: (n, L, L) bool, line i is identical to the lower-numbered line j
    """

    nu: Float[NDArray, "n L 2"]
    c: Float[NDArray, "n L"]
    valid: Bool[NDArray, "n L"]
    set_ok: Bool[NDArray, "n S"]
    starts: Int[NDArray, " S"]
    own: Int[NDArray, " L"]
    n_src: int
    coincide: Bool[NDArray, "n L L"] | None = None

    @property
    def direction(self) -> Float[NDArray, "n L 2"]:
        """Each line's direction, the normal turned a quarter counter-clockwise."""
        return np.stack([-self.nu[..., 1], self.nu[..., 0]], axis=-1)

    @property
    def base(self) -> Float[NDArray, "n L 2"]:
        """Each line's point nearest the origin."""
        return -self.c[..., None] * self.nu


@dataclasses.dataclass(frozen=True, eq=False)
class _Spans:
    """Where each line lies inside each set, and the stretch of it that can carry boundary.

    lo_set, hi_set: (n, L, S) parameter interval of line i inside set s
    lo, hi:         (n, L) the line's own stretch (0 where none)
    ok:             (n, L) bool, the stretch exists and is longer than `TOL.on_surface`
    """

    lo_set: Float[NDArray, "n L S"]
    hi_set: Float[NDArray, "n L S"]
    lo: Float[NDArray, "n L"]
    hi: Float[NDArray, "n L"]
    ok: Bool[NDArray, "n L"]


@dataclasses.dataclass(frozen=True, eq=False)
class _Pieces:
    """The lines that carry pieces (I of them per point), each cut into P pieces.

    base, direction, nu: (n, I, 2) of each such line
    lo, hi:              (n, I, P) the pieces' parameter intervals
    ok:                  (n, I, P) bool, the piece is longer than `TOL.on_surface`
    coincide:            (n, I, L) bool, the line is identical to lower-numbered line j
    """

    base: Float[NDArray, "n I 2"]
    direction: Float[NDArray, "n I 2"]
    nu: Float[NDArray, "n I 2"]
    lo: Float[NDArray, "n I P"]
    hi: Float[NDArray, "n I P"]
    ok: Bool[NDArray, "n I P"]
    coincide: Bool[NDArray, "n I L"]


def _dot_lines(x: NDArray, y: NDArray) -> NDArray:
    """x (n, ..., 2) against every line's y (n, L, 2): (n, ..., L), without einsum's overhead."""
    n, big = y.shape[:2]
    shape = (n,) + (1,) * (x.ndim - 2) + (big,)
    return x[..., 0, None] * y[..., 0].reshape(shape) + x[..., 1, None] * y[..., 1].reshape(shape)


def _trace_lines(
    normals: NDArray, apex: NDArray, frame: _Frame, tol: float
) -> tuple[NDArray, NDArray, NDArray]:
    """The traces on the source plane of planes through `apex` (n, 3).

    normals (n, S, 3).  Returns unit 2-D lines (n, S, 3) as (a, b, c) with
    a u + b v + c <= 0 inside, a mask of the slots that are real constraints,
    and (n,) True where some plane parallel to the source plane excludes it
    altogether.
    """
    ab = dot_rows(normals, frame.axes)
    c = np.einsum("nsc,nc->ns", normals, frame.origin - apex)
    ln = np.linalg.norm(ab, axis=-1)
    parallel = ln <= TOL.parallel_source_plane
    lines = np.concatenate([ab, c[..., None]], axis=-1) / np.where(parallel, 1.0, ln)[..., None]
    return lines, ~parallel, parallel & (c > tol)


def _horizon_source(p: NDArray, n_p: NDArray, vertices: NDArray, frame: _Frame, scale: float,
                    clip: "NDArray | CutPolygons | None" = None) -> _Source:
    """Stage 1: the source clipped to each point's horizon (and to its own planes `clip`,
    (n, P, 4)), as half-planes of the source plane."""
    short = TOL.on_surface * scale
    poly, count = _point_source(p, n_p, vertices, clip)
    a3, b3, edge_ok = padded_edges(poly, count)
    a2 = dot_rows(a3 - frame.origin, frame.axes)
    b2 = dot_rows(b3 - frame.origin, frame.axes)
    t = b2 - a2
    ln = np.linalg.norm(t, axis=-1)
    edge_ok &= ln > short
    nu_s = np.stack([t[..., 1], -t[..., 0]], axis=-1) / np.where(edge_ok, ln, 1.0)[..., None]
    c_s = -np.einsum("nmk,nmk->nm", nu_s, a2)
    area = 0.5 * np.where(edge_ok, a2[..., 0] * b2[..., 1] - a2[..., 1] * b2[..., 0], 0.0).sum(axis=1)
    source_ok = (count >= 3) & (area > TOL.area * scale * scale)
    radius = np.linalg.norm(a2, axis=-1).max(axis=1)
    planes = _HalfPlanes(np.concatenate([nu_s, c_s[..., None]], axis=-1), edge_ok, source_ok)
    return _Source(a2, b2, planes, radius)


def _blocked_region(
    p: NDArray, parts: Sequence[ConvexPolyhedron | None], slot: NDArray, frame: _Frame, scale: float
) -> _HalfPlanes:
    """Stage 2: the region of the source plane that occluder slot[i] (-1: none) hides from point i.

    The slots of all points are filled per shape of occluder (`volumes.cone_planes_each`), then
    compacted so that every point's constraints come first.
    """
    eps = TOL.apex_on_face * scale
    tol = TOL.line_snap * scale
    normals, cone = cone_planes_each(p, parts, slot, eps)
    lines, real, excluded = _trace_lines(normals, p, frame, tol)
    ok = (slot >= 0) & ~(excluded & cone).any(axis=1)
    valid = cone & real
    valid &= ok[:, None]
    order = np.argsort(~valid, axis=1, kind="stable")
    keep = max(int(valid.sum(axis=1).max()), 1)
    return _HalfPlanes(
        np.take_along_axis(lines, order[:, :keep, None], axis=1), np.take_along_axis(valid, order[:, :keep], axis=1), ok
    )


def _stack_lines(sets: Sequence[_HalfPlanes]) -> _Lines:
    """Stage 3: the lines of every set side by side (set 0, the source, first)."""
    sizes = [s.valid.shape[1] for s in sets]
    starts = np.cumsum([0] + sizes[:-1])
    own = np.repeat(np.arange(len(sizes)), sizes)
    lines = np.concatenate([s.lines for s in sets], axis=1)
    set_ok = np.stack([s.ok for s in sets], axis=1)
    valid = np.concatenate([s.valid for s in sets], axis=1) & set_ok[:, own] & sets[0].ok[:, None]
    return _Lines(lines[..., :2].copy(), lines[..., 2].copy(), valid, set_ok, starts, own, sizes[0])


def _merge_coincident(lines: _Lines, radius: NDArray, scale: float) -> _Lines:
    """Stage 4: lines that coincide over the source (within `TOL.line_snap`) become one line.

    A line identical to a lower-numbered one takes its normal and offset (the
    sign flipped to keep its own side), and `coincide` records the pair.
    """
    tol = TOL.line_snap * scale
    nu, c, valid = lines.nu.copy(), lines.c.copy(), lines.valid
    n, big = c.shape
    rows = np.arange(n)
    coincide = np.zeros((n, big, big), dtype=bool)
    for i in range(1, big):
        d_i = np.stack([-nu[:, i, 1], nu[:, i, 0]], axis=-1)
        base_i = -c[:, i, None] * nu[:, i]
        same = valid[:, :i] & valid[:, i, None]
        for sign in (1.0, -1.0):
            e = base_i + sign * radius[:, None] * d_i
            same &= np.abs(nu[:, :i, 0] * e[:, None, 0] + nu[:, :i, 1] * e[:, None, 1] + c[:, :i]) <= tol
        has = same.any(axis=1)
        if not has.any():
            continue
        first = np.argmax(same, axis=1)
        flip = np.where(np.einsum("nk,nk->n", nu[rows, first], nu[:, i]) >= 0.0, 1.0, -1.0)
        nu[:, i] = np.where(has[:, None], flip[:, None] * nu[rows, first], nu[:, i])
        c[:, i] = np.where(has, flip * c[rows, first], c[:, i])
        coincide[:, i, :i] = same
    return dataclasses.replace(lines, nu=nu, c=c, coincide=coincide)


def _line_spans(lines: _Lines, source: _Source, scale: float) -> _Spans:
    """Stage 5: where each line lies inside (the closure of) each set, and its own stretch."""
    tol = TOL.line_snap * scale
    short = TOL.on_surface * scale
    nu, c, valid, starts, own, n_src = lines.nu, lines.c, lines.valid, lines.starts, lines.own, lines.n_src
    big = c.shape[1]
    d = lines.direction
    g0 = _dot_lines(lines.base, nu) + c[:, None, :]
    g1 = _dot_lines(d, nu)
    steep = np.abs(g1) > TOL.parallel_lines
    # exact crossings (a tolerance here would lengthen every piece); parallel
    # lines, made identical above, are inside within the tolerance
    cut = -g0 / np.where(steep, g1, 1.0)
    lo = np.where(steep & (g1 < 0.0), cut, -np.inf)
    hi = np.where(steep & (g1 > 0.0), cut, np.inf)
    shut = ~steep & (g0 > tol)
    lo = np.where(valid[:, None, :], np.where(shut, np.inf, lo), -np.inf)
    hi = np.where(valid[:, None, :], np.where(shut, -np.inf, hi), np.inf)
    lo_set = np.maximum.reduceat(lo, starts, axis=2)
    hi_set = np.minimum.reduceat(hi, starts, axis=2)

    # each line's own stretch: its edge for the source, its set within the source otherwise
    s_a = (source.a * d[:, :n_src]).sum(axis=-1)
    s_b = (source.b * d[:, :n_src]).sum(axis=-1)
    own_lo = lo_set[:, np.arange(big), own]
    own_hi = hi_set[:, np.arange(big), own]
    dom_lo = np.concatenate([np.minimum(s_a, s_b), np.maximum(own_lo, lo_set[..., 0])[:, n_src:]], axis=1)
    dom_hi = np.concatenate([np.maximum(s_a, s_b), np.minimum(own_hi, hi_set[..., 0])[:, n_src:]], axis=1)
    finite = np.isfinite(dom_lo) & np.isfinite(dom_hi)
    dom_lo = np.where(finite, dom_lo, 0.0)
    dom_hi = np.where(finite, dom_hi, 0.0)
    dom_ok = valid & finite & (dom_hi - dom_lo > short)
    return _Spans(lo_set, hi_set, np.where(dom_ok, dom_lo, 0.0), np.where(dom_ok, dom_hi, 0.0), dom_ok)


def _cut_pieces(lines: _Lines, spans: _Spans, scale: float) -> _Pieces:
    """Stage 6: each line with a stretch cut where it enters or leaves any set.

    Only lines with a stretch inside the source carry pieces; all stay
    constraints of their sets.
    """
    short = TOL.on_surface * scale
    pick = np.argsort(~spans.ok, axis=1, kind="stable")[:, : max(int(spans.ok.sum(axis=1).max()), 1)]

    def take(x: NDArray) -> NDArray:
        return np.take_along_axis(x, pick.reshape(pick.shape + (1,) * (x.ndim - 2)), axis=1)

    lo_i, hi_i, ok_i = take(spans.lo), take(spans.hi), take(spans.ok)
    lo_set_i, hi_set_i = take(spans.lo_set), take(spans.hi_set)
    empty = ~lines.set_ok[:, None, :] | (lo_set_i > hi_set_i)
    cuts_lo = np.where(empty, lo_i[..., None], np.clip(lo_set_i, lo_i[..., None], hi_i[..., None]))
    cuts_hi = np.where(empty, lo_i[..., None], np.clip(hi_set_i, lo_i[..., None], hi_i[..., None]))
    cuts = np.sort(np.concatenate([lo_i[..., None], hi_i[..., None], cuts_lo, cuts_hi], axis=2), axis=2)
    p_lo = cuts[..., :-1]
    p_hi = cuts[..., 1:]
    piece_ok = ok_i[..., None] & (p_hi - p_lo > short)
    return _Pieces(take(lines.base), take(lines.direction), take(lines.nu), p_lo, p_hi, piece_ok, take(lines.coincide))


def _visible_sides(lines: _Lines, spans: _Spans, pieces: _Pieces, scale: float) -> tuple[NDArray, NDArray]:
    """Stage 7: (visible on the inner side, kept) (n, I, P) of each piece.

    A piece is kept where the visible region lies on exactly one side of it
    and no lower-numbered identical line already covers it.
    """
    tol = TOL.line_snap * scale
    on_line = TOL.on_line * scale
    nu, valid, starts, set_ok = lines.nu, lines.valid, lines.starts, lines.set_ok
    mid = pieces.base[:, :, None, :] + (0.5 * (pieces.lo + pieces.hi))[..., None] * pieces.direction[:, :, None, :]
    h = _dot_lines(mid, nu) + lines.c[:, None, None, :]
    through = np.abs(h) <= on_line
    facing = _dot_lines(pieces.nu, nu)[:, :, None, :]
    outside = h > 0.0
    vis = []
    for side in (1.0, -1.0):
        out = np.where(through, side * facing > 0.0, outside) & valid[:, None, None, :]
        inside = ~np.logical_or.reduceat(out, starts, axis=3) & set_ok[:, None, None, :]
        vis.append(inside[..., 0] & ~inside[..., 1:].any(axis=-1))
    vis_out, vis_in = vis

    along = _dot_lines(mid, lines.direction)
    covered = (along >= spans.lo[:, None, None, :] - tol) & (along <= spans.hi[:, None, None, :] + tol)
    dup = (pieces.coincide[:, :, None, :] & covered & spans.ok[:, None, None, :]).any(axis=-1)
    return vis_in, pieces.ok & (vis_out != vis_in) & ~dup


def _contour_sum(
    p: NDArray, n_p: NDArray, frame: _Frame, pieces: _Pieces, vis_in: NDArray, keep: NDArray, edge_terms: EdgeTerms
) -> Float[NDArray, " n"]:
    """Stage 8: eq. (14) over the kept pieces, each run with the visible side inside.

    Visible on the inner side: run along the line's direction (counter-clockwise
    about the visible region); otherwise backwards.
    """
    n = len(p)
    s0 = np.where(vis_in, pieces.lo, pieces.hi)
    s1 = np.where(vis_in, pieces.hi, pieces.lo)
    ua = pieces.base[:, :, None, :] + s0[..., None] * pieces.direction[:, :, None, :]
    ub = pieces.base[:, :, None, :] + s1[..., None] * pieces.direction[:, :, None, :]
    qa = frame.origin + dot_rows(ua, frame.axes.T)
    qb = frame.origin + dot_rows(ub, frame.axes.T)
    terms = edge_terms(p, n_p, qa.reshape(n, -1, 3), qb.reshape(n, -1, 3))
    return np.where(keep.reshape(n, -1), terms, 0.0).sum(axis=1)


def _source_polygon(p: NDArray, n_p: NDArray, vertices: NDArray, frame: _Frame, scale: float, clip: "NDArray | CutPolygons | None"
                    ) -> tuple[Float[NDArray, "n m 2"], Int[NDArray, " n"]]:
    """The source clipped to each point's horizon (and `clip`), as padded 2-D polygons of the
    source plane's frame; empty (count 0) where `_horizon_source` finds no area."""
    poly, count = _point_source(p, n_p, vertices, clip)
    poly2 = dot_rows(poly - frame.origin, frame.axes)
    a, b, edge = padded_edges(poly, count)
    a2, b2 = dot_rows(a - frame.origin, frame.axes), dot_rows(b - frame.origin, frame.axes)
    area = 0.5 * np.where(edge, a2[..., 0] * b2[..., 1] - a2[..., 1] * b2[..., 0], 0.0).sum(axis=1)
    return poly2, np.where((count >= 3) & (area > TOL.area * scale * scale), count, 0)


def _planar_contour(p: NDArray, n_p: NDArray, frame: _Frame, poly2: NDArray, count: NDArray, edge_terms: EdgeTerms
                    ) -> Float[NDArray, " n"]:
    """eq. (14) over each padded 2-D polygon of the source plane (counter-clockwise about the normal)."""
    poly = frame.origin + dot_rows(poly2, frame.axes.T)
    a, b, valid = padded_edges(poly, count)
    return np.where(valid, edge_terms(p, n_p, a, b), 0.0).sum(axis=1)


#: up to this many near occluders a point's visible part is found by inclusion-exclusion over
#: convex clips (at most 2^K - 1 of them, only those whose every subset meets); beyond, by the
#: line arrangement of `_visible_chunk`.  Shadows on the source seldom overlap three at a
#: time, so the clips are fewer than 2^K: by day in the computer room (a window for a
#: source, 14 solids; 100 000 points of the camera's view) a point with 4 near occluders
#: costs 130 us against the arrangement's 205, with 5 about the same (330-370 against 310),
#: with 6 more (580 against 420)
INCLUSION_MAX = 4


def _inclusion_chunk(p: NDArray, n_p: NDArray, vertices: NDArray, frame: _Frame, parts: Sequence[ConvexPolyhedron | None],
                     sel: NDArray, scale: float, clip: "NDArray | CutPolygons | None", edge_terms: EdgeTerms) -> Float[NDArray, " n"]:
    """`_visible_chunk` for points with few occluders: S_h minus the union of the C_k by inclusion-exclusion,

    E(S_h minus the union) = sum over subsets T of (-1)^|T| E(S_h n (n_{k in T} C_k)),

    each intersection a convex polygon: S_h (in the source plane's frame) clipped by the
    half-planes of `_blocked_region`, the same sets as the arrangement's.  Where one C_k
    covers S_h the clip returns S_h's own vertices and the terms cancel exactly.  A few
    polygon clips and edge sums per point instead of the arrangement's lines x lines x sets.
    """
    poly2, count = _source_polygon(p, n_p, vertices, frame, scale, clip)
    regions = [_blocked_region(p, parts, sel[:, j], frame, scale) for j in range(sel.shape[1])]
    out = _planar_contour(p, n_p, frame, poly2, count, edge_terms)
    # each intersection is its subset's last-but-one intersection clipped once more, at the
    # points where that one is not empty (rows): where two occluders' shadows on the source do
    # not overlap, no superset of the pair is clipped or summed at all
    rows0 = np.flatnonzero(count > 0)
    meets: dict[tuple[int, ...], tuple[NDArray, NDArray, NDArray]] = {(): (poly2[rows0], count[rows0], rows0)}
    for size in range(1, len(regions) + 1):
        for subset in itertools.combinations(range(len(regions)), size):
            parent = meets.get(subset[:-1])
            if parent is None or not len(parent[2]):
                continue
            poly, cnt, rows = parent
            region = regions[subset[-1]]
            cut, kept = _clip_by_region(poly, cnt, _HalfPlanes(region.lines[rows], region.valid[rows], region.ok[rows]))
            live = np.flatnonzero(kept > 0)
            meets[subset] = cut[live], kept[live], rows[live]
            if len(live):
                out[rows[live]] += (-1.0) ** size * _planar_contour(p[rows[live]], n_p[rows[live]], frame, cut[live], kept[live], edge_terms)
    return out


def _clip_by_region(poly2: NDArray, count: NDArray, region: _HalfPlanes) -> tuple[NDArray, NDArray]:
    """Padded 2-D convex polygons (n, m, 2) cut to one blocked region each (its valid half-planes;
    empty where the region is not `ok`).  Only the polygons a line cuts go through
    `_polyclip.clip_by_values`; the others are kept or emptied whole (as `clip_halfplane` does,
    without padding every polygon at every line)."""
    poly2, count = poly2.copy(), np.where(region.ok, count, 0)
    for k in range(region.valid.shape[1]):
        live = np.flatnonzero(region.valid[:, k] & (count > 0))
        if not len(live):
            continue
        line = region.lines[live, k]
        sv = poly2[live, :, 0] * line[:, :1] + poly2[live, :, 1] * line[:, 1:2] + line[:, 2:3]
        used = np.arange(poly2.shape[1])[None, :] < count[live, None]
        inside, outside = (used & (sv <= 0.0)).any(axis=1), (used & (sv > 0.0)).any(axis=1)
        count[live[~inside]] = 0
        cut = np.flatnonzero(inside & outside)
        if not len(cut):
            continue
        piece, c_new = clip_by_values(poly2[live[cut]], count[live[cut]], sv[cut])
        if int(c_new.max()) > poly2.shape[1]:
            # one more slot for all, filled with each polygon's first vertex (the padding rule)
            poly2 = np.concatenate([poly2, poly2[:, :1]], axis=1)
        poly2[live[cut]] = piece[:, : poly2.shape[1]]
        count[live[cut]] = c_new
    return poly2, count


def _visible_chunk(
    p: NDArray,
    n_p: NDArray,
    vertices: NDArray,
    frame: _Frame,
    parts: Sequence[ConvexPolyhedron | None],
    sel: NDArray,
    scale: float,
    clip: "NDArray | CutPolygons | None",
    edge_terms: EdgeTerms,
) -> Float[NDArray, " n"]:
    """The exact path for n points, each with the occluders sel (n, Kp) (-1: none): the stages in turn
    (up to INCLUSION_MAX occluders, `_inclusion_chunk`)."""
    if sel.shape[1] <= INCLUSION_MAX:
        return _inclusion_chunk(p, n_p, vertices, frame, parts, sel, scale, clip, edge_terms)
    source = _horizon_source(p, n_p, vertices, frame, scale, clip)
    sets = [source.planes] + [_blocked_region(p, parts, sel[:, j], frame, scale) for j in range(sel.shape[1])]
    lines = _merge_coincident(_stack_lines(sets), source.radius, scale)
    spans = _line_spans(lines, source, scale)
    pieces = _cut_pieces(lines, spans, scale)
    vis_in, keep = _visible_sides(lines, spans, pieces, scale)
    return _contour_sum(p, n_p, frame, pieces, vis_in, keep, edge_terms)


def visible_polygon_illuminance(
    points: Float[NDArray, "N 3"],
    normals: Float[NDArray, "N 3"],
    vertices: Float[NDArray, "m 3"],
    luminance: float,
    occluders: Sequence[ConvexPolyhedron | None],
    near: Bool[NDArray, "N K"],
    *,
    length_scale: float,
    clip: "Float[NDArray, 'N P 4'] | CutPolygons | None" = None,
    edge_terms: EdgeTerms = lambert_edge_terms,
) -> Float[NDArray, " N"]:
    """Exact illuminance (lux) from the part of a polygon source each point sees.

    The source (m, 3) emits on its counter-clockwise side with `luminance`;
    only the occluders marked in `near` (N, K) are tried at each point, and
    they must already be clipped to the source's lit side (as in
    `ShadowVolumes.occluders`).  Paper Fig. 8: eq. (14) over the boundary of
    the source (clipped to the horizon) minus the occluders' blocked regions.
    Points are grouped by their number of near occluders and cut into chunks
    whose largest temporary stays near `_CHUNK_ELEMENTS`.

    clip (N, P, 4): planes of each point's own that cut the source too (keep
    plane . (x, 1) <= 0; a window cut by the horizontal plane through the point
    into sky and ground, `nishita_jax.daylight`), or each point's source already
    so cut (`CutPolygons`).  edge_terms: the contour
    integral's 1-form over directed edges, (p, n, a, b) -> (N, K) as
    `lambert_edge_terms` (the default: a uniform luminance); any form additive
    along an edge serves (a sky whose luminance is a polynomial in direction,
    `nishita_jax.sky.polynomial_edge_terms`).
    """
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    vertices = np.asarray(vertices, dtype=np.float64)
    frame = _source_frame(vertices)
    n = len(points)
    out = np.zeros(n)
    front = dot_rows(points - frame.origin, frame.normal[None])[:, 0] > 0.0
    near = near & np.array([o is not None for o in occluders], dtype=bool)[None, :]
    counts = near.sum(axis=1)
    todo = np.flatnonzero(front)
    todo = todo[np.argsort(counts[todo], kind="stable")]
    edges = max([len(o.edges) for o in occluders if o is not None] + [1])
    i = 0
    while i < len(todo):
        kp = int(counts[todo[i]])
        j = int(np.searchsorted(counts[todo], kp, side="right"))
        group = todo[i:j]
        lines = len(vertices) + 1 + kp * min(edges, 8)
        per_point = lines * lines * (2 * kp + 3)
        step = max(16, _CHUNK_ELEMENTS // per_point)
        for s in range(0, len(group), step):
            idx = group[s : s + step]
            order = np.argsort(~near[idx], axis=1, kind="stable")[:, :kp]
            sel = np.where(np.take_along_axis(near[idx], order, axis=1), order, -1)
            cut = None if clip is None else clip[idx]
            out[idx] = _visible_chunk(points[idx], normals[idx], vertices, frame, occluders, sel, length_scale, cut, edge_terms)
        i = j
    return np.maximum(float(luminance) * out, 0.0)


def polygon_source_shadowed(
    free: Float[NDArray, " N"],
    points: Float[NDArray, "N 3"],
    normals: Float[NDArray, "N 3"],
    vertices: Float[NDArray, "m 3"],
    luminance: float,
    occluders: Sequence[ConvexPolyhedron],
    owner: Int[NDArray, " N"],
    length_scale: float,
    store: VolumeStore | None = None,
) -> Shadowed:
    """The shadow test of a convex polygon source: its shadow volumes (from `store` if given),
    then the exact path.

    free: (N,) its unoccluded illuminance at the points.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    sorted_ = triage(free, points, vertices, occluders, owner, length_scale, planar=True, store=store)
    rows = sorted_.rows
    if not len(rows):
        return sorted_.settled
    exact = visible_polygon_illuminance(
        points[rows], normals[rows], vertices, luminance, sorted_.parts, sorted_.near, length_scale=length_scale
    )
    return sorted_.finish(exact)
