"""Hierarchical form factors: links to clusters of mesh points where they are far and wholly seen.

The dense and tiled operators visit every pair of the n mesh points, so
visibility and form factors cost n^2 whatever the room.  Most of those pairs
are far apart compared with their size, where the form factor from point i to
a group J of coplanar points is, to second order in (radius_J / r), the
point factor of J's area-weighted centroid carrying J's area and J's
area-weighted mean radiosity (Hanrahan, Salzman & Aupperle 1991, with the
receiver kept at full resolution as in a final gather).  This module builds,
once per geometry and in NumPy float64:

* a binary tree of clusters on each face (`ClusterTree`): each node a
  contiguous range of a permutation of the face's points, split at the median
  of its longer extent, down to single points;
* for every mesh point i, the links that cover the room as it sees it
  (`links_of`): a node J is taken whole when it is far (radius_J < theta r),
  wholly above i's horizon (J's box of cells against i's plane), beyond the near field (so that the exact
  near-field corrections always fall on single-point links), and no solid
  can meet the hull of i and J (a conservative shaft test against the
  solids' boxes, solids behind either plane left out: v = 1 for all of J,
  with no ray), or, for a node of at most `MEMBERS` points, a ray to each
  member sees all of them; otherwise it is opened (a small node's seen
  members become single-point links at once).  A single point is a link of
  its own, with its binary shadow function v_ij from one ray, as in the
  dense operator: every far link is wholly visible either way.

`HierarchicalFormFactors` is the `AbstractFormFactors` of those links: a
mat-vec is a gather of cluster means (one segment sum over the n log n
memberships) and one segment sum over the links, pure JAX and differentiable.
In an empty room the links grow as n (about 175 per point); in furnished
rooms what a solid may block is opened down to nodes of `MEMBERS` points
and single points with rays: links grow as about n^1.55 and rays n^1.85
(`hierarchical_links` gives the figures).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import os
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from numpy.typing import DTypeLike

from ._tolerance import TOL
from ._types import AnyArray, Array, Bool, Float, Int, NDArray
from .budget import Progress
from .errors import ArgumentError
from .formfactor import AbstractFormFactors, FormFactorStats
from .precision import check_float
from .linear import linear_operator_near
from .mesh import Mesh
from .nearfield import NEAR_FIELD_CELLS, kernel_r2_min, length_scale_of, mesh_cells, mesh_positions, near_field
from ._embree import SegmentEnds
from .shafts import shaft_blockers, solids_behind
from .visibility import Occluders, PackedVisibility, pairs_visible, point_ends

__all__ = ["THETA", "hierarchical_links", "ClusterTree", "HierarchicalFormFactors", "Links", "build_tree", "cell_boxes", "facing_visible", "hierarchical_operator", "links_of"]

#: opening angle: a cluster of radius R at distance r is taken whole when R < THETA r.
#: The error of the centroid approximation is of order THETA^2 per link and
#: of both signs; 0.25 keeps the mesh solution within about 1e-3 of the dense
#: one on the benchmark rooms (tests/test_hierarchy.py measures it)
THETA = 0.25
#: a far link's factor is the sum of the point factors of the node's descendants this many
#: levels down (up to 2^depth of them), not of its centroid alone: the centroid rule's
#: error, of order (R / r)^2 and of one sign (the kernel is convex), shrinks with their
#: radius, at no cost to a product (the factor is computed once)
QUADRATURE_DEPTH = 4
#: targets whose links are found together: bounds the candidate arrays (fewer where the first
#: level's (pair, solid) masks, a bit per solid, would take more than _CHUNK_MASK_BYTES).  The
#: floor's 532 solids had cut a block to 15 targets when the masks were a byte per solid: its
#: links at 2 m took 33.5-36 s on one thread so, 25.9 s with 246 targets a block, the same links
_TARGET_CHUNK = 256
_CHUNK_MASK_BYTES = 1 << 26
#: far nodes of at most this many points skip the shaft test: where some solid may block them,
#: they get a ray to each member instead of being opened (open-plan at 4,229 and 7,601
#: points: links 801 -> 503 and 1,154 -> 727 per point, the build 2-3 times faster, every far
#: link still wholly visible)
MEMBERS = 16


def hierarchical_links(setting: str) -> bool:
    """Whether a mesh links hierarchically under ``[mesh] links = setting``.

    Only when asked: on every room measured here (up to 10^4 points) all pairs cost
    less (benchmarks/bench_hierarchy.py, both in one process, 2 cores): open-plan 2.9,
    3.4 and 4.3 times all pairs at 2,267, 4,229 and 7,601 points (2026-12-25, load
    about 1; 5.4, 10.9 and 9.6 times before the build ran its shaft test on far nodes
    only and sent rays to the members of small ones), an empty room 2.0, 4.0 and 3.5
    times at 1,208, 4,508 and 9,886 (load 10).  The empty room's links are n^1.0
    (about 175 per point); in furnished rooms links are 367, 503 and 727 per point
    and rays 1,471, 2,487 and 4,074 per point over those sizes, about half of all
    pairs at 7,601 points, and the rays are most of the build.  A rule by size
    belongs here once a size where it wins is measured.
    """
    return setting == "hierarchical"


@dataclasses.dataclass(frozen=True, eq=False)
class ClusterTree:
    """Binary trees of coplanar mesh points, one per face, nodes in one array.

    order (n,): the points, node by node contiguous; start, stop (c,): each
    node's range of `order`; centre (c, 3) area-weighted centroid; normal
    (c, 3); area (c,); radius (c,): of a ball about centre holding every
    member's cell; cell (c,): the largest cell size of its members; children
    (c, 2): -1 for a leaf; point (c,): a leaf's mesh point, else -1;
    box_lo, box_hi (c, 3): a box holding every member's cell (the horizon test);
    quadrature (c, q): the descendants whose centroids and areas sum a far
    link's factor (-1 padded); axes (c, 2, 3): two unit vectors in the
    node's plane, along which its first moments are taken; roots (f,).
    """

    order: Int[NDArray, " n"]
    start: Int[NDArray, " c"]
    stop: Int[NDArray, " c"]
    centre: Float[NDArray, "c 3"]
    normal: Float[NDArray, "c 3"]
    area: Float[NDArray, " c"]
    radius: Float[NDArray, " c"]
    cell: Float[NDArray, " c"]
    children: Int[NDArray, "c 2"]
    point: Int[NDArray, " c"]
    box_lo: Float[NDArray, "c 3"]
    box_hi: Float[NDArray, "c 3"]
    quadrature: Int[NDArray, "c q"]
    axes: Float[NDArray, "c 2 3"]
    roots: Int[NDArray, " f"]

    @property
    def size(self) -> int:
        return len(self.start)

    def moments(self, positions: Float[NDArray, "n 3"], area: Float[NDArray, " n"]
                ) -> tuple[Int[NDArray, " k"], Int[NDArray, " k"], Float[NDArray, " k"], Float[NDArray, "k 2"]]:
        """(node, point, a_p / A_J, a_p (y_p - centre_J) . axes_J) over the memberships: x's area-weighted
        mean and first moments over each node are segment sums of these weights times x[point]."""
        node, point = self.memberships()
        weight = area[point] / np.where(self.area[node] > 0, self.area[node], 1.0)
        arm = np.einsum("kac,kc->ka", self.axes[node], positions[point] - self.centre[node]) * area[point][:, None]
        return node, point, weight, arm

    def memberships(self) -> tuple[Int[NDArray, " k"], Int[NDArray, " k"]]:
        """(node, point) for every internal node and each of its members: n log n pairs."""
        inner = np.flatnonzero(self.point < 0)
        counts = self.stop[inner] - self.start[inner]
        node = np.repeat(inner, counts)
        offset = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        return node, self.order[np.repeat(self.start[inner], counts) + offset]


def build_tree(positions: Float[NDArray, "n 3"], normals: Float[NDArray, "n 3"], area: Float[NDArray, " n"],
               cell_size: Float[NDArray, " n"], face: Int[NDArray, " n"],
               cell_box: tuple[Float[NDArray, "n 3"], Float[NDArray, "n 3"]] | None = None) -> ClusterTree:  # long: level by level, vectorised
    """The cluster tree of the points, face by face (points of one face share a plane).

    cell_box: each point's cell's bounding box (`cell_boxes`); without it, a box of half-width
    cell_size sqrt(1/2) about the point, which holds the cell too but is looser."""
    n = len(positions)
    order = np.lexsort((np.arange(n), face))
    # level by level: every open range is sorted along its longer extent and halved
    starts, stops = [], []
    bounds = np.flatnonzero(np.diff(face[order])) + 1
    lo = np.concatenate([[0], bounds]) if n else np.zeros(0, np.int64)
    hi = np.concatenate([bounds, [n]]) if n else np.zeros(0, np.int64)
    parent = np.full(len(lo), -1)
    parents, levels = [], []
    while len(lo):
        starts.append(lo)
        stops.append(hi)
        parents.append(parent)
        levels.append(len(lo))
        split = np.flatnonzero(hi - lo > 1)
        if len(split) == 0:
            break
        seg = np.repeat(np.arange(len(split)), hi[split] - lo[split])
        idx = np.concatenate([np.arange(a, b) for a, b in zip(lo[split], hi[split])])
        p = positions[order[idx]]
        span_min = np.full((len(split), 3), np.inf)
        span_max = np.full((len(split), 3), -np.inf)
        np.minimum.at(span_min, seg, p)
        np.maximum.at(span_max, seg, p)
        axis = np.argmax(span_max - span_min, axis=1)
        key = p[np.arange(len(idx)), axis[seg]]
        within = np.lexsort((order[idx], key, seg))
        order[idx] = order[idx][within]
        mid = (lo[split] + hi[split]) // 2
        first = sum(levels) - levels[-1]
        parent = np.repeat(first + split, 2)
        lo = np.stack([lo[split], mid], axis=1).ravel()
        hi = np.stack([mid, hi[split]], axis=1).ravel()
    start = np.concatenate(starts) if starts else np.zeros(0, np.int64)
    stop = np.concatenate(stops) if stops else np.zeros(0, np.int64)
    par = np.concatenate(parents) if parents else np.zeros(0, np.int64)
    c = len(start)
    children = np.full((c, 2), -1, np.int64)
    kids = np.flatnonzero(par >= 0)
    children[par[kids], np.arange(len(kids)) % 2] = kids  # kids come in (left, right) pairs
    counts = stop - start
    member_node = np.repeat(np.arange(c), counts)
    member = order[np.concatenate([np.arange(a, b) for a, b in zip(start, stop)])] if c else np.zeros(0, np.int64)
    w = area[member]
    node_area = np.bincount(member_node, w, minlength=c)
    safe = np.where(node_area > 0, node_area, 1.0)
    centre = np.stack([np.bincount(member_node, w * positions[member, k], minlength=c) for k in range(3)], axis=1) / safe[:, None]
    plain = np.stack([np.bincount(member_node, positions[member, k], minlength=c) for k in range(3)], axis=1) / counts[:, None]
    centre = np.where((node_area > 0)[:, None], centre, plain)
    reach = np.linalg.norm(positions[member] - centre[member_node], axis=1) + cell_size[member] * np.sqrt(0.5)
    radius = np.zeros(c)
    np.maximum.at(radius, member_node, reach)
    cell = np.zeros(c)
    np.maximum.at(cell, member_node, cell_size[member])
    half = cell_size[:, None] * np.sqrt(0.5)
    lo_p, hi_p = cell_box if cell_box is not None else (positions - half, positions + half)
    box_lo, box_hi = np.full((c, 3), np.inf), np.full((c, 3), -np.inf)
    np.minimum.at(box_lo, member_node, lo_p[member])
    np.maximum.at(box_hi, member_node, hi_p[member])
    point = np.where(counts == 1, order[start], -1)
    nrm = normals[order[start]] if c else np.zeros((0, 3))
    u = np.cross(nrm, np.where(np.abs(nrm[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]]))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    axes = np.stack([u, np.cross(nrm, u)], axis=1)
    return ClusterTree(order=order, start=start, stop=stop, centre=centre, normal=nrm, area=node_area,
                       radius=np.where(counts == 1, 0.0, radius), cell=cell, children=children, point=point, box_lo=box_lo, box_hi=box_hi,
                       quadrature=_descendants(children, QUADRATURE_DEPTH), axes=axes, roots=np.arange(levels[0]) if levels else np.zeros(0, np.int64))


def _descendants(children: Int[NDArray, "c 2"], depth: int) -> Int[NDArray, "c q"]:
    """Each node's descendants `depth` levels down (a leaf above that depth stands for itself), -1 padded:
    together they are exactly the node's members, once each."""
    idx = np.arange(len(children))[:, None]
    for _ in range(depth):
        kids = np.where(idx[:, :, None] >= 0, children[np.maximum(idx, 0)], -1)
        stop = (idx >= 0) & (kids[:, :, 0] < 0)
        kids[stop, 0] = idx[stop]
        idx = kids.reshape(len(children), -1)
    return idx


