"""The direct light a mesh cell receives, as its mean over the cell where it varies (issue 13).

A mesh point's radiosity stands for its whole cell (eq. 7's A_j), so the
light it emits is the cell's *mean* direct illuminance, not the value at one
sample: a shadow edge across a cell at the back of a shelf made a cell read
fully lit or fully dark, and coarse closed rooms lost 2-16 % of the flux
balance.  Where the direct light at a point differs from that at a grid
neighbour by more than ``VARIES`` of the larger (a shadow or penumbra edge,
a source close to the face, a hot spot; a smooth change that large costs the
centroid under half a percent, its error being of second order), it is
replaced by its mean over
the cell's pieces: each convex piece is cut into triangles from its
centroid, each triangle into 4^level similar ones, and the direct light is
summed over their centroids weighted by area (exact for a linear variation,
converging as the area of a triangle for a shadow edge).  Elsewhere the
centroid's value is that mean to second order and is kept.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ._types import Bool, Float, Int, NDArray
from .mesh import Mesh

__all__ = ["VARIES", "LEVEL", "SPREAD", "DEEP", "DEEP_SHARE", "varying_cells", "cell_triangles", "cell_samples", "cell_means", "mean_direct"]

#: the relative change of the direct light to a grid neighbour above which a cell is integrated
VARIES = 0.25
#: each piece's triangles are cut into 4^LEVEL
LEVEL = 1
#: cells whose samples at LEVEL still spread by more than this (relative to the largest) are
#: sampled again at DEEP: a shadow edge or a source a few centimetres from the face (half its
#: flux in one corner of a cell) ...
SPREAD = 0.5
DEEP = 2
#: ... at most this fraction of the mesh per light, those whose spread times area is largest
#: (what they can get wrong of the flux): a sample of an area source in penumbra costs tens of
#: microseconds
DEEP_SHARE = 0.02


def varying_cells(mesh: Mesh, e0: Float[NDArray, " n"], floor: float) -> Bool[NDArray, " n"]:
    """(n,) bool: points whose direct light differs from a grid neighbour's by more than VARIES (relative, floored)."""
    a, b = mesh.grid_edges.T
    jump = np.abs(e0[a] - e0[b]) > VARIES * np.maximum(np.maximum(e0[a], e0[b]), floor)
    hit = np.zeros(mesh.n, dtype=bool)
    hit[a[jump]] = True
    hit[b[jump]] = True
    # a split node's other points go with the point its grid holds
    return np.isin(mesh.node_groups, mesh.node_groups[hit])


def _split(tris: Float[NDArray, "t 3 3"], level: int) -> Float[NDArray, "u 3 3"]:
    for _ in range(level):
        a, b, d = tris[:, 0], tris[:, 1], tris[:, 2]
        ab, bd, da = 0.5 * (a + b), 0.5 * (b + d), 0.5 * (d + a)
        tris = np.concatenate([np.stack(t, axis=1) for t in ((a, ab, da), (ab, b, bd), (da, bd, d), (ab, bd, da))])
    return tris


def cell_triangles(mesh: Mesh, which: Bool[NDArray, " n"], level: int = LEVEL
                   ) -> tuple[Float[NDArray, "Q 3 3"], Int[NDArray, " Q"], Float[NDArray, " Q"]]:
    """The pieces of the points in `which` as triangles: (triangles, owner point, area), grouped by owner.

    Each convex piece is fanned from its vertex mean and each triangle cut into
    4^level similar ones; the triangles keep the piece's orientation (they
    emit to the same side) and tile it exactly.
    """
    ks = np.flatnonzero(which[mesh.piece_owner])
    ks = ks[np.argsort(mesh.piece_owner[ks], kind="stable")]
    tris, own = [np.zeros((0, 3, 3))], [np.zeros(0, np.int64)]
    for m in np.unique(mesh.piece_counts[ks]):
        sel = ks[mesh.piece_counts[ks] == m]
        poly = mesh.piece_polygons[sel, :m]
        c = poly.mean(axis=1, keepdims=True)
        t = np.stack([np.broadcast_to(c, poly.shape), poly, np.roll(poly, -1, axis=1)], axis=2).reshape(-1, 3, 3)
        t = _split(t, level)
        # _split lays the 4 children of all triangles block by block: owner repeats alike
        tris.append(t)
        own.append(np.tile(np.repeat(mesh.piece_owner[sel], m), 4**level))
    tri, owner = np.concatenate(tris), np.concatenate(own)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    keep = area > 0.0
    tri, owner, area = tri[keep], owner[keep], area[keep]
    order = np.argsort(owner, kind="stable")
    return tri[order], owner[order], area[order]


