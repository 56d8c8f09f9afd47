"""Form factors between mesh points (paper §3.2, eqs. 3 and 7), in JAX.

The interreflection of eq. (3) couples every pair of mesh points by

    G_ij = v_ij * max(n_i . d, 0) * max(-n_j . d, 0) * A_j / (pi r^4),
    d = p_j - p_i,  r = |d|,

which is the paper's eq. (7) with F(S_a, P_j) = n_i . d and F(S_b, P_i) =
-n_j . d (signed distances to the planes of the two faces) and the factor
corrected to 1 / (pi r^4): as printed, eq. (7) divides by pi r^2, which is
not dimensionless.  G is cos_i cos_j A_j / (pi r^2), the point-to-area form
factor of a small patch of area A_j seen from p_i.  v_ij is the shadow
function of §3.2 (1 if nothing lies between the points).  Reflectance is kept
out of G: the paper's alpha_ij = v_ij w_j rho_j F_ij is G_ij rho_j, so a change
of reflectance never recomputes G nor v.

The point formula is the first term of an expansion in (cell width / r): it
is wrong near its own cell and infinite as r -> 0.  So:

* r^2 is clamped from below by (cell_size / 4)^2 (the larger of the two
  points'), which keeps every pair finite, coincident points on a shared edge
  included, and keeps A_i G_ij = A_j G_ji exact;
* pairs closer than `NEAR_FIELD_CELLS` cell widths get the exact
  point-to-polygon factor of what point j stands for (Lambert's contour
  integral, the paper's eq. (14) with L = 1/pi, after clipping each polygon
  to the horizon of p_i).  It is computed once in NumPy float64 as a sparse
  list and added as a correction (exact minus the kernel's own value), so
  that the dense kernel needs no distance test.
* a row that still sums above 1 (the far-field point formula overestimates
  by a fraction of a percent; binary shadow functions count the silhouette
  band of an occluder twice, up to ~3% at a 0.25 m mesh) is scaled down to
  1, and `stats` says how many rows and by how much.

Receiving position.  A mesh point on the edge between two faces (the floor at
the foot of a wall) lies in the plane of the other face, where the exact
factor to that face is 0 although it is 1/2 an epsilon away: a point formula
at such a node loses half of its hemisphere (a room's corner nodes sum to
1/4).  Form factors, and the shadow functions with them, are therefore taken
at the *form-factor position* of each point, the area centroid of what it
stands for (`cell_centroids`, `mesh_positions`): the node itself inside a
face, a quarter of a cell inside the face on its edges, the centroid of the
uncovered part next to a solid standing on the face.  What a point stands for
is best given as convex pieces with an owner (`cell_owner`): a cell half
covered by a desk is then exact; with one cell polygon per point the factor
is scaled by the uncovered fraction, which undercounts a cell whose covered
part the receiver could not see anyway (rows of the desk's foot then sum to
0.86 instead of 1).

Operators.  `AbstractFormFactors` is the one operator type: every
implementation answers `matvec(x) = G @ x`, `rmatvec(y) = G.T @ y`,
`row_sums()`, and `n`, `dtype`, `kind`, `stats`, and differentiates in
forward and reverse mode with respect to x.  What depends on how G is stored
(a linear solve: LU or GMRES; a warm start's G U) dispatches on the class.
`DenseFormFactors` holds G as an (n, n) array;
`TiledFormFactors` holds only the points, the packed shadow bits and the
sparse correction, and recomputes G in row tiles at every product (the paper's
§3.3: "matrix A is not necessarily stored in the main memory"), so its memory
is O(n * tile), in reverse-mode differentiation too (the tile loop is
checkpointed: each tile is recomputed in the backward pass, never stored).
`make_operator` picks one from n and the memory available.

Positions are centred and divided by the scene's size before they are cast to
the working dtype, so G (dimensionless) is the same for a millimetre and a
kilometre room, and float32 keeps its digits far from the origin.
"""

from __future__ import annotations

import abc
import concurrent.futures
import dataclasses
import os
import time
from functools import partial
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial import cKDTree

from ._tolerance import TOL
from ._types import Array, Bool, Float, Int, NDArray
from .errors import ArgumentError

__all__ = [
    "NEAR_FIELD_CELLS",
    "cell_centroids",
    "mesh_cells",
    "mesh_positions",
    "point_polygon_factor",
    "point_factor_pairs",
    "pair_factors",
    "NearField",
    "near_field",
    "FormFactorStats",
    "AbstractFormFactors",
    "DenseFormFactors",
    "TiledFormFactors",
    "make_operator",
    "gather_matrix",
]

#: pairs closer than this many cell widths get the exact point-to-polygon
#: factor.  Measured by `benchmarks/bench_solve.py --near-field` (a 1264-point
#: box room, pairs off a common plane): the point formula is off by up to 42%
#: per pair at 1-1.5 widths, 16% at 2-2.5, 7.5% at 3-4, 4.4% at 4-5, 1.9% at
#: 6-8.  Uncorrected, rows sum to up to 1.40; corrected, they lie in
#: [0.993, 1.011] for c = 2, [0.998, 1.005] for c = 3, [0.9992, 1.0032] for
#: c = 4, [0.9996, 1.0023] for c = 6.  c = 4 costs about 6 exact pairs per
#: point, under 1 s for 20000 points.
NEAR_FIELD_CELLS = 4.0

#: byte size of one (tile, n) block of G in the tiled product.
TILE_BYTES = 16 * 2**20


# --------------------------------------------------------------------------
# NumPy float64: cell centroids and the exact point-to-polygon factor


