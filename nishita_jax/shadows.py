"""Shadows for direct light: shadow volumes, the classification of points, point and linear sources.

The occluders are the scene's convex solids; sources and the room never
occlude.  A receiving point never takes a shadow from the solid it lies on
(`owner`): that solid lies behind the point's horizon, by convexity.  Each
source kind's shadow test returns a `Shadowed`: the shadowed illuminance and
how each point was settled (lit, umbra, or the exact path).  The exact path of
a polygon source (the paper's Fig. 8) is `nishita_jax.penumbra`; which of
these a source uses is the business of its class (`nishita_jax.lights`).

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
sees the whole source and gets exactly the unoccluded value (the source's own
`illuminance`, so it is bitwise that value).  The hull is taken of V and of
the points Q_l + T (v - Q_l) (v the vertices of V) with T = 2 R / d, R the
largest distance from the source to a receiving point and d a lower bound of
the distance between the source and V (separating axes): a point x of the
true, unbounded hull lies on a ray q + s (v - q) with s = |x - q| / |v - q| <=
R / d, so the truncated hull is exact at every receiving point.  An occluder
that (nearly) touches its source gets no penumbra volume: every point near it
goes to the exact path.  The volumes are computed once per (occluder, source
polygon) and all points are classified against them by vectorised plane tests
(`triage`).  For an area source the occluder is first clipped to the lit side
of the source's plane: only that part can come between the source and a lit
point.

Linear sources (paper, ref. [8] and §3.2, Fig. 2).  For each occluder the
parameters of the tube hidden from p form one interval (the shadow of a convex
body from a point is convex): the triangle (p, start, end) is clipped by the
occluder's planes and the clipped vertices are projected centrally from p
onto the tube.  The union of the intervals is removed from [0, 1] and the
closed form `direct.segment_illuminance` is summed over the remaining pieces.
The shadow volumes of the tube's two ends classify the points first, as for
an area source.

Tolerances, all relative to the length scale (`_tolerance.TOL`): a point
within a ray offset of a volume's boundary is sent to the exact path (the
classification only ever saves work); a point within `TOL.apex_on_face` of a face's
plane lies on it; solids are shrunk by `TOL.graze` for a tube's intervals.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from ._lazy import convex_hull
from ._polyclip import clip_halfspaces
from ._tolerance import TOL
from ._types import Bool, Float, Int, NDArray
from .direct import segment_illuminance
from .geometry import ConvexPolyhedron, polygon_normal, segments_blocked
from .polytopes import SMALL_POINTS, hull_planes

__all__ = [
    "ShadowVolumes",
    "VolumeStore",
    "Shadowed",
    "Triage",
    "cone_planes",
    "dot_rows",
    "shadow_volumes",
    "classify_points",
    "source_reach",
    "triage",
    "point_shadowed",
    "point_source_shadowed",
    "linear_visible_intervals",
    "linear_source_shadowed",
]

#: largest truncation factor T of a penumbra volume; beyond it, no penumbra
#: volume (a limit on the hull's conditioning, not a tolerance).
_MAX_STRETCH = 1e6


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
    umbra: tuple[Float[NDArray, "_P 4"], ...]
    penumbra: tuple[Float[NDArray, "_P 4"], ...]


@dataclasses.dataclass(frozen=True, eq=False)
class Shadowed:
    """One source's shadow test at N points: the illuminance and how each point was settled.

    illuminance: (N,) float, lux with shadows
    lit:         (N,) bool, settled as seeing the whole source (the unoccluded value)
    umbra:       (N,) bool, settled as seeing none of it (0)
    exact:       (N,) bool, took the exact path (the visible part of the source)

    A point the source does not reach (unoccluded value 0) is in none of the
    three masks; a point is in at most one.
    """

    illuminance: Float[NDArray, " N"]
    lit: Bool[NDArray, " N"]
    umbra: Bool[NDArray, " N"]
    exact: Bool[NDArray, " N"]

    @classmethod
    def unoccluded(cls, free: Float[NDArray, " N"]) -> "Shadowed":
        """No shadow at all: every point the source reaches is lit."""
        none = np.zeros(len(free), dtype=bool)
        return cls(free, free > 0.0, none, none)


# ---------------------------------------------------------------------------
# cones and shadow volumes


def dot_rows(x: Float[NDArray, "... k"], rows: Float[NDArray, "f k"]) -> Float[NDArray, "... f"]:
    """x (..., k) against each row (f, k): (..., f).

    einsum, not matmul: with an inner dimension of 2 or 3 a threaded BLAS
    spends its time waking threads (30x slower on a loaded 2-core machine).
    """
    return np.einsum("...k,fk->...f", x, rows)


def cone_planes(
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
    f = dot_rows(apex, nf) + poly.planes[:, 3]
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
    axis = ln > TOL.parallel_axes * scale  # not parallel: a separating axis
    cross = cross[axis] / ln[axis, None]
    axes = np.concatenate([poly.planes[:, :3], extra_axes.reshape(-1, 3), cross])
    pv = poly.vertices @ axes.T
    pq = points @ axes.T
    sep = np.maximum(pv.min(axis=0) - pq.max(axis=0), pq.min(axis=0) - pv.max(axis=0))
    return float(max(sep.max(), 0.0))


def _hull_planes(points: NDArray) -> NDArray | None:
    centre = points.mean(axis=0)
    size = float(np.abs(points - centre).max())
    if len(points) <= SMALL_POINTS:
        eq = hull_planes((points - centre) / size)
    else:
        try:
            hull = convex_hull((points - centre) / size)
        except ValueError:
            return None
        eq = None if hull is None else hull.equations
    if eq is None:
        return None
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
    eps = TOL.apex_on_face * length_scale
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
        normals, offsets, valid = cone_planes(q, part, eps)
        front = q @ part.planes[:, :3].T + part.planes[:, 3] > eps
        rows = [np.concatenate([normals[valid], offsets[valid][:, None]], axis=1)]
        rows += [part.planes[front[l]] for l in range(len(q))]
        umbrae.append(np.concatenate(rows))
        gap = _separation(q, directions, extra, part)
        far = max(reach, float(np.linalg.norm(part.vertices[:, None] - q[None], axis=-1).max()))
        stretch = 2.0 * far / gap if gap > TOL.touch * length_scale else np.inf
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
    xyz = np.ascontiguousarray(np.asarray(points, dtype=np.float64).T)
    for k, part in enumerate(volumes.occluders):
        if part is None:
            continue
        pen = volumes.penumbra[k]
        idx = _inside_all(xyz, np.flatnonzero(owner != k), pen, margin, strict=False)
        near[idx, k] = True
        umbra[_inside_all(xyz, idx, volumes.umbra[k], -margin, strict=True)] = True
    return umbra, near


def _inside_all(xyz: Float[NDArray, "3 N"], idx: Int[NDArray, " R"], planes: Float[NDArray, "P 4"], bound: float, *, strict: bool
                ) -> Int[NDArray, " S"]:
    """The points of idx with plane . (x, 1) <= bound for every plane (< with strict), a plane at a
    time on the points still in: a volume holds a small part of the room, and most points leave
    at the first planes."""
    for a, b, c, d in planes:
        x, y, z = xyz[0, idx], xyz[1, idx], xyz[2, idx]
        v = x * a + y * b + z * c
        idx = idx[v < bound - d] if strict else idx[v <= bound - d]
        if not len(idx):
            break
    return idx


def source_reach(points: Float[NDArray, "N 3"], vertices: Float[NDArray, "m 3"]) -> float:
    """The largest distance from a source vertex to a corner of the points' bounding box (0 for none)."""
    if not len(points):
        return 0.0
    lo = points.min(axis=0)
    hi = points.max(axis=0)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return float(np.linalg.norm(corners[:, None] - vertices[None], axis=-1).max())


