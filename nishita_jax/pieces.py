"""Convex pieces in a face's plane, in 2-D and vectorised: what a mesh point stands for.

The mesh (`nishita_jax.mesh`) works in each face's own axes (``eu``, ``ev``):
a point's dual cell is a rectangle around its node, clipped to the face
(`intersect`), split into each material's region (a patch, less the later
patches), less the footprints of covering solids (`subtract`).  Every such
set is a union of disjoint convex polygons, held as a `Pieces` batch with
each polygon relative to its owner node so that coordinates stay small (the
digits of a node far from the origin are not spent on every vertex).

A half-plane is a row ``(a, b, c)``, ``a x + b y + c <= 0`` with (a, b) a
unit vector; the clipping itself is `nishita_jax._polyclip.clip_by_values`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._polyclip import clip_by_values
from ._types import Bool, Float, Int, NDArray

__all__ = [
    "Pieces",
    "empty_pieces",
    "concat",
    "clip",
    "clip_polygon_2d",
    "polygon_lines",
    "local_lines",
    "intersect",
    "subtract",
    "overlaps",
    "area_2d",
    "components",
]


@dataclasses.dataclass(frozen=True, eq=False)
class Pieces:
    """A batch of convex polygons in 2-D, each relative to its owner node.

    verts (P, K, 2), counter-clockwise, padded by repeating vertex 0 (so that
    sums over all K slots with wrap-around give exact areas); count (P,);
    owner (P,) node; tag (P,) material slot.
    """

    verts: Float[NDArray, "P K 2"]
    count: Int[NDArray, " P"]
    owner: Int[NDArray, " P"]
    tag: Int[NDArray, " P"]

    def __len__(self) -> int:
        return int(self.count.shape[0])

    def select(self, mask: Bool[NDArray, " P"]) -> "Pieces":
        return Pieces(self.verts[mask], self.count[mask], self.owner[mask], self.tag[mask])

    def areas(self) -> Float[NDArray, " P"]:
        x, y = self.verts[..., 0], self.verts[..., 1]
        xn, yn = _next(x), _next(y)
        return 0.5 * np.sum(x * yn - xn * y, axis=1)

    def centroids(self) -> Float[NDArray, "P 2"]:
        x, y = self.verts[..., 0], self.verts[..., 1]
        xn, yn = _next(x), _next(y)
        cross = x * yn - xn * y
        a = 0.5 * np.sum(cross, axis=1)
        safe = np.where(a > 0.0, a, 1.0)
        c = np.stack([np.sum((x + xn) * cross, axis=1), np.sum((y + yn) * cross, axis=1)], axis=1) / (6.0 * safe[:, None])
        # an empty piece has no centroid; its first vertex is as good as any
        return np.where((a > 0.0)[:, None], c, self.verts[:, 0])

    def bbox(self) -> Float[NDArray, "P 4"]:
        lo = self.verts.min(axis=1)
        hi = self.verts.max(axis=1)
        return np.concatenate([lo, hi], axis=1)

    def contain_origin(self, tol: float) -> Bool[NDArray, " P"]:
        """(P,) bool: the owner node (the local origin) lies in the closed piece, within tol."""
        v = self.verts
        d = _next(v) - v
        # cross(d, 0 - v) >= -tol |d|; padding edges have d = 0 and pass
        cross = -(d[..., 0] * v[..., 1] - d[..., 1] * v[..., 0])
        return np.all(cross >= -tol * np.hypot(d[..., 0], d[..., 1]), axis=1) & (self.count >= 3)


def _next(a: NDArray) -> NDArray:
    # the next vertex along axis 1, wrapping round (np.roll, without its overhead)
    return np.concatenate((a[:, 1:], a[:, :1]), axis=1)


def empty_pieces() -> Pieces:
    return Pieces(np.zeros((0, 3, 2)), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64))


def concat(parts: list[Pieces]) -> Pieces:
    parts = [p for p in parts if len(p)]
    if not parts:
        return empty_pieces()
    k = max(p.verts.shape[1] for p in parts)
    verts = []
    for p in parts:
        pad = k - p.verts.shape[1]
        verts.append(np.concatenate([p.verts, np.repeat(p.verts[:, :1], pad, axis=1)], axis=1) if pad else p.verts)
    return Pieces(
        np.concatenate(verts),
        np.concatenate([p.count for p in parts]),
        np.concatenate([p.owner for p in parts]),
        np.concatenate([p.tag for p in parts]),
    )


def clip(pieces: Pieces, lines: Float[NDArray, "P 3"]) -> Pieces:
    """Each piece's part with a x + b y + c <= 0 (Sutherland-Hodgman, all pieces at once).

    Empty results are dropped.
    """
    if not len(pieces):
        return pieces
    v = pieces.verts
    s = v[..., 0] * lines[:, :1] + v[..., 1] * lines[:, 1:2] + lines[:, 2:3]
    # padding repeats vertex 0, so it never adds an outside vertex
    cut = np.any(s > 0.0, axis=1)
    if not np.any(cut):
        return pieces
    if not np.all(cut):
        return concat([pieces.select(~cut), _clip_all(pieces.select(cut), s[cut])])
    return _clip_all(pieces, s)


def _clip_all(pieces: Pieces, s: Float[NDArray, "P K"]) -> Pieces:
    # the package's one Sutherland-Hodgman, on the lines' values at the vertices
    verts, count = clip_by_values(pieces.verts, pieces.count, s)
    live = count > 0
    if not np.any(live):
        return empty_pieces()
    res = Pieces(verts, count, pieces.owner, pieces.tag).select(live)
    return dataclasses.replace(res, verts=res.verts[:, : int(res.count.max())])


def polygon_lines(poly: Float[NDArray, "m 2"]) -> Float[NDArray, "m 3"]:
    """Half-planes a x + b y + c <= 0 (unit (a, b)) whose intersection is a CCW convex polygon."""
    d = np.roll(poly, -1, axis=0) - poly
    length = np.hypot(d[:, 0], d[:, 1])
    ok = length > 0.0
    d, q, length = d[ok], poly[ok], length[ok]
    n = np.stack([d[:, 1], -d[:, 0]], axis=1) / length[:, None]
    return np.concatenate([n, -(n * q).sum(axis=1, keepdims=True)], axis=1)


def local_lines(line: Float[NDArray, " 3"], centres: Float[NDArray, "P 2"]) -> Float[NDArray, "P 3"]:
    # a line in face coordinates, seen from each piece's owner node
    out = np.empty((len(centres), 3))
    out[:, :2] = line[:2]
    out[:, 2] = line[2] + centres @ line[:2]
    return out


def clip_polygon_2d(poly: Float[NDArray, "m 2"], lines: Float[NDArray, "L 3"]) -> Float[NDArray, "k 2"] | None:
    pieces = Pieces(poly[None], np.array([len(poly)]), np.zeros(1, np.int64), np.zeros(1, np.int64))
    for line in lines:
        pieces = clip(pieces, line[None])
        if not len(pieces):
            return None
    return pieces.verts[0, : pieces.count[0]]


def intersect(pieces: Pieces, poly: Float[NDArray, "m 2"], centres: Float[NDArray, "N 2"]) -> Pieces:
    """Pieces clipped to a convex polygon (face coordinates); pieces off its bounding box are dropped."""
    pieces = pieces.select(overlaps(pieces, poly, centres))
    for line in polygon_lines(poly):
        pieces = clip(pieces, local_lines(line, centres[pieces.owner]))
    return pieces


def subtract(pieces: Pieces, poly: Float[NDArray, "m 2"], centres: Float[NDArray, "N 2"], min_area: float) -> Pieces:
    """Pieces minus a convex polygon, as disjoint convex pieces.

    P minus H is the union over H's edges k of P clipped to the outside of
    edge k and the inside of edges 0..k-1.
    """
    hit = overlaps(pieces, poly, centres)
    if not np.any(hit):
        return pieces
    out = [pieces.select(~hit)]
    current = pieces.select(hit)
    for line in polygon_lines(poly):
        lines = local_lines(line, centres[current.owner])
        outside = clip(current, -lines)
        out.append(outside.select(outside.areas() > min_area))
        current = clip(current, lines)
        if not len(current):
            break
    return concat(out)


def overlaps(pieces: Pieces, poly: Float[NDArray, "m 2"], centres: Float[NDArray, "N 2"]) -> Bool[NDArray, " P"]:
    box = pieces.bbox()
    c = centres[pieces.owner]
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    return np.all(box[:, :2] + c < hi, axis=1) & np.all(box[:, 2:] + c > lo, axis=1)


def area_2d(poly: Float[NDArray, "m 2"]) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _adjacent(a: Float[NDArray, "k 2"], b: Float[NDArray, "l 2"], tol: float) -> bool:
    """Do two convex pieces share a stretch of boundary longer than tol?"""
    for p, q in zip(a, np.roll(a, -1, axis=0)):
        d = q - p
        length = float(np.hypot(*d))
        if length <= tol:
            continue
        u = d / length
        # b's vertices on the line of this edge: their positions along it
        off = (b - p) @ np.array([-u[1], u[0]])
        t = (b - p) @ u
        for i in range(len(b)):
            j = (i + 1) % len(b)
            if abs(off[i]) <= tol and abs(off[j]) <= tol:
                lo, hi = max(0.0, min(t[i], t[j])), min(length, max(t[i], t[j]))
                if hi - lo > tol:
                    return True
    return False


def components(pieces: Pieces, group: Int[NDArray, " P"], tol: float) -> Int[NDArray, " P"]:
    """(P,) a label per piece, equal for pieces of one group that are joined through shared edges.

    A solid resting on a face across a cell cuts the cell into parts that
    see different light (the wall inside a shelf and above it): they are
    kept apart so that each part's point samples its own side.
    """
    label = np.arange(len(pieces))
    order = np.argsort(group, kind="stable")
    g = group[order]
    starts = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
    ends = np.r_[starts[1:], len(g)]
    for s0, e0 in zip(starts, ends):
        if e0 - s0 < 2:
            continue
        idx = order[s0:e0]
        polys = [pieces.verts[k, : pieces.count[k]] for k in idx]
        parent = list(range(len(idx)))

        def find(x: int) -> int:
            while parent[x] != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            return x

        for i in range(len(idx)):
            for j in range(i + 1, len(idx)):
                if find(i) != find(j) and _adjacent(polys[i], polys[j], tol):
                    parent[find(i)] = find(j)
        label[idx] = idx[[find(i) for i in range(len(idx))]]
    return label