def cell_boxes(mesh: Mesh) -> tuple[Float[NDArray, "n 3"], Float[NDArray, "n 3"]]:
    """(lo, hi): the bounding box of each mesh point's cell, from its pieces' vertices."""
    poly, count, owner = mesh_cells(mesh)
    valid = (np.arange(poly.shape[1])[None, :] < count[:, None])[..., None]
    lo, hi = np.full((mesh.n, 3), np.inf), np.full((mesh.n, 3), -np.inf)
    np.minimum.at(lo, owner, np.where(valid, poly, np.inf).min(axis=1))
    np.maximum.at(hi, owner, np.where(valid, poly, -np.inf).max(axis=1))
    return lo, hi


@dataclasses.dataclass(frozen=True, eq=False)
class Links:
    """Point-to-node links: target rows (m,) sorted, node (m,), factor G (m,) float64 (v = 1 on every link),
    and slope (m, 2): the gradient of the kernel along the node's axes at its centre, times which the
    node's first moments of x correct the mean (zero on single points)."""

    rows: Int[NDArray, " m"]
    node: Int[NDArray, " m"]
    factor: Float[NDArray, " m"]
    slope: Float[NDArray, "m 2"]
    rays: int
    far: int


def _point_factor(pi: NDArray, ni: NDArray, pj: NDArray, nj: NDArray, aj: NDArray, r2min: NDArray) -> NDArray:
    d = pj - pi
    r2 = np.einsum("ij,ij->i", d, d)
    ci = np.maximum(np.einsum("ij,ij->i", ni, d), 0.0)
    cj = np.maximum(-np.einsum("ij,ij->i", nj, d), 0.0)
    r2c = np.maximum(r2, r2min)
    return np.where(r2c > 0.0, ci * cj * aj / (np.pi * np.where(r2c > 0.0, r2c, 1.0) ** 2), 0.0)