@dataclasses.dataclass(eq=False)
class VolumeStore:
    """Each source's shadow volumes against one scene's solids, built once for every direct-light
    pass of a prepare (the targets, the mesh points, the cells where the light varies).

    Building them is most of the direct light where solids are many (the 2,000 m^2 floor: about
    1.5 s per source against 532 solids, in each of the three passes).  They are built with
    `reach` (every point of the scene lies within it of every source vertex), so one build serves
    every pass (a scene's `length_scale`, the diagonal of its surfaces and sources, holds every
    point inside them); a pass with other solids, another length scale or a longer reach builds
    its own.  Owned by its caller, never shared between scenes."""

    occluders: tuple[ConvexPolyhedron, ...]
    reach: float
    length_scale: float
    built: dict[tuple[bool, bytes], ShadowVolumes] = dataclasses.field(default_factory=dict)

    @classmethod
    def spanning(cls, occluders: Sequence[ConvexPolyhedron], length_scale: float) -> VolumeStore:
        """The store of a scene whose surfaces and sources span `length_scale` (its diagonal, the
        reach that holds every point inside them)."""
        return cls(tuple(occluders), float(length_scale), float(length_scale))

    def volumes(self, vertices: Float[NDArray, "m 3"], occluders: Sequence[ConvexPolyhedron], *, reach: float,
                planar: bool, length_scale: float) -> ShadowVolumes:
        """`shadow_volumes` of the source, from the store where it serves these solids and this reach."""
        mine = (len(occluders) == len(self.occluders) and length_scale == self.length_scale and reach <= self.reach
                and all(a is b for a, b in zip(occluders, self.occluders)))
        if not mine:
            return shadow_volumes(vertices, occluders, reach=reach, length_scale=length_scale, planar=planar)
        key = (bool(planar), np.asarray(vertices, dtype=np.float64).tobytes())
        if key not in self.built:
            self.built[key] = shadow_volumes(vertices, occluders, reach=self.reach, length_scale=length_scale, planar=planar)
        return self.built[key]


