"""The float32 Embree frame of the occlusion test: what Embree may decide, and its margins.

Embree (through `embreex`) answers ~10-25 M segment queries per second on one
core, but in float32, too coarse for the pull-in eps ~ 1e-7 L of
`nishita_jax.visibility`.  It is therefore used only for decisions that
float32 cannot get wrong, and everything else is left to the exact float64
test, so that both backends give the same v.  Each solid is given to Embree
twice, as triangles (qhull's, of the half-space intersection) bounding the
solid with its planes moved in and moved out by a margin delta =
TOL.embree_margin M (M >= L / 2 the radius of the float32 frame): 400 times
eps and ~40 times the float32 error of a query.  Then

1. a segment that crosses a shrunk mesh passes through a solid: blocked;
2. a segment that misses every grown mesh and has one end outside all of them
   is clear of every solid: visible;
3. anything else goes to the exact test.

(Embree's triangle test is not perfectly watertight: a wrong v needs a ray to
slip between triangles of a shrunk and of a grown mesh, both.)

A segment from a point on a solid's face leaves that face at once, yet it
starts inside the grown mesh and would always end in step 3.  So each end is
classified first: a point within h delta (h = TOL.embree_host) of exactly one
solid (its host) has a face f of the host with F_f >= -TOL.on_occluder L (the
face it lies on) that the segment may leave outwards (n_f . d > 0).  The host
can then never block the segment (F_f only grows along it), and past t_a =
(h delta - F_f) / (n_f . d) the segment is outside the host's grown mesh.  If
no other solid is closer to the point than t_a |d| + h delta (max_f F(S_f, P)
bounds that distance from below; solids are looked up in a uniform grid,
within TOL.embree_reach M), [0, t_a] is clear and Embree is asked about [t_a,
t_b] only.  The same at the other end.  The exact test is then left with the
segments that pass within delta of a solid they do not start or end on: 0.1
to 1 % of those tested in the furnished rooms measured
(benchmarks/bench_visibility.py, the shipped computer room).  Query points
further than TOL.embree_safe_radius M from the frame's centre are not trusted
to float32 at all.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Sequence

import numpy as np

from ._lazy import convex_hull, halfspace_corners, linprog
from ._tolerance import TOL
from ._types import Bool, Float, Int, NDArray
from .errors import GeometryError
from .geometry import ConvexPolyhedron
from .polytopes import SMALL_PLANES, chebyshev_ball, halfspace_triangles

try:
    from embreex import rtcore_scene as _rtcore_scene
    from embreex.mesh_construction import TriangleMesh as _TriangleMesh

    HAVE_EMBREE = True
except ImportError:  # the NumPy backend then answers every query
    _rtcore_scene = None
    _TriangleMesh = None
    HAVE_EMBREE = False

if TYPE_CHECKING:
    from embreex.rtcore_scene import EmbreeScene

__all__ = ["HAVE_EMBREE", "Frame", "SegmentEnds", "EndsOf", "build_frame", "classify_ends", "float32_verdicts"]

#: at most this many faces (of at most two solids) through a point are kept.
_ROWS = 4
#: cells per axis of the uniform grid that finds the solids near a point.
_GRID_CELLS = 48


# --------------------------------------------------------------------------
# Embree meshes of the shrunk and grown solids


def _chebyshev_centre(planes: Float[NDArray, "F 4"]) -> tuple[Float[NDArray, " 3"], float]:
    """Centre and radius of the largest ball inside {n.x + d <= 0}."""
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
    planes = poly.planes.copy()
    planes[:, 3] -= offset
    small = len(planes) <= SMALL_PLANES
    centre, radius = chebyshev_ball(planes) if small else _chebyshev_centre(planes)
    size = float(np.linalg.norm(poly.bounds[1] - poly.bounds[0]))
    if radius <= TOL.embree_flat * size:  # flat: qhull would fail
        return None
    # qhull works best near the origin at unit size
    local = planes.copy()
    local[:, 3] = (planes[:, 3] + planes[:, :3] @ centre) / size
    if small:
        tris = halfspace_triangles(local)
        return None if tris is None else tris * size + centre
    pts = halfspace_corners(local, np.zeros(3))
    hull = None if pts is None else convex_hull(pts)
    if hull is None:
        return None
    return pts[hull.simplices] * size + centre


def _embree_scene(tris: list[Float[NDArray, "_T 3 3"]], centre: Float[NDArray, " 3"]) -> EmbreeScene | None:
    if not tris:
        return None
    t = np.concatenate(tris)
    scene = _rtcore_scene.EmbreeScene(robust=True)
    verts = np.ascontiguousarray((t.reshape(-1, 3) - centre), dtype=np.float32)
    faces = np.arange(len(verts), dtype=np.int32).reshape(-1, 3)
    _TriangleMesh(scene, verts, faces)
    return scene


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
    def build(cls, bounds: Float[NDArray, "P 2 3"], reach: float, cells_per_axis: int = _GRID_CELLS) -> _Grid:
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


@dataclasses.dataclass(frozen=True, eq=False)
class Frame:
    """The two Embree scenes for one float32 frame (centre, radius M), and the grid of its solids.

    shrunk, grown: the scenes of the solids moved in and out by `margin`
    (shrunk None when no solid is thick enough to keep a mesh); grown_solid:
    the solid of each of the grown scene's triangles.
    """

    centre: Float[NDArray, " 3"]
    radius: float
    margin: float
    shrunk: EmbreeScene | None
    grown: EmbreeScene | None
    grid: _Grid
    grown_solid: Int[NDArray, " T"]

    @property
    def host_reach(self) -> float:
        """How close to a solid a segment end is hosted by it (`TOL.embree_host` margins)."""
        return TOL.embree_host * self.margin

    def hits(
        self, scene: EmbreeScene | None, origins: Float[NDArray, "N 3"], dirs: Float[NDArray, "N 3"], tfar: Float[NDArray, " N"]
    ) -> Bool[NDArray, " N"]:
        """(N,) bool: the segment origin + t dir, 0 <= t <= tfar, meets a triangle of `scene`."""
        if scene is None or len(origins) == 0:
            return np.zeros(len(origins), dtype=bool)
        res = scene.run(
            np.ascontiguousarray(origins - self.centre, dtype=np.float32),
            np.ascontiguousarray(dirs, dtype=np.float32),
            dists=np.ascontiguousarray(tfar, dtype=np.float32),
            query="OCCLUDED",
        )
        return np.asarray(res) != -1

    def first_hit(self, origins: Float[NDArray, "N 3"], dirs: Float[NDArray, "N 3"], tfar: Float[NDArray, " N"]
                  ) -> tuple[Int[NDArray, " N"], Float[NDArray, " N"]]:
        """(solid, t) of the first grown triangle on origin + t dir, 0 <= t <= tfar (solid -1 where none)."""
        if self.grown is None or len(origins) == 0:
            return np.full(len(origins), -1, np.int64), np.full(len(origins), np.inf)
        res = self.grown.run(np.ascontiguousarray(origins - self.centre, dtype=np.float32),
                             np.ascontiguousarray(dirs, dtype=np.float32),
                             dists=np.ascontiguousarray(tfar, dtype=np.float32), query="INTERSECT", output=1)
        prim = np.asarray(res["primID"])
        solid = np.where(prim >= 0, self.grown_solid[np.maximum(prim, 0)], -1)
        return solid, np.where(prim >= 0, np.asarray(res["tfar"], np.float64), np.inf)

    def safe(self, points: Float[NDArray, "m 3"]) -> Bool[NDArray, " m"]:
        """(m,) bool: the point lies within TOL.embree_safe_radius M of the frame's centre (per axis)."""
        r = TOL.embree_safe_radius * self.radius
        out = np.ones(len(points), dtype=bool)
        for axis in range(3):
            out &= np.abs(points[:, axis] - self.centre[axis]) < r
        return out


