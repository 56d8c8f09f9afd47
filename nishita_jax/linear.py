"""A linear radiosity over each cell where a receiver is close to it (issue 13).

The mesh's radiosity is a constant per cell, which a receiver far away
cannot tell from the cell's true variation (the midpoint rule cancels the
linear part), but one next to the cell can: a ceiling sensor in a corner
beside a wall whose light falls towards the corner read 1.6 % high at a
0.2 m mesh, the error first order in the width.  Near a receiver the cell is
therefore cut into triangles (`celldirect.cell_triangles`), each bringing its
exact factor times E at its centroid from `linear_reconstruction`: the
least-squares plane through the cell's point and its grid neighbours of the
same material.  The result is still a linear map of the mesh's E with
geometry-only weights (rho of the neighbours is the cell's own), so nothing
downstream changes: the gather's rows (`linear_near_field`) and the
operator's sparse near-field correction (`linear_operator_near`) only gain
entries on the neighbours.
"""

from __future__ import annotations

import numpy as np

from ._types import Bool, Float, Int, NDArray
from .celldirect import cell_triangles
from .mesh import Mesh
from .neighbours import pairs_between
from .nearfield import NEAR_FIELD_CELLS, PAIR_CHUNK, NearField, mesh_positions, point_polygon_factor
from .visibility import Occluders, pairs_visible, point_ends

__all__ = ["LINEAR_REACH", "linear_reconstruction", "linear_near_field", "linear_operator_near"]

#: mesh pairs closer than this many cell widths take the linear radiosity
#: (farther, the linear part of the cell's light cancels to under 0.3 %)
LINEAR_REACH = 2.0


def linear_reconstruction(mesh: Mesh, which: Int[NDArray, " m"]) -> tuple[Int[NDArray, "m 4"], Float[NDArray, "m 2 4"]]:
    """E near each point `which` as a linear function of its own and its grid neighbours' values.

    Returns (neighbours (m, 4), -1 for none, and M (m, 2, 4)): the gradient of
    E in the point's face axes is ``M @ (E[nb] - E[j])``, the least-squares
    plane through the neighbours of the same material (their actual
    positions: a point moved off its node counts where it stands).  M is 0
    where the neighbours do not span the face (a lone point, a split one):
    E is then the point's constant.
    """
    pos = mesh_positions(mesh)
    a, b = mesh.grid_edges.T
    both = np.concatenate([np.stack([a, b], 1), np.stack([b, a], 1)])
    both = both[mesh.material[both[:, 0]] == mesh.material[both[:, 1]]]
    both = both[np.lexsort((both[:, 1], both[:, 0]))]
    nb = -np.ones((mesh.n, 4), np.int64)
    first = np.searchsorted(both[:, 0], both[:, 0])
    slot = np.arange(len(both)) - first
    ok = slot < 4
    nb[both[ok, 0], slot[ok]] = both[ok, 1]
    nb = nb[which]
    grids = mesh.faces
    eu = np.array([g.eu for g in grids])[mesh.face[which]]
    ev = np.array([g.ev for g in grids])[mesh.face[which]]
    d3 = np.where((nb >= 0)[..., None], pos[np.maximum(nb, 0)] - pos[which][:, None, :], 0.0)
    d = np.stack([np.einsum("mkc,mc->mk", d3, eu), np.einsum("mkc,mc->mk", d3, ev)], axis=2)  # (m, 4, 2)
    dtd = np.einsum("mki,mkj->mij", d, d)
    det = dtd[:, 0, 0] * dtd[:, 1, 1] - dtd[:, 0, 1] ** 2
    size = mesh.cell_size[which]
    good = det > 1e-6 * size**4
    inv = np.zeros_like(dtd)
    safe = np.where(good, det, 1.0)
    inv[:, 0, 0], inv[:, 1, 1] = dtd[:, 1, 1] / safe, dtd[:, 0, 0] / safe
    inv[:, 0, 1] = inv[:, 1, 0] = -dtd[:, 0, 1] / safe
    m_ = np.einsum("mij,mkj->mik", inv, d) * good[:, None, None]
    return nb, m_


#: (receiver, triangle) rows of `_entries` taken at once: each holds about 1 KB of temporaries
#: (the factor's clipping, the weights), so that a block stays near 0.3 GB however many pairs
_ROWS = 1 << 18