@dataclasses.dataclass(frozen=True, eq=False)
class Triage:
    """The points a source reaches, sorted by its shadow volumes.

    settled: the shadow test with every point settled but those of `rows`
             (their illuminance is still the unoccluded value, to be replaced
             by `finish`)
    parts:   `ShadowVolumes.occluders`: per occluder, the part of it that can
             block the source, or None (empty where the source reaches no point)
    rows:    (R,) int, the points that take the exact path
    near:    (R, K) bool, the occluders that may hide part of the source from each
    """

    settled: Shadowed
    parts: tuple[ConvexPolyhedron | None, ...]
    rows: Int[NDArray, " R"]
    near: Bool[NDArray, "R K"]

    def finish(self, exact: Float[NDArray, " R"]) -> Shadowed:
        """The shadow test with the exact path's values at `rows`."""
        e = self.settled.illuminance.copy()
        e[self.rows] = exact
        return dataclasses.replace(self.settled, illuminance=e)


def triage(
    free: Float[NDArray, " N"],
    points: Float[NDArray, "N 3"],
    vertices: Float[NDArray, "m 3"],
    occluders: Sequence[ConvexPolyhedron],
    owner: Int[NDArray, " N"],
    length_scale: float,
    *,
    planar: bool,
    store: VolumeStore | None = None,
) -> Triage:
    """Sort the points the source with these vertices reaches into lit, umbra and exact.

    free: (N,) its unoccluded illuminance (0: not reached, settled with no
    work); vertices and planar as in `shadow_volumes`, built once in `store` if given.  A point inside an
    umbra volume gets 0, a point outside every penumbra volume keeps its free
    value, the others are returned as `Triage.rows` for the exact path.
    """
    active = np.flatnonzero(free > 0.0)
    e = free.copy()
    none = np.zeros(len(points), dtype=bool)
    lit = free > 0.0
    umbra, exact = none.copy(), none.copy()
    if not len(active):
        return Triage(Shadowed(e, lit, umbra, exact), (), active, np.zeros((0, len(occluders)), dtype=bool))
    margin = TOL.ray_offset * length_scale
    reach = source_reach(points[active], vertices)
    vol = (shadow_volumes(vertices, occluders, reach=reach, length_scale=length_scale, planar=planar) if store is None
           else store.volumes(vertices, occluders, reach=reach, planar=planar, length_scale=length_scale))
    um, near = classify_points(points[active], vol, owner[active], margin)
    go = ~um & near.any(axis=1)
    umbra[active[um]] = True
    exact[active[go]] = True
    lit[active[um | go]] = False
    e[active[um]] = 0.0
    return Triage(Shadowed(e, lit, umbra, exact), vol.occluders, active[go], near[go])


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


def point_source_shadowed(
    free: Float[NDArray, " N"],
    points: Float[NDArray, "N 3"],
    position: Float[NDArray, " 3"],
    occluders: Sequence[ConvexPolyhedron],
    owner: Int[NDArray, " N"],
    length_scale: float,
) -> Shadowed:
    """The shadow test of a point source at `position`: each reached point is lit or in umbra."""
    active = free > 0.0
    blocked = np.zeros(len(points), dtype=bool)
    idx = np.flatnonzero(active)
    blocked[idx] = point_shadowed(points[idx], position, occluders, owner[idx], TOL.ray_offset * length_scale)
    return Shadowed(np.where(blocked, 0.0, free), active & ~blocked, blocked, np.zeros(len(points), dtype=bool))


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
    ok = nn > (TOL.on_tube * np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)) ** 2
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
        used = (np.arange(poly.shape[1])[None, :] < count[:, None]) & (s > TOL.at_apex)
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


def linear_source_shadowed(
    free: Float[NDArray, " N"],
    points: Float[NDArray, "N 3"],
    normals: Float[NDArray, "N 3"],
    start: Float[NDArray, " 3"],
    end: Float[NDArray, " 3"],
    intensity: float,
    occluders: Sequence[ConvexPolyhedron],
    owner: Int[NDArray, " N"],
    length_scale: float,
    store: VolumeStore | None = None,
) -> Shadowed:
    """The shadow test of a linear source: its ends' volumes, then the visible intervals."""
    ends = np.stack([np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)])
    sorted_ = triage(free, points, ends, occluders, owner, length_scale, planar=False, store=store)
    rows = sorted_.rows
    if not len(rows):
        return sorted_.settled
    t0, t1 = linear_visible_intervals(points[rows], ends[0], ends[1], occluders, sorted_.near, TOL.graze * length_scale)
    return sorted_.finish(segment_illuminance(points[rows], normals[rows], ends[0], ends[1], intensity, t0, t1))
