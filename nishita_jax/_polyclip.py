"""Batched clipping of convex polygons, in NumPy.

Many polygons are clipped at once, one plane each: the source polygon against
the horizon of each receiving point (the correction to the paper's eq. (14):
only the part of a source above a point's tangent plane lights it), against
the planes of shadow volumes (paper appendix, Fig. 6), mesh cells against
faces, and (in 2-D, in a face's own coordinates) the mesh's cells against
patches and solids' footprints.  Polygons of different lengths share one
padded array:

* ``poly``  (N, m, d), d = 3 or 2: polygon k is ``poly[k, :count[k]]``,
  vertices in order;
* ``count`` (N,) int: its number of vertices, 0 for an empty polygon.

Slots past ``count[k]`` hold a copy of the first vertex (or zeros when the
polygon is empty), never NaN, so that any arithmetic on the whole array stays
finite (and sums over all slots with wrap-around, such as a shoelace area,
are exact).  The clipping is Sutherland-Hodgman with the loop over the m
vertex slots and every polygon handled at once; a convex polygon cut by one
plane gains at most one vertex, so the output has m + 1 slots.  Its core,
`clip_by_values`, sees only each vertex's signed value on the plane, so one
implementation serves planes in 3-D (`clip_halfspace`), lines in 2-D
(`clip_halfplane`) and single polygons (`nishita_jax.geometry.clip_polygon`).
"""

from __future__ import annotations

import numpy as np

from ._types import Bool, Float, Int, NDArray
from .errors import ArgumentError

__all__ = [
    "pad_polygons",
    "padded_edges",
    "clip_by_values",
    "clip_halfspace",
    "clip_halfspaces",
    "clip_halfplane",
    "polygon_area_batch",
    "polygon_normal_batch",
]


def _check(poly: NDArray, count: NDArray, dim: int = 3) -> tuple[NDArray, NDArray]:
    poly = np.asarray(poly, dtype=np.float64)
    count = np.asarray(count)
    if poly.ndim != 3 or poly.shape[2] != dim:
        raise ArgumentError(f"padded polygons must have shape (N, m, {dim}), got {poly.shape}")
    if count.shape != poly.shape[:1]:
        raise ArgumentError(f"count must have shape ({poly.shape[0]},), got {count.shape}")
    if not np.issubdtype(count.dtype, np.integer):
        raise ArgumentError("count must be an integer array")
    if np.any(count < 0) or np.any(count > poly.shape[1]):
        raise ArgumentError(f"every count must lie in [0, {poly.shape[1]}]")
    return poly, count.astype(np.int64)


def pad_polygons(
    polygons: list[Float[NDArray, "_m d"]], slots: int | None = None
) -> tuple[Float[NDArray, "N m d"], Int[NDArray, " N"]]:
    """Stack polygons of different lengths (all (m_k, 3), or all (m_k, 2)) into the padded form."""
    m = max([len(p) for p in polygons] + [0]) if slots is None else int(slots)
    dim = np.shape(polygons[0])[-1] if len(polygons) and np.ndim(polygons[0]) == 2 else 3
    out = np.zeros((len(polygons), max(m, 1), dim))
    count = np.zeros(len(polygons), dtype=np.int64)
    for k, p in enumerate(polygons):
        p = np.asarray(p, dtype=np.float64).reshape(-1, dim)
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
    poly: Float[NDArray, "N m 3"], count: Int[NDArray, " N"], plane: Float[NDArray, "N 4"] | Float[NDArray, " 4"]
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
    plane = np.broadcast_to(np.asarray(plane, dtype=np.float64), (poly.shape[0], 4))
    s = np.einsum("nmk,nk->nm", poly, plane[:, :3]) + plane[:, 3:4]
    return _clip_where_cut(poly, count, s)


def clip_halfplane(
    poly: Float[NDArray, "N m 2"], count: Int[NDArray, " N"], line: Float[NDArray, "N 3"] | Float[NDArray, " 3"]
) -> tuple[Float[NDArray, "N m+1 2"], Int[NDArray, " N"]]:
    """The 2-D `clip_halfspace`: keep the part of each polygon where line[0] x + line[1] y + line[2] <= 0.

    poly (N, m, 2) float padded convex polygons, count (N,) int, line (N, 3)
    float (or (3,), broadcast).  Returns (N, m + 1, 2) padded polygons and
    (N,) counts, with the same rules as `clip_halfspace`.
    """
    poly, count = _check(poly, count, dim=2)
    line = np.broadcast_to(np.asarray(line, dtype=np.float64), (poly.shape[0], 3))
    s = poly[..., 0] * line[:, :1] + poly[..., 1] * line[:, 1:2] + line[:, 2:3]
    return _clip_where_cut(poly, count, s)


