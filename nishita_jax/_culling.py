"""Culling codes of `nishita_jax.visibility`: which pairs of points need no segment test.

A pair (i, j) is skipped if, for every solid, the segment's bounding box
misses the solid's (both ends on the outer side of one of its six slab
planes: a bitwise AND of per-point outcodes, Cohen-Sutherland style) or the
solid lies behind the tangent plane of either point (paper §3.2, step 2).
Per point, each solid has one byte: 6 slab bits and a "behind" bit; 8 solids
share a uint64 word, so that a pair is culled by a few word operations
whatever the number of solids.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ._types import Bool, Float, Int, NDArray, UInt
from .geometry import ConvexPolyhedron

__all__ = ["outcodes", "behind_codes", "all_culled"]

# bit masks of the per-solid bytes in a word
_OUTCODE_MASK = np.uint64(0x3F3F3F3F3F3F3F3F)
_BEHIND_BIT = 6
_LOW7 = np.uint64(0x7F7F7F7F7F7F7F7F)
_HIGH = np.uint64(0x8080808080808080)


def outcodes(bounds: Float[NDArray, "P 2 3"], points: Float[NDArray, "m 3"]) -> UInt[NDArray, "m W"]:
    """(m, ceil(P/8)) uint64: per point and solid, 6 bits, which side of each of the solid's
    slab planes it lies on.  Solid k occupies byte k % 8 of word k // 8; unused bytes
    are all ones (always culled)."""
    nw = (len(bounds) + 7) // 8
    codes = np.full((len(points), nw), _OUTCODE_MASK, dtype=np.uint64)
    for k in range(len(bounds)):
        lo, hi = bounds[k]
        c = np.zeros(len(points), dtype=np.uint64)
        for axis in range(3):
            c |= (points[:, axis] < lo[axis]).astype(np.uint64) << np.uint64(2 * axis)
            c |= (points[:, axis] > hi[axis]).astype(np.uint64) << np.uint64(2 * axis + 1)
        w, byte = divmod(k, 8)
        codes[:, w] &= ~(np.uint64(0xFF) << np.uint64(8 * byte))
        codes[:, w] |= c << np.uint64(8 * byte)
    return codes


def behind_codes(
    polyhedra: Sequence[ConvexPolyhedron], points: Float[NDArray, "m 3"], normals: Float[NDArray, "m 3"], on_occluder: float
) -> UInt[NDArray, "m W"]:
    """(m, ceil(P/8)) uint64: per point and solid, bit 6 of the solid's byte, the solid lies
    behind the point's tangent plane (no vertex more than on_occluder, a length, in front of it)."""
    nw = (len(polyhedra) + 7) // 8
    bits = np.zeros((len(points), nw), dtype=np.uint64)
    offset = np.einsum("ij,ij->i", normals, points)
    for k, p in enumerate(polyhedra):
        support = np.max(p.vertices @ normals.T, axis=0) - offset
        w, byte = divmod(k, 8)
        bits[:, w] |= (support <= on_occluder).astype(np.uint64) << np.uint64(8 * byte + _BEHIND_BIT)
    return bits


def all_culled(
    codes_i: UInt[NDArray, "t W"], codes_j: UInt[NDArray, "m W"], behind_i: UInt[NDArray, "t W"] | None, behind_j: UInt[NDArray, "m W"]
) -> Bool[NDArray, "t m"]:
    """(t, m) bool: every solid is culled for the pair (i, j), i.e. every solid's byte of
    (code_i & code_j) | behind_i | behind_j is non-zero."""
    out = None
    for w in range(codes_i.shape[1]):
        x = codes_i[:, w, None] & codes_j[None, :, w]
        x |= behind_j[None, :, w]
        if behind_i is not None:
            x |= behind_i[:, w, None]
        # a byte is non-zero iff adding 0x7f to its low 7 bits, or the byte itself, sets bit 7
        x = ((x & _LOW7) + _LOW7) | x
        culled = (x & _HIGH) == _HIGH
        out = culled if out is None else out & culled
    return out
