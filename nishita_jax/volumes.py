"""Shadow volumes for direct light, and the classification of points against them.

Shadow volumes (paper, Appendix (1), Fig. 6).  For an occluder V and a source
with vertices Q_1..Q_m, U_l is the shadow volume of V from Q_l: the points x
whose segment x -> Q_l meets V.  Written as half-spaces, U_l is the cone from
Q_l over V (planes through Q_l and the silhouette edges of V seen from Q_l)
cut by the faces of V that face Q_l; it is exact and unbounded.  The umbra
volume is the intersection of all U_l: a point in it has every segment to a
source vertex blocked by V, hence (V and the source convex) every segment to
the source, and its illuminance is exactly 0.  The penumbra volume is the
convex hull of all U_l: a point outside the penumbra volumes of all occluders
sees the whole source and gets exactly the unoccluded value (the source's own
`illuminance`, so it is bitwise that value).  The hull is taken of V and of
the points Q_l + T (v - Q_l) (v the vertices of V) with T = 2 R / d, R the
largest distance from the source to a receiving point and d a lower bound of
the distance between the source and V (separating axes): a point x of the
true, unbounded hull lies on a ray q + s (v - q) with s = |x - q| / |v - q| <=
R / d, so the truncated hull is exact at every receiving point.  An occluder
that (nearly) touches its source gets no penumbra volume: every point near it
goes to the exact path.  The volumes are computed once per (occluder, source
polygon) and all points are classified against them by vectorised plane tests
(`triage`).  For an area source the occluder is first clipped to the lit side
of the source's plane: only that part can come between the source and a lit
point.

The volumes are built for the solids of one shape at once (`_Stack`), and blocks of nearby
points are tested against all volumes at once: a loop over the 2,000 m^2 floor's 532 solids,
their planes and its points took 2.6 s a source, most of the floor's direct light.

Tolerances, all relative to the length scale (`_tolerance.TOL`): a point
within a ray offset of a volume's boundary is sent to the exact path (the
classification only ever saves work); a point within `TOL.apex_on_face` of a face's
plane lies on it.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from ._lazy import convex_hull
from ._tolerance import TOL
from ._types import Bool, Float, Int, NDArray
from .geometry import ConvexPolyhedron, plane_sides, polygon_normal
from .polytopes import SMALL_POINTS, facet_planes, hull_planes

__all__ = ["ShadowVolumes", "VolumeStore", "cone_planes", "cone_planes_each", "shadow_volumes", "classify_points", "source_reach"]


#: largest truncation factor T of a penumbra volume; beyond it, no penumbra
#: volume (a limit on the hull's conditioning, not a tolerance).
_MAX_STRETCH = 1e6


@dataclasses.dataclass(frozen=True, eq=False)
class ShadowVolumes:
    """Umbra and penumbra volumes of each occluder for one source (Appendix, Fig. 6).

    occluders: per occluder, the part of it that can block this source (for a
               planar source, clipped to the source's lit side), or None if
               none can.
    umbra:     per occluder, (P, 4) planes; a point inside all of them lies in
               the umbra.  (0, 4) when every source vertex lies in the occluder.
    penumbra:  per occluder, (P, 4) planes of the penumbra volume; (0, 4) when
               the occluder (nearly) touches the source: no volume, every point
               is near.
    """

    occluders: tuple[ConvexPolyhedron | None, ...]
    umbra: tuple[Float[NDArray, "_P 4"], ...]
    penumbra: tuple[Float[NDArray, "_P 4"], ...]


@dataclasses.dataclass(frozen=True, eq=False)
class _Stack:
    """Solids of one shape (as many vertices, edges and faces), stacked for products over all of
    them at once: `index` into the caller's list, vertices (B, V, 3), edges and edge_faces
    (B, E, 2), planes (B, F, 4)."""

    index: Int[NDArray, " B"]
    vertices: Float[NDArray, "B V 3"]
    edges: Int[NDArray, "B E 2"]
    edge_faces: Int[NDArray, "B E 2"]
    planes: Float[NDArray, "B F 4"]

    @classmethod
    def of(cls, solids: Sequence[ConvexPolyhedron | None]) -> list[_Stack]:
        shapes: dict[tuple[int, int, int], list[int]] = {}
        for k, p in enumerate(solids):
            if p is not None:
                shapes.setdefault((len(p.vertices), len(p.edges), len(p.planes)), []).append(k)
        return [cls(np.array(ks), np.stack([solids[k].vertices for k in ks]), np.stack([solids[k].edges for k in ks]),
                    np.stack([solids[k].edge_faces for k in ks]), np.stack([solids[k].planes for k in ks]))
                for ks in shapes.values()]

    def take(self, sel: Int[NDArray, " b"]) -> _Stack:
        return _Stack(self.index[sel], self.vertices[sel], self.edges[sel], self.edge_faces[sel], self.planes[sel])

    def edge_ends(self) -> tuple[Float[NDArray, "B E 3"], Float[NDArray, "B E 3"]]:
        at = np.arange(len(self.index))[:, None]
        return self.vertices[at, self.edges[..., 0]], self.vertices[at, self.edges[..., 1]]


def cone_planes(
    apex: Float[NDArray, "n 3"], poly: ConvexPolyhedron, eps: float
) -> tuple[Float[NDArray, "n S 3"], Float[NDArray, "n S"], Bool[NDArray, "n S"]]:
    """Half-spaces whose intersection is the cone from each apex over `poly`.

    Slots: one per edge (the plane through the apex and the edge, used where
    the edge is on the silhouette: one face in front of the apex, the other
    not), then one per face (the face's plane moved through the apex, used
    where the apex lies on the solid's surface, within `eps`, and no face is
    in front of it: the tangent cone).  An apex inside the solid has no
    constraint: the cone is all of space.  Normals are unit and point out of
    the cone; a point x is inside where normal . x + offset <= 0.
    """
    one = _Stack(np.zeros(1, np.int64), poly.vertices[None], poly.edges[None], poly.edge_faces[None], poly.planes[None])
    normals, offsets, valid, _ = _stack_cones(apex, one, eps)
    return normals[0], offsets[0], valid[0]


def cone_planes_each(apex: Float[NDArray, "n 3"], solids: Sequence[ConvexPolyhedron | None], which: Int[NDArray, " n"], eps: float
                     ) -> tuple[Float[NDArray, "n S 3"], Bool[NDArray, "n S"]]:
    """`cone_planes` of solids[which[i]] from apex[i] for every i (which -1: none), the slots padded to
    the most any of them has (normals 0, not valid): one product per shape of solid, not a call per
    solid (a penumbra chunk of the 2,000 m^2 floor met dozens of solids, each for a few points)."""
    used = np.unique(which[which >= 0])
    width = max([len(solids[k].edges) + len(solids[k].planes) for k in used] + [1])
    normals = np.zeros((len(apex), width, 3))
    valid = np.zeros((len(apex), width), dtype=bool)
    lookup = np.full(len(solids), -1, np.int64)
    for st in _Stack.of([solids[k] for k in used]):
        lookup[used[st.index]] = np.arange(len(st.index))
        rows = np.flatnonzero(np.isin(which, used[st.index]))
        nrm, _, val, _ = _stack_cones(apex[rows], st.take(lookup[which[rows]]), eps, paired=True)
        normals[rows, : nrm.shape[2]] = nrm[0]
        valid[rows, : nrm.shape[2]] = val[0]
    return normals, valid


def _stack_cones(apex: Float[NDArray, "n 3"], st: _Stack, eps: float, *, paired: bool = False
                 ) -> tuple[Float[NDArray, "B n S 3"], Float[NDArray, "B n S"], Bool[NDArray, "B n S"], Bool[NDArray, "B n F"]]:
    """`cone_planes` of every solid of a stack from every apex, and which faces lie in front of each
    apex; paired (as many solids as apexes): apex i with solid i only, as a stack of one (B = 1).
    The same arithmetic either way, element by element."""
    nf = st.planes[..., :3]
    va, vb = st.edge_ends()
    if paired:  # one solid per apex, as a stack of one: (1, n, ...)
        f = np.einsum("nc,nfc->nf", apex, nf)[None] + st.planes[None, :, :, 3]
    else:
        f = np.einsum("nc,bfc->bnf", apex, nf) + st.planes[:, None, :, 3]
    front = f > eps
    on = np.abs(f) <= eps
    if paired:
        rows = np.arange(len(apex))[:, None]
        sil = (front[0][rows, st.edge_faces[..., 0]] != front[0][rows, st.edge_faces[..., 1]])[None]  # (1, n, E)
        va, vb, centre = va[None], vb[None], st.vertices.mean(axis=1)[None]
    else:
        at = np.arange(len(st.index))[:, None]
        sil = np.swapaxes(front[at, :, st.edge_faces[..., 0]] != front[at, :, st.edge_faces[..., 1]], 1, 2)  # (B, n, E)
        va, vb, centre = va[:, None], vb[:, None], st.vertices.mean(axis=1)[:, None, :]
    # a front face lies more than eps from the apex, so a silhouette edge does
    # too and the cross product keeps its digits
    w = np.cross(vb - va, apex[None, :, None, :] - va)
    ln = np.sqrt(np.einsum("bnec,bnec->bne", w, w))
    ok = sil & (ln > 0.0)
    w = w / np.where(ok, ln, 1.0)[..., None]
    inward = np.einsum("bnec,bnc->bne", w, centre - apex[None])
    w = np.where((inward > 0.0)[..., None], -w, w)
    tangent = on & ~front.any(axis=2, keepdims=True)
    faces = nf[None] if paired else np.broadcast_to(nf[:, None], (len(st.index), len(apex)) + nf.shape[1:])
    normals = np.concatenate([w, faces], axis=2)
    offsets = -np.einsum("bnsc,nc->bns", normals, apex)
    return normals, offsets, np.concatenate([ok, tangent], axis=2), front


def _separation(points: NDArray, directions: NDArray, extra_axes: NDArray, st: _Stack) -> Float[NDArray, " B"]:
    """A lower bound of the distance between hull(points) and each solid (separating axes)."""
    va, vb = st.edge_ends()
    ve = vb - va
    cross = np.cross(directions[None, :, None, :], ve[:, None, :, :]).reshape(len(st.index), -1, 3)
    ln = np.sqrt(np.einsum("bac,bac->ba", cross, cross))
    scale = np.linalg.norm(directions, axis=1).max() * np.sqrt(np.einsum("bec,bec->be", ve, ve)).max(axis=1)
    axis = ln > TOL.parallel_axes * scale[:, None]  # not parallel: a separating axis (else none: 0 below)
    cross = np.where(axis[..., None], cross / np.where(axis, ln, 1.0)[..., None], 0.0)
    axes = np.concatenate([st.planes[..., :3], np.broadcast_to(extra_axes.reshape(1, -1, 3), (len(st.index), len(extra_axes.reshape(-1, 3)), 3)), cross], axis=1)
    pv = np.einsum("bvc,bac->bva", st.vertices, axes)
    pq = np.einsum("mc,bac->bma", points, axes)
    sep = np.maximum(pv.min(axis=1) - pq.max(axis=1), pq.min(axis=1) - pv.max(axis=1))
    return np.maximum(sep.max(axis=1), 0.0)


def _hull_planes(points: NDArray) -> NDArray | None:
    centre = points.mean(axis=0)
    size = float(np.abs(points - centre).max())
    if len(points) <= SMALL_POINTS:
        eq = hull_planes((points - centre) / size)
    else:
        try:
            hull = convex_hull((points - centre) / size)
        except ValueError:
            return None
        eq = None if hull is None else hull.equations
    if eq is None:
        return None
    return np.concatenate([eq[:, :3], (eq[:, 3] * size - eq[:, :3] @ centre)[:, None]], axis=1)


def _penumbra_directions(q: Float[NDArray, "m 3"], st: _Stack, planar: bool) -> Float[NDArray, "B K 3"]:
    """Every facet normal each solid's penumbra volume can have, up to sign, and some it has not.

    The volume is the hull of V and of T V + (1 - T) S (S the source, T > 1).  A facet of the
    second is a face of V, the source's plane or spanned by an edge of V and one of S (a
    Minkowski sum); one between the two supports V and touches S from the far side, so it holds
    an edge of V and a source vertex, a vertex of V and a source edge, or one edge of each."""
    B = len(st.index)
    va, vb = st.edge_ends()
    ev = vb - va
    if planar:
        es, first = np.roll(q, -1, axis=0) - q, q
        own = [st.planes[..., :3], np.broadcast_to(polygon_normal(q), (B, 1, 3))]
    else:
        es, first = (q[1] - q[0])[None], q[:1]
        own = [st.planes[..., :3]]
    pairs = [np.cross(ev[:, :, None, :], es[None, None, :, :]),                            # edge, edge
             np.cross(ev[:, :, None, :], va[:, :, None, :] - q[None, None, :, :]),         # edge, vertex
             np.cross(es[None, None, :, :], st.vertices[:, :, None, :] - first[None, None, :, :])]  # vertex, edge
    return np.concatenate(own + [x.reshape(B, -1, 3) for x in pairs], axis=1)


def _lit_parts(solids: Sequence[ConvexPolyhedron], cut: Float[NDArray, " 4"]) -> list[ConvexPolyhedron | None]:
    """`ConvexPolyhedron.clipped` of each solid by `cut`, with one product for the solids of a shape
    (most lie wholly on one side: only those across the plane are clipped one by one)."""
    parts: list[ConvexPolyhedron | None] = list(solids)
    for st in _Stack.of(solids):
        for k, inner, outer in zip(st.index, *plane_sides(st.vertices, cut)):
            if not inner:
                parts[k] = None if outer else solids[k].clipped(cut)
    return parts


def shadow_volumes(
    vertices: Float[NDArray, "m 3"],
    occluders: Sequence[ConvexPolyhedron],
    *,
    reach: float,
    length_scale: float,
    planar: bool = True,
    lit: dict[bytes, list[ConvexPolyhedron | None]] | None = None,
) -> ShadowVolumes:
    """Umbra and penumbra volumes of each occluder for the source with these vertices.

    vertices: (m, 3) the source's corners: a convex polygon emitting on its
              counter-clockwise side (``planar=True``), or the two ends of a
              linear source (``planar=False``).
    reach:    the largest distance from a source vertex to a point that will
              be classified; the penumbra volumes are exact within it.
    lit:      the occluders' parts on the lit side of each source plane met so far
              (`VolumeStore`'s): sources in one plane (a ceiling's panels) clip the
              solids that cross it once, not once each.

    Solids of one shape are taken together (`_Stack`, the module docstring).
    """
    q = np.asarray(vertices, dtype=np.float64)
    eps = TOL.apex_on_face * length_scale
    if planar:
        ns = polygon_normal(q)
        directions = np.roll(q, -1, axis=0) - q
        extra = np.concatenate([ns[None], np.cross(ns, directions)])
        extra = extra / np.linalg.norm(extra, axis=1, keepdims=True)
        cut = np.concatenate([-ns, [ns @ q.mean(axis=0)]])
        parts = None if lit is None else lit.get(cut.tobytes())
        if parts is None:
            parts = _lit_parts(occluders, cut)
            if lit is not None:
                lit[cut.tobytes()] = parts
    else:
        directions = (q[1] - q[0])[None]
        extra = np.zeros((0, 3))
        parts = list(occluders)
    umbrae: list[NDArray] = [np.zeros((0, 4))] * len(parts)
    penumbrae: list[NDArray] = [np.zeros((0, 4))] * len(parts)
    for st in _Stack.of(parts):
        normals, offsets, valid, front = _stack_cones(q, st, eps)
        for b, k in enumerate(st.index):
            rows = [np.concatenate([normals[b][valid[b]], offsets[b][valid[b]][:, None]], axis=1)]
            umbrae[k] = np.concatenate(rows + [st.planes[b][front[b, l]] for l in range(len(q))])
        gap = _separation(q, directions, extra, st)
        far = np.maximum(reach, np.linalg.norm(st.vertices[:, :, None] - q[None, None], axis=-1).max(axis=(1, 2)))
        stretch = np.where(gap > TOL.touch * length_scale, 2.0 * far / np.where(gap > 0.0, gap, 1.0), np.inf)
        go = np.flatnonzero(stretch <= _MAX_STRETCH)  # else no penumbra volume: every point is near
        if not len(go):
            continue
        t = np.maximum(stretch[go], 2.0)[:, None, None, None]
        sub = st.take(go)
        tips = q[None, :, None, :] + t * (sub.vertices[:, None, :, :] - q[None, :, None, :])
        hulls = np.concatenate([sub.vertices, tips.reshape(len(go), -1, 3)], axis=1)
        # the candidates' planes, products over the stack, instead of an incremental hull over the
        # points of each solid (3.5 ms a solid); qhull for large solids, whose candidates (their
        # edges times the source's) would outnumber its work
        found = (facet_planes(hulls, _penumbra_directions(q, sub, planar)) if hulls.shape[1] <= SMALL_POINTS
                 else [None] * len(hulls))
        for k, hull, planes in zip(sub.index, hulls, found):
            planes = _hull_planes(hull) if planes is None else planes
            penumbrae[k] = np.zeros((0, 4)) if planes is None else planes
    return ShadowVolumes(tuple(parts), tuple(umbrae), tuple(penumbrae))


def classify_points(
    points: Float[NDArray, "N 3"],
    volumes: ShadowVolumes,
    owner: Int[NDArray, " N"],
    margin: float,
) -> tuple[Bool[NDArray, " N"], Bool[NDArray, "N K"]]:
    """(umbra (N,), near (N, K)) of each point against each occluder's volumes.

    near[i, k]: point i lies in occluder k's penumbra volume, or within
    `margin` of it (occluder k may hide part of the source).  umbra[i]: point
    i lies inside some occluder's umbra volume by more than `margin`.  A point
    is never near its owner.
    """
    n = len(points)
    near = np.zeros((n, len(volumes.occluders)), dtype=bool)
    umbra = np.zeros(n, dtype=bool)
    xyz = np.ascontiguousarray(np.asarray(points, dtype=np.float64).T)
    live = np.array([k for k, part in enumerate(volumes.occluders) if part is not None], dtype=np.int64)
    if not len(live) or not n:
        return umbra, near
    # every volume against every point, in products over all volumes and over blocks of nearby
    # points: a floor's 532 volumes cost a Python step per volume and plane when tested one at a
    # time (0.27 s a source), and a product over every (volume, point) grows as their product
    pen = _by_selectivity(_padded([volumes.penumbra[k] for k in live]), xyz, margin)
    l, i = _candidates(xyz, pen[:, :_FIRST_PLANES], live, owner, margin)
    go = _pairs_inside(xyz, l, i, pen, margin, strict=False)
    l, i = l[go], i[go]
    near[i, live[l]] = True
    umb = _padded([volumes.umbra[k] for k in live])
    umbra[i[_pairs_inside(xyz, l, i, umb, -margin, strict=True)]] = True
    return umbra, near


#: each volume's planes tested on the boxes of blocks of `_GROUP` points neighbouring in Morton
#: order (a box outside one of them holds no point of the volume), the elements of one product,
#: and the points that order the planes
_FIRST_PLANES = 8
_GROUP = 32
_BLOCK = 1 << 22
_SAMPLE = 256


def _padded(planes: list[Float[NDArray, "_P 4"]]) -> Float[NDArray, "L P 4"]:
    """The volumes' planes in one array, padded with planes every point is inside (offset -inf),
    to at least `_FIRST_PLANES`."""
    pad = np.zeros((len(planes), max(_FIRST_PLANES, max(len(p) for p in planes)), 4))
    pad[..., 3] = -np.inf
    for l, p in enumerate(planes):
        pad[l, : len(p)] = p
    return pad


def _inside(x: NDArray, y: NDArray, z: NDArray, plane: Float[NDArray, "... 4"], bound: float, strict: bool) -> Bool[NDArray, "..."]:
    v = x * plane[..., 0] + y * plane[..., 1] + z * plane[..., 2]
    return v < bound - plane[..., 3] if strict else v <= bound - plane[..., 3]


def _by_selectivity(pad: Float[NDArray, "L P 4"], xyz: Float[NDArray, "3 N"], bound: float) -> Float[NDArray, "L P 4"]:
    """Each volume's planes, those that keep the fewest of a sample of the points first."""
    sample = xyz[:, :: max(1, xyz.shape[1] // _SAMPLE)]
    kept = _inside(*(sample[c][None, None] for c in range(3)), pad[..., None, :], bound, False).sum(axis=2)
    return np.take_along_axis(pad, np.argsort(kept, axis=1, kind="stable")[..., None], axis=1)


def _spread(v: NDArray) -> NDArray:
    """The low 21 bits of each value, two zero bits after each (Morton's interleave)."""
    v = v & np.uint64(0x1FFFFF)
    for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F), (4, 0x10C30C30C30C30C3),
                        (2, 0x1249249249249249)):
        v = (v | (v << np.uint64(shift))) & np.uint64(mask)
    return v


