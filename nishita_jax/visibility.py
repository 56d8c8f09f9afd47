"""Binary shadow functions v_ij between points, and segment occlusion queries.

The paper's §3.2 multiplies each form factor by a step function v_ij: 1 if
no object lies between mesh points P_i and P_j, 0 if one does.  Here v_ij is
decided for every pair of points that face each other, as a segment query
against the scene's solids (the room and the light sources never occlude).

What "blocked" means.  Mesh points and sensors lie on the very faces that
could block them, so the decision is made with two tolerances of
`nishita_jax._tolerance.TOL`, both times the caller's `length_scale` L:

* both ends of the segment are pulled in along it by eps = TOL.ray_offset L;
* a solid blocks the pulled-in segment if the segment enters its interior
  shrunk by eta = TOL.on_surface L, i.e. a point with F(S, P) < -eta for every
  face plane S of the solid (the paper's eq. 6).

So a segment that only starts or ends on a surface, or grazes along a face or
an edge, is not blocked; one that passes through a solid is.  The exact test
is parametric clipping of the segment against the solid's planes (Cyrus-Beck)
in float64; it is the NumPy backend, and the referee of the Embree backend.

Embree (through `embreex`, where it imports) decides first whatever float32
cannot get wrong: a segment through a solid shrunk by a margin is blocked, one
that misses every solid grown by it is clear (`nishita_jax._embree`, which
says how the ends of segments on a solid's face are trimmed so that they
decide too).  The rest, 0.1 to 1 % of the segments tested in furnished rooms,
goes to the exact test, so that both backends give the same v.

Culling for `visibility_matrix` (the paper's steps 2 and 3 of §3.2, cheaper):
only pairs that face each other are tested, n_i.(p_j - p_i) > eta and
n_j.(p_i - p_j) > eta (so points on one face or on coplanar faces never are);
v = 1 for every other pair, whose form factor is zero anyway.  A pair is then
skipped if, for every solid, the segment's bounding box misses the solid's or
the solid lies behind the tangent plane of either point (paper step 2;
bitwise codes per point, `nishita_jax._culling`).  Each unordered pair is tested
once, in row tiles, and the result is stored packed, n^2 / 8 bytes.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import os
import time
from typing import Sequence

import numpy as np

from ._culling import all_culled, behind_codes, outcodes
from ._exact import exact_blocked, padded_planes, solid_groups
from ._embree import HAVE_EMBREE, EndsOf, Frame, SegmentEnds, build_frame, classify_ends, float32_verdicts
from ._tolerance import TOL
from ._types import ArrayLike, Bool, Float, Int, NDArray
from .budget import Progress
from .errors import ArgumentError
from .geometry import ConvexPolyhedron
from .shadowbits import BITORDER, PackedVisibility, check_visibility

__all__ = [
    "HAVE_EMBREE",
    "BITORDER",
    "Occluders",
    "PackedVisibility",
    "check_visibility",
    "pairs_visible",
    "point_ends",
    "segments_visible",
    "visibility_matrix",
    "visibility_to_points",
]

#: segments per batch inside a query (bounds the temporaries).
_CHUNK = 1 << 16


# --------------------------------------------------------------------------
# boxes (the exact test itself is `_exact.exact_blocked`)


def _bbox_meets(
    a: Float[NDArray, "N 3"], b: Float[NDArray, "N 3"], bounds: Float[NDArray, "2 3"]
) -> Bool[NDArray, " N"]:
    out = np.ones(len(a), dtype=bool)
    for axis in range(3):
        lo = np.minimum(a[:, axis], b[:, axis])
        hi = np.maximum(a[:, axis], b[:, axis])
        out &= (hi >= bounds[0, axis]) & (lo <= bounds[1, axis])
    return out


# --------------------------------------------------------------------------
# occluders


class Occluders:
    """The solids that block light, ready for segment queries.

    Built once from the scene's convex solids (light sources and the room
    never occlude).  Holds their planes and bounding boxes, and, where
    `embreex` imports, Embree scenes of the solids shrunk and grown by a
    margin (see the module docstring), built per float32 frame on first use
    and kept.

    polyhedra: tuple of ConvexPolyhedron
    bounds:    (P, 2, 3) float64, per-solid bounding boxes
    groups:    the solids in groups of nearby ones (`SolidGroups`)
    backend:   'embree', 'numpy' (embreex missing, or `use_embree=False`),
               or 'none' (no solid)
    """

    __slots__ = ("polyhedra", "bounds", "backend", "groups", "_frames", "_box", "_planes")

    def __init__(self, polyhedra: Sequence[ConvexPolyhedron], *, use_embree: bool | None = None) -> None:
        polys = tuple(polyhedra)
        for p in polys:
            if not isinstance(p, ConvexPolyhedron):
                raise ArgumentError(f"occluders must be ConvexPolyhedron, got {type(p).__name__}")
            if not np.all(np.isfinite(p.planes)) or not np.all(np.isfinite(p.vertices)):
                raise ArgumentError("an occluder has a non-finite vertex or plane")
        if use_embree and not HAVE_EMBREE:
            raise ArgumentError("use_embree=True but embreex cannot be imported")
        self.polyhedra = polys
        self.bounds = np.array([p.bounds for p in polys]).reshape(-1, 2, 3)
        if not polys:
            self.backend = "none"
        elif HAVE_EMBREE and use_embree is not False:
            self.backend = "embree"
        else:
            self.backend = "numpy"
        self._frames: dict[float, Frame] = {}
        self.groups = solid_groups(self.bounds)
        self._planes = padded_planes(polys)
        self._box = (
            np.stack([self.bounds[:, 0].min(axis=0), self.bounds[:, 1].max(axis=0)]) if polys else np.zeros((2, 3))
        )

    @property
    def empty(self) -> bool:
        return not self.polyhedra

    def __len__(self) -> int:
        return len(self.polyhedra)

    def __repr__(self) -> str:
        return f"Occluders({len(self.polyhedra)} solids, backend={self.backend!r})"

    def frame(self, length_scale: float) -> Frame:
        """The Embree scenes for queries at `length_scale` (backend 'embree' only), built on
        first use and kept: the frame's radius is rounded up to a power of 2."""
        if self.backend != "embree":
            raise ArgumentError(f"Occluders.frame: the {self.backend!r} backend has no Embree frame")
        need = max(0.5 * float(np.linalg.norm(self._box[1] - self._box[0])), 0.5 * length_scale)
        radius = float(2.0 ** np.ceil(np.log2(need)))
        frame = self._frames.get(radius)
        if frame is None:
            frame = build_frame(self.polyhedra, self.bounds, self._box.mean(axis=0), radius)
            self._frames[radius] = frame
        return frame


