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

Shadow volumes (paper, Appendix (1), Fig. 6) are `nishita_jax.volumes`: the umbra and
penumbra volumes of each occluder for a source, which sort the points into lit, umbra and
the exact path (`triage`).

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

from ._polyclip import clip_halfspaces
from ._tolerance import TOL
from ._types import Bool, Float, Int, NDArray
from .direct import segment_illuminance
from .geometry import ConvexPolyhedron, segments_blocked
from .volumes import VolumeStore, classify_points, shadow_volumes, source_reach

__all__ = [
    "Shadowed",
    "Triage",
    "dot_rows",
    "triage",
    "point_shadowed",
    "point_source_shadowed",
    "linear_visible_intervals",
    "linear_source_shadowed",
]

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
