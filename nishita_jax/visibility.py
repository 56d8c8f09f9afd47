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

Embree (through `embreex`) answers ~10-25 M segment queries per second on one
core, but in float32, too coarse for eps ~ 1e-7 L.  It is therefore used only
for decisions that float32 cannot get wrong, and everything else is left to
the exact test, so that both backends give the same v.  Each solid is given to
Embree twice, as triangles (qhull's, of the half-space intersection) bounding
the solid with its planes moved in and moved out by a margin delta = 4e-5 M
(M >= L / 2 the radius of the float32 frame): 400 times eps and ~40 times the
float32 error of a query.  Then

1. a segment that crosses a shrunk mesh passes through a solid: blocked;
2. a segment that misses every grown mesh and has one end outside all of them
   is clear of every solid: visible;
3. anything else goes to the exact test.

(Embree's triangle test is not perfectly watertight: a wrong v needs a ray to
slip between triangles of a shrunk and of a grown mesh, both.)

A segment from a point on a solid's face leaves that face at once, yet it
starts inside the grown mesh and would always end in step 3.  So each end is
classified first: a point within 2 delta of exactly one solid (its host) has
a face f of the host with F_f >= -eta/2 (the face it lies on) that the
segment may leave outwards (h = n_f . d > 0).  The host can then never block
the segment (F_f only grows along it), and past t_a = (2 delta - F_f) / h the
segment is outside the host's grown mesh.  If no other solid is closer to the
point than t_a |d| + 2 delta (max_f F(S_f, P) bounds that distance from
below; solids are looked up in a uniform grid, within 0.02 M), [0, t_a] is
clear and Embree is asked about [t_a, t_b] only.  The same at the other end.
The exact test is then left with the segments that pass within delta of a
solid they do not start or end on: 0.1 to 1 % of those tested in the furnished
rooms measured (benchmarks/bench_visibility.py, the shipped computer room).

Culling for `visibility_matrix` (the paper's steps 2 and 3 of §3.2, cheaper):
only pairs that face each other are tested, n_i.(p_j - p_i) > eta and
n_j.(p_i - p_j) > eta (so points on one face or on coplanar faces never are);
v = 1 for every other pair, whose form factor is zero anyway.  A pair is then
skipped if, for every solid, the segment's bounding box misses the solid's
(both ends on the outer side of one of its six slab planes: a bitwise AND of
per-point outcodes, Cohen-Sutherland style) or the solid lies behind the
tangent plane of either point (paper step 2).  Each unordered pair is tested
once, in row tiles, and the result is stored packed, n^2 / 8 bytes.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import os
import time
from typing import Any, ClassVar, Sequence

import numpy as np

from ._tolerance import TOL
from ._types import Bool, Float, Int, NDArray
from .errors import ArgumentError, GeometryError
from .geometry import ConvexPolyhedron, GeometryError

try:
    from embreex import rtcore_scene as _rtcore_scene
    from embreex.mesh_construction import TriangleMesh as _TriangleMesh

    HAVE_EMBREE = True
except ImportError:  # the NumPy backend then answers every query
    _rtcore_scene = None
    _TriangleMesh = None
    HAVE_EMBREE = False

__all__ = [
    "HAVE_EMBREE",
    "Occluders",
    "PackedVisibility",
    "segments_visible",
    "visibility_matrix",
    "visibility_to_points",
]

#: Embree margin delta, relative to the radius M of the float32 frame.
_MARGIN_REL = 4e-5
#: a point within this many delta of a solid is hosted by it.
_HOST = 2.0
#: query points further than this many M from the frame centre are not
#: trusted to float32 and go to the exact test.
_SAFE_RADIUS = 4.0
#: solids further than this (times M) from a point are not looked at when its
#: segments are classified; it bounds how much of a segment may be skipped.
_NEAR_REL = 0.02
#: segments per batch inside a query (bounds the temporaries).
_CHUNK = 1 << 16
_OUTCODE_MASK = np.uint64(0x3F3F3F3F3F3F3F3F)
_BEHIND_BIT = 6
_LOW7 = np.uint64(0x7F7F7F7F7F7F7F7F)
_HIGH = np.uint64(0x8080808080808080)


# --------------------------------------------------------------------------
# the exact test


def _blocked_by_planes(
    a: Float[NDArray, "N 3"], d: Float[NDArray, "N 3"], planes: Float[NDArray, "F 4"], eta: float
) -> Bool[NDArray, " N"]:
    """Does a + t d, 0 < t < 1, enter {F < -eta for every plane}? (Cyrus-Beck)"""
    # (F, N) layout: reductions over the short face axis run along contiguous rows
    num = -(planes[:, :3] @ a.T + (planes[:, 3] + eta)[:, None])  # inside plane f where t * den < num
    den = planes[:, :3] @ d.T
    pos = den > 0.0
    neg = den < 0.0
    t = num / np.where(pos | neg, den, 1.0)
    t_hi = np.min(np.where(pos, t, 1.0), axis=0, initial=1.0)
    t_lo = np.max(np.where(neg, t, 0.0), axis=0, initial=0.0)
    parallel_out = np.any(~(pos | neg) & (num <= 0.0), axis=0)
    return (t_lo < t_hi) & ~parallel_out


def _bbox_meets(
    a: Float[NDArray, "N 3"], b: Float[NDArray, "N 3"], bounds: Float[NDArray, "2 3"]
) -> Bool[NDArray, " N"]:
    out = np.ones(len(a), dtype=bool)
    for axis in range(3):
        lo = np.minimum(a[:, axis], b[:, axis])
        hi = np.maximum(a[:, axis], b[:, axis])
        out &= (hi >= bounds[0, axis]) & (lo <= bounds[1, axis])
    return out


def _exact_blocked(occ: "Occluders", a: Float[NDArray, "N 3"], b: Float[NDArray, "N 3"], eta: float) -> Bool[NDArray, " N"]:
    """The referee: a->b (already pulled in) against every solid, bounding boxes first."""
    blocked = np.zeros(len(a), dtype=bool)
    for k, poly in enumerate(occ.polyhedra):
        live = np.nonzero(~blocked & _bbox_meets(a, b, occ.bounds[k]))[0]
        for s in range(0, len(live), _CHUNK):
            idx = live[s : s + _CHUNK]
            blocked[idx] = _blocked_by_planes(a[idx], b[idx] - a[idx], poly.planes, eta)
    return blocked


# --------------------------------------------------------------------------
# Embree meshes of the shrunk and grown solids


def _chebyshev_centre(planes: Float[NDArray, "F 4"]) -> tuple[Float[NDArray, " 3"], float]:
    """Centre and radius of the largest ball inside {n.x + d <= 0}."""
    from scipy.optimize import linprog

    nf = len(planes)
    c = np.zeros(4)
    c[3] = -1.0
    a_ub = np.hstack([planes[:, :3], np.ones((nf, 1))])
    res = linprog(c, A_ub=a_ub, b_ub=-planes[:, 3], bounds=[(None, None)] * 3 + [(0, None)], method="highs")
    if res.status != 0:
        return np.zeros(3), 0.0
    return res.x[:3], float(res.x[3])


def _offset_triangles(poly: ConvexPolyhedron, offset: float) -> Float[NDArray, "T 3 3"] | None:
    """Triangles bounding {F(S, x) <= offset for every face S}, or None if that is empty or flat.

    The corners come from qhull's half-space intersection, the triangles from
    its hull of them (the offset solid's faces are no longer the solid's)."""
    from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

    planes = poly.planes.copy()
    planes[:, 3] -= offset
    centre, radius = _chebyshev_centre(planes)
    size = float(np.linalg.norm(poly.bounds[1] - poly.bounds[0]))
    if radius <= 1e-6 * size:  # flat: qhull would fail
        return None
    # qhull works best near the origin at unit size
    local = planes.copy()
    local[:, 3] = (planes[:, 3] + planes[:, :3] @ centre) / size
    try:
        pts = HalfspaceIntersection(local, np.zeros(3)).intersections
        hull = ConvexHull(pts)
    except QhullError:
        return None
    return pts[hull.simplices] * size + centre


@dataclasses.dataclass(frozen=True, eq=False)
class _Frame:
    """The two Embree scenes for one float32 frame (centre, radius M)."""

    centre: Float[NDArray, " 3"]
    radius: float
    margin: float
    shrunk: Any  # EmbreeScene or None (no solid thick enough)
    grown: Any
    grid: _Grid

    def hits(self, scene: Any, origins: Float[NDArray, "N 3"], dirs: Float[NDArray, "N 3"], tfar: Float[NDArray, " N"]) -> Bool[NDArray, " N"]:
        if scene is None or len(origins) == 0:
            return np.zeros(len(origins), dtype=bool)
        res = scene.run(
            np.ascontiguousarray(origins - self.centre, dtype=np.float32),
            np.ascontiguousarray(dirs, dtype=np.float32),
            dists=np.ascontiguousarray(tfar, dtype=np.float32),
            query="OCCLUDED",
        )
        return np.asarray(res) != -1


@dataclasses.dataclass(frozen=True, eq=False)
class _Grid:
    """Uniform cells over the solids, each listing the solids within `reach` of it,
    so that a point is compared with its neighbours only."""

    origin: Float[NDArray, " 3"]
    cell: float
    dims: Int[NDArray, " 3"]
    members: Bool[NDArray, "P C"]  # solid k within reach of cell c
    reach: float

    @classmethod
    def build(cls, bounds: Float[NDArray, "P 2 3"], reach: float, cells_per_axis: int = 48) -> "_Grid":
        lo = bounds[:, 0].min(axis=0) - reach
        hi = bounds[:, 1].max(axis=0) + reach
        cell = max(reach, float(np.max(hi - lo)) / cells_per_axis)
        dims = np.maximum(np.ceil((hi - lo) / cell).astype(np.int64), 1)
        members = np.zeros((len(bounds), int(np.prod(dims))), dtype=bool)
        for k, (blo, bhi) in enumerate(bounds):
            c0 = np.clip(np.floor((blo - reach - lo) / cell).astype(np.int64), 0, dims - 1)
            c1 = np.clip(np.floor((bhi + reach - lo) / cell).astype(np.int64), 0, dims - 1)
            ix, iy, iz = np.meshgrid(*(np.arange(c0[a], c1[a] + 1) for a in range(3)), indexing="ij")
            members[k, ((ix * dims[1] + iy) * dims[2] + iz).ravel()] = True
        return cls(lo, cell, dims, members, reach)

    def cells(self, points: Float[NDArray, "m 3"]) -> Int[NDArray, " m"]:
        """Cell index of each point, -1 outside the grid (then no solid is within reach)."""
        ijk = np.floor((points - self.origin) / self.cell).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < self.dims), axis=1)
        ijk = np.where(inside[:, None], ijk, 0)
        return np.where(inside, (ijk[:, 0] * self.dims[1] + ijk[:, 1]) * self.dims[2] + ijk[:, 2], -1)