# --------------------------------------------------------------------------
# the query engine


@dataclasses.dataclass
class _Counts:
    tested: int = 0
    blocked: int = 0
    exact: int = 0


def _resolve(
    occ: Occluders,
    a: Float[NDArray, "N 3"],
    b: Float[NDArray, "N 3"],
    ends: EndsOf | None,
    eps: float,
    eta: float,
    frame: Frame | None,
    counts: _Counts,
) -> Bool[NDArray, " N"]:
    """(N,) bool blocked, for segments a->b that need a test.

    ends = (ends of the starts, index of each start in them, the same for the
    ends); None with frame None for the exact test alone."""
    counts.tested += len(a)
    seg = b - a
    length = np.sqrt(np.einsum("ij,ij->i", seg, seg))
    live = length > 2.0 * eps  # shorter ones have nothing left once both ends are pulled in
    if frame is None:
        out, undecided = np.zeros(len(a), dtype=bool), live
    else:
        out, undecided = float32_verdicts(frame, a, seg, length, live, ends)
    idx = np.nonzero(undecided)[0]
    counts.exact += len(idx)
    if len(idx):
        u = np.take(seg, idx, axis=0) * (eps / length[idx])[:, None]
        out[idx] = exact_blocked(occ.bounds, occ.groups, occ._planes, np.take(a, idx, axis=0) + u, np.take(b, idx, axis=0) - u, eta)
    counts.blocked += int(np.count_nonzero(out))
    return out


def _check_points(name: str, x: ArrayLike, n: int | None = None) -> Float[NDArray, "m 3"]:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ArgumentError(f"{name} must have shape (n, 3), got {arr.shape}")
    if n is not None and len(arr) != n:
        raise ArgumentError(f"{name} has {len(arr)} rows, expected {n}")
    if not np.all(np.isfinite(arr)):
        raise ArgumentError(f"{name} has a NaN or infinite entry")
    return arr


def _check_scale(length_scale: float) -> float:
    s = float(length_scale)
    if not (np.isfinite(s) and s > 0.0):
        raise ArgumentError(f"length_scale must be positive and finite, got {length_scale!r}")
    return s


