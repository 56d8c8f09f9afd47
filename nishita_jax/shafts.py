"""The shaft test of the hierarchical links (`hierarchy.links_of`): which solids may block
the light between a point and a cluster of mesh points.

A link is taken as unshadowed only when no solid can meet the hull of the point and the
cluster's disc; the test is conservative (a solid whose box meets any piece of the shaft
"may block"), so a "no" is certain and a "maybe" opens the cluster or costs a ray.
"""
from __future__ import annotations

import numpy as np

from ._types import Bool, Float, NDArray
from ._exact import SolidGroups, solid_groups
from .visibility import Occluders

__all__ = ["SHAFT_PIECES", "SolidGroups", "solid_groups", "solids_behind", "shaft_blockers"]

#: pieces of the cone from a point to a cluster in the shaft test (more: fewer false
#: "may be blocked", each costing a test per solid)
SHAFT_PIECES = 4
#: (pair, solid) entries of the shaft test at once: each holds about 200 bytes of temporaries
_SHAFT_ENTRIES = 1 << 20


def solids_behind(occluders: Occluders, p: Float[NDArray, "m 3"], nrm: Float[NDArray, "m 3"], eta: float) -> Bool[NDArray, "m S"]:
    """Which solids lie wholly behind the plane through p with normal nrm (they cannot block what is in front)."""
    out = np.zeros((len(p), len(occluders.polyhedra)), bool)
    own = np.einsum("ij,ij->i", nrm, p)
    for s, poly in enumerate(occluders.polyhedra):
        out[:, s] = (nrm @ poly.vertices.T).max(axis=1) - own < eta
    return out


def _slab_axis(p: Float[NDArray, " k"], d: Float[NDArray, " k"], lo: Float[NDArray, " k"], hi: Float[NDArray, " k"],
               grow: Float[NDArray, " k"]) -> tuple[Float[NDArray, " k"], Float[NDArray, " k"]]:
    """Where p + t d is inside [lo - grow, hi + grow] along one axis: (t_enter, t_leave), +-inf when d = 0.

    One axis at a time on contiguous 1-D arrays: NumPy's reductions over a short
    trailing axis of 3 cost more than the arithmetic (the whole shaft test ran
    4-5 us per (pair, solid) so)."""
    blo, bhi = lo - grow, hi + grow
    flat = d == 0.0
    safe = np.where(flat, 1.0, d)
    ta, tb = (blo - p) / safe, (bhi - p) / safe
    enter, leave = np.minimum(ta, tb), np.maximum(ta, tb)
    if flat.any():
        inside = (p >= blo) & (p <= bhi)
        enter = np.where(flat, np.where(inside, -np.inf, np.inf), enter)
        leave = np.where(flat, np.where(inside, np.inf, -np.inf), leave)
    return enter, leave


def _slab_span(p: Float[NDArray, "3 k"], d: Float[NDArray, "3 k"], lo: Float[NDArray, "3 k"], hi: Float[NDArray, "3 k"],
               grow: Float[NDArray, " k"]) -> tuple[Float[NDArray, " k"], Float[NDArray, " k"]]:
    """(t_min, t_max) of each line p + t d inside its box [lo, hi] grown by `grow` (axis-major inputs)."""
    tmin, tmax = _slab_axis(p[0], d[0], lo[0], hi[0], grow)
    for a in (1, 2):
        e, lv = _slab_axis(p[a], d[a], lo[a], hi[a], grow)
        np.maximum(tmin, e, out=tmin)
        np.minimum(tmax, lv, out=tmax)
    return tmin, tmax


def shaft_blockers(occluders: Occluders, p: Float[NDArray, "m 3"], d: Float[NDArray, "m 3"], r: Float[NDArray, " m"],
                    maybe: Bool[NDArray, "m S"], eta: float, groups: SolidGroups | None = None) -> Bool[NDArray, "m S"]:
    """Of the solids in `maybe`, those that may meet the hull of p and the disc (p + d, r)
    (`_shaft_block`), over blocks of rows holding about _SHAFT_ENTRIES (pair, solid) entries
    each: the temporaries stay bounded however many solids a shaft may meet (a 2,000 m^2 floor
    with 532 solids was killed for memory without this).  The boxes of `groups` (default: the
    occluders' own) are tested first (`SolidGroups`): the same verdicts, fewer tests."""
    groups = occluders.groups if groups is None else groups
    if len(groups.start) < len(occluders.polyhedra):
        near = np.logical_or.reduceat(maybe[:, groups.member], groups.start, axis=1) if len(maybe) else \
            np.zeros((0, len(groups.start)), bool)
        met = _blocks(groups.bounds, p, d, r, near, eta)
        maybe = maybe & met[:, groups.group]
    return _blocks(occluders.bounds, p, d, r, maybe, eta)