def _cross(a: NDArray, b: NDArray) -> NDArray:
    """Cross product along the last axis (np.cross copies its inputs: slow on big batches)."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def _fan_centroids(poly: Float[NDArray, "P K 3"], count: Int[NDArray, " P"]) -> tuple[NDArray, NDArray]:
    """(P,) areas and (P, 3) area centroids of padded convex polygons."""
    k = poly.shape[1]
    slot = np.arange(k)
    valid = slot[None, :] < count[:, None]
    safe_count = np.maximum(count, 1)
    mean = (poly * valid[..., None]).sum(axis=1) / safe_count[:, None]
    nxt = (slot[None, :] + 1) % safe_count[:, None]
    a = poly - mean[:, None, :]
    b = np.take_along_axis(poly, nxt[..., None], axis=1) - mean[:, None, :]
    # fan of triangles (mean, a, b), each weighted by its area
    cross = _cross(a, b) * valid[..., None]
    normal = cross.sum(axis=1)
    length = np.linalg.norm(normal, axis=1)
    unit = normal / np.where(length > 0.0, length, 1.0)[:, None]
    w = 0.5 * (cross * unit[:, None, :]).sum(axis=2)
    total = w.sum(axis=1)
    c = ((a + b) / 3.0 * w[..., None]).sum(axis=1)
    ok = total > 0.0
    return np.where(ok, total, 0.0), mean + np.where(ok[:, None], c / np.where(ok, total, 1.0)[:, None], 0.0)


def cell_centroids(
    cell_polygons: Float[NDArray, "P K 3"],
    cell_counts: Int[NDArray, " P"],
    cell_owner: Int[NDArray, " P"] | None = None,
    n: int | None = None,
) -> Float[NDArray, "n 3"]:
    """The form-factor position of each point: the area centroid of what it stands for.

    Without `cell_owner`, polygon k belongs to point k; with it, the P convex
    pieces are grouped by owner (n points, default max owner + 1) and their
    centroids averaged by area.  A point without area gets the mean of its
    polygons' vertices.
    """
    poly = np.asarray(cell_polygons, dtype=np.float64)
    count = np.asarray(cell_counts, dtype=np.int64)
    areas, cents = _fan_centroids(poly, count)
    if cell_owner is None:
        return cents
    owner = np.asarray(cell_owner, dtype=np.int64)
    n = int(owner.max(initial=-1) + 1) if n is None else int(n)
    tot = np.bincount(owner, weights=areas, minlength=n)
    acc = np.stack([np.bincount(owner, weights=areas * cents[:, d], minlength=n) for d in range(3)], axis=1)
    cnt = np.maximum(np.bincount(owner, minlength=n), 1)
    fallback = np.stack([np.bincount(owner, weights=cents[:, d], minlength=n) for d in range(3)], axis=1) / cnt[:, None]
    ok = tot > 0.0
    pos = np.where(ok[:, None], acc / np.where(ok, tot, 1.0)[:, None], fallback)
    # the centroid of a non-convex union (a cell with a corner under a solid)
    # can fall in the notch, under the solid: then take the largest piece's
    inside = np.zeros(n, dtype=bool)
    np.logical_or.at(inside, owner, _in_convex(poly, count, pos[owner]))
    largest = np.full(n, -1)
    order = np.lexsort((areas, owner))  # by owner, then area: the last of each owner is its largest
    largest[owner[order]] = order
    fix = ~inside & (largest >= 0)
    pos[fix] = cents[largest[fix]]
    return pos


def _in_convex(poly: Float[NDArray, "P K 3"], count: Int[NDArray, " P"], x: Float[NDArray, "P 3"]) -> NDArray:
    """(P,) bool: x[k] lies in the closed convex polygon k (projected along its normal)."""
    k = poly.shape[1]
    slot = np.arange(k)
    valid = slot[None, :] < count[:, None]
    nxt = (slot[None, :] + 1) % np.maximum(count, 1)[:, None]
    b = np.take_along_axis(poly, nxt[..., None], axis=1)
    edge = b - poly
    normal = (_cross(poly - poly[:, :1], b - poly[:, :1]) * valid[..., None]).sum(axis=1)
    side = (_cross(edge, x[:, None, :] - poly) * normal[:, None, :]).sum(axis=2)
    size = np.sqrt((edge * edge).sum(axis=2)).max(axis=1)
    tol = 1e-9 * size[:, None] ** 2 * np.sqrt((normal * normal).sum(axis=1))[:, None]
    return np.all((side >= -tol) | ~valid, axis=1) & (count >= 3)


def _clip_above(
    poly: Float[NDArray, "N K 3"], count: Int[NDArray, " N"], s: Float[NDArray, "N K"]
) -> tuple[Float[NDArray, "N K+1 3"], Int[NDArray, " N"]]:
    """Sutherland-Hodgman on padded convex polygons: keep the part where the
    (affine) vertex function s >= 0."""
    n, k = poly.shape[:2]
    slot = np.arange(k)
    valid = slot[None, :] < count[:, None]
    nxt = (slot[None, :] + 1) % np.maximum(count, 1)[:, None]
    b = np.take_along_axis(poly, nxt[..., None], axis=1)
    sb = np.take_along_axis(s, nxt, axis=1)
    inside_a = s >= 0.0
    inside_b = sb >= 0.0
    keep = valid & inside_a
    crossing = valid & (inside_a != inside_b)
    den = s - sb
    t = np.where(crossing, s / np.where(crossing, den, 1.0), 0.0)
    hit = poly + t[..., None] * (b - poly)
    cand = np.stack([poly, hit], axis=2).reshape(n, 2 * k, 3)
    mask = np.stack([keep, crossing], axis=2).reshape(n, 2 * k)
    new_count = np.minimum(mask.sum(axis=1), k + 1)
    # compact the kept candidates to the front; unused slots repeat the first
    # vertex (finite, and never summed)
    slot_of = np.cumsum(mask, axis=1) - 1
    mask &= slot_of <= k
    row, col = np.nonzero(mask)
    out = np.empty((n, k + 1, 3))
    out[row, slot_of[row, col]] = cand[row, col]
    first = out[:, :1, :].copy()
    first[new_count == 0] = poly[new_count == 0, :1, :]
    unused = np.arange(k + 1)[None, :] >= new_count[:, None]
    out = np.where(unused[..., None], first, out)
    return out, new_count


def point_polygon_factor(
    points: Float[NDArray, "N 3"],
    normals: Float[NDArray, "N 3"],
    poly: Float[NDArray, "N K 3"],
    count: Int[NDArray, " N"],
    *,
    length_scale: float | None = None,
) -> Float[NDArray, " N"]:
    """Exact form factor from a point (with its receiving normal) to a convex polygon.

    F = 1/pi * integral over the polygon of cos_i cos_j / r^2 dA, evaluated by
    Lambert's contour integral (paper eq. (14) with the luminance set to
    1/pi) over the polygon clipped to the point's horizon n . (x - p) >= 0.
    The polygon (first count[k] vertices of poly[k]) emits on the side from
    which its vertices run counter-clockwise; a point behind it, or in its
    plane, gets 0.  Edges through the point and zero-length edges add 0, so the
    result is always finite.  `length_scale` sets the "in its plane"
    tolerance (default: the points' bounding-box diagonal).
    """
    p = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    poly = np.asarray(poly, dtype=np.float64)
    count = np.asarray(count, dtype=np.int64)
    if p.shape[0] == 0:
        return np.zeros(0)
    if length_scale is None:
        length_scale = float(np.linalg.norm(np.ptp(np.concatenate([p, poly.reshape(-1, 3)]), axis=0)))
    eps = TOL.on_surface * max(length_scale, np.finfo(float).tiny)
    k = poly.shape[1]
    slot = np.arange(k)
    valid = slot[None, :] < count[:, None]
    nxt = (slot[None, :] + 1) % np.maximum(count, 1)[:, None]
    b = np.take_along_axis(poly, nxt[..., None], axis=1)
    pnormal = (_cross(poly, b) * valid[..., None]).sum(axis=1)  # Newell: emitting side
    plen = np.linalg.norm(pnormal, axis=1)
    pnormal = pnormal / np.where(plen > 0.0, plen, 1.0)[:, None]
    height = ((p - poly[:, 0, :]) * pnormal).sum(axis=1)  # > 0: p faces the emitting side
    front = (plen > 0.0) & (height > eps) & (count >= 3)

    f = np.zeros(len(p))
    idx = np.nonzero(front)[0]
    p, nrm, poly, count = p[idx], nrm[idx], poly[idx], count[idx]
    s = ((poly - p[:, None, :]) * nrm[:, None, :]).sum(axis=2)
    # most polygons lie wholly above the horizon: clip only those it cuts
    cut = np.any((s < 0.0) & (np.arange(k)[None, :] < count[:, None]), axis=1)
    clipped = np.concatenate([poly, poly[:, :1, :]], axis=1)
    ccount = count.copy()
    if cut.any():
        clipped[cut], ccount[cut] = _clip_above(poly[cut], count[cut], s[cut])
    kk = clipped.shape[1]
    slot = np.arange(kk)
    valid = slot[None, :] < ccount[:, None]
    nxt = (slot[None, :] + 1) % np.maximum(ccount, 1)[:, None]
    u = clipped - p[:, None, :]
    v = np.take_along_axis(u, nxt[..., None], axis=1)
    ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    cx = uy * vz - uz * vy
    cy = uz * vx - ux * vz
    cz = ux * vy - uy * vx
    clen = np.sqrt(cx * cx + cy * cy + cz * cz)
    angle = np.arctan2(clen, ux * vx + uy * vy + uz * vz)
    cn = cx * nrm[:, 0:1] + cy * nrm[:, 1:2] + cz * nrm[:, 2:3]
    ok = valid & (clen > 0.0)
    term = np.where(ok, angle * cn / np.where(ok, clen, 1.0), 0.0)
    # the polygon runs clockwise seen from a point in front of it
    f[idx] = np.where(ccount >= 3, np.maximum(-term.sum(axis=1) / (2.0 * np.pi), 0.0), 0.0)
    return f


def point_factor_pairs(
    pi: Float[NDArray, "m 3"],
    ni: Float[NDArray, "m 3"],
    pj: Float[NDArray, "m 3"],
    nj: Float[NDArray, "m 3"],
    area_j: Float[NDArray, " m"],
    r2_min: Float[NDArray, " m"],
) -> Float[NDArray, " m"]:
    """The point formula for a list of pairs, in NumPy: the same arithmetic as
    `pair_factors` (without v), used for the near-field correction."""
    d = pj - pi
    r2 = (d * d).sum(axis=1)
    ci = np.maximum((ni * d).sum(axis=1), 0.0)
    cj = np.maximum(-(nj * d).sum(axis=1), 0.0)
    r2c = np.maximum(r2, r2_min)
    ok = r2c > 0.0
    safe = np.where(ok, r2c, 1.0)
    return np.where(ok, ci * cj * area_j / (np.pi * safe * safe), 0.0)


# --------------------------------------------------------------------------
# the JAX kernel


def pair_factors(
    rows: tuple[Array, ...], cols: tuple[Array, ...]
) -> Float[Array, "t n"]:
    """G (without v) for every pair of a row block and a column block.

    rows = (x, y, z, nx, ny, nz, r2min), each (t,); cols = (x, y, z, nx, ny,
    nz, area, r2min), each (n,): structure of arrays, which XLA fuses into one
    loop over pairs with no (t, n, 3) temporaries.
    """
    xi, yi, zi, nxi, nyi, nzi, r2i = (a[:, None] for a in rows)
    xj, yj, zj, nxj, nyj, nzj, aj, r2j = (a[None, :] for a in cols)
    dx = xj - xi
    dy = yj - yi
    dz = zj - zi
    r2 = dx * dx + dy * dy + dz * dz
    ci = jnp.maximum(nxi * dx + nyi * dy + nzi * dz, 0.0)
    cj = jnp.maximum(-(nxj * dx + nyj * dy + nzj * dz), 0.0)
    r2c = jnp.maximum(r2, jnp.maximum(r2i, r2j))
    ok = r2c > 0.0
    safe = jnp.where(ok, r2c, 1.0)
    return jnp.where(ok, ci * cj * aj / (jnp.pi * safe * safe), 0.0)


def _unpack_bits(bits: Array, bitorder: str) -> Array:
    """(t, nb) uint8 -> (t, 8 nb) uint8 of 0/1, as np.unpackbits(axis=1)."""
    shifts = jnp.arange(8, dtype=jnp.uint8)
    if bitorder == "big":
        shifts = 7 - shifts
    out = (bits[:, :, None] >> shifts[None, None, :]) & jnp.uint8(1)
    return out.reshape(bits.shape[0], bits.shape[1] * 8)


# --------------------------------------------------------------------------
# visibility adapters: PackedVisibility (nishita_jax.visibility) or anything
# with the same attributes


def _vis_bitorder(visibility: Any) -> str:
    order = getattr(visibility, "bitorder", "big")
    if order not in ("big", "little"):
        raise ArgumentError(f"visibility.bitorder must be 'big' or 'little', got {order!r}")
    return order


def _vis_all_visible(visibility: Any) -> bool:
    return bool(getattr(visibility, "all_visible", False)) or getattr(visibility, "bits", None) is None


def _pair_visible(visibility: Any, i: NDArray, j: NDArray) -> NDArray:
    if _vis_all_visible(visibility):
        return np.ones(len(i), dtype=bool)
    bits = np.asarray(visibility.bits)
    byte = bits[i, j >> 3]
    bit = j & 7
    shift = 7 - bit if _vis_bitorder(visibility) == "big" else bit
    return ((byte >> shift.astype(np.uint8)) & 1).astype(bool)


# --------------------------------------------------------------------------
# the near field


@dataclasses.dataclass(frozen=True, eq=False)
class NearField:
    """Sparse exact correction for close pairs.

    rows, cols:  (m,) int32, the pair (i receives from j), i != j, v_ij = 1
                 (pairs in shadow need no correction: both terms carry v_ij)
    correction:  (m,) float64, exact_ij - kernel_ij
    exact:       (m,) float64, the exact factor from p_i to what j stands for
                 (its pieces, or its cell times A_j / area(cell_j))
    r2_min:      (n,) float64, the kernel's clamp (cell_size / 4)^2 per point
    c:           near-field radius in cell widths
    """

    rows: Int[NDArray, " m"]
    cols: Int[NDArray, " m"]
    correction: Float[NDArray, " m"]
    exact: Float[NDArray, " m"]
    r2_min: Float[NDArray, " n"]
    c: float
    seconds: float

    @property
    def n(self) -> int:
        return len(self.r2_min)

    @property
    def pairs(self) -> int:
        return len(self.rows)


def _check_mesh(points, normals, area, cell_size=None):
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    area = np.asarray(area, dtype=np.float64)
    n = points.shape[0] if points.ndim == 2 else -1
    if points.shape != (n, 3) or normals.shape != (n, 3) or area.shape != (n,):
        raise ArgumentError(
            f"points {points.shape} and normals {normals.shape} must be (n, 3), area {area.shape} (n,)"
        )
    for name, a in (("points", points), ("normals", normals), ("area", area)):
        if not np.all(np.isfinite(a)):
            raise ArgumentError(f"{name} holds a NaN or an infinity")
    if np.any(area < 0.0):
        raise ArgumentError("area must be >= 0")
    if cell_size is None:
        return points, normals, area
    cell_size = np.asarray(cell_size, dtype=np.float64)
    if cell_size.shape != (n,) or not np.all(np.isfinite(cell_size)) or np.any(cell_size <= 0.0):
        raise ArgumentError("cell_size must be (n,), finite and > 0")
    return points, normals, area, cell_size


def _length_scale(*arrays: NDArray) -> float:
    pts = np.concatenate([np.asarray(a).reshape(-1, 3) for a in arrays])
    scale = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))) if len(pts) else 0.0
    return scale if scale > 0.0 else 1.0


@dataclasses.dataclass(frozen=True, eq=False)
class _Cells:
    """The convex pieces each point stands for, grouped by owner (CSR)."""

    poly: Float[NDArray, "P K 3"]
    count: Int[NDArray, " P"]
    order: Int[NDArray, " P"]  # piece indices sorted by owner
    start: Int[NDArray, " n"]
    per: Int[NDArray, " n"]
    ratio: Float[NDArray, " n"]  # area_j / total piece area of j

    @classmethod
    def build(cls, cell_polygons, cell_counts, cell_owner, area) -> "_Cells":
        n = len(area)
        poly = np.asarray(cell_polygons, dtype=np.float64)
        count = np.asarray(cell_counts, dtype=np.int64)
        if poly.ndim != 3 or poly.shape[2] != 3 or count.shape != (poly.shape[0],):
            raise ArgumentError(f"cell_polygons must be (P, K, 3) with cell_counts (P,), got {poly.shape}, {count.shape}")
        if np.any(count > poly.shape[1]) or np.any(count < 0):
            raise ArgumentError("cell_counts must lie in [0, K]")
        if not np.all(np.isfinite(poly)):
            raise ArgumentError("cell_polygons hold a NaN or an infinity")
        if cell_owner is None:
            if poly.shape[0] != n:
                raise ArgumentError(f"cell_polygons must have one polygon per point ({n}), got {poly.shape[0]}; pass cell_owner for pieces")
            owner = np.arange(n)
        else:
            owner = np.asarray(cell_owner, dtype=np.int64)
            if owner.shape != (poly.shape[0],) or np.any(owner < 0) or np.any(owner >= n):
                raise ArgumentError(f"cell_owner must be (P,) indices into the {n} points")
        areas, _ = _fan_centroids(poly, count)
        per = np.bincount(owner, minlength=n)
        tot = np.bincount(owner, weights=areas, minlength=n)
        order = np.argsort(owner, kind="stable")
        start = np.concatenate([[0], np.cumsum(per)[:-1]]).astype(np.int64)
        ratio = np.where(tot > 0.0, area / np.where(tot > 0.0, tot, 1.0), 0.0)
        return cls(poly, count, order, start, per, ratio)

    def expand(self, j: Int[NDArray, " m"]) -> tuple[Int[NDArray, " q"], Int[NDArray, " q"]]:
        """For pairs with cells j: (pair index, piece index) for every piece of each j."""
        reps = self.per[j]
        pair = np.repeat(np.arange(len(j)), reps)
        first = np.repeat(np.cumsum(reps) - reps, reps)
        offset = np.arange(len(pair)) - first
        return pair, self.order[self.start[j[pair]] + offset]


def _exact_pairs(ti, tn, cells: _Cells, i, j, scale):
    """exact factor from target i to everything point j stands for, and a mask
    of the pairs for which it can be > 0."""
    pair, piece = cells.expand(j)
    eps = TOL.on_surface * scale
    poly = cells.poly[piece]
    count = cells.count[piece]
    valid = np.arange(poly.shape[1])[None, :] < count[:, None]
    above = ((((poly - ti[i[pair]][:, None, :]) * tn[i[pair]][:, None, :]).sum(axis=2) > eps) & valid).any(axis=1)
    f = np.zeros(len(pair))
    f[above] = point_polygon_factor(ti[i[pair[above]]], tn[i[pair[above]]], poly[above], count[above], length_scale=scale)
    exact = np.bincount(pair, weights=f, minlength=len(i)) * cells.ratio[j]
    facing = np.bincount(pair, weights=above, minlength=len(i)) > 0
    return exact, facing


def near_field(
    points: Float[NDArray, "n 3"],
    normals: Float[NDArray, "n 3"],
    area: Float[NDArray, " n"],
    cell_polygons: Float[NDArray, "P K 3"],
    cell_counts: Int[NDArray, " P"],
    cell_size: Float[NDArray, " n"],
    visibility: Any,
    *,
    c: float = NEAR_FIELD_CELLS,
    cell_owner: Int[NDArray, " P"] | None = None,
) -> NearField:
    """The exact near-field correction for pairs closer than c cell widths.

    points are the form-factor positions (`cell_centroids`, see the module
    docstring), normals the receiving-side unit normals, area the weights w_j
    A_cell, cell_size the mesh width.  cell_polygons/cell_counts are the
    convex region each point stands for, counter-clockwise seen from its
    receiving side: one per point (its dual cell clipped to the face; the
    exact factor is then scaled by area_j / area(cell_j) where part of the
    cell is covered), or, with `cell_owner` (P,), any number of convex pieces
    per point whose union is exactly what it stands for (no scaling: exact
    also where a solid covers part of the cell).  A pair (i, j) is near when
    |p_i - p_j| < c * max(cell_size_i, cell_size_j); pairs are found with a
    k-d tree, never with an n x n distance matrix.  The exact factor is
    multiplied by the shadow function v_ij of `visibility`.
    """
    t0 = time.perf_counter()
    points, normals, area, cell_size = _check_mesh(points, normals, area, cell_size)
    if not np.isfinite(c) or c < 0.0:
        raise ArgumentError(f"near-field radius c must be finite and >= 0, got {c}")
    n = len(points)
    if getattr(visibility, "n", n) != n:
        raise ArgumentError(f"visibility is for {visibility.n} points, the mesh has {n}")
    cells = _Cells.build(cell_polygons, cell_counts, cell_owner, area)
    r2_min = (cell_size / 4.0) ** 2
    empty = np.zeros(0, dtype=np.int32)
    if n < 2 or c == 0.0:
        return NearField(empty, empty, np.zeros(0), np.zeros(0), r2_min, float(c), time.perf_counter() - t0)
    scale = _length_scale(points, cells.poly)
    pairs = cKDTree(points).query_pairs(r=c * float(cell_size.max()), output_type="ndarray").astype(np.int64)
    a, b = pairs[:, 0], pairs[:, 1]
    close = np.linalg.norm(points[a] - points[b], axis=1) < c * np.maximum(cell_size[a], cell_size[b])
    a, b = a[close], b[close]
    i = np.concatenate([a, b])
    j = np.concatenate([b, a])
    # neighbours on the same plane (most of them) have kernel = exact = 0
    d = points[j] - points[i]
    eps = TOL.on_surface * scale
    coplanar = (np.abs((normals[i] * d).sum(axis=1)) <= eps) & (np.abs((normals[j] * d).sum(axis=1)) <= eps)
    keep = ~coplanar & _pair_visible(visibility, i, j)
    i, j = i[keep], j[keep]
    # chunks on threads: the exact factor is vectorised NumPy, which releases the GIL
    chunks = np.array_split(np.arange(len(i)), max(1, min(os.cpu_count() or 1, len(i) // 20_000)))
    with concurrent.futures.ThreadPoolExecutor(len(chunks)) as pool:
        parts = list(pool.map(lambda k: _exact_pairs(points, normals, cells, i[k], j[k], scale), chunks))
    exact, facing = np.concatenate([e for e, _ in parts]), np.concatenate([f for _, f in parts])
    r2 = np.maximum(r2_min[i], r2_min[j])
    kernel = point_factor_pairs(points[i], normals[i], points[j], normals[j], area[j], r2)
    keep = facing | (kernel != 0.0)
    i, j, exact, kernel = i[keep], j[keep], exact[keep], kernel[keep]
    order = np.lexsort((j, i))
    return NearField(
        rows=i[order].astype(np.int32),
        cols=j[order].astype(np.int32),
        correction=(exact - kernel)[order],
        exact=exact[order],
        r2_min=r2_min,
        c=float(c),
        seconds=time.perf_counter() - t0,
    )


# --------------------------------------------------------------------------
# operators


@dataclasses.dataclass(frozen=True)
class FormFactorStats:
    """What `make_operator` built, for the JSON summary (hashable: static in a Module).

    row_sum_max/min: row sums of G before any scaling; rows_scaled: how many
    rows summed above 1 and were scaled down to 1; row_excess_max: the largest
    such excess (row sum - 1).
    """

    kind: str
    n: int
    dtype: str
    tile: int
    near_pairs: int
    row_sum_max: float
    row_sum_min: float
    rows_scaled: int
    row_excess_max: float
    # a static field of the operator: were the time compared, every prepare of
    # the same geometry would miss jit's cache and compile again
    seconds: float = dataclasses.field(compare=False)
    memory_bytes: int = 0

    def as_dict(self) -> dict[str, int | float | str]:
        return dataclasses.asdict(self)


class AbstractFormFactors(eqx.Module):
    """The form-factor operator G of n mesh points, however it is stored.

    Properties: `n` the number of points; `dtype` the working dtype of the
    products; `kind` a short name for the summary ('dense', 'tiled'); `stats`
    a dict of what was built (`FormFactorStats.as_dict`).
    matvec, rmatvec and row_sums are pure JAX, jittable and differentiable
    (forward and reverse mode) with respect to their argument.  A verb whose
    best algorithm depends on the storage is a `functools.singledispatch`
    function registered per class (`solve.solve_linear`), never a probe of
    the operator's attributes.
    """

    @property
    @abc.abstractmethod
    def n(self) -> int:
        """The number of mesh points."""

    @property
    @abc.abstractmethod
    def dtype(self) -> np.dtype:
        """The dtype of G and of its products."""

    @property
    @abc.abstractmethod
    def kind(self) -> str:
        """A short name of the storage, for the summary: 'dense', 'tiled', ..."""

    @property
    @abc.abstractmethod
    def stats(self) -> dict[str, int | float | str]:
        """What was built: `FormFactorStats.as_dict()`."""

    @abc.abstractmethod
    def matvec(self, x: Float[Array, " n"]) -> Float[Array, " n"]:
        """G @ x."""

    @abc.abstractmethod
    def rmatvec(self, y: Float[Array, " n"]) -> Float[Array, " n"]:
        """G.T @ y."""

    @abc.abstractmethod
    def row_sums(self) -> Float[Array, " n"]:
        """G @ 1: the fraction of each point's hemisphere that G accounts for."""


class DenseFormFactors(AbstractFormFactors):
    """G materialised as an (n, n) array, the near-field correction scattered in."""

    matrix: Float[Array, "n n"]
    info: FormFactorStats = eqx.field(static=True)

    @property
    def kind(self) -> str:
        return "dense"

    @property
    def stats(self) -> dict[str, int | float | str]:
        return self.info.as_dict()

    @property
    def n(self) -> int:
        return self.matrix.shape[0]

    @property
    def dtype(self) -> np.dtype:
        return self.matrix.dtype

    def matvec(self, x: Float[Array, " n"]) -> Float[Array, " n"]:
        return self.matrix @ x

    def rmatvec(self, y: Float[Array, " n"]) -> Float[Array, " n"]:
        return self.matrix.T @ y

    def row_sums(self) -> Float[Array, " n"]:
        return self.matrix.sum(axis=1)


class _TiledArrays(eqx.Module):
    rows: tuple  # 7 padded (n_pad,) arrays: x y z nx ny nz r2min
    cols: tuple  # 8 padded (n_pad,) arrays: x y z nx ny nz area r2min
    bits: Any  # (n_pad, n_pad/8) uint8, or None when all visible
    near_rows: Int[Array, " m"]
    near_cols: Int[Array, " m"]
    near_corr: Float[Array, " m"]
    row_scale: Float[Array, " n_pad"]


def _tile_slice(arrays: tuple, start, size: int) -> tuple:
    return tuple(jax.lax.dynamic_slice(a, (start,), (size,)) for a in arrays)


def _tiled_forward(tile: int, bitorder: str, arrs: _TiledArrays, x: Array) -> Array:
    """G @ x for padded x: row tiles of the kernel, the sparse correction, the row scale."""
    n_pad = x.shape[0]

    # checkpointed: under reverse mode each tile of G is recomputed, never
    # kept as a residual (that would be all of G, for every bounce); forward
    # mode and linear transposition (lineax) go through it as through any scan
    @partial(jax.checkpoint, prevent_cse=False)
    def body(_, t):
        i0 = t * tile
        g = pair_factors(_tile_slice(arrs.rows, i0, tile), arrs.cols)
        if arrs.bits is not None:
            b = jax.lax.dynamic_slice(arrs.bits, (i0, 0), (tile, arrs.bits.shape[1]))
            g = jnp.where(_unpack_bits(b, bitorder) != 0, g, 0.0)
        return None, g @ x

    _, y = jax.lax.scan(body, None, jnp.arange(n_pad // tile))
    y = y.reshape(n_pad)
    y = y + jax.ops.segment_sum(arrs.near_corr * x[arrs.near_cols], arrs.near_rows, num_segments=n_pad)
    return arrs.row_scale * y


def _tiled_transpose(tile: int, bitorder: str, arrs: _TiledArrays, y: Array) -> Array:
    """G.T @ y: column tiles of the kernel (G is not symmetric: A_j)."""
    n_pad = y.shape[0]
    y = arrs.row_scale * y

    @partial(jax.checkpoint, prevent_cse=False)
    def body(_, t):
        j0 = t * tile
        cols = _tile_slice(arrs.cols, j0, tile)
        g = pair_factors(arrs.rows, cols)  # (n_pad, tile)
        if arrs.bits is not None:
            b = jax.lax.dynamic_slice(arrs.bits, (0, j0 // 8), (n_pad, tile // 8))
            g = jnp.where(_unpack_bits(b, bitorder) != 0, g, 0.0)
        return None, y @ g

    _, out = jax.lax.scan(body, None, jnp.arange(n_pad // tile))
    out = out.reshape(n_pad)
    return out + jax.ops.segment_sum(arrs.near_corr * y[arrs.near_rows], arrs.near_cols, num_segments=n_pad)


class TiledFormFactors(AbstractFormFactors):
    """G recomputed in row tiles at every product; memory O(n * tile).

    Holds the form-factor positions and normals (centred, divided by the
    scene's size, as structure of arrays padded to a multiple of `tile`), the
    packed shadow bits (None when every pair sees each other), the sparse
    near-field correction and the per-row scale that caps row sums at 1.
    """

    arrays: _TiledArrays
    points: int = eqx.field(static=True)
    tile: int = eqx.field(static=True)
    bitorder: str = eqx.field(static=True)
    info: FormFactorStats = eqx.field(static=True)

    @property
    def n(self) -> int:
        return self.points

    @property
    def kind(self) -> str:
        return "tiled"

    @property
    def stats(self) -> dict[str, int | float | str]:
        return self.info.as_dict()

    @property
    def dtype(self) -> np.dtype:
        return self.arrays.row_scale.dtype

    def _pad(self, x: Array) -> Array:
        n_pad = self.arrays.row_scale.shape[0]
        return jnp.zeros(n_pad, self.dtype).at[: self.n].set(x.astype(self.dtype))

    def matvec(self, x: Float[Array, " n"]) -> Float[Array, " n"]:
        return _tiled_forward(self.tile, self.bitorder, self.arrays, self._pad(x))[: self.n]

    def rmatvec(self, y: Float[Array, " n"]) -> Float[Array, " n"]:
        return _tiled_transpose(self.tile, self.bitorder, self.arrays, self._pad(y))[: self.n]

    def row_sums(self) -> Float[Array, " n"]:
        return self.matvec(jnp.ones(self.n, self.dtype))


def _available_bytes() -> int:
    try:
        stats = jax.devices()[0].memory_stats()
    except Exception:  # noqa: BLE001 -- backends without memory_stats raise various errors
        stats = None
    if stats and "bytes_limit" in stats:
        return int(stats["bytes_limit"] - stats.get("bytes_in_use", 0))
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES"))


def _default_dtype():
    return jnp.float64 if jax.config.jax_enable_x64 else jnp.float32


@partial(jax.jit, static_argnames=("bitorder", "all_visible", "n", "cap"))
def _dense_matrix(rows, cols, bits, near_rows, near_cols, near_corr, *, bitorder, all_visible, n, cap):
    g = pair_factors(rows, cols)
    if not all_visible:
        g = jnp.where(_unpack_bits(bits, bitorder)[:, :n] != 0, g, 0.0)
    g = g.at[near_rows, near_cols].add(near_corr)
    sums = g.sum(axis=1)
    if cap:
        g = g * jnp.where(sums > 1.0, 1.0 / jnp.where(sums > 1.0, sums, 1.0), 1.0)[:, None]
    return g, sums


@partial(jax.jit, static_argnames=("tile", "bitorder"))
def _tiled_row_sums(arrs, *, tile, bitorder):
    return _tiled_forward(tile, bitorder, arrs, jnp.ones_like(arrs.row_scale))


def _soa(points, normals, area, r2_min, centre, scale, dtype):
    p = (points - centre) / scale
    rows = tuple(jnp.asarray(a, dtype) for a in (*p.T, *normals.T, r2_min / scale**2))
    cols = tuple(jnp.asarray(a, dtype) for a in (*p.T, *normals.T, area / scale**2, r2_min / scale**2))
    return rows, cols


def _is_mesh(x: Any) -> bool:
    return all(hasattr(x, k) for k in ("points", "normals", "area", "cell_polygons", "cell_counts", "cell_size"))


def mesh_cells(mesh: Any) -> tuple[NDArray, NDArray, NDArray | None]:
    """(polygons, counts, owner) of what each mesh point stands for: the
    mesh's convex pieces (`piece_polygons`, `piece_counts`, `piece_owner`)
    where it has them, else its cell polygons (owner None)."""
    if all(hasattr(mesh, k) for k in ("piece_polygons", "piece_counts", "piece_owner")):
        return np.asarray(mesh.piece_polygons), np.asarray(mesh.piece_counts), np.asarray(mesh.piece_owner)
    return np.asarray(mesh.cell_polygons), np.asarray(mesh.cell_counts), None


def mesh_positions(mesh: Any) -> Float[NDArray, "n 3"]:
    """The form-factor positions of a `Mesh`: area centroids of what each point stands for.

    With the mesh's pieces this is exact.  With cell polygons only, a cell
    that is partly covered (area weight below its polygon's area) may have its
    centroid under the covering solid, where it would see nothing: such
    points keep the mesh point itself, which the mesh places on what the
    point stands for.
    """
    poly, count, owner = mesh_cells(mesh)
    n = mesh.n if hasattr(mesh, "n") else len(mesh.area)
    pos = cell_centroids(poly, count, owner, n=n)
    if owner is None:
        areas, _ = _fan_centroids(np.asarray(poly, dtype=np.float64), np.asarray(count, dtype=np.int64))
        partial_cell = np.asarray(mesh.area) < (1.0 - 1e-9) * areas
        pos = np.where(partial_cell[:, None], np.asarray(mesh.points, dtype=np.float64), pos)
    return pos


def make_operator(
    points: Any,
    normals: Any,
    area: Float[NDArray, " n"] | None = None,
    visibility: Any = None,
    near_field: NearField | None = None,
    *,
    memory_budget_bytes: int | None = None,
    dtype: Any = None,
    kind: str | None = None,
    tile: int | None = None,
    cap_row_sums: bool = True,
    c: float = NEAR_FIELD_CELLS,
) -> DenseFormFactors | TiledFormFactors:
    """The form-factor operator G of the mesh, dense or tiled.

    Two ways to call it:

    * ``make_operator(points, normals, area, visibility, near_field, ...)``:
      points (n, 3) the form-factor positions, normals (n, 3), area (n,), as
      given to `near_field`;
    * ``make_operator(mesh, visibility, ...)`` with a `nishita_jax.mesh.Mesh`:
      positions from `mesh_positions`, near field (radius c) from the mesh's
      cells.

    visibility: a `PackedVisibility` (`bits` (n, ceil(n/8)) uint8 from
    np.packbits along axis 1, `bitorder`, `all_visible`; all visible gives
    the paper's "without shadow functions").  The dense kind is chosen when
    three n x n arrays of `dtype` (default float64 under x64) fit in
    `memory_budget_bytes` (default: half the memory available now), else the
    tiled one; kind="dense"|"tiled" forces it, and `tile` sets the rows per
    tile.  With cap_row_sums, a row of G summing above 1 (the far-field point
    formula overestimates by a fraction of a percent) is scaled down to 1;
    how many rows and by how much is in `.stats`.
    """
    if _is_mesh(points):
        if area is not None or visibility is not None or near_field is not None:
            raise ArgumentError("make_operator(mesh, visibility, ...): pass the options by keyword")
        mesh, visibility = points, normals
        poly, count, owner = mesh_cells(mesh)
        pos = mesh_positions(mesh)
        near_field = globals()["near_field"](
            pos, mesh.normals, mesh.area, poly, count, mesh.cell_size, visibility, c=c, cell_owner=owner
        )
        points, normals, area = pos, mesh.normals, mesh.area
    if visibility is None or near_field is None:
        raise ArgumentError("make_operator needs visibility and near_field (or call it as make_operator(mesh, visibility))")
    return _make_operator(
        points, normals, area, visibility, near_field, memory_budget_bytes=memory_budget_bytes,
        dtype=dtype, kind=kind, tile=tile, cap_row_sums=cap_row_sums,
    )


def _make_operator(points, normals, area, visibility, near_field, *, memory_budget_bytes, dtype, kind, tile, cap_row_sums):
    t0 = time.perf_counter()
    points, normals, area = _check_mesh(points, normals, area)
    n = len(points)
    if near_field.n != n:
        raise ArgumentError(f"near_field is for {near_field.n} points, the mesh has {n}")
    if getattr(visibility, "n", n) != n:
        raise ArgumentError(f"visibility is for {visibility.n} points, the mesh has {n}")
    dtype = jnp.dtype(_default_dtype() if dtype is None else dtype)
    if dtype not in (jnp.dtype(jnp.float32), jnp.dtype(jnp.float64)):
        raise ArgumentError(f"dtype must be float32 or float64, got {dtype}")
    if dtype == jnp.dtype(jnp.float64) and not jax.config.jax_enable_x64:
        raise ArgumentError("dtype float64 needs jax_enable_x64 (set JAX_ENABLE_X64=1)")
    itemsize = dtype.itemsize
    if memory_budget_bytes is None:
        memory_budget_bytes = _available_bytes() // 2
    if kind is None:
        kind = "dense" if 3 * n * n * itemsize <= memory_budget_bytes else "tiled"
    if kind not in ("dense", "tiled"):
        raise ArgumentError(f"kind must be 'dense' or 'tiled', got {kind!r}")
    all_visible = _vis_all_visible(visibility)
    bitorder = _vis_bitorder(visibility)
    if not all_visible:
        bits_np = np.asarray(visibility.bits, dtype=np.uint8)
        if bits_np.shape != (n, (n + 7) // 8):
            raise ArgumentError(f"visibility.bits must be (n, ceil(n/8)) = ({n}, {(n + 7) // 8}), got {bits_np.shape}")
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0)) if n else np.zeros(3)
    scale = _length_scale(points)
    near_rows = jnp.asarray(near_field.rows, jnp.int32)
    near_cols = jnp.asarray(near_field.cols, jnp.int32)
    near_corr = jnp.asarray(near_field.correction, dtype)
    if kind == "dense":
        rows, cols = _soa(points, normals, area, near_field.r2_min, centre, scale, dtype)
        bits = None if all_visible else jnp.asarray(bits_np)
        matrix, sums = _dense_matrix(
            rows, cols, bits, near_rows, near_cols, near_corr,
            bitorder=bitorder, all_visible=all_visible, n=n, cap=cap_row_sums,
        )
        sums = np.asarray(sums, dtype=np.float64)
        memory = n * n * itemsize
        tile_used = n
    else:
        if tile is None:
            tile = max(8, min(1024, TILE_BYTES // max(1, n * itemsize), n))
            # as many tiles as that needs, then as small as they can be: least padding
            tile = -(-n // -(-n // tile)) if n else 8
        if int(tile) < 1:
            raise ArgumentError(f"tile must be >= 1, got {tile}")
        tile = int(-(-int(tile) // 8) * 8)
        n_pad = max(tile, -(-n // tile) * tile)
        pad = n_pad - n

        def padded(a):
            return np.concatenate([a, np.zeros((pad,) + a.shape[1:], a.dtype)])

        # padding points sit at the centre with zero normal and area: their
        # rows and columns of G vanish
        p_pad = np.concatenate([points, np.tile(centre, (pad, 1))])
        rows, cols = _soa(p_pad, padded(normals), padded(area), padded(near_field.r2_min), centre, scale, dtype)
        if all_visible:
            bits = None
        else:
            b = np.zeros((n_pad, n_pad // 8), np.uint8)
            b[:n, : bits_np.shape[1]] = bits_np  # padding columns have zero area anyway
            bits = jnp.asarray(b)
        arrs = _TiledArrays(
            rows=rows, cols=cols, bits=bits, near_rows=near_rows, near_cols=near_cols,
            near_corr=near_corr, row_scale=jnp.ones(n_pad, dtype),
        )
        sums_pad = np.asarray(_tiled_row_sums(arrs, tile=tile, bitorder=bitorder), dtype=np.float64)
        sums = sums_pad[:n]
        if cap_row_sums:
            s = np.where(sums_pad > 1.0, 1.0 / np.where(sums_pad > 1.0, sums_pad, 1.0), 1.0)
            arrs = eqx.tree_at(lambda a: a.row_scale, arrs, jnp.asarray(s, dtype))
        memory = 4 * tile * n_pad * itemsize + (0 if bits is None else n_pad * n_pad // 8)
        tile_used = tile
    over = sums > 1.0
    stats = FormFactorStats(
        kind=kind,
        n=n,
        dtype=str(dtype),
        tile=int(tile_used),
        near_pairs=near_field.pairs,
        row_sum_max=float(sums.max(initial=0.0)),
        row_sum_min=float(sums.min()) if n else 0.0,
        rows_scaled=int(over.sum()) if cap_row_sums else 0,
        row_excess_max=float((sums - 1.0).max(initial=0.0)),
        seconds=time.perf_counter() - t0,
        memory_bytes=int(memory),
    )
    if kind == "dense":
        return DenseFormFactors(matrix=matrix, info=stats)
    return TiledFormFactors(arrays=arrs, points=n, tile=tile_used, bitorder=bitorder, info=stats)


# --------------------------------------------------------------------------
# gathering at sensors and grid points


@jax.jit
def _gather_kernel(rows, cols, visible):
    return jnp.where(visible, pair_factors(rows, cols), 0.0)


def gather_matrix(
    targets: Float[NDArray, "S 3"],
    target_normals: Float[NDArray, "S 3"],
    points: Any,
    normals: Any,
    area: Float[NDArray, " n"] | None = None,
    visible: Bool[NDArray, "S n"] | None = None,
    cell_polygons: Float[NDArray, "P K 3"] | None = None,
    cell_counts: Int[NDArray, " P"] | None = None,
    cell_size: Float[NDArray, " n"] | None = None,
    *,
    c: float = NEAR_FIELD_CELLS,
    cell_owner: Int[NDArray, " P"] | None = None,
) -> Float[NDArray, "S n"]:
    """(S, n) float64 form factors from sensor or grid points to the mesh points.

    The indirect illuminance at target s is (gather @ (rho * E))[s].  Called
    as ``gather_matrix(targets, target_normals, points, normals, area,
    visible, cell_polygons, cell_counts, cell_size)`` (mesh arrays as for
    `near_field`) or ``gather_matrix(targets, target_normals, mesh,
    visible)``.  The same point formula as G, with the exact factor of what
    point j stands for where the target is closer than c * cell_size_j,
    times visible[s, j].
    """
    if _is_mesh(points):
        mesh, visible = points, normals
        cell_polygons, cell_counts, cell_owner = mesh_cells(mesh)
        points, normals, area, cell_size = mesh_positions(mesh), mesh.normals, mesh.area, mesh.cell_size
    if area is None or visible is None or cell_polygons is None or cell_counts is None or cell_size is None:
        raise ArgumentError("gather_matrix needs area, visible, cell_polygons, cell_counts and cell_size (or a mesh)")
    targets = np.asarray(targets, dtype=np.float64)
    target_normals = np.asarray(target_normals, dtype=np.float64)
    points, normals, area, cell_size = _check_mesh(points, normals, area, cell_size)
    s, n = len(targets), len(points)
    visible = np.asarray(visible, dtype=bool)
    if targets.shape != (s, 3) or target_normals.shape != (s, 3):
        raise ArgumentError("targets and target_normals must be (S, 3)")
    if visible.shape != (s, n):
        raise ArgumentError(f"visible must be (S, n) = ({s}, {n}), got {visible.shape}")
    if not (np.all(np.isfinite(targets)) and np.all(np.isfinite(target_normals))):
        raise ArgumentError("targets or target_normals hold a NaN or an infinity")
    cells = _Cells.build(cell_polygons, cell_counts, cell_owner, area)
    if s == 0 or n == 0:
        return np.zeros((s, n))
    r2_min = (cell_size / 4.0) ** 2
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    scale = _length_scale(points, targets)
    rows, cols = _soa(points, normals, area, r2_min, centre, scale, _default_dtype())
    t = (targets - centre) / scale
    trows = tuple(jnp.asarray(a, rows[0].dtype) for a in (*t.T, *target_normals.T, np.zeros(s)))
    g = np.array(_gather_kernel(trows, cols, jnp.asarray(visible)), dtype=np.float64)
    if c > 0.0:
        dm = cKDTree(targets).sparse_distance_matrix(cKDTree(points), c * float(cell_size.max()), output_type="ndarray")
        i = dm["i"].astype(np.int64)
        j = dm["j"].astype(np.int64)
        keep = (dm["v"] < c * cell_size[j]) & visible[i, j]
        i, j = i[keep], j[keep]
        exact, _ = _exact_pairs(targets, target_normals, cells, i, j, _length_scale(points, cells.poly, targets))
        g[i, j] = exact
    return g