def _embree_scene(tris: list[NDArray], centre: NDArray) -> Any:
    if not tris:
        return None
    t = np.concatenate(tris)
    scene = _rtcore_scene.EmbreeScene(robust=True)
    verts = np.ascontiguousarray((t.reshape(-1, 3) - centre), dtype=np.float32)
    faces = np.arange(len(verts), dtype=np.int32).reshape(-1, 3)
    _TriangleMesh(scene, verts, faces)
    return scene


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
    backend:   'embree', 'numpy' (embreex missing, or `use_embree=False`),
               or 'none' (no solid)
    """

    __slots__ = ("polyhedra", "bounds", "backend", "_frames", "_box")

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
        self._frames: dict[float, _Frame] = {}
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

    def _frame(self, length_scale: float) -> _Frame:
        """The Embree scenes for queries at `length_scale`; radius rounded up to a power of 2."""
        centre = self._box.mean(axis=0)
        need = max(0.5 * float(np.linalg.norm(self._box[1] - self._box[0])), 0.5 * length_scale)
        radius = float(2.0 ** np.ceil(np.log2(need)))
        frame = self._frames.get(radius)
        if frame is None:
            margin = _MARGIN_REL * radius
            shrunk = [t for t in (_offset_triangles(p, -margin) for p in self.polyhedra) if t is not None]
            grown = [_offset_triangles(p, margin) for p in self.polyhedra]
            if any(t is None for t in grown):
                raise GeometryError("an occluder could not be grown by the Embree margin")
            grid = _Grid.build(self.bounds, _NEAR_REL * radius)
            frame = _Frame(centre, radius, margin, _embree_scene(shrunk, centre), _embree_scene(grown, centre), grid)
            self._frames[radius] = frame
        return frame


# --------------------------------------------------------------------------
# classification of segment ends


#: at most this many faces (of at most two solids) through a point are kept.
_ROWS = 4


@dataclasses.dataclass(frozen=True)
class _Ends:
    """Per point, what the trimming of segments from it needs.

    hosts:  number of solids within 2 margin of the point (0, 1 or 2), or -1
            when there are more, or more faces through the point than _ROWS
    normal, f, slot: the faces of those solids through the point
            (F >= -eta/2): unit normal, F at the point, and which host (0 or 1)
            they belong to; slot -1 pads
    clear:  a lower bound on the distance to every other solid
    safe:   the point is inside the float32 frame
    """

    hosts: Int[NDArray, " m"]
    normal: Float[NDArray, "R m 3"]
    f: Float[NDArray, "R m"]
    slot: Int[NDArray, "R m"]
    clear: Float[NDArray, " m"]
    safe: Bool[NDArray, " m"]

    def trim(self, idx: Int[NDArray, " N"], d: Float[NDArray, "N 3"], length: Float[NDArray, " N"], margin: float) -> tuple[NDArray, NDArray]:
        """For segments from points idx along d: the fraction that may be skipped, and
        whether the rest starts outside every grown mesh.

        Along d, F_f = f + t h with h = n_f . d.  A host never blocks if one of
        its faces through the point has h > 0 (F_f only grows), and is left
        behind, grown by margin, once F_f = 2 margin; the segment must leave
        every host so, and no other solid may be nearer than that."""
        hosts = self.hosts[idx]
        t0 = np.full(len(idx), np.inf)
        t1 = np.full(len(idx), np.inf)
        for r in range(len(self.f)):  # row by row: reductions over a short axis are slow
            slot = self.slot[r][idx]
            h = np.einsum("ij,ij->i", np.take(self.normal[r], idx, axis=0), d)
            leaves = (h > 0.0) & (slot >= 0)
            t = np.where(leaves, (_HOST * margin - self.f[r][idx]) / np.where(leaves, h, 1.0), np.inf)
            np.minimum(t0, np.where(slot == 0, t, np.inf), out=t0)
            np.minimum(t1, np.where(slot == 1, t, np.inf), out=t1)
        t = np.where(hosts == 2, np.maximum(t0, t1), np.where(hosts == 1, t0, 0.0))
        ok = (hosts >= 1) & (t * length + _HOST * margin < self.clear[idx])  # inf fails here
        return np.where(ok, t, 0.0), ok | (hosts == 0)


def _ends(occ: Occluders, points: Float[NDArray, "m 3"], eta: float, frame: _Frame) -> _Ends:
    """Classify points as segment ends: the solids within 2 margin (looked up in the
    frame's grid), their faces through the point, and the distance to the rest."""
    m = len(points)
    reach = _HOST * frame.margin
    grid = frame.grid
    cell = grid.cells(points)
    host = np.full((m, 2), -1, dtype=np.int64)
    hosts = np.zeros(m, dtype=np.int64)
    clear = np.full(m, grid.reach)  # solids outside the grid's reach are further than that
    normal = np.zeros((m, _ROWS, 3))
    fval = np.zeros((m, _ROWS))
    slot = np.full((m, _ROWS), -1, dtype=np.int64)
    rows = np.zeros(m, dtype=np.int64)
    for k, poly in enumerate(occ.polyhedra):
        sel = np.nonzero(grid.members[k][cell] & (cell >= 0))[0]
        if len(sel) == 0:
            continue
        fk = poly.planes[:, :3] @ points[sel].T + poly.planes[:, 3:]  # (F, k)
        fmax = fk.max(axis=0)
        near = fmax <= reach
        far = sel[~near]
        clear[far] = np.minimum(clear[far], fmax[~near])
        sel, fk = sel[near], fk[:, near]
        if len(sel) == 0:
            continue
        which = hosts[sel]
        hosts[sel] += 1
        first = which == 0
        host[sel[first], 0] = k
        host[sel[which == 1], 1] = k
        for face in range(len(poly.planes)):
            on = fk[face] >= -0.5 * eta
            at = sel[on]
            r = rows[at]
            room = (r < _ROWS) & (which[on] < 2)
            at, r = at[room], r[room]
            normal[at, r] = poly.planes[face, :3]
            fval[at, r] = fk[face, on][room]
            slot[at, r] = which[on][room]
            rows[sel[on]] += 1
    hosts = np.where((hosts > 2) | (rows > _ROWS), -1, hosts)
    used = max(int(np.max(rows, initial=0)), 1)
    # row-major by face row, so that each row is gathered on its own
    return _Ends(
        hosts,
        np.ascontiguousarray(normal[:, :used].transpose(1, 0, 2)),
        np.ascontiguousarray(fval[:, :used].T),
        np.ascontiguousarray(slot[:, :used].T),
        clear,
        _in_frame(points, frame),
    )


def _in_frame(points: Float[NDArray, "m 3"], frame: _Frame) -> Bool[NDArray, " m"]:
    r = _SAFE_RADIUS * frame.radius
    out = np.ones(len(points), dtype=bool)
    for axis in range(3):
        out &= np.abs(points[:, axis] - frame.centre[axis]) < r
    return out


# --------------------------------------------------------------------------
# the query engine


@dataclasses.dataclass
class _Counts:
    tested: int = 0
    blocked: int = 0
    exact: int = 0


def _take(x: NDArray, idx: NDArray | None) -> NDArray:
    # np.take along axis 0 is several times faster than fancy indexing of rows
    return x if idx is None else np.take(x, idx, axis=0)


def _resolve(
    occ: Occluders,
    a: Float[NDArray, "N 3"],
    b: Float[NDArray, "N 3"],
    ends: tuple[_Ends, Int[NDArray, " N"], _Ends, Int[NDArray, " N"]] | None,
    eps: float,
    eta: float,
    frame: _Frame | None,
    counts: _Counts,
) -> Bool[NDArray, " N"]:
    """(N,) bool blocked, for segments a->b that need a test.

    ends = (ends of the starts, index of each start in them, the same for the
    ends); None with frame None for the exact test alone."""
    counts.tested += len(a)
    seg = b - a
    length = np.sqrt(np.einsum("ij,ij->i", seg, seg))
    live = length > 2.0 * eps  # shorter ones have nothing left after pulling in
    out = np.zeros(len(a), dtype=bool)
    if frame is None:
        undecided = live
    else:
        ea, ia, eb, ib = ends
        safe = ea.safe[ia] & eb.safe[ib]
        ok = live & safe
        undecided = live & ~safe
        okidx = None if ok.all() else np.nonzero(ok)[0]
        # the pull-in (eps << margin) cannot change a float32 verdict: raw segments here
        a_, s_ = _take(a, okidx), _take(seg, okidx)
        deep = frame.hits(frame.shrunk, a_, s_, np.ones(len(a_)))
        if okidx is None:
            out[:] = deep
        else:
            out[okidx] = deep
        rest = np.nonzero(~deep)[0]
        idx = rest if okidx is None else okidx[rest]
        if len(idx):
            a_, s_ = np.take(a_, rest, axis=0), np.take(s_, rest, axis=0)
            ta, clear_a = ea.trim(ia[idx], s_, length[idx], frame.margin)
            tb, clear_b = eb.trim(ib[idx], -s_, length[idx], frame.margin)
            tb = 1.0 - tb
            # the skipped ends cover the segment: each is clear, so all is
            covered = ta >= tb
            sure = covered.copy()
            ask = None if not covered.any() else np.nonzero(~covered)[0]
            a_, s_, ta_, tb_ = _take(a_, ask), _take(s_, ask), _take(ta, ask), _take(tb, ask)
            grazed = frame.hits(frame.grown, a_ + ta_[:, None] * s_, s_, tb_ - ta_)
            verdict = ~grazed & (_take(clear_a, ask) | _take(clear_b, ask))
            if ask is None:
                sure = verdict
            else:
                sure[ask] = verdict
            undecided[idx[~sure]] = True
    idx = np.nonzero(undecided)[0]
    counts.exact += len(idx)
    if len(idx):
        u = np.take(seg, idx, axis=0) * (eps / length[idx])[:, None]
        out[idx] = _exact_blocked(occ, np.take(a, idx, axis=0) + u, np.take(b, idx, axis=0) - u, eta)
    counts.blocked += int(np.count_nonzero(out))
    return out


def _check_points(name: str, x: Any, n: int | None = None) -> NDArray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ArgumentError(f"{name} must have shape (n, 3), got {arr.shape}")
    if n is not None and len(arr) != n:
        raise ArgumentError(f"{name} has {len(arr)} rows, expected {n}")
    if not np.all(np.isfinite(arr)):
        raise ArgumentError(f"{name} has a NaN or infinite entry")
    return arr


def _check_scale(length_scale: Any) -> float:
    s = float(length_scale)
    if not (np.isfinite(s) and s > 0.0):
        raise ArgumentError(f"length_scale must be positive and finite, got {length_scale!r}")
    return s


def _unit_normals(name: str, x: Any, n: int) -> NDArray:
    arr = _check_points(name, x, n)
    norm = np.linalg.norm(arr, axis=1)
    if np.any(norm == 0.0):
        raise ArgumentError(f"{name} has a zero-length row")
    return arr / norm[:, None]


def _frame_or_none(occ: Occluders, length_scale: float) -> _Frame | None:
    return occ._frame(length_scale) if occ.backend == "embree" else None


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
            ends = (_ends(occluders, aa, eta, frame), own, _ends(occluders, bb, eta, frame), own)
        out[idx] = ~_resolve(occluders, aa, bb, ends, eps, eta, frame, counts)
    return out


# --------------------------------------------------------------------------
# culling codes


def _outcodes(occ: Occluders, points: Float[NDArray, "m 3"]) -> Int[NDArray, "m W"]:
    """Per point and solid, 6 bits: which side of each of the solid's slab planes it lies on.
    Solid k occupies byte k % 8 of word k // 8; unused bytes are all ones (always culled)."""
    nw = (len(occ) + 7) // 8
    codes = np.full((len(points), nw), _OUTCODE_MASK, dtype=np.uint64)
    for k in range(len(occ)):
        lo, hi = occ.bounds[k]
        c = np.zeros(len(points), dtype=np.uint64)
        for axis in range(3):
            c |= (points[:, axis] < lo[axis]).astype(np.uint64) << np.uint64(2 * axis)
            c |= (points[:, axis] > hi[axis]).astype(np.uint64) << np.uint64(2 * axis + 1)
        w, byte = divmod(k, 8)
        codes[:, w] &= ~(np.uint64(0xFF) << np.uint64(8 * byte))
        codes[:, w] |= c << np.uint64(8 * byte)
    return codes


def _behind(occ: Occluders, points: Float[NDArray, "m 3"], normals: Float[NDArray, "m 3"], eta: float) -> Int[NDArray, "m W"]:
    """Per point and solid, bit 6 of the solid's byte: the solid lies behind the point's tangent plane."""
    nw = (len(occ) + 7) // 8
    bits = np.zeros((len(points), nw), dtype=np.uint64)
    offset = np.einsum("ij,ij->i", normals, points)
    for k, p in enumerate(occ.polyhedra):
        support = np.max(p.vertices @ normals.T, axis=0) - offset
        w, byte = divmod(k, 8)
        bits[:, w] |= (support <= 0.5 * eta).astype(np.uint64) << np.uint64(8 * byte + _BEHIND_BIT)
    return bits


def _all_culled(
    codes_i: Int[NDArray, "t W"], codes_j: Int[NDArray, "m W"], behind_i: Int[NDArray, "t W"] | None, behind_j: Int[NDArray, "m W"]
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


# --------------------------------------------------------------------------
# packed result


@dataclasses.dataclass(frozen=True, eq=False)
class PackedVisibility:
    """v_ij for n points, packed 8 to a byte.

    bits:   (n, ceil(n/8)) uint8, np.packbits(v, axis=1, bitorder='little'):
            v[i, j] is bit (j & 7) of bits[i, j >> 3]; None when all_visible.
    v is symmetric with v_ii = 1, and v_ij = 1 for pairs that do not face each
    other (their form factor is zero).  Statistics count unordered pairs i < j:
    pairs_total = n(n-1)/2, pairs_facing (None when not counted), pairs_tested
    (left after culling, given to a segment test), pairs_blocked, pairs_exact
    (of the tested, those the float64 test decided); seconds of wall clock;
    backend 'embree', 'numpy' or 'none'.
    """

    n: int
    bits: Int[NDArray, "n nb"] | None
    all_visible: bool
    pairs_total: int
    pairs_facing: int | None
    pairs_tested: int
    pairs_blocked: int
    seconds: float
    backend: str
    pairs_exact: int = 0
    bitorder: ClassVar[str] = "little"

    @classmethod
    def all_ones(cls, n: int) -> "PackedVisibility":
        """Every pair visible, nothing tested (no occluders, or shadows switched off)."""
        return cls(int(n), None, True, n * (n - 1) // 2, None, 0, 0, 0.0, "none")

    @property
    def nbytes(self) -> int:
        return 0 if self.bits is None else int(self.bits.nbytes)

    @property
    def stats(self) -> dict[str, Any]:
        return {
            "n": self.n,
            "pairs_total": self.pairs_total,
            "pairs_facing": self.pairs_facing,
            "pairs_tested": self.pairs_tested,
            "pairs_blocked": self.pairs_blocked,
            "pairs_exact": self.pairs_exact,
            "seconds": self.seconds,
            "backend": self.backend,
            "bytes": self.nbytes,
        }

    def rows(self, i0: int, i1: int) -> Bool[NDArray, "k n"]:
        """v[i0:i1, :] as bool."""
        if not (0 <= i0 <= i1 <= self.n):
            raise ArgumentError(f"rows({i0}, {i1}) outside 0..{self.n}")
        if self.bits is None:
            return np.ones((i1 - i0, self.n), dtype=bool)
        return np.unpackbits(self.bits[i0:i1], axis=1, count=self.n, bitorder=self.bitorder).astype(bool)

    def dense(self) -> Bool[NDArray, "n n"]:
        return self.rows(0, self.n)


def _tile_rows(
    occ: Occluders,
    p: NDArray,
    nrm: NDArray,
    i0: int,
    i1: int,
    codes: NDArray,
    behind: NDArray,
    ends: _Ends | None,
    eps: float,
    eta: float,
    frame: _Frame | None,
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
        need &= ~_all_culled(codes[i0:i1], codes[j0:j1], behind[i0:i1], behind[j0:j1])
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
    bits[i0:i1, i0 // 8 :] = np.packbits(rows, axis=1, bitorder=PackedVisibility.bitorder)
    if i1 < n:
        bits[i1:, i0 // 8 : i1 // 8] = np.packbits(rows[:, t:].T, axis=1, bitorder=PackedVisibility.bitorder)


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
    ends = _ends(occluders, p, eta, frame) if frame is not None else None
    codes = _outcodes(occluders, p)
    behind = _behind(occluders, p, nrm, eta)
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
    with concurrent.futures.ThreadPoolExecutor(workers) if workers > 1 else contextlib.nullcontext() as pool:
        tiles = pool.map(one_tile, range(len(starts))) if pool is not None else map(one_tile, range(len(starts)))
        facing = 0
        for i0, (rows, f) in zip(starts, tiles):
            i1 = min(i0 + tile, n)
            facing += f
            _store_tile(bits, rows, i0, i1, n)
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
        ends_s, ends_p = _ends(occluders, src, eta, frame), _ends(occluders, p, eta, frame)
    codes_s, codes_p = _outcodes(occluders, src), _outcodes(occluders, p)
    behind_p = _behind(occluders, p, nrm, eta)
    own = np.einsum("ij,ij->i", nrm, p)
    rows_per = max(1, (1 << 16) // len(p))
    starts = list(range(0, len(src), rows_per))

    def one_block(s0: int) -> None:
        s1 = min(s0 + rows_per, len(src))
        need = src[s0:s1] @ nrm.T > own[None, :] + eta
        need &= ~_all_culled(codes_s[s0:s1], codes_p, None, behind_p)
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
