"""Batched clipping of convex polygons, in NumPy.

Many polygons are clipped at once, one plane each: the source polygon against
the horizon of each receiving point (the correction to the paper's eq. (14):
only the part of a source above a point's tangent plane lights it), against
the planes of shadow volumes (paper appendix, Fig. 6), mesh cells against
faces.  Polygons of different lengths share one padded array:

* ``poly``  (N, m, 3): polygon k is ``poly[k, :count[k]]``, vertices in order;
* ``count`` (N,) int: its number of vertices, 0 for an empty polygon.

Slots past ``count[k]`` hold a copy of the first vertex (or zeros when the
polygon is empty), never NaN, so that any arithmetic on the whole array stays
finite.  The clipping is Sutherland-Hodgman with the loop over the m vertex
slots and every polygon handled at once; a convex polygon cut by one plane
gains at most one vertex, so the output has m + 1 slots.
"""

from __future__ import annotations

import numpy as np

from ._types import Bool, Float, Int, NDArray
from .errors import ArgumentError

__all__ = [
    "pad_polygons",
    "padded_edges",
    "clip_halfspace",
    "clip_halfspaces",
    "polygon_area_batch",
    "polygon_normal_batch",
]


def _check(poly: NDArray, count: NDArray) -> tuple[NDArray, NDArray]:
    poly = np.asarray(poly, dtype=np.float64)
    count = np.asarray(count)
    if poly.ndim != 3 or poly.shape[2] != 3:
        raise ArgumentError(f"padded polygons must have shape (N, m, 3), got {poly.shape}")
    if count.shape != poly.shape[:1]:
        raise ArgumentError(f"count must have shape ({poly.shape[0]},), got {count.shape}")
    if not np.issubdtype(count.dtype, np.integer):
        raise ArgumentError("count must be an integer array")
    if np.any(count < 0) or np.any(count > poly.shape[1]):
        raise ArgumentError(f"every count must lie in [0, {poly.shape[1]}]")
    return poly, count.astype(np.int64)


def pad_polygons(
    polygons: list[Float[NDArray, "m_k 3"]], slots: int | None = None
) -> tuple[Float[NDArray, "N m 3"], Int[NDArray, " N"]]:
    """Stack polygons of different lengths into the padded form."""
    m = max([len(p) for p in polygons] + [0]) if slots is None else int(slots)
    out = np.zeros((len(polygons), max(m, 1), 3))
    count = np.zeros(len(polygons), dtype=np.int64)
    for k, p in enumerate(polygons):
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        if len(p) > m:
            raise ArgumentError(f"polygon {k} has {len(p)} vertices, more than the {m} slots")
        if len(p):
            out[k, : len(p)] = p
            out[k, len(p):] = p[0]
        count[k] = len(p)
    return out, count


def padded_edges(
    poly: Float[NDArray, "N m 3"], count: Int[NDArray, " N"]
) -> tuple[Float[NDArray, "N m 3"], Float[NDArray, "N m 3"], Bool[NDArray, "N m"]]:
    """The directed edges a -> b of each padded polygon, and which slots are edges.

    Edge i of polygon k runs from vertex i to vertex (i + 1) mod count[k]; for
    slots i >= count[k] (and polygons with fewer than 3 vertices) ``valid`` is
    False and a = b, so a term that vanishes on zero-length edges needs no mask.
    """
    poly, count = _check(poly, count)
    n, m, _ = poly.shape
    idx = np.arange(m)
    nxt = np.where(idx[None, :] + 1 < count[:, None], idx[None, :] + 1, 0)
    b = np.take_along_axis(poly, nxt[..., None], axis=1)
    valid = (idx[None, :] < count[:, None]) & (count[:, None] >= 3)
    a = np.where(valid[..., None], poly, b)
    return a, b, valid


def clip_halfspace(
    poly: Float[NDArray, "N m 3"], count: Int[NDArray, " N"], plane: Float[NDArray, "N 4"]
) -> tuple[Float[NDArray, "N m+1 3"], Int[NDArray, " N"]]:
    """Keep the part of each convex polygon where plane[:3] . x + plane[3] <= 0.

    poly:  (N, m, 3) float, padded convex polygons (see the module docstring)
    count: (N,) int, vertices used per polygon
    plane: (N, 4) float, one plane per polygon (a plane of shape (4,) is
           broadcast to all); its normal need not be unit.

    Returns (N, m + 1, 3) padded polygons and (N,) counts.  A vertex exactly on
    the plane is kept; an edge is cut only where its ends lie strictly on
    opposite sides, so the output never holds a duplicated crossing point.
    A result with fewer than 3 vertices (the polygon only touches the plane)
    is empty: count 0.
    """
    poly, count = _check(poly, count)
    n, m, _ = poly.shape
    plane = np.broadcast_to(np.asarray(plane, dtype=np.float64), (n, 4))
    used = np.arange(m)[None, :] < count[:, None]
    s = np.einsum("nmk,nk->nm", poly, plane[:, :3]) + plane[:, 3:4]
    any_in = np.any(used & (s <= 0.0), axis=1)
    any_out = np.any(used & (s > 0.0), axis=1)
    # most polygons lie wholly on one side (a source above a point's horizon):
    # only the others go through Sutherland-Hodgman
    new_count = np.where(any_out | (count < 3), 0, count)
    out = np.concatenate([poly, poly[:, :1]], axis=1)
    cut = np.flatnonzero(any_in & any_out)
    if len(cut):
        out[cut], new_count[cut] = _sutherland_hodgman(poly[cut], count[cut], s[cut])
    slot = np.arange(m + 1)
    filler = np.where((new_count > 0)[:, None], out[:, 0], 0.0)
    out = np.where((slot[None, :] < new_count[:, None])[..., None], out, filler[:, None, :])
    return out, new_count