def facing_visible(occluders: Occluders, points: Float[NDArray, "n 3"], normals: Float[NDArray, "n 3"], i: Int[NDArray, " N"],
                   j: Int[NDArray, " N"], *, length_scale: float, ends: SegmentEnds | None) -> Bool[NDArray, " N"]:
    """v of the point pairs (i, j) as `visibility.visibility_matrix` decides it: only pairs that face
    each other by more than TOL.on_surface are tested, the rest count as visible (their exact
    near-field factor can be non-zero where the centroids' kernel is not); `ends` from
    `visibility.point_ends` of the points."""
    eta = TOL.on_surface * length_scale
    d = np.take(points, j, axis=0) - np.take(points, i, axis=0)
    test = (np.einsum("ij,ij->i", np.take(normals, i, axis=0), d) > eta) & (np.einsum("ij,ij->i", np.take(normals, j, axis=0), -d) > eta)
    out = np.ones(len(i), bool)
    if test.any():
        out[test] = pairs_visible(occluders, points, i[test], j[test], length_scale=length_scale, ends=ends)
    return out


def _kernel_slope(p: Float[NDArray, "m 3"], ni: Float[NDArray, "m 3"], c: Float[NDArray, "m 3"], nj: Float[NDArray, "m 3"],
                  axes: Float[NDArray, "m 2 3"]) -> Float[NDArray, "m 2"]:
    """d/dy of k(y) = (n_i.d)(-n_j.d) / (pi |d|^4), d = y - p, along the axes (in j's plane), at y = c."""
    d = c - p
    a = np.einsum("ij,ij->i", ni, d)
    b = -np.einsum("ij,ij->i", nj, d)
    r2 = np.einsum("ij,ij->i", d, d)
    grad = (b[:, None] * ni) / (np.pi * r2**2)[:, None] - (4.0 * a * b / (np.pi * r2**3))[:, None] * d
    return np.einsum("mac,mc->ma", axes, grad)


