"""Points closer than a radius, by a uniform grid of cells in NumPy.

What the near field, the gathers and the job estimate ask of a k-d tree is
one fixed radius over a few thousand points: a grid of cells one radius wide
answers that with sorts and searches, and spares every command the import of
scipy.spatial (0.8 s of a cold start on a 2-core machine, more than the
queries it served). Results are the same pairs as ``cKDTree``'s
(``query_pairs``, ``sparse_distance_matrix``: distance <= r), in
lexicographic order; `close_pairs` gives the near field's pairs, and their
number for a job's estimate, by the same rule.
"""

from __future__ import annotations

from typing import Iterator

import numpy as np

from ._types import Float, Int, NDArray

__all__ = ["close_pairs", "pairs_between", "pairs_within"]

#: cells per axis at most: the keys of three axes fit in 63 bits (a radius far
#: below the points' spread gets wider cells: still right, only more candidates)
_MAX_CELLS = 1 << 20

#: candidate pairs per block of queries (`_candidates`): about 24 bytes each, and their filters
_BLOCK_CANDIDATES = 1 << 22

_OFFSETS = np.stack(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij"), axis=-1).reshape(-1, 3)
#: the cell itself and the 13 neighbours after it in (x, y, z) order: every unordered pair of points in
#: neighbouring cells is met once, from the earlier cell (or, in one cell, as i < j)
_HALF = _OFFSETS[13:]


def _cells(a: Float[NDArray, "n 3"], b: Float[NDArray, "m 3"], r: float) -> tuple[Int[NDArray, "n 3"], Int[NDArray, "m 3"]]:
    """Integer cell coordinates (>= 1, so that a neighbour -1 stays >= 0) of both point sets."""
    lo = np.minimum(a.min(axis=0), b.min(axis=0))
    hi = np.maximum(a.max(axis=0), b.max(axis=0))
    h = max(r, float((hi - lo).max()) / (_MAX_CELLS - 4), np.finfo(np.float64).tiny)
    return (np.floor((a - lo) / h).astype(np.int64) + 1, np.floor((b - lo) / h).astype(np.int64) + 1)


def _key(c: Int[NDArray, "k 3"]) -> Int[NDArray, " k"]:
    return (c[:, 0] << 42) | (c[:, 1] << 21) | c[:, 2]


def _candidates(a: Float[NDArray, "n 3"], b: Float[NDArray, "m 3"], r: float, *, half: bool = False
                ) -> Iterator[tuple[Int[NDArray, " k"], Int[NDArray, " k"], Float[NDArray, " k"]]]:
    """(i, j, squared distance) of every a_i, b_j in neighbouring cells (a superset), in blocks of
    consecutive i holding about _BLOCK_CANDIDATES pairs each: the candidates are several times the
    pairs kept, and a floor's 6.7 million near pairs held 1.2 GiB of them at once.

    half (b is a): each unordered pair once, from `_HALF`'s 14 cells instead of 27, with i < j
    within a cell; (i, j) then comes in either order."""
    ca, cb = _cells(a, b, r)
    kb = _key(cb)
    order = np.argsort(kb, kind="stable")
    kb = kb[order]
    offsets = _HALF if half else _OFFSETS
    # each query point against the points of its neighbouring cells
    keys = _key((ca[:, None, :] + offsets[None]).reshape(-1, 3))
    start = np.searchsorted(kb, keys, side="left")
    count = np.searchsorted(kb, keys, side="right") - start
    if half:
        # in its own cell (offset 0, the first), a point meets only those sorted after it
        rank = np.empty(len(a), np.int64)
        rank[order] = np.arange(len(a))
        own = np.arange(0, len(keys), len(offsets))
        count[own] = start[own] + count[own] - rank - 1
        start[own] = rank + 1
    per_query = np.cumsum(count.reshape(len(a), len(offsets)).sum(axis=1))
    cuts = np.searchsorted(per_query, np.arange(_BLOCK_CANDIDATES, int(per_query[-1]) if len(a) else 0, _BLOCK_CANDIDATES))
    bounds = np.unique(np.concatenate([[0], cuts + 1, [len(a)]])) if len(a) else np.zeros(1, np.int64)
    for q0, q1 in zip(bounds[:-1], bounds[1:]):
        s, c = start[q0 * len(offsets):q1 * len(offsets)], count[q0 * len(offsets):q1 * len(offsets)]
        nonempty = np.flatnonzero(c)
        s, c = s[nonempty], c[nonempty]
        total = int(c.sum())
        qi = q0 + np.repeat(nonempty // len(offsets), c)
        first = np.repeat(s - (np.cumsum(c) - c), c)
        qj = order[first + np.arange(total)]
        yield qi, qj, _distance(a, b, qi, qj, square=True)


def _distance(a: Float[NDArray, "n 3"], b: Float[NDArray, "m 3"], i: Int[NDArray, " k"], j: Int[NDArray, " k"], *,
              square: bool = False) -> Float[NDArray, " k"]:
    """|a_i - b_j| (or its square) per pair, by coordinate: a gather of rows (a[i]) is ten
    times slower than three gathers of contiguous columns."""
    at, bt = np.ascontiguousarray(a.T), np.ascontiguousarray(b.T)
    d2 = (at[0][i] - bt[0][j]) ** 2 + (at[1][i] - bt[1][j]) ** 2 + (at[2][i] - bt[2][j]) ** 2
    return d2 if square else np.sqrt(d2)


def pairs_between(a: Float[NDArray, "n 3"], b: Float[NDArray, "m 3"], r: float
                  ) -> tuple[Int[NDArray, " p"], Int[NDArray, " p"], Float[NDArray, " p"]]:
    """(i, j, distance) for every a_i, b_j with |a_i - b_j| <= r, sorted by (i, j)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 3)
    if len(a) == 0 or len(b) == 0 or not r >= 0.0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    parts = []
    for qi, qj, d2 in _candidates(a, b, float(r)):
        # the square (a cheap superset first), then the distance itself against r
        near = d2 <= r * r * (1.0 + 1e-12)
        qi, qj = qi[near], qj[near]
        d = _distance(a, b, qi, qj)
        keep = d <= r
        qi, qj, d = qi[keep], qj[keep], d[keep]
        # qi runs in order already, block after block: sort each row's j only
        o = np.lexsort((qj, qi))
        parts.append((qi[o], qj[o], d[o]))
    return tuple(np.concatenate(x) for x in zip(*parts)) if parts else (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))


def _unordered(p: Float[NDArray, "n 3"], r: float) -> Iterator[tuple[Int[NDArray, " k"], Int[NDArray, " k"], Float[NDArray, " k"]]]:
    """(i, j, distance), i < j, of the pairs of `p` within about r (the square against r first, a cheap
    superset; the caller's own test on the distance decides), block by block, each pair once."""
    for qi, qj, d2 in _candidates(p, p, r, half=True):
        near = d2 <= r * r * (1.0 + 1e-12)
        qi, qj = qi[near], qj[near]
        yield np.minimum(qi, qj), np.maximum(qi, qj), _distance(p, p, qi, qj)


def pairs_within(points: Float[NDArray, "n 3"], r: float) -> Int[NDArray, "p 2"]:
    """(p, 2) pairs i < j of `points` with |x_i - x_j| <= r, sorted (as ``cKDTree.query_pairs``), half the
    candidates of `pairs_between`."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) < 2 or not r >= 0.0:
        return np.zeros((0, 2), np.int64)
    kept = [(i[d <= r], j[d <= r]) for i, j, d in _unordered(p, float(r))]
    i, j = (np.concatenate(x) for x in zip(*kept))
    o = np.lexsort((j, i))
    return np.stack([i[o], j[o]], axis=1)


def close_pairs(points: Float[NDArray, "n 3"], size: Float[NDArray, " n"], c: float, *, count_only: bool = False
                ) -> tuple[Int[NDArray, " m"], Int[NDArray, " m"]] | int:
    """Ordered pairs (i, j), i != j, with |x_i - x_j| < c max(size_i, size_j), each unordered pair tested
    once, i's pairs (sorted) before j's.  count_only: their number, block by block, holding no pair (a
    job's estimate, before it is refused or run)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    size = np.asarray(size, dtype=np.float64).reshape(-1)
    if len(p) < 2:
        return 0 if count_only else (np.zeros(0, np.int64), np.zeros(0, np.int64))
    rows, cols, total = [], [], 0
    for i, j, d in _unordered(p, c * float(size.max())):
        close = d < c * np.maximum(size[i], size[j])
        total += 2 * int(np.count_nonzero(close))
        if not count_only:
            rows.append(i[close])
            cols.append(j[close])
    if count_only:
        return total
    a, b = np.concatenate(rows), np.concatenate(cols)
    o = np.lexsort((b, a))
    a, b = a[o], b[o]
    return np.concatenate([a, b]), np.concatenate([b, a])