def cell_samples(mesh: Mesh, which: Bool[NDArray, " n"], level: int = LEVEL
                 ) -> tuple[Float[NDArray, "Q 3"], Int[NDArray, " Q"], Float[NDArray, " Q"]]:
    """Sample points over the pieces of the points in `which`: (triangle centroids, owner point, area weight)."""
    tri, owner, area = cell_triangles(mesh, which, level)
    return tri.mean(axis=1), owner, area


def cell_means(per_light: Float[NDArray, "L n"], samples: Float[NDArray, "L Q"], owner: Int[NDArray, " Q"],
               weight: Float[NDArray, " Q"]) -> Float[NDArray, "L n"]:
    """per_light with the columns of the sampled points replaced by their area-weighted sample means."""
    out = np.array(per_light, dtype=np.float64, copy=True)
    if len(owner) == 0:
        return out
    n = out.shape[1]
    total = np.bincount(owner, weight, minlength=n)
    hit = total > 0.0
    for light in range(out.shape[0]):
        s = np.bincount(owner, weight * samples[light], minlength=n)
        out[light, hit] = s[hit] / total[hit]
    return out


def mean_direct(mesh: Mesh, per_light: Float[NDArray, "L n"],
                direct_at: Callable[[int, Float[NDArray, "Q 3"], Int[NDArray, " Q"]], Float[NDArray, " Q"]]
                ) -> Float[NDArray, "L n"]:
    """per_light (the direct light at the mesh points) with each varying cell's value its mean over the cell.

    direct_at(light, points, owner) gives one light's direct light at points
    on the pieces of mesh points `owner`.  Each light is integrated where
    its own light varies, so that a light's share does not depend on the
    others (the result stays linear in the sources), and only there (a
    sample of an area source in penumbra costs tens of microseconds).
    Cells are sampled at LEVEL, and those whose samples still spread by
    more than SPREAD at DEEP (at most DEEP_SHARE of the mesh).
    """
    out = np.array(per_light, dtype=np.float64, copy=True)
    for light in range(out.shape[0]):
        e0 = out[light]
        which = varying_cells(mesh, e0, 1e-3 * float(e0.max(initial=0.0)))
        for level in (LEVEL, DEEP):
            if not which.any():
                break
            pts, own, wts = cell_samples(mesh, which, level)
            at = np.asarray(direct_at(light, pts, own), dtype=np.float64).reshape(len(own))
            out[light] = cell_means(out[light][None], at[None], own, wts)[0]
            hi, lo = np.zeros(mesh.n), np.full(mesh.n, np.inf)
            np.maximum.at(hi, own, at)
            np.minimum.at(lo, own, at)
            spread = np.where(which & (hi > 0.0), hi - lo, 0.0)
            which = spread > SPREAD * hi
            cap = max(1, int(DEEP_SHARE * mesh.n))
            if which.sum() > cap:
                # near ties all go in (a symmetric room has equal scores that rounding reorders: the
                # choice must not depend on the unit)
                score = spread * mesh.area
                which &= score >= (1.0 - 1e-9) * np.sort(score[which])[-cap]
    return out