def _far_factor(tree: ClusterTree, p: Float[NDArray, "m 3"], nrm: Float[NDArray, "m 3"], node: Int[NDArray, " m"]
                ) -> Float[NDArray, " m"]:
    """The factor from each point to a node, summed over the node's quadrature descendants.

    `_point_factor` with r2min = 0, broadcast over the (m, Q) descendants instead of
    repeating each point Q times (the repeats cost more than the kernel)."""
    q = tree.quadrature[node]  # (m, Q)
    valid = q >= 0
    qq = np.where(valid, q, 0)
    d = np.take(tree.centre, qq, axis=0) - p[:, None, :]  # (m, Q, 3)
    r2 = np.einsum("mqj,mqj->mq", d, d)
    ci = np.maximum(np.einsum("mj,mqj->mq", nrm, d), 0.0)
    cj = np.maximum(-np.einsum("mj,mqj->mq", np.take(tree.normal, node, axis=0), d), 0.0)
    aj = np.where(valid, np.take(tree.area, qq), 0.0)
    g = np.where(r2 > 0.0, ci * cj * aj / (np.pi * np.where(r2 > 0.0, r2, 1.0) ** 2), 0.0)
    return g.sum(axis=1)


def _member_rays(tree: ClusterTree, leaf_of: Int[NDArray, " n"], occluders: Occluders, positions: Float[NDArray, "n 3"],
                 normals: Float[NDArray, "n 3"], r2min: Float[NDArray, " n"], I: Int[NDArray, " a"], J: Int[NDArray, " a"], *,
                 length_scale: float, ends: SegmentEnds | None
                 ) -> tuple[Bool[NDArray, " a"], tuple[Int[NDArray, " k"], Int[NDArray, " k"], Float[NDArray, " k"]]]:
    """A ray from each I to each member of its node J (the v_ij of the dense operator): whether J
    is seen whole, and (rows, leaf nodes, factors) of the seen members of the others."""
    count = tree.stop[J] - tree.start[J]
    owner = np.repeat(np.arange(len(J)), count)
    mi = I[owner]
    mj = tree.order[tree.start[J][owner] + np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)]
    seen = facing_visible(occluders, positions, normals, mi, mj, length_scale=length_scale, ends=ends)
    whole = np.bincount(owner, seen, minlength=len(J)) == count
    part = seen & ~whole[owner]
    li, lj = mi[part], mj[part]
    g = _point_factor(positions[li], normals[li], positions[lj], normals[lj], tree.area[leaf_of[lj]], np.maximum(r2min[li], r2min[lj]))
    take = g > 0.0
    return whole, (li[take], leaf_of[lj][take], g[take])