def _unit_normals(name: str, x: ArrayLike, n: int) -> Float[NDArray, "m 3"]:
    arr = _check_points(name, x, n)
    norm = np.linalg.norm(arr, axis=1)
    if np.any(norm == 0.0):
        raise ArgumentError(f"{name} has a zero-length row")
    return arr / norm[:, None]


def _frame_or_none(occ: Occluders, length_scale: float) -> Frame | None:
    return occ.frame(length_scale) if occ.backend == "embree" else None


def _ends(occ: Occluders, points: Float[NDArray, "m 3"], length_scale: float, frame: Frame) -> SegmentEnds:
    """The points classified as segment ends against the occluders (`_embree.classify_ends`)."""
    return classify_ends(occ.polyhedra, points, TOL.on_occluder * length_scale, frame)


def segments_visible(
    occluders: Occluders,
    starts: Float[NDArray, "N 3"],
    ends: Float[NDArray, "N 3"],
    *,
    length_scale: float,
) -> Bool[NDArray, " N"]:
    """(N,) bool: True where the segment start->end is not blocked by any occluder.

    Ends are pulled in by TOL.ray_offset * length_scale and solids shrunk by
    TOL.on_surface * length_scale (module docstring): a segment that starts,
    ends or grazes on a surface is visible, one through a solid's interior is not.
    """
    a = _check_points("starts", starts)
    b = _check_points("ends", ends, len(a))
    scale = _check_scale(length_scale)
    out = np.ones(len(a), dtype=bool)
    if occluders.empty or len(a) == 0:
        return out
    eps = TOL.ray_offset * scale
    eta = TOL.on_surface * scale
    frame = _frame_or_none(occluders, scale)
    # the union of the solids' boxes here; each solid's own box inside the exact test
    need = _bbox_meets(a, b, occluders._box)
    counts = _Counts()
    for s in range(0, len(a), _CHUNK):
        idx = np.nonzero(need[s : s + _CHUNK])[0] + s
        if len(idx) == 0:
            continue
        aa, bb = a[idx], b[idx]
        ends = None
        if frame is not None:
            own = np.arange(len(idx))
            ends = (_ends(occluders, aa, scale, frame), own, _ends(occluders, bb, scale, frame), own)
        out[idx] = ~_resolve(occluders, aa, bb, ends, eps, eta, frame, counts)
    return out


def point_ends(occluders: Occluders, points: Float[NDArray, "n 3"], *, length_scale: float) -> SegmentEnds | None:
    """The points classified once as segment ends (`_embree.classify_ends`), for `pairs_visible`;
    None where there is no Embree frame (the exact test needs none)."""
    frame = None if occluders.empty else _frame_or_none(occluders, _check_scale(length_scale))
    return None if frame is None else _ends(occluders, _check_points("points", points), length_scale, frame)


def pairs_visible(
    occluders: Occluders,
    points: Float[NDArray, "n 3"],
    i: Int[NDArray, " N"],
    j: Int[NDArray, " N"],
    *,
    length_scale: float,
    ends: SegmentEnds | None,
) -> Bool[NDArray, " N"]:
    """`segments_visible(points[i], points[j])`, with the points' ends classified once (`point_ends`)
    rather than once per segment: a caller that asks about the same points many times over (the
    hierarchical links, level by level) pays the classification once.  The same verdicts: every
    step of the query is per segment."""
    out = np.ones(len(i), dtype=bool)
    if occluders.empty or len(i) == 0:
        return out
    scale = _check_scale(length_scale)
    eps = TOL.ray_offset * scale
    eta = TOL.on_surface * scale
    frame = _frame_or_none(occluders, scale)
    counts = _Counts()
    # gathered and tested a block at a time: over a gather's 1.3 million segments at once the
    # coordinates and their box test cost as much as the queries (fresh pages, memory traffic)
    for s in range(0, len(i), _CHUNK):
        ii, jj = i[s : s + _CHUNK], j[s : s + _CHUNK]
        a, b = np.take(points, ii, axis=0), np.take(points, jj, axis=0)
        need = np.flatnonzero(_bbox_meets(a, b, occluders._box))
        if len(need) == 0:
            continue
        e = None if frame is None else (ends, ii[need], ends, jj[need])
        out[s + need] = ~_resolve(occluders, a[need], b[need], e, eps, eta, frame, counts)
    return out


# --------------------------------------------------------------------------
# packed result