def _candidates(xyz: Float[NDArray, "3 N"], first: Float[NDArray, "L F 4"], live: Int[NDArray, " L"], owner: Int[NDArray, " N"],
                bound: float) -> tuple[Int[NDArray, " M"], Int[NDArray, " M"]]:
    """(volume, point) pairs, the point not the volume's own, holding every pair where the point lies
    inside the volume's planes `first`: those of the blocks of points whose boxes reach inside them."""
    N = xyz.shape[1]
    lo0 = xyz.min(axis=1)
    span = float((xyz.max(axis=1) - lo0).max())
    q = ((xyz - lo0[:, None]) * ((2**21 - 1) / span if span > 1e-300 else 0.0)).astype(np.uint64)
    order = np.argsort(_spread(q[0]) | (_spread(q[1]) << np.uint64(1)) | (_spread(q[2]) << np.uint64(2)), kind="stable")
    starts = np.arange(0, N, _GROUP)
    pts = xyz[:, order]
    lo, hi = np.minimum.reduceat(pts, starts, axis=1), np.maximum.reduceat(pts, starts, axis=1)  # (3, B)
    # the box's least value of each plane, a little below (rounding: never above any point's)
    slack = 1e-12 * float(np.abs(xyz).max()) * 8
    rows: list[NDArray] = []
    cols: list[NDArray] = []
    step = max(1, _BLOCK // len(first))
    for b0 in range(0, len(starts), step):
        blo, bhi = lo[:, b0:b0 + step], hi[:, b0:b0 + step]
        ok = np.ones((len(first), blo.shape[1]), bool)
        for f in range(first.shape[1]):
            n = first[:, f]
            least = sum(n[:, c, None] * np.where(n[:, c, None] > 0.0, blo[c][None], bhi[c][None]) for c in range(3))
            ok &= least - slack <= bound - n[:, 3, None]
        l, b = np.nonzero(ok)
        rows.append(l)
        cols.append(b + b0)
    l, b = np.concatenate(rows), np.concatenate(cols)
    count = np.minimum(_GROUP, N - starts[b])
    l = np.repeat(l, count)
    i = order[np.repeat(starts[b], count) + np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)]
    own = owner[i] != live[l]
    return l[own], i[own]