def links_of(tree: ClusterTree, positions: Float[NDArray, "n 3"], normals: Float[NDArray, "n 3"],
             cell_size: Float[NDArray, " n"], occluders: Occluders, *, length_scale: float, theta: float = THETA,
             c: float = NEAR_FIELD_CELLS, shadows: bool = True, workers: int | None = None
             ) -> Links:  # long: one traversal, its tests side by side
    """Every point's links (module docstring); without `shadows` every ray is visible.

    Each (point, node) pair carries the solids that may block some segment from the point to the
    node's members; a child can only be blocked by what may block its parent, so the set only
    shrinks on the way down (far nodes of more than MEMBERS points are tested), and a single
    point or small node whose set is empty is visible with no ray.
    Blocks of targets run on `workers` threads (default: one per CPU; the links do not
    depend on it)."""
    if not (0.0 < theta < 1.0):
        raise ArgumentError(f"theta must be in (0, 1), got {theta}")
    n = len(positions)
    S = len(occluders.polyhedra) if shadows else 0
    r2min = kernel_r2_min(cell_size)
    eta = TOL.on_surface * length_scale
    # the solids that may block a pair travel with it as packed bits (8 per byte): a floor's 532
    # solids made the bool rows most of the traversal's copying
    front_point = np.packbits(~solids_behind(occluders, positions, normals, eta)[:, :S], axis=1)
    ends = point_ends(occluders, positions, length_scale=length_scale) if S else None
    front_node = np.packbits(~solids_behind(occluders, tree.centre, tree.normal, eta)[:, :S], axis=1)
    chunk = max(8, min(_TARGET_CHUNK, _CHUNK_MASK_BYTES // max(1, len(tree.roots) * front_point.shape[1])))
    leaf_of = np.zeros(n, np.int64)
    leaf_of[tree.point[tree.point >= 0]] = np.flatnonzero(tree.point >= 0)

    def one_chunk(t0: int) -> tuple[list, list, list, list, int, int]:
        # a block of targets on its own: its links, rays and far links
        rows, nodes, factors, slopes = [], [], [], []
        rays = far = 0
        targets = np.arange(t0, min(n, t0 + chunk))
        I = np.repeat(targets, len(tree.roots))
        J = np.tile(tree.roots, len(targets))
        M = np.take(front_point, I, axis=0) & np.take(front_node, J, axis=0)
        while len(I):
            # np.take: several times faster than fancy indexing of rows
            d = np.take(tree.centre, J, axis=0) - np.take(positions, I, axis=0)
            rj = tree.radius[J]
            # i in front of J's plane (a planar node: all members or none), and some of J above i's horizon
            h = np.einsum("ij,ij->i", np.take(normals, I, axis=0), d)
            keep = (np.einsum("ij,ij->i", np.take(tree.normal, J, axis=0), -d) > eta) & (h > -rj)
            I, J, d, h, rj, M = I[keep], J[keep], d[keep], h[keep], rj[keep], M[keep]
            leaf = tree.point[J] >= 0
            dist = np.linalg.norm(d, axis=1)
            reach = c * np.maximum(cell_size[I], tree.cell[J])
            # wholly above i's horizon: the node's box, not its ball, against i's plane.  A ball
            # about a cluster that touches i's plane (the foot of a wall seen from the floor)
            # always crosses it, so those clusters were opened to single points: about
            # perimeter / width links per point, which made the links grow as n^1.3-1.5
            nI = np.take(normals, I, axis=0)
            blo, bhi = np.take(tree.box_lo, J, axis=0), np.take(tree.box_hi, J, axis=0)
            low = np.einsum("ij,ij->i", nI, 0.5 * (blo + bhi) - np.take(positions, I, axis=0)) - np.einsum("ij,ij->i", np.abs(nI), 0.5 * (bhi - blo))
            far_ok = ~leaf & (rj < theta * dist) & (low > -eta) & (dist - rj > reach)
            # the boxes only where they can take a node whole: a near node is opened whatever they
            # say (their pruning of its children's solids saved fewer rays than it cost: open-plan
            # at 4,229 points, one thread, 11.3 s against 9.3 s), and a node of at most MEMBERS
            # points, or a single point, is decided by a ray to each member if anything may block it
            big = np.flatnonzero(far_ok & (tree.stop[J] - tree.start[J] > MEMBERS)) if S else np.zeros(0, np.int64)
            if len(big):
                M[big] = np.packbits(shaft_blockers(occluders, np.take(positions, I[big], axis=0), d[big], rj[big],
                                                    np.unpackbits(M[big], axis=1, count=S).astype(bool), eta), axis=1)
            clear = ~M.any(axis=1)
            # single points: exact kernel; a ray only where some solid may be in the way
            ok = leaf & (tree.point[J] != I) & (h > 0.0)
            li, lj, lk = I[ok], tree.point[J[ok]], J[ok]
            if len(li):
                v = clear[ok].copy()
                ask = np.flatnonzero(~v)
                if len(ask):
                    v[ask] = facing_visible(occluders, positions, normals, li[ask], lj[ask], length_scale=length_scale,
                                            ends=ends)
                    rays += len(ask)
                g = _point_factor(positions[li], normals[li], positions[lj], normals[lj], tree.area[lk],
                                  np.maximum(r2min[li], r2min[lj]))
                take = v & (g > 0.0)
                rows.append(li[take])
                nodes.append(lk[take])
                factors.append(g[take])
                slopes.append(np.zeros((int(take.sum()), 2)))
            admit = far_ok & clear
            decided = admit.copy()
            # a far node that may be blocked and holds few points: a ray to each member, the v_ij of
            # the dense operator.  All seen: the node is taken whole, as if the shaft were clear;
            # some: the seen ones are single-point links (their node's children would end so)
            ask = np.flatnonzero(far_ok & ~clear & (tree.stop[J] - tree.start[J] <= MEMBERS))
            if len(ask):
                whole, (li, lk, g) = _member_rays(tree, leaf_of, occluders, positions, normals, r2min, I[ask], J[ask],
                                                  length_scale=length_scale, ends=ends)
                rays += int((tree.stop[J[ask]] - tree.start[J[ask]]).sum())
                admit[ask[whole]] = True
                decided[ask] = True
                rows.append(li)
                nodes.append(lk)
                factors.append(g)
                slopes.append(np.zeros((len(li), 2)))
            if admit.any():
                ai, aj = I[admit], J[admit]
                rows.append(ai)
                nodes.append(aj)
                factors.append(_far_factor(tree, positions[ai], normals[ai], aj))
                slopes.append(_kernel_slope(positions[ai], normals[ai], tree.centre[aj], tree.normal[aj], tree.axes[aj]))
                far += len(ai)
            opened = ~leaf & ~decided
            I, J, M = np.repeat(I[opened], 2), tree.children[J[opened]].ravel(), np.repeat(M[opened], 2, axis=0)
        return rows, nodes, factors, slopes, rays, far

    # NumPy's array work and Embree's queries release the GIL: blocks of targets on threads use
    # the cores, and the links, sorted at the end, do not depend on their order
    starts = range(0, n, chunk)
    workers = max(1, min(int(workers) if workers is not None else (os.cpu_count() or 1), len(starts)))
    # a floor's links take minutes: say how far they are (on the command line, after a second)
    progress = Progress(f"hierarchical links of {n} points", n, quiet=1.0)
    parts = []
    with concurrent.futures.ThreadPoolExecutor(workers) if workers > 1 else contextlib.nullcontext() as pool:
        for t0, part in zip(starts, pool.map(one_chunk, starts) if pool is not None else map(one_chunk, starts)):
            parts.append(part)
            progress.update(min(n, t0 + chunk))
    progress.close()
    rows = [x for p in parts for x in p[0]]
    nodes = [x for p in parts for x in p[1]]
    factors = [x for p in parts for x in p[2]]
    slopes = [x for p in parts for x in p[3]]
    rays, far = sum(p[4] for p in parts), sum(p[5] for p in parts)
    r = np.concatenate(rows) if rows else np.zeros(0, np.int64)
    k = np.concatenate(nodes) if nodes else np.zeros(0, np.int64)
    g = np.concatenate(factors) if factors else np.zeros(0)
    sl = np.concatenate(slopes) if slopes else np.zeros((0, 2))
    order = np.lexsort((k, r))
    return Links(rows=r[order], node=k[order], factor=g[order], slope=sl[order], rays=rays, far=far)


class HierarchicalFormFactors(AbstractFormFactors):
    """G as links to points and to cluster means (module docstring), plus the exact near-field corrections.

    link_rows (m,) sorted, link_cols (m,) into [x, cluster means], link_g
    (m,); the far links again as slope_rows, slope_nodes, slope (f, 2): the
    kernel's gradient times the cluster's first moments of x, which makes a
    far link exact for x linear over the cluster; member_node, member_point,
    member_weight (a_p / A_J), member_arm (a_p times p's offset along the
    node's axes): the memberships that make the means and the moments;
    row_scale (n,): the cap.
    """

    link_rows: Int[Array, " m"]
    link_cols: Int[Array, " m"]
    link_g: Float[Array, " m"]
    slope_rows: Int[Array, " f"]
    slope_nodes: Int[Array, " f"]
    slope: Float[Array, "f 2"]
    member_node: Int[Array, " k"]
    member_point: Int[Array, " k"]
    member_weight: Float[Array, " k"]
    member_arm: Float[Array, "k 2"]
    row_scale: Float[Array, " n"]
    points: int = eqx.field(static=True)
    nodes: int = eqx.field(static=True)
    info: FormFactorStats = eqx.field(static=True)

    @property
    def kind(self) -> str:
        return "hierarchical"

    @property
    def stats(self) -> dict[str, int | float | str]:
        return self.info.as_dict()

    @property
    def n(self) -> int:
        return self.points

    @property
    def dtype(self) -> np.dtype:
        return self.link_g.dtype

    def matvec(self, x: Float[AnyArray, " n"]) -> Float[Array, " n"]:
        x = jnp.asarray(x, self.dtype)
        xm = x[self.member_point]
        means = jax.ops.segment_sum(self.member_weight * xm, self.member_node, num_segments=self.nodes)
        moments = jax.ops.segment_sum(self.member_arm * xm[:, None], self.member_node, num_segments=self.nodes)
        s = jnp.concatenate([x, means])
        y = jax.ops.segment_sum(self.link_g * s[self.link_cols], self.link_rows, num_segments=self.points,
                                indices_are_sorted=True)
        y = y + jax.ops.segment_sum(jnp.sum(self.slope * moments[self.slope_nodes], axis=1), self.slope_rows,
                                    num_segments=self.points, indices_are_sorted=True)
        return self.row_scale * y

    def rmatvec(self, y: Float[AnyArray, " n"]) -> Float[Array, " n"]:
        y = self.row_scale * jnp.asarray(y, self.dtype)
        t = jax.ops.segment_sum(self.link_g * y[self.link_rows], self.link_cols, num_segments=self.points + self.nodes)
        tm = jax.ops.segment_sum(self.slope * y[self.slope_rows][:, None], self.slope_nodes, num_segments=self.nodes)
        back = self.member_weight * t[self.points + self.member_node] + jnp.sum(self.member_arm * tm[self.member_node], axis=1)
        return t[: self.points] + jax.ops.segment_sum(back, self.member_point, num_segments=self.points)

    def row_sums(self) -> Float[Array, " n"]:
        return self.matvec(jnp.ones(self.points, self.dtype))


def hierarchical_operator(mesh: Mesh, occluders: Occluders, *, shadows: bool = True, theta: float = THETA,
                          c: float = NEAR_FIELD_CELLS, dtype: DTypeLike | None = None, cap_row_sums: bool = True
                          ) -> tuple[HierarchicalFormFactors, dict[str, int | float | str | None]]:
    """The hierarchical operator of a mesh, and the summary of its visibility (rays, links).

    What the dense `formfactor.mesh_operator` gets from the n x n shadow bits
    comes here from the links' own rays; the near field is the same exact
    correction, kept on the visible pairs.
    """
    t0 = time.perf_counter()
    dtype = check_float(dtype)
    pos = mesh_positions(mesh)
    poly, count, owner = mesh_cells(mesh)
    scale = length_scale_of(pos, poly)
    tree = build_tree(pos, mesh.normals, mesh.area, mesh.cell_size, mesh.face, cell_box=cell_boxes(mesh))
    links = links_of(tree, pos, mesh.normals, mesh.cell_size, occluders, length_scale=scale, theta=theta, c=c,
                     shadows=shadows)
    t1 = time.perf_counter()
    nf = near_field(pos, mesh.normals, mesh.area, poly, count, mesh.cell_size, PackedVisibility.all_ones(mesh.n), c=c,
                    cell_owner=owner)
    if shadows and nf.pairs:
        r, k = nf.rows.astype(np.int64), nf.cols.astype(np.int64)
        seen = facing_visible(occluders, pos, mesh.normals, r, k, length_scale=scale,
                              ends=point_ends(occluders, pos, length_scale=scale))
        nf = dataclasses.replace(nf, rows=nf.rows[seen], cols=nf.cols[seen], correction=nf.correction[seen],
                                 exact=nf.exact[seen])
    nf = linear_operator_near(mesh, nf, length_scale=scale)
    n = mesh.n
    # a link's column: a point's own value, or its cluster's mean after the n points
    cols = np.where(tree.point[links.node] >= 0, tree.point[links.node], n + links.node)
    rows = np.concatenate([links.rows, nf.rows.astype(np.int64)])
    cols = np.concatenate([cols, nf.cols.astype(np.int64)])
    g = np.concatenate([links.factor, nf.correction])
    order = np.lexsort((cols, rows))
    member_node, member_point, weight, arm = tree.moments(pos, mesh.area)
    far = np.flatnonzero(tree.point[links.node] < 0)
    sums = np.bincount(rows, g, minlength=n)
    scale_rows = np.where(cap_row_sums & (sums > 1.0), 1.0 / np.where(sums > 1.0, sums, 1.0), 1.0)
    over = sums > 1.0
    m = len(rows)
    memory = m * (4 + 4 + dtype.itemsize) + len(far) * (8 + 2 * dtype.itemsize) + len(member_node) * (8 + 3 * dtype.itemsize)
    info = FormFactorStats(kind="hierarchical", n=n, dtype=str(dtype), tile=0, near_pairs=nf.pairs,
                           row_sum_max=float(sums.max(initial=0.0)), row_sum_min=float(sums.min()) if n else 0.0,
                           rows_scaled=int(over.sum()) if cap_row_sums else 0, row_excess_max=float((sums - 1.0).max(initial=0.0)),
                           seconds=time.perf_counter() - t0, memory_bytes=int(memory))
    op = HierarchicalFormFactors(
        link_rows=jnp.asarray(rows[order], jnp.int32), link_cols=jnp.asarray(cols[order], jnp.int32),
        link_g=jnp.asarray(g[order], dtype), slope_rows=jnp.asarray(links.rows[far], jnp.int32),
        slope_nodes=jnp.asarray(links.node[far], jnp.int32), slope=jnp.asarray(links.slope[far], dtype),
        member_node=jnp.asarray(member_node, jnp.int32), member_point=jnp.asarray(member_point, jnp.int32),
        member_weight=jnp.asarray(weight, dtype), member_arm=jnp.asarray(arm, dtype),
        row_scale=jnp.asarray(scale_rows, dtype), points=n, nodes=tree.size, info=info)
    visibility = {"kind": "links", "rays": int(links.rays + nf.pairs), "links": int(len(links.rows)), "far_links": int(links.far),
                  "pairs_all": int(n * (n - 1)), "nodes": int(tree.size), "seconds": t1 - t0}
    return op, visibility