def build_frame(
    polyhedra: Sequence[ConvexPolyhedron], bounds: Float[NDArray, "P 2 3"], centre: Float[NDArray, " 3"], radius: float
) -> Frame:
    """The Embree scenes of the solids for the frame (centre, radius M)."""
    margin = TOL.embree_margin * radius
    shrunk = [t for t in (_offset_triangles(p, -margin) for p in polyhedra) if t is not None]
    grown = [_offset_triangles(p, margin) for p in polyhedra]
    if any(t is None for t in grown):
        raise GeometryError("an occluder could not be grown by the Embree margin")
    grid = _Grid.build(bounds, TOL.embree_reach * radius)
    solid = np.concatenate([np.full(len(t), k, np.int64) for k, t in enumerate(grown)]) if grown else np.zeros(0, np.int64)
    return Frame(centre, radius, margin, _embree_scene(shrunk, centre), _embree_scene(grown, centre), grid, solid)


# --------------------------------------------------------------------------
# classification of segment ends


@dataclasses.dataclass(frozen=True)
class SegmentEnds:
    """Per point, what the trimming of segments from it needs.

    hosts:  number of solids within the host reach of the point (0, 1 or 2),
            or -1 when there are more, or more faces through the point than _ROWS
    normal, f, slot: the faces of those solids through the point
            (F >= -TOL.on_occluder L): unit normal, F at the point, and which host
            (0 or 1) they belong to; slot -1 pads
    clear:  a lower bound on the distance to every other solid
    safe:   the point is inside the float32 frame
    host:   the first host's solid (-1 without)
    """

    hosts: Int[NDArray, " m"]
    normal: Float[NDArray, "R m 3"]
    f: Float[NDArray, "R m"]
    slot: Int[NDArray, "R m"]
    clear: Float[NDArray, " m"]
    safe: Bool[NDArray, " m"]
    host: Int[NDArray, " m"]

    def leaves(self, idx: Int[NDArray, " N"], d: Float[NDArray, "N 3"]) -> Bool[NDArray, " N"]:
        """Whether a segment from points idx along d leaves their one host outwards through a face
        the point lies on (n_f . d > 0, F_f only grows: the host never blocks it)."""
        out = np.zeros(len(idx), dtype=bool)
        for r in range(len(self.f)):
            h = np.einsum("ij,ij->i", np.take(self.normal[r], idx, axis=0), d)
            out |= (self.slot[r][idx] == 0) & (h > 0.0)
        return out & (self.hosts[idx] == 1)

    def trim(
        self, idx: Int[NDArray, " N"], d: Float[NDArray, "N 3"], length: Float[NDArray, " N"], reach: float
    ) -> tuple[Float[NDArray, " N"], Bool[NDArray, " N"]]:
        """For segments from points idx along d: the fraction that may be skipped, and
        whether the rest starts outside every grown mesh.

        Along d, F_f = f + t h with h = n_f . d.  A host never blocks if one of
        its faces through the point has h > 0 (F_f only grows), and is left
        behind, grown by the margin, once F_f = reach (the host reach); the
        segment must leave every host so, and no other solid may be nearer
        than that."""
        hosts = self.hosts[idx]
        t0 = np.full(len(idx), np.inf)
        t1 = np.full(len(idx), np.inf)
        for r in range(len(self.f)):  # row by row: reductions over a short axis are slow
            slot = self.slot[r][idx]
            h = np.einsum("ij,ij->i", np.take(self.normal[r], idx, axis=0), d)
            leaves = (h > 0.0) & (slot >= 0)
            t = np.where(leaves, (reach - self.f[r][idx]) / np.where(leaves, h, 1.0), np.inf)
            np.minimum(t0, np.where(slot == 0, t, np.inf), out=t0)
            np.minimum(t1, np.where(slot == 1, t, np.inf), out=t1)
        t = np.where(hosts == 2, np.maximum(t0, t1), np.where(hosts == 1, t0, 0.0))
        ok = (hosts >= 1) & (t * length + reach < self.clear[idx])  # inf fails here
        return np.where(ok, t, 0.0), ok | (hosts == 0)