def _blocks(bounds: Float[NDArray, "S 2 3"], p: Float[NDArray, "m 3"], d: Float[NDArray, "m 3"], r: Float[NDArray, " m"],
            maybe: Bool[NDArray, "m S"], eta: float) -> Bool[NDArray, "m S"]:
    cum = np.cumsum(maybe.sum(axis=1))
    total = int(cum[-1]) if len(cum) else 0
    cuts = np.searchsorted(cum, np.arange(_SHAFT_ENTRIES, total, _SHAFT_ENTRIES), side="right")
    edges = np.unique(np.concatenate([[0], cuts, [len(maybe)]]))
    if len(edges) <= 2:
        return _shaft_block(bounds, p, d, r, maybe, eta)
    out = np.zeros_like(maybe)
    for a, b in zip(edges[:-1], edges[1:]):
        out[a:b] = _shaft_block(bounds, p[a:b], d[a:b], r[a:b], maybe[a:b], eta)
    return out


def _shaft_block(bounds: Float[NDArray, "S 2 3"], p: Float[NDArray, "m 3"], d: Float[NDArray, "m 3"], r: Float[NDArray, " m"],
                 maybe: Bool[NDArray, "m S"], eta: float) -> Bool[NDArray, "m S"]:
    """Of the boxes in `maybe`, those that may meet the hull of p and the disc (p + d, r).

    A point of the hull at parameter t along p->c lies within t r of the axis, so the hull lies in
    the union of SHAFT_PIECES pieces of the segment, piece k grown by the cone's radius at its far
    end; each (pair, solid) still in question is tested against the solid's box (slabs), the
    whole segment grown by r first.

    Piece k's box lies inside the whole segment's (grown by r t1 <= r), so its span of t lies
    inside the whole one's: a piece is tested only where the whole span reaches its range
    [t0, t1], and only until one piece has met the box; a single point (r = 0) is decided by the
    whole test (its pieces are the same box, and they cover [0, 1]).  Those skip tests whose
    answer is already known, so the verdicts are those of testing every piece."""
    pi, si = np.nonzero(maybe)
    out = np.zeros_like(maybe)
    if len(pi) == 0:
        return out
    lo_all = np.ascontiguousarray(bounds[:, 0].T)  # (3, S)
    hi_all = np.ascontiguousarray(bounds[:, 1].T)
    pt, dt = np.ascontiguousarray(p.T), np.ascontiguousarray(d.T)
    pp, dd = np.take(pt, pi, axis=1), np.take(dt, pi, axis=1)
    lo, hi = np.take(lo_all, si, axis=1), np.take(hi_all, si, axis=1)
    rr = r[pi]
    tmin, tmax = _slab_span(pp, dd, lo, hi, rr + eta)
    hit = (tmax >= np.maximum(tmin, 0.0)) & (tmin <= 1.0)
    point = rr == 0.0
    found = hit & point
    open_ = np.flatnonzero(hit & ~point)
    for k in range(SHAFT_PIECES):
        t0, t1 = k / SHAFT_PIECES, (k + 1) / SHAFT_PIECES
        ask = open_[(tmax[open_] >= t0) & (tmin[open_] <= t1)]
        if len(ask) == 0:
            continue
        a0, a1 = _slab_span(pp[:, ask], dd[:, ask], lo[:, ask], hi[:, ask], rr[ask] * t1 + eta)
        met = (a1 >= np.maximum(a0, t0)) & (a0 <= t1)
        found[ask[met]] = True
        open_ = np.setdiff1d(open_, ask[met], assume_unique=True)
    out[pi[found], si[found]] = True
    return out
