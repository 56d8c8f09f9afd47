"""The near field of the form factors (paper §3.2, eq. 7), in NumPy float64.

`nishita_jax.formfactor` couples mesh points by the point formula
cos_i cos_j A_j / (pi r^2), the first term of an expansion in (cell width / r):
wrong near its own cell and infinite as r -> 0.  What it cannot do is here,
once per geometry, in float64:

* where each point receives (`cell_centroids`, `mesh_positions`);
* the exact point-to-polygon form factor (`point_polygon_factor`: Lambert's
  contour integral, the paper's eq. (14) with L = 1/pi, after clipping each
  polygon to the horizon of the receiving point, by `nishita_jax.direct`);
* the sparse list of close pairs and their correction (`near_field`: exact
  minus the kernel's own value, so that the dense kernel needs no distance
  test), and the exact pairs of a gather at sensors (`gather_exact_pairs`).

Receiving position.  A mesh point on the edge between two faces (the floor at
the foot of a wall) lies in the plane of the other face, where the exact
factor to that face is 0 although it is 1/2 an epsilon away: a point formula
at such a node loses half of its hemisphere (a room's corner nodes sum to
1/4).  Form factors, and the shadow functions with them, are therefore taken
at the *form-factor position* of each point, the area centroid of what it
stands for: the node itself inside a face, a quarter of a cell inside the face
on its edges, the centroid of the uncovered part next to a solid standing on
the face.  What a point stands for is best given as convex pieces with an
owner (`cell_owner`, as a `Mesh` has them): a cell half covered by a desk is
then exact; with one cell polygon per point the factor is scaled by the
uncovered fraction, which undercounts a cell whose covered part the receiver
could not see anyway (rows of the desk's foot then sum to 0.86 instead of 1).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import os
import time

import numpy as np

from ._tolerance import TOL
from ._types import ArrayLike, Bool, Float, Int, NDArray
from .direct import polygon_illuminance_padded
from .budget import Progress
from .errors import ArgumentError
from .mesh import Mesh
from .neighbours import close_pairs, pairs_between
from .visibility import PackedVisibility, check_visibility

__all__ = [
    "NEAR_FIELD_CELLS",
    "PAIR_CHUNK",
    "kernel_r2_min",
    "cell_centroids",
    "mesh_cells",
    "mesh_positions",
    "point_polygon_factor",
    "point_factor_pairs",
    "check_mesh_arrays",
    "check_target_arrays",
    "length_scale_of",
    "CellPieces",
    "NearField",
    "near_field",
    "gather_exact_pairs",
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

#: pairs per thread of the exact near field (fewer are not worth a thread).
_PAIRS_PER_THREAD = 20_000
#: the most pairs of the exact near field in one chunk (its clipping holds a few kB per pair)
_MAX_CHUNK = 1 << 16


def kernel_r2_min(cell_size: Float[NDArray, " n"]) -> Float[NDArray, " n"]:
    """(n,) float64: the kernel's clamp of r^2 per point, (cell_size / 4)^2.

    The larger of the two points' clamps applies to a pair: every pair stays
    finite (coincident points on a shared edge included) and A_i G_ij = A_j
    G_ji stays exact.  The near field replaces the clamped value wherever it
    matters (r < `NEAR_FIELD_CELLS` cell widths).
    """
    return (np.asarray(cell_size, dtype=np.float64) / 4.0) ** 2


# --------------------------------------------------------------------------
# cell centroids


def _cross(a: Float[NDArray, "... 3"], b: Float[NDArray, "... 3"]) -> Float[NDArray, "... 3"]:
    """Cross product along the last axis (np.cross copies its inputs: slow on big batches)."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def _fan_centroids(
    poly: Float[NDArray, "P K 3"], count: Int[NDArray, " P"]
) -> tuple[Float[NDArray, " P"], Float[NDArray, "P 3"]]:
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
    """(n, 3) float64: the form-factor position of each point, the area centroid of what it stands for.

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


def _in_convex(
    poly: Float[NDArray, "P K 3"], count: Int[NDArray, " P"], x: Float[NDArray, "P 3"]
) -> Bool[NDArray, " P"]:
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
    tol = TOL.in_piece * size[:, None] ** 2 * np.sqrt((normal * normal).sum(axis=1))[:, None]
    return np.all((side >= -tol) | ~valid, axis=1) & (count >= 3)


def mesh_cells(mesh: Mesh) -> tuple[Float[NDArray, "P K 3"], Int[NDArray, " P"], Int[NDArray, " P"]]:
    """(polygons, counts, owner) of what each mesh point stands for: the mesh's
    disjoint convex pieces (`Mesh.piece_polygons`, `piece_counts`, `piece_owner`)."""
    return np.asarray(mesh.piece_polygons), np.asarray(mesh.piece_counts), np.asarray(mesh.piece_owner)


def mesh_positions(mesh: Mesh) -> Float[NDArray, "n 3"]:
    """(n, 3) float64: the form-factor positions of a `Mesh`, the area centroids of its pieces."""
    poly, count, owner = mesh_cells(mesh)
    return cell_centroids(poly, count, owner, n=mesh.n)


# --------------------------------------------------------------------------
# the exact point-to-polygon factor and the point formula


def _emitting_planes(
    poly: Float[NDArray, "N K 3"], count: Int[NDArray, " N"]
) -> tuple[Float[NDArray, "N 3"], Bool[NDArray, " N"]]:
    """(N, 3) unit Newell normals of padded polygons (their emitting side), and (N,) whether
    the polygon has an area and at least 3 vertices."""
    k = poly.shape[1]
    slot = np.arange(k)
    valid = slot[None, :] < count[:, None]
    nxt = (slot[None, :] + 1) % np.maximum(count, 1)[:, None]
    b = np.take_along_axis(poly, nxt[..., None], axis=1)
    pnormal = (_cross(poly, b) * valid[..., None]).sum(axis=1)
    plen = np.linalg.norm(pnormal, axis=1)
    return pnormal / np.where(plen > 0.0, plen, 1.0)[:, None], (plen > 0.0) & (count >= 3)


def _in_front(
    p: Float[NDArray, "N 3"], poly: Float[NDArray, "N K 3"], unit: Float[NDArray, "N 3"], ok: Bool[NDArray, " N"], eps: float
) -> Bool[NDArray, " N"]:
    """(N,) bool: polygon k (with `_emitting_planes` unit, ok) has an area and p[k] lies
    more than eps in front of its emitting side."""
    return ok & (((p - poly[:, 0, :]) * unit).sum(axis=1) > eps)


def _factor_in_front(
    p: Float[NDArray, "N 3"], nrm: Float[NDArray, "N 3"], poly: Float[NDArray, "N K 3"], count: Int[NDArray, " N"]
) -> Float[NDArray, " N"]:
    """The exact factor of polygons known to lie in front of their points."""
    return polygon_illuminance_padded(p, nrm, poly, count, 1.0 / np.pi)


def point_polygon_factor(
    points: Float[NDArray, "N 3"],
    normals: Float[NDArray, "N 3"],
    poly: Float[NDArray, "N K 3"],
    count: Int[NDArray, " N"],
    *,
    length_scale: float | None = None,
) -> Float[NDArray, " N"]:
    """(N,) float64: the exact form factor from a point (with its receiving normal) to a convex polygon.

    F = 1/pi * integral over the polygon of cos_i cos_j / r^2 dA: the
    illuminance from the polygon at luminance 1/pi
    (`direct.polygon_illuminance_padded`, Lambert's contour integral over the
    polygon clipped to the point's horizon).  The polygon (first count[k]
    vertices of poly[k]) emits on the side from which its vertices run
    counter-clockwise; a point behind it, or in its plane (within
    TOL.on_surface times `length_scale`, default the bounding-box diagonal of
    the points and polygons), gets exactly 0.  Edges through the point and
    zero-length edges add 0, so the result is always finite.
    """
    p = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    poly = np.asarray(poly, dtype=np.float64)
    count = np.asarray(count, dtype=np.int64)
    if p.shape[0] == 0:
        return np.zeros(0)
    if length_scale is None:
        length_scale = float(np.linalg.norm(np.ptp(np.concatenate([p, poly.reshape(-1, 3)]), axis=0)))
    # direct's own front test is > 0: a point an ulp off the polygon's plane
    # would get a rounding-sized factor instead of 0
    eps = TOL.on_surface * max(length_scale, np.finfo(float).tiny)
    idx = np.flatnonzero(_in_front(p, poly, *_emitting_planes(poly, count), eps))
    f = np.zeros(len(p))
    if len(idx):
        f[idx] = _factor_in_front(p[idx], nrm[idx], poly[idx], count[idx])
    return f


def point_factor_pairs(
    pi: Float[NDArray, "m 3"],
    ni: Float[NDArray, "m 3"],
    pj: Float[NDArray, "m 3"],
    nj: Float[NDArray, "m 3"],
    area_j: Float[NDArray, " m"],
    r2_min: Float[NDArray, " m"],
) -> Float[NDArray, " m"]:
    """(m,) float64: the point formula for a list of pairs, in NumPy: the same
    arithmetic as `formfactor.pair_factors` (without v), for the near-field correction."""
    d = pj - pi
    r2 = (d * d).sum(axis=1)
    ci = np.maximum((ni * d).sum(axis=1), 0.0)
    cj = np.maximum(-(nj * d).sum(axis=1), 0.0)
    r2c = np.maximum(r2, r2_min)
    ok = r2c > 0.0
    safe = np.where(ok, r2c, 1.0)
    return np.where(ok, ci * cj * area_j / (np.pi * safe * safe), 0.0)


# --------------------------------------------------------------------------
# checked inputs


def check_mesh_arrays(
    points: ArrayLike, normals: ArrayLike, area: ArrayLike, cell_size: ArrayLike | None = None
) -> tuple[Float[NDArray, "n 3"], Float[NDArray, "n 3"], Float[NDArray, " n"], Float[NDArray, " n"] | None]:
    """The mesh arrays as float64, checked: points and normals (n, 3), area (n,) >= 0,
    all finite; cell_size (n,) finite and > 0 when given (else None)."""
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
        return points, normals, area, None
    cell_size = np.asarray(cell_size, dtype=np.float64)
    if cell_size.shape != (n,) or not np.all(np.isfinite(cell_size)) or np.any(cell_size <= 0.0):
        raise ArgumentError("cell_size must be (n,), finite and > 0")
    return points, normals, area, cell_size


def check_target_arrays(
    targets: ArrayLike, target_normals: ArrayLike, visible: ArrayLike, n: int
) -> tuple[Float[NDArray, "S 3"], Float[NDArray, "S 3"], Bool[NDArray, "S n"]]:
    """The targets of a gather as float64, checked: targets and target_normals (S, 3),
    finite; visible (S, n) bool, for n mesh points."""
    targets = np.asarray(targets, dtype=np.float64)
    target_normals = np.asarray(target_normals, dtype=np.float64)
    visible = np.asarray(visible, dtype=bool)
    s = len(targets)
    if targets.shape != (s, 3) or target_normals.shape != (s, 3):
        raise ArgumentError("targets and target_normals must be (S, 3)")
    if visible.shape != (s, n):
        raise ArgumentError(f"visible must be (S, n) = ({s}, {n}), got {visible.shape}")
    if not (np.all(np.isfinite(targets)) and np.all(np.isfinite(target_normals))):
        raise ArgumentError("targets or target_normals hold a NaN or an infinity")
    return targets, target_normals, visible


def length_scale_of(*arrays: ArrayLike) -> float:
    """The diagonal of the bounding box of all the (..., 3) points given; 1 when that is 0."""
    pts = np.concatenate([np.asarray(a).reshape(-1, 3) for a in arrays])
    scale = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))) if len(pts) else 0.0
    return scale if scale > 0.0 else 1.0


@dataclasses.dataclass(frozen=True, eq=False)
class CellPieces:
    """The convex pieces each of n points stands for, grouped by owner (CSR).

    poly (P, K, 3) float64 and count (P,) int64: the padded pieces; unit
    (P, 3) their unit normals (emitting side), emits (P,) whether they have an
    area; order (P,) piece indices sorted by owner, start (n,) and per (n,)
    where each point's run of them starts and how long it is; ratio (n,)
    float64, area_j over the total area of j's pieces (1 for pieces, below 1
    for a cell polygon partly covered).
    """

    poly: Float[NDArray, "P K 3"]
    count: Int[NDArray, " P"]
    unit: Float[NDArray, "P 3"]
    emits: Bool[NDArray, " P"]
    order: Int[NDArray, " P"]
    start: Int[NDArray, " n"]
    per: Int[NDArray, " n"]
    ratio: Float[NDArray, " n"]

    @classmethod
    def build(
        cls,
        cell_polygons: ArrayLike,
        cell_counts: ArrayLike,
        cell_owner: ArrayLike | None,
        area: Float[NDArray, " n"],
    ) -> CellPieces:
        """Checked pieces: one polygon per point without `cell_owner`, else owner (P,) of each."""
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
        start = (np.cumsum(per) - per).astype(np.int64)  # (n,), also for n = 0
        ratio = np.where(tot > 0.0, area / np.where(tot > 0.0, tot, 1.0), 0.0)
        return cls(poly, count, *_emitting_planes(poly, count), order, start, per, ratio)

    def expand(self, j: Int[NDArray, " m"]) -> tuple[Int[NDArray, " q"], Int[NDArray, " q"]]:
        """For pairs with cells j: (pair index, piece index) for every piece of each j."""
        reps = self.per[j]
        pair = np.repeat(np.arange(len(j)), reps)
        first = np.repeat(np.cumsum(reps) - reps, reps)
        offset = np.arange(len(pair)) - first
        return pair, self.order[self.start[j[pair]] + offset]


#: (receiver, point) pairs taken at once by the exact factors of a near field (here and in
#: `linear`): their temporaries (a few (pieces, 4, 3) arrays) stay near 0.2 GB however many
#: sensors a gather has
PAIR_CHUNK = 1 << 20


def _exact_pairs(
    ti: Float[NDArray, "S 3"],
    tn: Float[NDArray, "S 3"],
    cells: CellPieces,
    i: Int[NDArray, " m"],
    j: Int[NDArray, " m"],
    scale: float,
) -> tuple[Float[NDArray, " m"], Bool[NDArray, " m"]]:
    """The exact factor from receiver i to everything point j stands for, and a mask
    of the pairs for which it can be > 0 (some vertex above the receiver's horizon).

    The pieces' planes are the mesh's, so their in-plane test (`point_polygon_factor`'s)
    reads `cells.unit` instead of computing a normal per pair."""
    if len(i) > PAIR_CHUNK:
        parts = [_exact_pairs(ti, tn, cells, i[s:s + PAIR_CHUNK], j[s:s + PAIR_CHUNK], scale) for s in range(0, len(i), PAIR_CHUNK)]
        return np.concatenate([e for e, _ in parts]), np.concatenate([f for _, f in parts])
    pair, piece = cells.expand(j)
    eps = TOL.on_surface * scale
    # np.take along axis 0 is several times faster than fancy indexing of rows
    poly = np.take(cells.poly, piece, axis=0)
    count = cells.count[piece]
    rec = i[pair]
    p, n = np.take(ti, rec, axis=0), np.take(tn, rec, axis=0)
    valid = np.arange(poly.shape[1])[None, :] < count[:, None]
    above = ((((poly - p[:, None, :]) * n[:, None, :]).sum(axis=2) > eps) & valid).any(axis=1)
    k = np.flatnonzero(above & _in_front(p, poly, np.take(cells.unit, piece, axis=0), cells.emits[piece], eps))
    f = np.zeros(len(pair))
    f[k] = _factor_in_front(np.take(p, k, axis=0), np.take(n, k, axis=0), np.take(poly, k, axis=0), count[k])
    exact = np.bincount(pair, weights=f, minlength=len(i)) * cells.ratio[j]
    facing = np.bincount(pair, weights=above, minlength=len(i)) > 0
    return exact, facing


# --------------------------------------------------------------------------
# the near field of the operator


@dataclasses.dataclass(frozen=True, eq=False)
class NearField:
    """Sparse exact correction for close pairs.

    rows, cols:  (m,) int32, the pair (i receives from j), i != j, v_ij = 1
                 (pairs in shadow need no correction: both terms carry v_ij)
    correction:  (m,) float64, exact_ij - kernel_ij
    exact:       (m,) float64, the exact factor from p_i to what j stands for
                 (its pieces, or its cell times A_j / area(cell_j))
    r2_min:      (n,) float64, the kernel's clamp `kernel_r2_min` per point
    c:           near-field radius in cell widths
    seconds:     wall clock of `near_field`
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


def _off_plane_and_visible(points: Float[NDArray, "n 3"], normals: Float[NDArray, "n 3"], i: Int[NDArray, " m"],
                           j: Int[NDArray, " m"], visibility: PackedVisibility, eps: float) -> Bool[NDArray, " m"]:
    """The pairs off one plane (on one, kernel = exact = 0) that see each other, in blocks: a floor's
    6.7 million close pairs held 1.2 GiB of gathered coordinates at once."""
    keep = np.zeros(len(i), bool)
    for s in range(0, len(i), PAIR_CHUNK):
        a, b = i[s:s + PAIR_CHUNK], j[s:s + PAIR_CHUNK]
        d = np.take(points, b, axis=0) - np.take(points, a, axis=0)
        coplanar = (np.abs((np.take(normals, a, axis=0) * d).sum(axis=1)) <= eps) & (np.abs((np.take(normals, b, axis=0) * d).sum(axis=1)) <= eps)
        keep[s:s + PAIR_CHUNK] = ~coplanar & visibility.pair_visible(a, b)
    return keep


def near_field(
    points: Float[NDArray, "n 3"],
    normals: Float[NDArray, "n 3"],
    area: Float[NDArray, " n"],
    cell_polygons: Float[NDArray, "P K 3"],
    cell_counts: Int[NDArray, " P"],
    cell_size: Float[NDArray, " n"],
    visibility: PackedVisibility,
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
    grid of cells (`neighbours`), never with an n x n distance matrix.  The exact factor is
    multiplied by the shadow function v_ij of `visibility`.
    """
    t0 = time.perf_counter()
    points, normals, area, cell_size = check_mesh_arrays(points, normals, area, cell_size)
    if not np.isfinite(c) or c < 0.0:
        raise ArgumentError(f"near-field radius c must be finite and >= 0, got {c}")
    n = len(points)
    visibility = check_visibility(visibility, n)
    cells = CellPieces.build(cell_polygons, cell_counts, cell_owner, area)
    r2_min = kernel_r2_min(cell_size)
    empty = np.zeros(0, dtype=np.int32)
    if n < 2 or c == 0.0:
        return NearField(empty, empty, np.zeros(0), np.zeros(0), r2_min, float(c), time.perf_counter() - t0)
    scale = length_scale_of(points, cells.poly)
    i, j = close_pairs(points, cell_size, c)
    keep = _off_plane_and_visible(points, normals, i, j, visibility, TOL.on_surface * scale)
    i, j = i[keep], j[keep]

    def one(k: Int[NDArray, " k"]) -> tuple[Float[NDArray, " k"], Bool[NDArray, " k"], Float[NDArray, " k"]]:
        a, b = i[k], j[k]
        return (*_exact_pairs(points, normals, cells, a, b, scale), point_factor_pairs(
            points[a], normals[a], points[b], normals[b], area[b], np.maximum(r2_min[a], r2_min[b])))

    # chunks on threads: the exact factor is vectorised NumPy, which releases the GIL (several
    # chunks per thread, so that a long stage can say how far it is; none over _MAX_CHUNK pairs)
    threads = max(1, min(os.cpu_count() or 1, len(i) // _PAIRS_PER_THREAD))
    count = max(1, min(8 * threads, len(i) // _PAIRS_PER_THREAD), -(-len(i) // _MAX_CHUNK))
    chunks = np.array_split(np.arange(len(i)), count)
    progress = Progress(f"near field of {len(i)} pairs", len(i), quiet=1.0)
    parts = []
    with concurrent.futures.ThreadPoolExecutor(threads) as pool:
        for part in pool.map(one, chunks):
            parts.append(part)
            progress.update(sum(len(e) for e, _, _ in parts))
    progress.close()
    exact, facing, kernel = (np.concatenate(x) for x in zip(*parts))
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


def gather_exact_pairs(
    targets: Float[NDArray, "S 3"],
    target_normals: Float[NDArray, "S 3"],
    points: Float[NDArray, "n 3"],
    cells: CellPieces,
    cell_size: Float[NDArray, " n"],
    visible: Bool[NDArray, "S n"],
    c: float,
) -> tuple[Int[NDArray, " m"], Int[NDArray, " m"], Float[NDArray, " m"]]:
    """The near field of a gather: (s, j, exact) for every visible pair of target s and
    mesh point j closer than c * cell_size_j, exact the factor from the target to
    what j stands for (checked arrays, as `formfactor.gather_matrix` passes them)."""
    i, j, dist = pairs_between(targets, points, c * float(cell_size.max()))
    keep = (dist < c * cell_size[j]) & visible[i, j]
    i, j = i[keep], j[keep]
    # the mesh's size, not the targets': a sensor far away must not widen the
    # near-plane tolerance of every other target's exact factors
    exact, _ = _exact_pairs(targets, target_normals, cells, i, j, length_scale_of(points, cells.poly))
    return i, j, exact