def _pairs_inside(xyz: Float[NDArray, "3 N"], l: Int[NDArray, " M"], i: Int[NDArray, " M"], pad: Float[NDArray, "L P 4"], bound: float,
                  *, strict: bool) -> Bool[NDArray, " M"]:
    """Whether point i[m] lies inside every plane of volume l[m] (< with strict, within `bound`), a
    plane slot at a time on the pairs still in: few pairs are left after the first slots."""
    live = np.arange(len(l))
    for p in range(pad.shape[1]):
        if not len(live):
            break
        ii = i[live]
        live = live[_inside(xyz[0, ii], xyz[1, ii], xyz[2, ii], pad[l[live], p], bound, strict)]
    out = np.zeros(len(l), bool)
    out[live] = True
    return out


def source_reach(points: Float[NDArray, "N 3"], vertices: Float[NDArray, "m 3"]) -> float:
    """The largest distance from a source vertex to a corner of the points' bounding box (0 for none)."""
    if not len(points):
        return 0.0
    lo = points.min(axis=0)
    hi = points.max(axis=0)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return float(np.linalg.norm(corners[:, None] - vertices[None], axis=-1).max())


@dataclasses.dataclass(eq=False)
class VolumeStore:
    """Each source's shadow volumes against one scene's solids, built once for every direct-light
    pass of a prepare (the targets, the mesh points, the cells where the light varies).

    Building them is a large part of the direct light where solids are many (the 2,000 m^2
    floor: about 0.25 s per source against 532 solids, and 1.5 s before the solids of one shape
    were taken together, in each of the three passes).  They are built with
    `reach` (every point of the scene lies within it of every source vertex), so one build serves
    every pass (a scene's `length_scale`, the diagonal of its surfaces and sources, holds every
    point inside them); a pass with other solids, another length scale or a longer reach builds
    its own.  Owned by its caller, never shared between scenes."""

    occluders: tuple[ConvexPolyhedron, ...]
    reach: float
    length_scale: float
    built: dict[tuple[bool, bytes], ShadowVolumes] = dataclasses.field(default_factory=dict)
    lit: dict[bytes, list[ConvexPolyhedron | None]] = dataclasses.field(default_factory=dict)

    @classmethod
    def spanning(cls, occluders: Sequence[ConvexPolyhedron], length_scale: float) -> VolumeStore:
        """The store of a scene whose surfaces and sources span `length_scale` (its diagonal, the
        reach that holds every point inside them)."""
        return cls(tuple(occluders), float(length_scale), float(length_scale))

    def volumes(self, vertices: Float[NDArray, "m 3"], occluders: Sequence[ConvexPolyhedron], *, reach: float,
                planar: bool, length_scale: float) -> ShadowVolumes:
        """`shadow_volumes` of the source, from the store where it serves these solids and this reach."""
        mine = (len(occluders) == len(self.occluders) and length_scale == self.length_scale and reach <= self.reach
                and all(a is b for a, b in zip(occluders, self.occluders)))
        if not mine:
            return shadow_volumes(vertices, occluders, reach=reach, length_scale=length_scale, planar=planar)
        key = (bool(planar), np.asarray(vertices, dtype=np.float64).tobytes())
        if key not in self.built:
            self.built[key] = shadow_volumes(vertices, occluders, reach=self.reach, length_scale=length_scale, planar=planar,
                                             lit=self.lit)
        return self.built[key]