def classify_ends(
    polyhedra: Sequence[ConvexPolyhedron], points: Float[NDArray, "m 3"], on_occluder: float, frame: Frame
) -> SegmentEnds:
    """Classify points as segment ends: the solids within the host reach (looked up in
    the frame's grid), their faces through the point (F >= -on_occluder, a length), and
    the distance to the rest."""
    m = len(points)
    reach = frame.host_reach
    grid = frame.grid
    cell = grid.cells(points)
    host = np.full((m, 2), -1, dtype=np.int64)
    hosts = np.zeros(m, dtype=np.int64)
    clear = np.full(m, grid.reach)  # solids outside the grid's reach are further than that
    normal = np.zeros((m, _ROWS, 3))
    fval = np.zeros((m, _ROWS))
    slot = np.full((m, _ROWS), -1, dtype=np.int64)
    rows = np.zeros(m, dtype=np.int64)
    for k, poly in enumerate(polyhedra):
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
            on = fk[face] >= -on_occluder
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
    return SegmentEnds(
        hosts,
        np.ascontiguousarray(normal[:, :used].transpose(1, 0, 2)),
        np.ascontiguousarray(fval[:, :used].T),
        np.ascontiguousarray(slot[:, :used].T),
        clear,
        frame.safe(points),
        host[:, 0],
    )


#: for N segments: (the classified starts, the index of each segment's start
#: in them, the same for the ends)
EndsOf = tuple[SegmentEnds, Int[NDArray, " N"], SegmentEnds, Int[NDArray, " N"]]