def _tile_rows(
    occ: Occluders,
    p: NDArray,
    nrm: NDArray,
    i0: int,
    i1: int,
    codes: NDArray,
    behind: NDArray,
    ends: SegmentEnds | None,
    eps: float,
    eta: float,
    frame: Frame | None,
    counts: _Counts,
    block: int,
) -> tuple[Bool[NDArray, "t m"], int]:
    """v[i0:i1, i0:] with the pairs i < j decided (the rest True), and the facing pair count.

    Columns go in blocks so that the pairwise temporaries stay in cache."""
    n = len(p)
    rows = np.ones((i1 - i0, n - i0), dtype=bool)
    pt, nt = p[i0:i1], nrm[i0:i1]
    own = np.einsum("ij,ij->i", nrm, p)
    facing = 0
    for j0 in range(i0, n, block):
        j1 = min(j0 + block, n)
        pc = p[j0:j1]
        # n_i.(p_j - p_i) and n_j.(p_i - p_j) by hand: BLAS threads do badly with k = 3
        nc = nrm[j0:j1]
        fi = nt[:, 0, None] * pc[None, :, 0]
        fi += nt[:, 1, None] * pc[None, :, 1]
        fi += nt[:, 2, None] * pc[None, :, 2]
        need = fi > own[i0:i1, None] + eta
        fi = pt[:, 0, None] * nc[None, :, 0]
        fi += pt[:, 1, None] * nc[None, :, 1]
        fi += pt[:, 2, None] * nc[None, :, 2]
        need &= fi > own[None, j0:j1] + eta
        if j0 < i1:
            need &= np.arange(i0, i1)[:, None] < np.arange(j0, j1)[None, :]
        facing += int(np.count_nonzero(need))
        need &= ~all_culled(codes[i0:i1], codes[j0:j1], behind[i0:i1], behind[j0:j1])
        r, c = np.nonzero(need)
        if len(r) == 0:
            continue
        ii = r + i0
        jj = c + j0
        a, b = np.take(p, ii, axis=0), np.take(p, jj, axis=0)
        blocked = _resolve(occ, a, b, None if ends is None else (ends, ii, ends, jj), eps, eta, frame, counts)
        rows[r, c + (j0 - i0)] = ~blocked
    return rows, facing