def _clip_where_cut(poly: NDArray, count: NDArray, s: NDArray) -> tuple[NDArray, NDArray]:
    """`clip_by_values` for the polygons the plane cuts; the others are kept or emptied whole."""
    n, m, _ = poly.shape
    used = np.arange(m)[None, :] < count[:, None]
    any_in = np.any(used & (s <= 0.0), axis=1)
    any_out = np.any(used & (s > 0.0), axis=1)
    # most polygons lie wholly on one side (a source above a point's horizon):
    # only the others go through Sutherland-Hodgman
    new_count = np.where(any_out | (count < 3), 0, count)
    out = np.concatenate([poly, poly[:, :1]], axis=1)
    cut = np.flatnonzero(any_in & any_out)
    if len(cut):
        out[cut], new_count[cut] = clip_by_values(poly[cut], count[cut], s[cut])
    return _pad(out, new_count), new_count


def _pad(out: NDArray, count: NDArray) -> NDArray:
    # slots past count repeat vertex 0 (zeros for an empty polygon): the module's convention
    slot = np.arange(out.shape[1])
    filler = np.where((count > 0)[:, None], out[:, 0], 0.0)
    return np.where((slot[None, :] < count[:, None])[..., None], out, filler[:, None, :])


def clip_by_values(
    poly: Float[NDArray, "N m d"], count: Int[NDArray, " N"], s: Float[NDArray, "N m"]
) -> tuple[Float[NDArray, "N m+1 d"], Int[NDArray, " N"]]:
    """Sutherland-Hodgman of each padded convex polygon against the half-space s <= 0.

    poly:  (N, m, d) float, padded convex polygons in any dimension d
    count: (N,) int, vertices used per polygon
    s:     (N, m) float, the plane's (or line's) signed value at each vertex
           slot; slots past count are not read

    The clipper needs no more than the value at each vertex: the crossing on
    edge a -> b is ``a + t (b - a)`` with ``t = s_a / (s_a - s_b)``.  Returns
    (N, m + 1, d) padded polygons (slots past the count repeat vertex 0) and
    (N,) counts, 0 where fewer than 3 vertices remain.  Vertices with
    s <= 0 are kept in order, each followed by the crossing on its outgoing
    edge where the edge's ends lie strictly on opposite sides.
    """
    poly = np.asarray(poly, dtype=np.float64)
    count = np.asarray(count, dtype=np.int64)
    s = np.asarray(s, dtype=np.float64)
    if poly.ndim != 3 or count.shape != poly.shape[:1] or s.shape != poly.shape[:2]:
        raise ArgumentError(f"clip_by_values: poly (N, m, d), count (N,) and s (N, m) do not fit: {poly.shape}, {count.shape}, {s.shape}")
    n, m, d = poly.shape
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

    cand = np.stack([poly, x], axis=2).reshape(n, 2 * m, d)
    keep = np.stack([inside, crossing], axis=2).reshape(n, 2 * m)
    pos = np.cumsum(keep, axis=1) - 1
    # dropped candidates all go to one spare slot past the end
    target = np.where(keep, np.minimum(pos, m), m + 1)
    out = np.zeros((n, m + 2, d))
    rows = np.broadcast_to(np.arange(n)[:, None], target.shape)
    # later writes win, so an (impossible for convex input) overflow beyond
    # m + 1 vertices keeps the first m vertices and the last one
    out[rows, target] = cand
    new_count = np.minimum(keep.sum(axis=1), m + 1)
    new_count = np.where(new_count >= 3, new_count, 0)
    return _pad(out[:, : m + 1], new_count), new_count


def clip_halfspaces(
    poly: Float[NDArray, "N m 3"], count: Int[NDArray, " N"], planes: Float[NDArray, "N P 4"] | Float[NDArray, "P 4"]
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