def _take(x: NDArray, idx: Int[NDArray, " k"] | None) -> NDArray:
    # np.take along axis 0 is several times faster than fancy indexing of rows
    return x if idx is None else np.take(x, idx, axis=0)


def float32_verdicts(
    frame: Frame,
    a: Float[NDArray, "N 3"],
    seg: Float[NDArray, "N 3"],
    length: Float[NDArray, " N"],
    live: Bool[NDArray, " N"],
    ends: EndsOf,
) -> tuple[Bool[NDArray, " N"], Bool[NDArray, " N"]]:
    """What Embree can decide of the live segments a -> a + seg (length |seg|):
    (blocked, undecided), undecided those left to the exact test (steps 1-3 of
    the module docstring, with the ends trimmed by their hosts)."""
    ea, ia, eb, ib = ends
    out = np.zeros(len(a), dtype=bool)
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
        ta, clear_a = ea.trim(ia[idx], s_, length[idx], frame.host_reach)
        tb, clear_b = eb.trim(ib[idx], -s_, length[idx], frame.host_reach)
        tb = 1.0 - tb
        # the skipped ends cover the segment: each is clear, so all is
        covered = ta >= tb
        sure = covered.copy()
        ask = None if not covered.any() else np.nonzero(~covered)[0]
        a_, s_, ta_, tb_ = _take(a_, ask), _take(s_, ask), _take(ta, ask), _take(tb, ask)
        grazed = frame.hits(frame.grown, a_ + ta_[:, None] * s_, s_, tb_ - ta_)
        clear_a_, clear_b_ = _take(clear_a, ask), _take(clear_b, ask)
        verdict = ~grazed & (clear_a_ | clear_b_)
        ia_, ib_ = _take(ia[idx], ask), _take(ib[idx], ask)
        retry = np.flatnonzero(grazed & (clear_a_ != clear_b_))
        if len(retry):
            verdict[retry] = _host_exit(frame, ea, eb, a_[retry], s_[retry], _take(length[idx], ask)[retry], ta_[retry], tb_[retry],
                                        ia_[retry], ib_[retry], clear_a_[retry])
        if ask is None:
            sure = verdict
        else:
            sure[ask] = verdict
        undecided[idx[~sure]] = True
    return out, undecided


def _host_exit(frame: Frame, ea: SegmentEnds, eb: SegmentEnds, a: Float[NDArray, "N 3"], seg: Float[NDArray, "N 3"], length: Float[NDArray, " N"],
               ta: Float[NDArray, " N"], tb: Float[NDArray, " N"], ia: Int[NDArray, " N"], ib: Int[NDArray, " N"],
               clear_a: Bool[NDArray, " N"]) -> Bool[NDArray, " N"]:
    """Sure-visible verdicts for grazed segments with one end certified and the other's trim failed.

    The uncertified end lies on a face of its one host and the segment leaves it outwards
    (`SegmentEnds.leaves`): the host never blocks it, and its grown mesh, convex and holding the
    end, is crossed once, where the segment leaves it.  If the first grown triangle from that
    end is the host's, no other solid's grown mesh is met before it; the rest, from half a
    margin past that exit to the certified end, is asked again (a grown mesh entered in that
    half margin is left again before the certified end, which lies outside all of them: the
    query meets it there).  A trim fails so where another solid is nearer than the end's grazing
    way out of its host (a desk face seen from 28 m across a floor): most of the segments the
    float32 test left to the exact one."""
    from_b = clear_a  # the a end is certified: retry from b, else from a
    host = np.where(from_b, eb.host[ib], ea.host[ia])
    d = np.where(from_b[:, None], -seg, seg)
    origin = np.where(from_b[:, None], a + seg, a)
    # along d from the end, up to the certified end's trim
    span = np.where(from_b, 1.0 - ta, tb)
    go = np.where(from_b, eb.leaves(ib, -seg), ea.leaves(ia, seg))
    out = np.zeros(len(a), dtype=bool)
    k = np.flatnonzero(go)
    if not len(k):
        return out
    solid, t1 = frame.first_hit(origin[k], d[k], span[k])
    lo = t1 + 0.5 * frame.margin / length[k]
    left = (solid == host[k]) & (lo < span[k])
    k, lo = k[left], lo[left]
    out[k] = ~frame.hits(frame.grown, origin[k] + lo[:, None] * d[k], d[k], span[k] - lo)
    return out