def _sutherland_hodgman(poly: NDArray, count: NDArray, s: NDArray) -> tuple[NDArray, NDArray]:
    """Clip to s <= 0, s the plane's value at each vertex; (n, m+1, 3) and counts."""
    n, m, _ = poly.shape
    idx = np.arange(m)
    used = idx[None, :] < count[:, None]
    nxt = np.where(idx[None, :] + 1 < count[:, None], idx[None, :] + 1, 0)
    q = np.take_along_axis(poly, nxt[..., None], axis=1)
    sq = np.take_along_axis(s, nxt, axis=1)
    inside = used & (s <= 0.0)
    crossing = used & (((s < 0.0) & (sq > 0.0)) | ((s > 0.0) & (sq < 0.0)))
    # s - sq is nonzero exactly where the edge crosses; elsewhere t is unused
    t = np.where(crossing, s / np.where(crossing, s - sq, 1.0), 0.0)
    x = poly + t[..., None] * (q - poly)

    cand = np.stack([poly, x], axis=2).reshape(n, 2 * m, 3)
    keep = np.stack([inside, crossing], axis=2).reshape(n, 2 * m)
    pos = np.cumsum(keep, axis=1) - 1
    # dropped candidates all go to one spare slot past the end
    target = np.where(keep, np.minimum(pos, m), m + 1)
    out = np.zeros((n, m + 2, 3))
    rows = np.broadcast_to(np.arange(n)[:, None], target.shape)
    # later writes win, so an (impossible for convex input) overflow beyond
    # m + 1 vertices keeps the first m vertices and the last one
    out[rows, target] = cand
    new_count = np.minimum(keep.sum(axis=1), m + 1)
    return out[:, : m + 1], np.where(new_count >= 3, new_count, 0)


def clip_halfspaces(
    poly: Float[NDArray, "N m 3"], count: Int[NDArray, " N"], planes: Float[NDArray, "N P 4"]
) -> tuple[Float[NDArray, "N m+P 3"], Int[NDArray, " N"]]:
    """Clip each polygon against P planes in turn (keep F <= 0 for all of them)."""
    planes = np.asarray(planes, dtype=np.float64)
    if planes.ndim == 2:
        planes = np.broadcast_to(planes, (np.shape(poly)[0],) + planes.shape)
    for k in range(planes.shape[1]):
        poly, count = clip_halfspace(poly, count, planes[:, k])
    return poly, count


def polygon_normal_batch(
    poly: Float[NDArray, "N m 3"], count: Int[NDArray, " N"]
) -> tuple[Float[NDArray, "N 3"], Float[NDArray, " N"]]:
    """Newell normal (the side from which the vertices run counter-clockwise) and area.

    Returns unit normals (zeros for empty or flat polygons) and areas.
    """
    a, b, valid = padded_edges(poly, count)
    centre = _centroid(poly, count)
    # about the vertex mean, so that a polygon far from the origin keeps its digits
    w = np.cross(a - centre[:, None], b - centre[:, None])
    w = np.where(valid[..., None], w, 0.0).sum(axis=1)
    length = np.linalg.norm(w, axis=1)
    normal = w / np.where(length > 0.0, length, 1.0)[:, None]
    return normal, 0.5 * length


def polygon_area_batch(poly: Float[NDArray, "N m 3"], count: Int[NDArray, " N"]) -> Float[NDArray, " N"]:
    """Area of each padded planar polygon (0 for empty ones)."""
    return polygon_normal_batch(poly, count)[1]


def _centroid(poly: NDArray, count: NDArray) -> NDArray:
    poly, count = _check(poly, count)
    used = np.arange(poly.shape[1])[None, :] < count[:, None]
    total = np.where(used[..., None], poly, 0.0).sum(axis=1)
    return total / np.maximum(count, 1)[:, None]