def _store_tile(bits: NDArray, rows: Bool[NDArray, "t m"], i0: int, i1: int, n: int) -> None:
    """Pack the tile v[i0:i1, i0:] into its rows of `bits` and, transposed, into its columns."""
    t = i1 - i0
    rows[:, :t] &= rows[:, :t].T  # the diagonal block: its lower half from its upper half
    bits[i0:i1, i0 // 8 :] = np.packbits(rows, axis=1, bitorder=BITORDER)
    if i1 < n:
        bits[i1:, i0 // 8 : i1 // 8] = np.packbits(rows[:, t:].T, axis=1, bitorder=BITORDER)


def visibility_matrix(
    occluders: Occluders,
    points: Float[NDArray, "n 3"],
    normals: Float[NDArray, "n 3"],
    *,
    length_scale: float,
    tile: int = 256,
    block: int = 2048,
    workers: int | None = None,
) -> PackedVisibility:
    """The shadow functions v_ij between mesh points (paper §3.2), packed.

    v_ij = 1 where the segment between points i and j is not blocked by an
    occluder, and also wherever the two points do not face each other
    (n_i.(p_j - p_i) <= eta or n_j.(p_i - p_j) <= eta): the form-factor kernel
    zeroes those.  Each unordered pair is decided once, in row tiles of
    `tile` rows (rounded up to a multiple of 8) by `block` columns, so the work
    memory is O(n * tile * workers) besides the n^2/8 bytes of the result.  Tiles
    run on `workers` threads (default: one per CPU; the result does not depend
    on it).  With no occluders the result is all ones and no segment is tested.
    """
    t0 = time.perf_counter()
    p = _check_points("points", points)
    n = len(p)
    nrm = _unit_normals("normals", normals, n)
    scale = _check_scale(length_scale)
    if int(tile) < 1:
        raise ArgumentError(f"tile must be a positive integer, got {tile!r}")
    if int(block) < 1:
        raise ArgumentError(f"block must be a positive integer, got {block!r}")
    tile = 8 * ((int(tile) + 7) // 8)
    if occluders.empty or n < 2:
        return dataclasses.replace(PackedVisibility.all_ones(n), seconds=time.perf_counter() - t0)
    eps = TOL.ray_offset * scale
    eta = TOL.on_surface * scale
    frame = _frame_or_none(occluders, scale)
    ends = _ends(occluders, p, scale, frame) if frame is not None else None
    codes = outcodes(occluders.bounds, p)
    behind = behind_codes(occluders.polyhedra, p, nrm, TOL.on_occluder * scale)
    nb = (n + 7) // 8
    bits = np.full((n, nb), 0xFF, dtype=np.uint8)
    starts = list(range(0, n, tile))
    tally = [_Counts() for _ in starts]

    def one_tile(k: int) -> tuple[NDArray, int]:
        i0 = starts[k]
        return _tile_rows(occluders, p, nrm, i0, min(i0 + tile, n), codes, behind, ends, eps, eta, frame, tally[k], int(block))

    # NumPy's pairwise arrays and Embree's queries release the GIL, so row
    # tiles on threads use the cores; each tile writes only its own tally
    workers = max(1, min(int(workers) if workers is not None else (os.cpu_count() or 1), len(starts)))
    progress = Progress(f"visibility of {n} points", n * (n - 1) // 2, quiet=1.0)
    with concurrent.futures.ThreadPoolExecutor(workers) if workers > 1 else contextlib.nullcontext() as pool:
        tiles = pool.map(one_tile, range(len(starts))) if pool is not None else map(one_tile, range(len(starts)))
        facing = 0
        for i0, (rows, f) in zip(starts, tiles):
            i1 = min(i0 + tile, n)
            facing += f
            _store_tile(bits, rows, i0, i1, n)
            progress.update(i1 * n - i1 * (i1 + 1) // 2)  # the pairs of rows < i1 (row i pairs with j > i)
    progress.close()
    counts = _Counts(*(sum(getattr(c, name) for c in tally) for name in ("tested", "blocked", "exact")))
    all_visible = counts.blocked == 0
    return PackedVisibility(
        n=n,
        bits=None if all_visible else bits,
        all_visible=all_visible,
        pairs_total=n * (n - 1) // 2,
        pairs_facing=facing,
        pairs_tested=counts.tested,
        pairs_blocked=counts.blocked,
        seconds=time.perf_counter() - t0,
        backend=occluders.backend,
        pairs_exact=counts.exact,
    )


def visibility_to_points(
    occluders: Occluders,
    sources: Float[NDArray, "S 3"],
    points: Float[NDArray, "n 3"],
    normals: Float[NDArray, "n 3"],
    *,
    length_scale: float,
    workers: int | None = None,
) -> Bool[NDArray, "S n"]:
    """(S, n) bool: can source s (a sensor or grid point) see mesh point j?

    True also where mesh point j does not face the source
    (n_j.(s - p_j) <= eta), whose form factor is zero.  Row blocks run on
    `workers` threads as in `visibility_matrix` (the result does not depend on it).
    """
    src = _check_points("sources", sources)
    p = _check_points("points", points)
    nrm = _unit_normals("normals", normals, len(p))
    scale = _check_scale(length_scale)
    out = np.ones((len(src), len(p)), dtype=bool)
    if occluders.empty or len(src) == 0 or len(p) == 0:
        return out
    eps = TOL.ray_offset * scale
    eta = TOL.on_surface * scale
    frame = _frame_or_none(occluders, scale)
    if frame is not None:
        ends_s, ends_p = _ends(occluders, src, scale, frame), _ends(occluders, p, scale, frame)
    codes_s, codes_p = outcodes(occluders.bounds, src), outcodes(occluders.bounds, p)
    behind_p = behind_codes(occluders.polyhedra, p, nrm, TOL.on_occluder * scale)
    own = np.einsum("ij,ij->i", nrm, p)
    rows_per = max(1, _CHUNK // len(p))
    starts = list(range(0, len(src), rows_per))

    def one_block(s0: int) -> None:
        s1 = min(s0 + rows_per, len(src))
        need = src[s0:s1] @ nrm.T > own[None, :] + eta
        need &= ~all_culled(codes_s[s0:s1], codes_p, None, behind_p)
        r, c = np.nonzero(need)
        if len(r) == 0:
            return
        ii = r + s0
        ends = None if frame is None else (ends_s, ii, ends_p, c)
        # each block writes only its own rows of `out`
        out[ii, c] = ~_resolve(occluders, np.take(src, ii, axis=0), np.take(p, c, axis=0), ends, eps, eta, frame, _Counts())

    workers = max(1, min(int(workers) if workers is not None else (os.cpu_count() or 1), len(starts)))
    if workers > 1:
        with concurrent.futures.ThreadPoolExecutor(workers) as pool:
            list(pool.map(one_block, starts))
    else:
        for s0 in starts:
            one_block(s0)
    return out