def _entries(receivers: Float[NDArray, "S 3"], normals: Float[NDArray, "S 3"], si: Int[NDArray, " m"], pj: Int[NDArray, " m"],
             mesh: Mesh, occluders: Occluders | None, length_scale: float, level: int
             ) -> tuple[Int[NDArray, " k"], Int[NDArray, " k"], Float[NDArray, " k"]]:
    """(row, column, weight) entries, repeats to be added, of receiver si[p] from cell pj[p] with a linear E
    (int32 indices: they are most of a near field's memory)."""
    pos = mesh_positions(mesh)
    cells = np.unique(pj)
    nb, m_ = linear_reconstruction(mesh, cells)
    row_of = np.full(mesh.n, -1, np.int64)
    row_of[cells] = np.arange(len(cells))
    tri, owner, _ = cell_triangles(mesh, np.isin(np.arange(mesh.n), cells), level)
    start = np.searchsorted(owner, np.arange(mesh.n))
    count = np.searchsorted(owner, np.arange(mesh.n), side="right") - start
    centres = tri.mean(axis=1)
    grids = mesh.faces
    eu_of, ev_of = np.array([g.eu for g in grids]), np.array([g.ev for g in grids])
    # each receiver and triangle centre classified once as a segment end (`pairs_visible`)
    shadowed = occluders is not None and not occluders.empty
    both = np.concatenate([receivers, centres]) if shadowed else None
    ends = point_ends(occluders, both, length_scale=length_scale) if shadowed else None
    # pairs in blocks of about _ROWS (pair, triangle) rows: the hull room's 11 million near pairs
    # at once held 4 KB a pair (+4.4 GB a million)
    total = np.cumsum(count[pj])
    cuts = np.searchsorted(total, np.arange(_ROWS, total[-1] if len(total) else 0, _ROWS), side="right")
    own: list[tuple[NDArray, NDArray, NDArray]] = []
    side: list[tuple[NDArray, NDArray, NDArray]] = []
    for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(si)]):
        if b <= a:
            continue
        ps, pc = si[a:b], pj[a:b]
        reps = count[pc]
        pair = np.repeat(np.arange(len(ps)), reps)
        q = start[pc][pair] + np.arange(len(pair)) - np.repeat(np.cumsum(reps) - reps, reps)
        s_of, j_of = ps[pair], pc[pair]
        f = point_polygon_factor(receivers[s_of], normals[s_of], tri[q], np.full(len(q), 3), length_scale=length_scale)
        if shadowed:
            live = np.flatnonzero(f > 0.0)
            seen = pairs_visible(occluders, both, s_of[live], len(receivers) + q[live], length_scale=length_scale, ends=ends)
            f[live[~seen]] = 0.0
        r = row_of[j_of]
        d = centres[q] - pos[j_of]
        off2 = np.stack([np.einsum("qc,qc->q", d, eu_of[mesh.face[j_of]]), np.einsum("qc,qc->q", d, ev_of[mesh.face[j_of]])], axis=1)
        coef = np.einsum("qa,qak->qk", off2, m_[r])  # weights on E[nb] - E[j]
        has = nb[r] >= 0
        coef = np.where(has, coef, 0.0)
        own.append((s_of.astype(np.int32), j_of.astype(np.int32), f * (1.0 - coef.sum(axis=1))))
        side.append((np.repeat(s_of[:, None], 4, axis=1)[has].astype(np.int32), nb[r][has].astype(np.int32), (f[:, None] * coef)[has]))
    # each cell's own entries first, then those on its neighbours, whatever the blocks: repeats of
    # one (row, column) are then added in one order
    parts = own + side
    return tuple(np.concatenate([p[k] for p in parts]) if parts else np.zeros(0, (np.int32, np.int32, np.float64)[k]) for k in range(3))


def linear_near_field(g: Float[NDArray, "S n"], targets: Float[NDArray, "S 3"], target_normals: Float[NDArray, "S 3"],
                      mesh: Mesh, candidate: Bool[NDArray, "S n"], occluders: Occluders | None, *, length_scale: float,
                      c: float = NEAR_FIELD_CELLS, level: int = 1) -> Float[NDArray, "S n"]:
    """Gather rows `g` with their near field (closer than c cells, `candidate` pairs) made linear.

    Each triangle of such a cell also brings its own visibility from the
    target (a ray to its centroid), replacing the cell's one ray.
    """
    out = np.array(g, dtype=np.float64, copy=True)
    if len(targets) == 0 or mesh.n == 0:
        return out
    pos = mesh_positions(mesh)
    si, pj, dist = pairs_between(targets, pos, c * float(mesh.cell_size.max()))
    keep = (dist < c * mesh.cell_size[pj]) & candidate[si, pj]
    si, pj = si[keep], pj[keep]
    if len(si) == 0:
        return out
    out[si, pj] = 0.0
    for s in range(0, len(si), PAIR_CHUNK):  # a gather of many sensors: its temporaries bounded
        rows, cols, weights = _entries(targets, target_normals, si[s:s + PAIR_CHUNK], pj[s:s + PAIR_CHUNK], mesh, occluders,
                                       length_scale, level)
        np.add.at(out, (rows, cols), weights)
    return out


def linear_operator_near(mesh: Mesh, near: NearField, *, length_scale: float, reach: float = LINEAR_REACH,
                         level: int = 0) -> NearField:
    """The operator's near field with the pairs closer than `reach` cells made linear.

    The pairs keep their shadow function v_ij (1: the near field holds
    visible pairs only) and their total exact factor, so row sums are
    unchanged; the linear part adds entries on j's neighbours.
    """
    if near.pairs == 0 or mesh.n == 0:
        return near
    pos = mesh_positions(mesh)
    i, j = near.rows.astype(np.int64), near.cols.astype(np.int64)
    close = np.flatnonzero((np.linalg.norm(pos[i] - pos[j], axis=1) < reach * mesh.cell_size[j]) & (near.exact > 0.0))
    if len(close) == 0:
        return near
    rows, cols, weights = _entries(pos, mesh.normals, i[close], j[close], mesh, None, length_scale, level)
    kernel = near.exact - near.correction
    correction = near.correction.copy()
    correction[close] = -kernel[close]  # the pair's own exact part comes back through the entries
    out_rows = np.concatenate([near.rows, rows])
    out_cols = np.concatenate([near.cols, cols])
    # by (row, column), ties in order, as np.lexsort would: one int64 key sorts in less memory
    order = np.argsort(out_rows.astype(np.int64) * mesh.n + out_cols, kind="stable")
    return NearField(rows=out_rows[order], cols=out_cols[order], correction=np.concatenate([correction, weights])[order],
                     exact=np.concatenate([near.exact, np.zeros(len(rows))])[order], r2_min=near.r2_min, c=near.c, seconds=near.seconds)
