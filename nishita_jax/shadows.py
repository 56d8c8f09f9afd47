"""Shadows for direct light: umbrae, penumbrae and the visible part of each source.

The occluders are the scene's convex solids; sources and the room never
occlude.  A receiving point never takes a shadow from the solid it lies on
(`owner`): that solid lies behind the point's horizon, by convexity.

Point sources (paper ref. [8]).  A binary shadow: the segment from the point
to the source is blocked by some solid or not (`geometry.segments_blocked`,
with the solid shrunk by a ray offset so that a segment that starts on, or
grazes, a face is not blocked).

Shadow volumes (paper, Appendix (1), Fig. 6).  For an occluder V and a source
with vertices Q_1..Q_m, U_l is the shadow volume of V from Q_l: the points x
whose segment x -> Q_l meets V.  Written as half-spaces, U_l is the cone from
Q_l over V (planes through Q_l and the silhouette edges of V seen from Q_l)
cut by the faces of V that face Q_l; it is exact and unbounded.  The umbra
volume is the intersection of all U_l: a point in it has every segment to a
source vertex blocked by V, hence (V and the source convex) every segment to
the source, and its illuminance is exactly 0.  The penumbra volume is the
convex hull of all U_l: a point outside the penumbra volumes of all occluders
sees the whole source and gets exactly the unoccluded value (it is computed by
`nishita_jax.direct.illuminance`, so it is bitwise that value).  The hull is
taken of V and of the points Q_l + T (v - Q_l) (v the vertices of V) with T =
2 R / d, R the largest distance from the source to a receiving point and d a
lower bound of the distance between the source and V (separating axes): a
point x of the true, unbounded hull lies on a ray q + s (v - q) with s =
|x - q| / |v - q| <= R / d, so the truncated hull is exact at every
receiving point.  An occluder that (nearly) touches its source gets no
penumbra volume: every point near it goes to the exact path.  The volumes are
computed once per (occluder, source polygon) and all points are classified
against them by vectorised plane tests.  For an area source the occluder is
first clipped to the lit side of the source's plane: only that part can come
between the source and a lit point.

Exact penumbra (paper, Appendix (2), Fig. 8).  At a point p in some penumbra
volume, the visible part of the source is the source S_h, already clipped to
p's horizon, minus the union of the blocked regions C_k = {q in the source
plane : segment p -> q meets occluder k}.  C_k is the plane's section of the
cone from p over the (pre-clipped) occluder, so it is convex and is held as
half-planes: the planes through p and the silhouette edges of the occluder
seen from p (or, for p on the occluder's surface, the planes of the faces
through p), restricted to the source plane.  An occluder that reaches to or
behind p's depth gives an unbounded C_k, which half-planes hold without
trouble; parts of an occluder behind p's horizon project outside S_h and need
no clipping.  The illuminance is L times the contour integral (eq. (14)) over
the boundary of the visible region, a sum of `direct.lambert_edge_terms` over
directed pieces of lines: the pieces of S_h's edges outside every C_k run
counter-clockwise, the pieces of the C_k's edges inside S_h and outside the
other C_j clockwise.  All the lines are handled alike: each is cut where it
enters or leaves any of the convex sets; a piece belongs to the boundary if
the visible region lies on exactly one side of it, which is decided at the
piece's midpoint for an infinitesimal step to each side (a line through the
midpoint decides by its direction, so coincident boundaries - a lamp's edge in
line with a desk's edge, seen from a point on that line - are decided
exactly); the visible side gives the direction.  Lines that coincide within a
tolerance over the source are first made identical, and a piece already
covered by a lower-numbered identical line is dropped, so that a shared
boundary is counted once.

Linear sources (paper, ref. [8] and §3.2, Fig. 2).  For each occluder the
parameters of the tube hidden from p form one interval (the shadow of a convex
body from a point is convex): the triangle (p, start, end) is clipped by the
occluder's planes and the clipped vertices are projected centrally from p
onto the tube.  The union of the intervals is removed from [0, 1] and the
closed form `direct.segment_illuminance` is summed over the remaining pieces.
The shadow volumes of the tube's two ends classify the points first, as for
an area source.

Polyhedron sources: every face whose front faces the point is an area source
of its own (the silhouette seen from the point is the union of those faces).

Tolerances, all relative to the length scale (`_tolerance.TOL`): a point
within a ray offset of a volume's boundary is sent to the exact path (the
classification only ever saves work); in the exact path a point within 1e-8
of a face's plane lies on it, and lines within 1e-8 of each other over the
source are one line; nothing else is rounded, so the exact path agrees with
quadrature to about 1e-14 wherever the geometry is not degenerate.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Sequence

import numpy as np

from ._polyclip import clip_halfspace, clip_halfspaces, padded_edges
from ._tolerance import TOL
from ._types import Bool, Float, Int, NDArray
from .errors import ArgumentError
from .direct import illuminance, lambert_edge_terms, polygon_illuminance, segment_illuminance
from .geometry import ConvexPolyhedron, plane_basis, polygon_normal, segments_blocked
from .scene import AreaLight, IESPointLight, LinearLight, PointLight, PolyhedronLight

__all__ = [
    "ShadowVolumes",
    "DirectResult",
    "shadow_volumes",
    "classify_points",
    "point_shadowed",
    "linear_visible_intervals",
    "visible_polygon_illuminance",
    "direct_illuminance",
]

#: relative to the length scale: lines of the source plane closer than this
#: over the whole source are taken to be one line.
_SNAP = 10.0 * TOL.on_surface
#: relative to the length scale: a midpoint closer than this to a line lies on it.
_ON_LINE = 1e-4 * TOL.on_surface
#: relative to the length scale: a point this close to a face's plane lies on
#: it (its cone over the solid is the tangent cone there).  Between the
#: rounding of a silhouette plane through a point that close to an edge
#: (1e-16 / this) and the error of taking the face's plane (this).
_ON_FACE = 10.0 * TOL.on_surface
#: relative to the length scale: solids are shrunk by this before the linear
#: source's intervals are cut, so that a segment that only grazes a face or
#: starts on it is not blocked; the intervals move by about as much.
_GRAZE = 1e-3 * TOL.on_surface
#: sin of the angle under which two lines count as parallel.
_PARALLEL = 1e-14
#: a plane whose trace on the source plane has a normal shorter than this is parallel to it.
_PLANE_PARALLEL = 1e-12
#: an occluder nearer its source than this (times the length scale) gets no penumbra volume.
_TOUCH = 1e-6
#: largest truncation factor T of a penumbra volume; beyond it, no penumbra volume.
_MAX_STRETCH = 1e6
#: elements of the largest temporary of the exact path, per chunk.
_CHUNK_ELEMENTS = 2_000_000


@dataclasses.dataclass(frozen=True, eq=False)
class ShadowVolumes:
    """Umbra and penumbra volumes of each occluder for one source (Appendix, Fig. 6).

    occluders: per occluder, the part of it that can block this source (for a
               planar source, clipped to the source's lit side), or None if
               none can.
    umbra:     per occluder, (P, 4) planes; a point inside all of them lies in
               the umbra.  (0, 4) when every source vertex lies in the occluder.
    penumbra:  per occluder, (P, 4) planes of the penumbra volume; (0, 4) when
               the occluder (nearly) touches the source: no volume, every point
               is near.
    """

    occluders: tuple[ConvexPolyhedron | None, ...]
    umbra: tuple[Float[NDArray, "P 4"], ...]
    penumbra: tuple[Float[NDArray, "P 4"], ...]


@dataclasses.dataclass(frozen=True, eq=False)
class DirectResult:
    """Direct illuminance of every light at every point, and how it was settled.

    per_light: (L, N) lux, with shadows (or without, with ``shadows=False``)
    total:     (N,) lux, the sum over the lights
    lit:       (L,) int, points settled as seeing the whole source (unoccluded value)
    umbra:     (L,) int, points settled as seeing none of it (0)
    penumbra:  (L,) int, points that took the exact path (visible part of the source)
    skipped:   (L,) int, points the source cannot reach at all (behind them or
               behind the source): 0 with no shadow work
    seconds:   (L,) wall-clock seconds per light
    """

    per_light: Float[NDArray, "L N"]
    total: Float[NDArray, " N"]
    lit: Int[NDArray, " L"]
    umbra: Int[NDArray, " L"]
    penumbra: Int[NDArray, " L"]
    skipped: Int[NDArray, " L"]
    seconds: Float[NDArray, " L"]
    #: (N,) bool: the point took the exact (clipping) path for at least one light
    clipped: Bool[NDArray, " N"] | None = None

    @property
    def stats(self) -> dict:
        """Plain numbers for reports: per light and summed."""
        lights = [
            {"lit": int(a), "umbra": int(b), "penumbra": int(c), "skipped": int(d), "seconds": float(s)}
            for a, b, c, d, s in zip(self.lit, self.umbra, self.penumbra, self.skipped, self.seconds)
        ]
        settled = int(self.lit.sum() + self.umbra.sum() + self.skipped.sum())
        work = settled + int(self.penumbra.sum())
        return {
            "lights": lights,
            "lit": int(self.lit.sum()),
            "umbra": int(self.umbra.sum()),
            "penumbra": int(self.penumbra.sum()),
            "skipped": int(self.skipped.sum()),
            "settled_share": settled / work if work else 1.0,
            "points_never_clipped_share": 1.0 - float(self.clipped.mean()) if self.clipped is not None and len(self.clipped) else 1.0,
            "seconds": float(self.seconds.sum()),
        }


# ---------------------------------------------------------------------------
# cones and shadow volumes


def _apply(x: NDArray, rows: NDArray) -> NDArray:
    """x (..., k) against each row (f, k): (..., f).

    einsum, not matmul: with an inner dimension of 2 or 3 a threaded BLAS
    spends its time waking threads (30x slower on a loaded 2-core machine).
    """
    return np.einsum("...k,fk->...f", x, rows)


def _cone_planes(
    apex: Float[NDArray, "n 3"], poly: ConvexPolyhedron, eps: float
) -> tuple[Float[NDArray, "n S 3"], Float[NDArray, "n S"], Bool[NDArray, "n S"]]:
    """Half-spaces whose intersection is the cone from each apex over `poly`.

    Slots: one per edge (the plane through the apex and the edge, used where
    the edge is on the silhouette: one face in front of the apex, the other
    not), then one per face (the face's plane moved through the apex, used
    where the apex lies on the solid's surface, within `eps`, and no face is
    in front of it: the tangent cone).  An apex inside the solid has no
    constraint: the cone is all of space.  Normals are unit and point out of
    the cone; a point x is inside where normal . x + offset <= 0.
    """
    nf = poly.planes[:, :3]
    f = _apply(apex, nf) + poly.planes[:, 3]
    front = f > eps
    on = np.abs(f) <= eps
    sil = front[:, poly.edge_faces[:, 0]] != front[:, poly.edge_faces[:, 1]]
    va = poly.vertices[poly.edges[:, 0]]
    vb = poly.vertices[poly.edges[:, 1]]
    # a front face lies more than eps from the apex, so a silhouette edge does
    # too and the cross product keeps its digits
    w = np.cross(vb - va, apex[:, None, :] - va)
    ln = np.linalg.norm(w, axis=-1)
    ok = sil & (ln > 0.0)
    w = w / np.where(ok, ln, 1.0)[..., None]
    inward = np.einsum("nec,nc->ne", w, poly.vertices.mean(axis=0) - apex)
    w = np.where((inward > 0.0)[..., None], -w, w)
    tangent = on & ~front.any(axis=1)[:, None]
    normals = np.concatenate([w, np.broadcast_to(nf, (len(apex),) + nf.shape)], axis=1)
    offsets = -np.einsum("nsc,nc->ns", normals, apex)
    return normals, offsets, np.concatenate([ok, tangent], axis=1)


def _separation(points: NDArray, directions: NDArray, extra_axes: NDArray, poly: ConvexPolyhedron) -> float:
    """A lower bound of the distance between hull(points) and `poly` (separating axes)."""
    ve = poly.vertices[poly.edges[:, 1]] - poly.vertices[poly.edges[:, 0]]
    cross = np.cross(directions[:, None, :], ve[None, :, :]).reshape(-1, 3)
    ln = np.linalg.norm(cross, axis=1)
    scale = np.linalg.norm(directions, axis=1).max() * np.linalg.norm(ve, axis=1).max()
    cross = cross[ln > 1e-9 * scale] / ln[ln > 1e-9 * scale, None]
    axes = np.concatenate([poly.planes[:, :3], extra_axes.reshape(-1, 3), cross])
    pv = poly.vertices @ axes.T
    pq = points @ axes.T
    sep = np.maximum(pv.min(axis=0) - pq.max(axis=0), pq.min(axis=0) - pv.max(axis=0))
    return float(max(sep.max(), 0.0))


def _hull_planes(points: NDArray) -> NDArray | None:
    from scipy.spatial import ConvexHull, QhullError

    centre = points.mean(axis=0)
    size = float(np.abs(points - centre).max())
    try:
        hull = ConvexHull((points - centre) / size)
    except (QhullError, ValueError):
        return None
    eq = hull.equations
    return np.concatenate([eq[:, :3], (eq[:, 3] * size - eq[:, :3] @ centre)[:, None]], axis=1)


def shadow_volumes(
    vertices: Float[NDArray, "m 3"],
    occluders: Sequence[ConvexPolyhedron],
    *,
    reach: float,
    length_scale: float,
    planar: bool = True,
) -> ShadowVolumes:
    """Umbra and penumbra volumes of each occluder for the source with these vertices.

    vertices: (m, 3) the source's corners: a convex polygon emitting on its
              counter-clockwise side (``planar=True``), or the two ends of a
              linear source (``planar=False``).
    reach:    the largest distance from a source vertex to a point that will
              be classified; the penumbra volumes are exact within it.
    """
    q = np.asarray(vertices, dtype=np.float64)
    eps = _ON_FACE * length_scale
    if planar:
        ns = polygon_normal(q)
        cut = np.concatenate([-ns, [ns @ q.mean(axis=0)]])
        directions = np.roll(q, -1, axis=0) - q
        extra = np.concatenate([ns[None], np.cross(ns, directions)])
        extra = extra / np.linalg.norm(extra, axis=1, keepdims=True)
    else:
        directions = (q[1] - q[0])[None]
        extra = np.zeros((0, 3))
    kept: list[ConvexPolyhedron | None] = []
    umbrae: list[NDArray] = []
    penumbrae: list[NDArray] = []
    for solid in occluders:
        part = solid.clipped(cut) if planar else solid
        if part is None:
            kept.append(None)
            umbrae.append(np.zeros((0, 4)))
            penumbrae.append(np.zeros((0, 4)))
            continue
        kept.append(part)
        normals, offsets, valid = _cone_planes(q, part, eps)
        front = q @ part.planes[:, :3].T + part.planes[:, 3] > eps
        rows = [np.concatenate([normals[valid], offsets[valid][:, None]], axis=1)]
        rows += [part.planes[front[l]] for l in range(len(q))]
        umbrae.append(np.concatenate(rows))
        gap = _separation(q, directions, extra, part)
        far = max(reach, float(np.linalg.norm(part.vertices[:, None] - q[None], axis=-1).max()))
        stretch = 2.0 * far / gap if gap > _TOUCH * length_scale else np.inf
        planes = None
        if stretch <= _MAX_STRETCH:
            stretch = max(stretch, 2.0)
            tips = q[:, None, :] + stretch * (part.vertices[None, :, :] - q[:, None, :])
            planes = _hull_planes(np.concatenate([part.vertices, tips.reshape(-1, 3)]))
        penumbrae.append(np.zeros((0, 4)) if planes is None else planes)
    return ShadowVolumes(tuple(kept), tuple(umbrae), tuple(penumbrae))


def classify_points(
    points: Float[NDArray, "N 3"],
    volumes: ShadowVolumes,
    owner: Int[NDArray, " N"],
    margin: float,
) -> tuple[Bool[NDArray, " N"], Bool[NDArray, "N K"]]:
    """(umbra (N,), near (N, K)) of each point against each occluder's volumes.

    near[i, k]: point i lies in occluder k's penumbra volume, or within
    `margin` of it (occluder k may hide part of the source).  umbra[i]: point
    i lies inside some occluder's umbra volume by more than `margin`.  A point
    is never near its owner.
    """
    n = len(points)
    near = np.zeros((n, len(volumes.occluders)), dtype=bool)
    umbra = np.zeros(n, dtype=bool)
    for k, part in enumerate(volumes.occluders):
        if part is None:
            continue
        pen = volumes.penumbra[k]
        near[:, k] = np.all(_apply(points, pen[:, :3]) <= margin - pen[:, 3], axis=1) & (owner != k)
        idx = np.flatnonzero(near[:, k])
        um = volumes.umbra[k]
        inside = np.all(_apply(points[idx], um[:, :3]) < -margin - um[:, 3], axis=1)
        umbra[idx[inside]] = True
    return umbra, near


# ---------------------------------------------------------------------------
# point sources


def point_shadowed(
    points: Float[NDArray, "N 3"],
    position: Float[NDArray, " 3"],
    occluders: Sequence[ConvexPolyhedron],
    owner: Int[NDArray, " N"],
    margin: float,
) -> Bool[NDArray, " N"]:
    """(N,) bool: the segment from each point to the point source is blocked by a solid."""
    position = np.asarray(position, dtype=np.float64)
    blocked = np.zeros(len(points), dtype=bool)
    lo_s = np.minimum(points, position)
    hi_s = np.maximum(points, position)
    for k, solid in enumerate(occluders):
        lo, hi = solid.bounds
        rows = np.flatnonzero((owner != k) & ~blocked & np.all(lo_s < hi, axis=1) & np.all(hi_s > lo, axis=1))
        if len(rows):
            ends = np.broadcast_to(position, (len(rows), 3))
            blocked[rows] = segments_blocked(points[rows], ends, solid.planes, margin)
    return blocked


# ---------------------------------------------------------------------------
# linear sources


def linear_visible_intervals(
    points: Float[NDArray, "N 3"],
    start: Float[NDArray, " 3"],
    end: Float[NDArray, " 3"],
    occluders: Sequence[ConvexPolyhedron],
    near: Bool[NDArray, "N K"],
    margin: float,
) -> tuple[Float[NDArray, "N J"], Float[NDArray, "N J"]]:
    """Visible parameter intervals [t0, t1] of the tube start -> end from each point.

    J = K + 1 pieces per point; pieces with t1 <= t0 are empty.  Only the
    occluders marked in `near` (N, K) are tried; each is shrunk by `margin`
    so that a segment grazing it is not blocked.
    """
    start = np.asarray(start, dtype=np.float64)
    end = np.asarray(end, dtype=np.float64)
    n, k_all = near.shape
    lo = np.full((n, k_all), 2.0)
    hi = np.full((n, k_all), 2.0)
    a = start - points
    b = end - points
    nrm = np.cross(a, b)
    nn = np.einsum("nc,nc->n", nrm, nrm)
    # a point on the tube's line sees it edge-on: segment_illuminance gives 0 there
    ok = nn > (1e-12 * np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)) ** 2
    for k, solid in enumerate(occluders):
        rows = np.flatnonzero(near[:, k] & ok)
        if not len(rows):
            continue
        tri = np.stack([points[rows], np.broadcast_to(start, (len(rows), 3)), np.broadcast_to(end, (len(rows), 3))], axis=1)
        planes = solid.planes.copy()
        planes[:, 3] += margin
        poly, count = clip_halfspaces(tri, np.full(len(rows), 3), planes)
        w = poly - points[rows, None, :]
        nr = nrm[rows, None, :]
        alpha = np.einsum("nmc,nmc->nm", np.cross(w, b[rows, None, :]), nr) / nn[rows, None]
        beta = np.einsum("nmc,nmc->nm", np.cross(a[rows, None, :], w), nr) / nn[rows, None]
        s = alpha + beta
        used = (np.arange(poly.shape[1])[None, :] < count[:, None]) & (s > 1e-12)
        t = np.clip(beta / np.where(used, s, 1.0), 0.0, 1.0)
        tmin = np.where(used, t, np.inf).min(axis=1)
        tmax = np.where(used, t, -np.inf).max(axis=1)
        has = (count >= 3) & (tmax > tmin)
        lo[rows[has], k] = tmin[has]
        hi[rows[has], k] = tmax[has]
    order = np.argsort(lo, axis=1, kind="stable")
    lo = np.take_along_axis(lo, order, axis=1)
    hi = np.take_along_axis(hi, order, axis=1)
    reach = np.maximum.accumulate(hi, axis=1)
    t0 = np.minimum(np.concatenate([np.zeros((n, 1)), reach], axis=1), 2.0)
    t1 = np.minimum(np.concatenate([lo, np.ones((n, 1))], axis=1), 1.0)
    return t0, t1


# ---------------------------------------------------------------------------
# area sources: the exact penumbra path


@dataclasses.dataclass(frozen=True)
class _Frame:
    """The source plane: origin (the source's centroid), in-plane axes, normal."""

    origin: NDArray
    axes: NDArray  # (2, 3): e1, e2 with (e1, e2, normal) right-handed
    normal: NDArray


def _source_frame(vertices: NDArray) -> _Frame:
    ns = polygon_normal(vertices)
    e1, e2 = plane_basis(ns)
    return _Frame(vertices.mean(axis=0), np.stack([e1, e2]), ns)


def _trace_lines(
    normals: NDArray, apex: NDArray, frame: _Frame, tol: float
) -> tuple[NDArray, NDArray, NDArray]:
    """The traces on the source plane of planes through `apex` (n, 3).

    normals (n, S, 3).  Returns unit 2-D lines (n, S, 3) as (a, b, c) with
    a u + b v + c <= 0 inside, a mask of the slots that are real constraints,
    and (n,) True where some plane parallel to the source plane excludes it
    altogether.
    """
    ab = _apply(normals, frame.axes)
    c = np.einsum("nsc,nc->ns", normals, frame.origin - apex)
    ln = np.linalg.norm(ab, axis=-1)
    parallel = ln <= _PLANE_PARALLEL
    lines = np.concatenate([ab, c[..., None]], axis=-1) / np.where(parallel, 1.0, ln)[..., None]
    return lines, ~parallel, parallel & (c > tol)


def _occluder_lines(
    p: NDArray, part: ConvexPolyhedron, frame: _Frame, eps: float, tol: float
) -> tuple[NDArray, NDArray, NDArray]:
    normals, _, valid = _cone_planes(p, part, eps)
    lines, real, excluded = _trace_lines(normals, p, frame, tol)
    excluded = (excluded & valid).any(axis=1)
    return lines, valid & real, excluded


def _visible_chunk(
    p: NDArray,
    n_p: NDArray,
    vertices: NDArray,
    frame: _Frame,
    parts: Sequence[ConvexPolyhedron | None],
    sel: NDArray,
    scale: float,
) -> NDArray:
    """The exact path for n points, each with the occluders sel (n, Kp) (-1: none)."""
    n = len(p)
    m = len(vertices)
    tol = _SNAP * scale
    on_line = _ON_LINE * scale
    eps = _ON_FACE * scale
    short = TOL.on_surface * scale

    # the source clipped to each point's horizon, in the plane's coordinates
    horizon = np.concatenate([-n_p, np.einsum("nc,nc->n", n_p, p)[:, None]], axis=1)
    poly, count = clip_halfspace(np.broadcast_to(vertices, (n, m, 3)), np.full(n, m), horizon)
    a3, b3, edge_ok = padded_edges(poly, count)
    a2 = _apply(a3 - frame.origin, frame.axes)
    b2 = _apply(b3 - frame.origin, frame.axes)
    t = b2 - a2
    ln = np.linalg.norm(t, axis=-1)
    edge_ok &= ln > short
    nu_s = np.stack([t[..., 1], -t[..., 0]], axis=-1) / np.where(edge_ok, ln, 1.0)[..., None]
    c_s = -np.einsum("nmk,nmk->nm", nu_s, a2)
    area = 0.5 * np.where(edge_ok, a2[..., 0] * b2[..., 1] - a2[..., 1] * b2[..., 0], 0.0).sum(axis=1)
    source_ok = (count >= 3) & (area > TOL.area * scale * scale)
    radius = np.linalg.norm(a2, axis=-1).max(axis=1)

    # each occluder's blocked region, as half-planes, compacted per slot
    line_blocks = [np.concatenate([nu_s, c_s[..., None]], axis=-1)]
    valid_blocks = [edge_ok]
    set_ok = [source_ok]
    for j in range(sel.shape[1]):
        kinds = [k for k in np.unique(sel[:, j]) if k >= 0]
        width = max([len(parts[k].edges) + len(parts[k].faces) for k in kinds] + [1])
        lines = np.zeros((n, width, 3))
        valid = np.zeros((n, width), dtype=bool)
        ok = sel[:, j] >= 0
        for k in kinds:
            rows = np.flatnonzero(sel[:, j] == k)
            lk, vk, ex = _occluder_lines(p[rows], parts[k], frame, eps, tol)
            lines[rows, : lk.shape[1]] = lk
            valid[rows, : vk.shape[1]] = vk
            ok[rows] &= ~ex
        valid &= ok[:, None]
        order = np.argsort(~valid, axis=1, kind="stable")
        keep = max(int(valid.sum(axis=1).max()), 1)
        line_blocks.append(np.take_along_axis(lines, order[:, :keep, None], axis=1))
        valid_blocks.append(np.take_along_axis(valid, order[:, :keep], axis=1))
        set_ok.append(ok)
    sizes = [b.shape[1] for b in valid_blocks]
    starts = np.cumsum([0] + sizes[:-1])
    own = np.repeat(np.arange(len(sizes)), sizes)
    lines = np.concatenate(line_blocks, axis=1)
    set_ok = np.stack(set_ok, axis=1)
    valid = np.concatenate(valid_blocks, axis=1) & set_ok[:, own] & source_ok[:, None]
    nu = lines[..., :2].copy()
    c = lines[..., 2].copy()
    big = lines.shape[1]
    rows = np.arange(n)

    # lines that coincide over the source become one line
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

    d = np.stack([-nu[..., 1], nu[..., 0]], axis=-1)
    base = -c[..., None] * nu

    def dot(x: NDArray, y: NDArray) -> NDArray:
        # x (..., 2) against every line's y (n, big, 2): (..., big), without einsum's overhead
        shape = (n,) + (1,) * (x.ndim - 2) + (big,)
        return x[..., 0, None] * y[..., 0].reshape(shape) + x[..., 1, None] * y[..., 1].reshape(shape)

    # where each line lies inside (the closure of) each set
    g0 = dot(base, nu) + c[:, None, :]
    g1 = dot(d, nu)
    steep = np.abs(g1) > _PARALLEL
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
    n_src = sizes[0]
    s_a = (a2 * d[:, :n_src]).sum(axis=-1)
    s_b = (b2 * d[:, :n_src]).sum(axis=-1)
    own_lo = lo_set[:, np.arange(big), own]
    own_hi = hi_set[:, np.arange(big), own]
    dom_lo = np.concatenate([np.minimum(s_a, s_b), np.maximum(own_lo, lo_set[..., 0])[:, n_src:]], axis=1)
    dom_hi = np.concatenate([np.maximum(s_a, s_b), np.minimum(own_hi, hi_set[..., 0])[:, n_src:]], axis=1)
    finite = np.isfinite(dom_lo) & np.isfinite(dom_hi)
    dom_lo = np.where(finite, dom_lo, 0.0)
    dom_hi = np.where(finite, dom_hi, 0.0)
    dom_ok = valid & finite & (dom_hi - dom_lo > short)
    dom_lo = np.where(dom_ok, dom_lo, 0.0)
    dom_hi = np.where(dom_ok, dom_hi, 0.0)

    # only lines with a stretch inside the source carry pieces (all stay constraints)
    pick = np.argsort(~dom_ok, axis=1, kind="stable")[:, : max(int(dom_ok.sum(axis=1).max()), 1)]

    def take(x: NDArray) -> NDArray:
        return np.take_along_axis(x, pick.reshape(pick.shape + (1,) * (x.ndim - 2)), axis=1)

    b_i, d_i, nu_i = take(base), take(d), take(nu)
    lo_i, hi_i, ok_i = take(dom_lo), take(dom_hi), take(dom_ok)
    lo_set_i, hi_set_i, coincide_i = take(lo_set), take(hi_set), take(coincide)

    # cut each line where it enters or leaves any set
    empty = ~set_ok[:, None, :] | (lo_set_i > hi_set_i)
    cuts_lo = np.where(empty, lo_i[..., None], np.clip(lo_set_i, lo_i[..., None], hi_i[..., None]))
    cuts_hi = np.where(empty, lo_i[..., None], np.clip(hi_set_i, lo_i[..., None], hi_i[..., None]))
    cuts = np.sort(np.concatenate([lo_i[..., None], hi_i[..., None], cuts_lo, cuts_hi], axis=2), axis=2)
    p_lo = cuts[..., :-1]
    p_hi = cuts[..., 1:]
    piece_ok = ok_i[..., None] & (p_hi - p_lo > short)

    # which side of each piece is visible: an infinitesimal step from its midpoint
    mid = b_i[:, :, None, :] + (0.5 * (p_lo + p_hi))[..., None] * d_i[:, :, None, :]
    h = dot(mid, nu) + c[:, None, None, :]
    through = np.abs(h) <= on_line
    facing = dot(nu_i, nu)[:, :, None, :]
    outside = h > 0.0
    vis = []
    for side in (1.0, -1.0):
        out = np.where(through, side * facing > 0.0, outside) & valid[:, None, None, :]
        inside = ~np.logical_or.reduceat(out, starts, axis=3) & set_ok[:, None, None, :]
        vis.append(inside[..., 0] & ~inside[..., 1:].any(axis=-1))
    vis_out, vis_in = vis

    # a piece that a lower-numbered identical line already covers is dropped
    along = dot(mid, d)
    covered = (along >= dom_lo[:, None, None, :] - tol) & (along <= dom_hi[:, None, None, :] + tol)
    dup = (coincide_i[:, :, None, :] & covered & dom_ok[:, None, None, :]).any(axis=-1)
    keep = piece_ok & (vis_out != vis_in) & ~dup

    # visible on the inner side: run along d (counter-clockwise about the region)
    s0 = np.where(vis_in, p_lo, p_hi)
    s1 = np.where(vis_in, p_hi, p_lo)
    ua = b_i[:, :, None, :] + s0[..., None] * d_i[:, :, None, :]
    ub = b_i[:, :, None, :] + s1[..., None] * d_i[:, :, None, :]
    qa = frame.origin + _apply(ua, frame.axes.T)
    qb = frame.origin + _apply(ub, frame.axes.T)
    terms = lambert_edge_terms(p, n_p, qa.reshape(n, -1, 3), qb.reshape(n, -1, 3))
    return np.where(keep.reshape(n, -1), terms, 0.0).sum(axis=1)


def visible_polygon_illuminance(
    points: Float[NDArray, "N 3"],
    normals: Float[NDArray, "N 3"],
    vertices: Float[NDArray, "m 3"],
    luminance: float,
    occluders: Sequence[ConvexPolyhedron | None],
    near: Bool[NDArray, "N K"],
    *,
    length_scale: float,
) -> Float[NDArray, " N"]:
    """Exact illuminance (lux) from the part of a polygon source each point sees.

    The source (m, 3) emits on its counter-clockwise side with `luminance`;
    only the occluders marked in `near` (N, K) are tried at each point, and
    they must already be clipped to the source's lit side (as in
    `ShadowVolumes.occluders`).  Paper Fig. 8: eq. (14) over the boundary of
    the source (clipped to the horizon) minus the occluders' blocked regions.
    """
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    vertices = np.asarray(vertices, dtype=np.float64)
    frame = _source_frame(vertices)
    n = len(points)
    out = np.zeros(n)
    front = _apply(points - frame.origin, frame.normal[None])[:, 0] > 0.0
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
            out[idx] = _visible_chunk(points[idx], normals[idx], vertices, frame, occluders, sel, length_scale)
        i = j
    return np.maximum(float(luminance) * out, 0.0)


# ---------------------------------------------------------------------------
# one light at a time


def _reach(points: NDArray, vertices: NDArray) -> float:
    if not len(points):
        return 0.0
    lo = points.min(axis=0)
    hi = points.max(axis=0)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return float(np.linalg.norm(corners[:, None] - vertices[None], axis=-1).max())


def _polygon_shadowed(
    points: NDArray,
    normals: NDArray,
    vertices: NDArray,
    luminance: float,
    free: NDArray,
    occluders: Sequence[ConvexPolyhedron],
    owner: NDArray,
    scale: float,
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """(E, umbra, exact, lit) for one polygon source; `free` is its unoccluded value."""
    active = np.flatnonzero(free > 0.0)
    e = free.copy()
    umbra = np.zeros(len(points), dtype=bool)
    exact = np.zeros(len(points), dtype=bool)
    lit = free > 0.0
    if not len(active):
        return e, umbra, exact, lit
    margin = TOL.ray_offset * scale
    vol = shadow_volumes(vertices, occluders, reach=_reach(points[active], vertices), length_scale=scale)
    um, near = classify_points(points[active], vol, owner[active], margin)
    go = ~um & near.any(axis=1)
    umbra[active[um]] = True
    exact[active[go]] = True
    lit[active[um | go]] = False
    e[active[um]] = 0.0
    if go.any():
        rows = active[go]
        e[rows] = visible_polygon_illuminance(
            points[rows], normals[rows], vertices, luminance, vol.occluders, near[go], length_scale=scale
        )
    return e, umbra, exact, lit


def _light_shadowed(light, points, normals, free, occluders, owner, scale):
    """(E, lit, umbra, exact) masks for one light."""
    margin = TOL.ray_offset * scale
    active = free > 0.0
    none = np.zeros(len(points), dtype=bool)
    if isinstance(light, (PointLight, IESPointLight)):
        blocked = np.zeros(len(points), dtype=bool)
        idx = np.flatnonzero(active)
        blocked[idx] = point_shadowed(points[idx], light.position, occluders, owner[idx], margin)
        return np.where(blocked, 0.0, free), active & ~blocked, blocked, none
    if isinstance(light, LinearLight):
        ends = np.stack([np.asarray(light.start, dtype=np.float64), np.asarray(light.end, dtype=np.float64)])
        idx = np.flatnonzero(active)
        e = free.copy()
        lit = active.copy()
        umbra = none.copy()
        exact = none.copy()
        if len(idx):
            vol = shadow_volumes(ends, occluders, reach=_reach(points[idx], ends), length_scale=scale, planar=False)
            um, near = classify_points(points[idx], vol, owner[idx], margin)
            go = ~um & near.any(axis=1)
            umbra[idx[um]] = True
            exact[idx[go]] = True
            lit[idx[um | go]] = False
            e[idx[um]] = 0.0
            rows = idx[go]
            if len(rows):
                t0, t1 = linear_visible_intervals(points[rows], ends[0], ends[1], occluders, near[go], _GRAZE * scale)
                e[rows] = segment_illuminance(points[rows], normals[rows], ends[0], ends[1], light.intensity, t0, t1)
        return e, lit, umbra, exact
    if isinstance(light, AreaLight):
        vertices = np.asarray(light.vertices, dtype=np.float64)
        e, umbra, exact, lit = _polygon_shadowed(points, normals, vertices, light.luminance, free, occluders, owner, scale)
        return e, lit, umbra, exact
    if isinstance(light, PolyhedronLight):
        solid = light.polyhedron
        total = np.zeros(len(points))
        all_lit = np.ones(len(points), dtype=bool)
        all_dark = np.ones(len(points), dtype=bool)
        exact = none.copy()
        for k in range(len(solid.faces)):
            verts = solid.face_polygon(k)
            face_free = polygon_illuminance(points, normals, verts, light.luminance)
            e, um, ex, lt = _polygon_shadowed(points, normals, verts, light.luminance, face_free, occluders, owner, scale)
            total += e
            reached = face_free > 0.0
            all_lit &= lt | ~reached
            all_dark &= um | ~reached
            exact |= ex
        all_lit &= active
        all_dark &= active & ~all_lit
        e = np.where(all_lit, free, np.where(all_dark, 0.0, np.maximum(total, 0.0)))
        return e, all_lit, all_dark, active & ~all_lit & ~all_dark
    raise ArgumentError(f"unknown light type {type(light).__name__}")


def direct_illuminance(
    points: Float[NDArray, "N 3"],
    normals: Float[NDArray, "N 3"],
    lights: Sequence,
    occluders: Sequence[ConvexPolyhedron],
    *,
    owner: Int[NDArray, " N"] | None = None,
    length_scale: float,
    shadows: bool = True,
) -> DirectResult:
    """Direct illuminance (lux) of every light at every point, with umbrae and penumbrae.

    points, normals: (N, 3), the receiving points and the unit normals of the
        surfaces they lie on (the side they measure).
    lights: scene lights (`PointLight`, `IESPointLight`, `LinearLight`,
        `AreaLight`, `PolyhedronLight`).
    occluders: the solids that block light (not the room, not the sources).
    owner: (N,) int, the index into `occluders` of the solid each point lies
        on, or -1; a point is never shadowed by its own solid.
    length_scale: the scene's size (`Scene.length_scale`), the unit of every
        tolerance.
    shadows: False gives the unoccluded values (and counts every reached point as lit).
    """
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ArgumentError(f"points must have shape (N, 3), got {points.shape}")
    if normals.shape != points.shape:
        raise ArgumentError(f"normals must have shape {points.shape}, got {normals.shape}")
    if not (np.all(np.isfinite(points)) and np.all(np.isfinite(normals))):
        raise ArgumentError("points and normals must be finite")
    if np.any(np.linalg.norm(normals, axis=1) == 0.0):
        raise ArgumentError("a normal has zero length")
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    if not (np.isfinite(length_scale) and length_scale > 0.0):
        raise ArgumentError(f"length_scale must be a positive number, got {length_scale!r}")
    occluders = tuple(occluders)
    for k, o in enumerate(occluders):
        if not isinstance(o, ConvexPolyhedron):
            raise ArgumentError(f"occluder {k} is a {type(o).__name__}, not a ConvexPolyhedron")
    n = len(points)
    if owner is None:
        owner = np.full(n, -1, dtype=np.int64)
    owner = np.asarray(owner)
    if owner.shape != (n,) or not np.issubdtype(owner.dtype, np.integer):
        raise ArgumentError(f"owner must be an integer array of shape ({n},), got {owner.dtype} {owner.shape}")
    if np.any(owner < -1) or np.any(owner >= len(occluders)):
        raise ArgumentError(f"owner values must lie in [-1, {len(occluders) - 1}]")
    lights = tuple(lights)
    per_light = np.zeros((len(lights), n))
    counts = np.zeros((4, len(lights)), dtype=np.int64)
    seconds = np.zeros(len(lights))
    clipped = np.zeros(n, dtype=bool)
    for li, light in enumerate(lights):
        clock = time.perf_counter()
        if not isinstance(light, (PointLight, IESPointLight, LinearLight, AreaLight, PolyhedronLight)):
            raise ArgumentError(f"light {li} is a {type(light).__name__}, not a scene light")
        free = illuminance(light, points, normals)
        if shadows and occluders and n:
            e, lit, umbra, exact = _light_shadowed(light, points, normals, free, occluders, owner, length_scale)
        else:
            e, lit = free, free > 0.0
            umbra = exact = np.zeros(n, dtype=bool)
        per_light[li] = e
        clipped |= exact
        counts[:, li] = [lit.sum(), umbra.sum(), exact.sum(), n - (free > 0.0).sum()]
        seconds[li] = time.perf_counter() - clock
    return DirectResult(
        per_light=per_light,
        total=per_light.sum(axis=0),
        lit=counts[0],
        umbra=counts[1],
        penumbra=counts[2],
        skipped=counts[3],
        seconds=seconds,
        clipped=clipped,
    )
