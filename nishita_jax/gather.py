"""The final gather at sensors and grid points: form factors from a target to the mesh points.

A target (a sensor, or a grid point that does not read its face's mesh by
eqs. 11-13) gathers its indirect illuminance from every mesh point it sees,
with the same point formula as G (`formfactor.pair_factors`) and the exact
factor of what a mesh point stands for where the target is near it
(`nearfield.gather_exact_pairs`).  Every scale here is the mesh's: a target
far away changes no other target's row.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ._types import Array, Bool, Float, Int, NDArray
from .formfactor import Cols, Rows, kernel_arrays, kernel_centre, pair_factors
from .mesh import Mesh
from .nearfield import (
    NEAR_FIELD_CELLS,
    CellPieces,
    check_mesh_arrays,
    check_target_arrays,
    gather_exact_pairs,
    kernel_r2_min,
    length_scale_of,
    mesh_cells,
    mesh_positions,
)
from .celldirect import cell_samples
from .precision import default_float
from .visibility import Occluders, pairs_visible, point_ends

__all__ = ["gather_matrix", "mesh_gather_matrix", "visible_fraction", "VISIBLE_LEVEL", "FRACTION_FLOOR"]

#: a shadow-edge cell's visible part is counted over 4^VISIBLE_LEVEL samples per triangle of its
#: pieces (16 per rectangle; with 4 the office-night's RMS error went from 0.39 % to 0.64 %)
VISIBLE_LEVEL = 1
#: cells on a shadow edge whose (unoriented at the target) point factor is below this keep their one ray
FRACTION_FLOOR = 1e-4


@jax.jit
def _gather_kernel(rows: Rows, cols: Cols, visible: Bool[Array, "S n"]) -> Float[Array, "S n"]:
    return jnp.where(visible, pair_factors(rows, cols), 0.0)


def gather_matrix(targets: Float[NDArray, "S 3"], target_normals: Float[NDArray, "S 3"], points: Float[NDArray, "n 3"],
                  normals: Float[NDArray, "n 3"], area: Float[NDArray, " n"], visible: Bool[NDArray, "S n"],
                  cell_polygons: Float[NDArray, "P K 3"], cell_counts: Int[NDArray, " P"], cell_size: Float[NDArray, " n"],
                  *, c: float = NEAR_FIELD_CELLS, cell_owner: Int[NDArray, " P"] | None = None) -> Float[NDArray, "S n"]:
    """(S, n) float64 form factors from sensor or grid points to the mesh points.

    The indirect illuminance at target s is (gather @ (rho * E))[s].  The mesh
    arrays are as for `nearfield.near_field`.  The same point formula as G,
    with the exact factor of what point j stands for where the target is
    closer than c * cell_size_j (`nearfield.gather_exact_pairs`), times
    visible[s, j].  For a `Mesh`, see `mesh_gather_matrix`.
    """
    points, normals, area, cell_size = check_mesh_arrays(points, normals, area, cell_size)
    targets, target_normals, visible = check_target_arrays(targets, target_normals, visible, len(points))
    s, n = len(targets), len(points)
    cells = CellPieces.build(cell_polygons, cell_counts, cell_owner, area)
    if s == 0 or n == 0:
        return np.zeros((s, n))
    centre = kernel_centre(points)
    # positions relative to the mesh's size alone (a far target must change no other row)
    scale = length_scale_of(points)
    rows, cols = kernel_arrays(points, normals, area, kernel_r2_min(cell_size), centre, scale, default_float())
    t = (targets - centre) / scale
    trows = tuple(jnp.asarray(a, rows[0].dtype) for a in (*t.T, *target_normals.T, np.zeros(s)))
    g = np.array(_gather_kernel(trows, cols, jnp.asarray(visible)), dtype=np.float64)
    if c > 0.0:
        i, j, exact = gather_exact_pairs(targets, target_normals, points, cells, cell_size, visible, c)
        g[i, j] = exact
    return g


def mesh_gather_matrix(targets: Float[NDArray, "S 3"], target_normals: Float[NDArray, "S 3"], mesh: Mesh,
                       visible: Bool[NDArray, "S n"], *, c: float = NEAR_FIELD_CELLS) -> Float[NDArray, "S n"]:
    """`gather_matrix` to the form-factor positions and pieces of a `Mesh`."""
    poly, count, owner = mesh_cells(mesh)
    return gather_matrix(
        targets, target_normals, mesh_positions(mesh), mesh.normals, mesh.area, visible, poly, count,
        mesh.cell_size, c=c, cell_owner=owner,
    )


def visible_fraction(occluders: Occluders, targets: Float[NDArray, "S 3"], mesh: Mesh, visible: Bool[NDArray, "S n"], *,
                     length_scale: float) -> tuple[Bool[NDArray, "S n"], Float[NDArray, "S n"]]:
    """Where a target's view of the mesh crosses a shadow edge, the part of each cell it sees.

    The shadow function v_sj of a cell is one ray to its point; a cell that
    an occluder's edge crosses as seen from the target is then all seen or
    all hidden, and which one flips as the mesh moves (a shelf board under a
    shelf top read 107 to 143 lux of indirect as the width went from 0.14 to
    0.3 m: the top's front edge hid half of the ceiling's hot spot above a
    tube).  On that boundary (a cell whose visibility differs from a grid
    neighbour's) the ray is replaced by the area-weighted fraction of
    `celldirect.cell_samples` the target sees.  Returns (boundary (S, n),
    fraction (S, n)): visible as 0/1 off the boundary.
    """
    frac = visible.astype(np.float64)
    s_count, n = visible.shape
    boundary = np.zeros((s_count, n), dtype=bool)
    if s_count == 0 or n == 0 or occluders.empty:
        return boundary, frac
    a, b = mesh.grid_edges.T
    # a pair whose point factor is below FRACTION_FLOOR cannot move the target by more than
    # that when its one ray is wrong; the flips of many such pairs cancel
    pos = mesh_positions(mesh)
    r2_min = (1e-6 * mesh.cell_size) ** 2

    def weight(s_: NDArray, j: NDArray) -> NDArray:
        d = pos[j] - targets[s_]
        r2 = np.maximum((d * d).sum(axis=1), r2_min[j])
        return np.maximum(-(d * mesh.normals[j]).sum(axis=1), 0.0) * mesh.area[j] / (np.pi * r2 * np.sqrt(r2))

    # the flips first (few: a shadow edge's cells), then their factors only; (256, edges) at a time
    picked = [np.nonzero(visible[s0 : s0 + 256, a] != visible[s0 : s0 + 256, b]) for s0 in range(0, s_count, 256)]
    si = np.concatenate([i_ + s0 for s0, (i_, _) in zip(range(0, s_count, 256), picked)])
    ei = np.concatenate([e_ for _, e_ in picked])
    big = np.maximum(weight(si, a[ei]), weight(si, b[ei])) > FRACTION_FLOOR
    si, ei = si[big], ei[big]
    boundary[si, a[ei]] = True
    boundary[si, b[ei]] = True
    # a split node's points go with the one its grid holds
    groups = mesh.node_groups
    by_group = np.zeros((s_count, int(groups.max()) + 1), dtype=bool)
    ps, pj = np.nonzero(boundary)
    by_group[ps, groups[pj]] = True
    boundary = by_group[:, groups]
    ps, pj = np.nonzero(boundary)
    if len(ps) == 0:
        return boundary, frac
    cells = np.unique(pj)
    pts, own, wts = cell_samples(mesh, np.isin(np.arange(n), cells), VISIBLE_LEVEL)
    order = np.argsort(own, kind="stable")
    pts, own, wts = pts[order], own[order], wts[order]
    start = np.searchsorted(own, np.arange(n))
    count = np.searchsorted(own, np.arange(n), side="right") - start
    reps = count[pj]
    pair = np.repeat(np.arange(len(ps)), reps)
    # sample k of pair p: start[pj[p]] + k, for k < count[pj[p]]
    offset = np.arange(len(pair)) - np.repeat(np.cumsum(reps) - reps, reps)
    sample = start[pj][pair] + offset
    # each target and sample point classified once as a segment end, not once per segment (`pairs_visible`)
    ends = np.concatenate([targets, pts])
    seen = pairs_visible(occluders, ends, ps[pair], s_count + sample, length_scale=length_scale,
                         ends=point_ends(occluders, ends, length_scale=length_scale))
    w = wts[sample]
    total = np.bincount(pair, w, minlength=len(ps))
    part = np.bincount(pair, w * seen, minlength=len(ps))
    frac[ps, pj] = np.where(total > 0.0, part / np.where(total > 0.0, total, 1.0), frac[ps, pj])
    return boundary, frac

