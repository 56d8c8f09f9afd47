"""The mesh of points on which interreflection is computed (paper §3.4-3.5).

Every face that can reflect light is laid out with a rectangular grid of
subsurfaces (Fig. 3).  Its mesh axes are ``eu`` along the face's longest edge
and ``ev = normal x eu``; the grid covers the face's bounding rectangle
``W_u x W_v`` in these axes, and its widths follow eq. (10),
``w = W / trunc(W / W_desired + 0.5)`` with at least one cell.  The
illuminance is computed at the subsurfaces' corners, the *nodes* (§3.2).

Area weights.  Node ``(i, j)`` stands for its *dual cell*, the ``w_u x w_v``
rectangle centred on it (the quarters of the four subsurfaces around it).  The
dual cells tile the plane, so their parts inside a face add up to the face's
area exactly.  On a rectangle this gives the paper's ``w_j = 1/4, 1/2, 1``
times ``A_cell = w_u w_v`` (§3.2); on any other convex face it is the area
fraction of the four cells around the point (§3.4, Fig. 3a).  A node whose
dual cell meets the face but which lies outside it is kept, and its point is
moved onto the face, to the centroid of what its cell holds, so that it
samples illuminance where it stands for area; it keeps its ``(i, j)`` role
for the bilinear lookup.

What a point stands for is the part of its dual cell that (a) lies on the
face and inside the room, (b) is not covered, and (c) has a reflectance above
zero.  A part is *covered* when a point lifted off it along the receiving
normal (by ``TOL.ray_offset`` times the scene's length scale, or by anything up
to ``TOL.contact`` times the mesh width: a desk a micron above the floor
covers it) lies strictly inside another solid or outside the room (for a solid crossing the face's plane:
its cross-section there): the floor under a desk, the desk's
underside on the floor, the back of a bookcase against a wall.  Such parts
neither receive nor reflect, and the paper's remark that faces of low
reflectance are ignored (§3.4) is taken literally for reflectance zero.
Materials follow Fig. 3b: a patch overrides the face's material where it lies,
the later patch winning where two overlap.  The part of a cell a point stands
for is computed exactly, as a set of disjoint convex pieces: the cell is
clipped to the face (convex), each material's region is a patch minus the
later patches, and a covering solid's cross-section or a patch of reflectance
zero is subtracted from a piece by splitting it along the edges of that convex
polygon.  The area weight is the pieces' total area, so on every face the
weights add up to the area that is uncovered and reflects, to rounding.

A node has one point per material among its pieces: a cell that a patch
edge crosses gives two points, each standing for its own material's pieces,
so that every material reflects over exactly its own area.  A point stands at
its node when the node lies in one of its pieces (closed, with tolerance),
else at the centroid of its largest piece.  The bilinear lookup reads the
node's point of largest area (illuminance, unlike radiosity, is continuous
across a patch edge).  ``cell_polygons`` holds each point's dual cell
clipped to the face and room (convex), shared by a node's points; its area
exceeds the area weight where part of it is covered, dark, of another
material, or off a bright patch on a dark face.  ``piece_polygons``
(with ``piece_owner``) holds the exact pieces, whose areas per point are the
weights.

Where the work is done: `nishita_jax.subsurfaces` meshes each face in
stages (plan, clip to the room, cells, material regions, covering solids,
points), `nishita_jax.pieces` holds the 2-D convex pieces they work on;
this module assembles the faces into a `Mesh`, says what was skipped
(`MeshStats`) and looks the mesh up.

Lookup (§3.5).  A point ``P`` of a face is given the value
``(1-a)(1-b) E_ij + a(1-b) E_i+1,j + (1-a)b E_i,j+1 + ab E_i+1,j+1`` with
``t_u = (P - P_00).eu / w_u``, ``i = floor(t_u)``, ``a = t_u - i`` and likewise
``t_v, j, b`` (eqs. 11-13; the paper's eq. 11 swaps the two middle weights,
which is a misprint: with ``a`` along ``i`` the weight of ``E_i+1,j`` is
``a(1-b)``).  Weights on nodes that carry no point are dropped and the rest
renormalised.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from ._tolerance import TOL
from ._types import Float, Int, NDArray
from .errors import ArgumentError
from .scene import MeshSettings, Scene
from .subsurfaces import (
    MAX_NODES,
    TARGET_CELLS,
    FaceBlock,
    FacePlan,
    FaceTally,
    MeshContext,
    check_nodes,
    default_width,
    mesh_face,
    plan_faces,
)

__all__ = [
    "TARGET_CELLS",
    "MAX_NODES",
    "FaceGrid",
    "Mesh",
    "MeshStats",
    "default_width",
    "build_mesh",
    "interpolation_cells",
    "interpolation_weights",
    "mesh_face_of",
]


@dataclasses.dataclass(frozen=True, eq=False)
class FaceGrid:
    """The grid of one meshed face.

    Node ``(i, j)`` sits at ``origin + i*wu*eu + j*wv*ev``; ``node_index`` is
    ``(nu+1, nv+1)`` int64, the mesh point of each node or -1.
    """

    surface: int
    face: int
    global_face: int
    polygon: Float[NDArray, "m 3"]
    normal: Float[NDArray, " 3"]
    origin: Float[NDArray, " 3"]
    eu: Float[NDArray, " 3"]
    ev: Float[NDArray, " 3"]
    wu: float
    wv: float
    nu: int
    nv: int
    node_index: Int[NDArray, "nu1 nv1"]
    material: str


@dataclasses.dataclass(frozen=True, eq=False)
class Mesh:
    """Mesh points of a scene, face by face (points of one face are contiguous).

    points, normals: (n, 3) float64; normals are the receiving side's.
    area:            (n,) float64, m^2: what the point stands for (see module doc).
    material:        (n,) int64 into `material_names` (the sorted names of the
                     scene's materials).
    face:            (n,) int64 into `faces`; surface: (n,) int64 into scene.surfaces.
    node:            (n, 2) int64, (i, j) on the point's FaceGrid.
    cell_polygons:   (n, K, 3) float64, the dual cell clipped to the face,
                     counter-clockwise seen from the receiving side, padded
                     by repeating its first vertex; cell_counts: (n,) vertices used.
    cell_size:       (n,) float64, max(wu, wv) of the point's face.
    stats:           what was skipped and why (`MeshStats`).
    piece_polygons:  (P, K2, 3) float64, exactly what the points stand for, as
                     disjoint convex pieces (CCW from the receiving side, padded
                     like cell_polygons); piece_counts (P,); piece_owner (P,)
                     the point each belongs to.  The pieces of point j have
                     total area area[j]: one piece (its clipped dual cell)
                     unless a patch edge, a covering solid or a dark patch
                     cuts the cell.
    """

    points: Float[NDArray, "n 3"]
    normals: Float[NDArray, "n 3"]
    area: Float[NDArray, " n"]
    material: Int[NDArray, " n"]
    material_names: tuple[str, ...]
    face: Int[NDArray, " n"]
    surface: Int[NDArray, " n"]
    node: Int[NDArray, "n 2"]
    cell_polygons: Float[NDArray, "n K 3"]
    cell_counts: Int[NDArray, " n"]
    cell_size: Float[NDArray, " n"]
    faces: tuple[FaceGrid, ...]
    width: float
    stats: "MeshStats"
    piece_polygons: Float[NDArray, "P K2 3"]
    piece_counts: Int[NDArray, " P"]
    piece_owner: Int[NDArray, " P"]

    @property
    def n(self) -> int:
        return int(self.points.shape[0])

    def reflectance(self, materials: dict[str, float]) -> Float[NDArray, " n"]:
        """(n,) float64: each point's reflectance, from a name -> reflectance map."""
        values = np.zeros(len(self.material_names))
        for k in np.unique(self.material):
            name = self.material_names[k]
            if name not in materials:
                raise ArgumentError(f"mesh.reflectance: no reflectance given for material {name!r}")
            values[k] = float(materials[name])
        return values[self.material]

    @functools.cached_property
    def grid_edges(self) -> Int[NDArray, "E 2"]:
        """(E, 2) int64: the pairs of points on neighbouring nodes (along u or v) of one grid.

        A node's point here is the one the lookup reads (`FaceGrid.node_index`);
        `node_groups` carries a flag found on it to the node's other points.
        """
        pairs = [np.zeros((0, 2), np.int64)]
        for g in self.faces:
            ni = g.node_index
            for a, b in ((ni[:-1], ni[1:]), (ni[:, :-1], ni[:, 1:])):
                ok = (a >= 0) & (b >= 0)
                pairs.append(np.stack([a[ok], b[ok]], axis=1))
        return np.concatenate(pairs)

    @functools.cached_property
    def node_groups(self) -> Int[NDArray, " n"]:
        """(n,) int64: the same value for the points of one node (one per material and part)."""
        if self.n == 0:
            return np.zeros(0, np.int64)
        key = np.stack([self.face, self.node[:, 0], self.node[:, 1]], axis=1)
        return np.unique(key, axis=0, return_inverse=True)[1].reshape(-1)

    @functools.cached_property
    def _lookup(self) -> "_Lookup":
        return _Lookup.of(self)

    @functools.cached_property
    def _face_of_global(self) -> tuple[Int[NDArray, " G"], Int[NDArray, " G"]]:
        """(first FaceGrid, number of FaceGrids) of each global face: a refined face has one per tile."""
        first = -np.ones(self.stats.global_faces, dtype=np.int64)
        count = np.zeros(self.stats.global_faces, dtype=np.int64)
        for k, g in reversed(list(enumerate(self.faces))):
            first[g.global_face] = k
            count[g.global_face] += 1
        return first, count


@dataclasses.dataclass(frozen=True)
class MeshStats:
    """What the mesh skipped, and why.

    width:          W of eq. (10), m
    global_faces:   faces of the scene's surfaces (`Scene.face_offsets`)
    faces_meshed:   faces that carry points
    faces_dark:     (surface, face) of the faces of reflectance 0 with no bright patch
    faces_covered:  (surface, face) of the faces nothing of which is uncovered
    nodes:          grid nodes examined
    nodes_off_face: nodes dropped because their dual cell misses the face
    nodes_dark:     ... because what of the face their cell holds is all of reflectance 0
    nodes_covered:  ... because it is all covered
    points_moved:   points placed at a centroid because their node lies off
                    the face, in a dark patch, in a covered part or outside
                    their material's pieces
    points_split:   points added because a patch edge crosses a cell (one
                    point per node and material)
    area_dark:      m^2 of the faces of reflectance 0 within meshed faces
    area_covered:   m^2 covered by solids within meshed faces

    The areas are sums over faces of differences of areas, so a face with
    nothing dark or covered adds its rounding (about 1e-16 m^2, of either sign).
    """

    width: float
    global_faces: int
    faces_meshed: int = 0
    faces_dark: tuple[tuple[int, int], ...] = ()
    faces_covered: tuple[tuple[int, int], ...] = ()
    nodes: int = 0
    nodes_off_face: int = 0
    nodes_dark: int = 0
    nodes_covered: int = 0
    points_moved: int = 0
    points_split: int = 0
    area_covered: float = 0.0
    area_dark: float = 0.0

    def summary(self) -> dict[str, float | int | list[list[int]]]:
        """The public form (the "mesh" entry of ``solve --json``'s "skipped"): these keys, these values."""
        return {
            "width": float(self.width),
            "global_faces": int(self.global_faces),
            "faces_meshed": int(self.faces_meshed),
            "faces_dark": [[int(s), int(k)] for s, k in self.faces_dark],
            "faces_covered": [[int(s), int(k)] for s, k in self.faces_covered],
            "nodes": int(self.nodes),
            "nodes_off_face": int(self.nodes_off_face),
            "nodes_dark": int(self.nodes_dark),
            "nodes_covered": int(self.nodes_covered),
            "points_moved": int(self.points_moved),
            "points_split": int(self.points_split),
            "area_covered": float(self.area_covered),
            "area_dark": float(self.area_dark),
        }


@dataclasses.dataclass(frozen=True, eq=False)
class _Lookup:
    """Per-face arrays stacked, so that lookups over many faces vectorise (F faces)."""

    origin: Float[NDArray, "F 3"]
    eu: Float[NDArray, "F 3"]
    ev: Float[NDArray, "F 3"]
    wu: Float[NDArray, " F"]
    wv: Float[NDArray, " F"]
    nu: Int[NDArray, " F"]
    nv: Int[NDArray, " F"]
    offset: Int[NDArray, " F"]  # first node of each face in `nodes`
    nodes: Int[NDArray, " N"]  # every face's node_index, flattened
    point_start: Int[NDArray, " F1"]  # first mesh point of each face

    @classmethod
    def of(cls, mesh: "Mesh") -> "_Lookup":
        faces = mesh.faces
        sizes = np.array([(g.nu + 1) * (g.nv + 1) for g in faces], dtype=np.int64)
        start = np.zeros(len(faces) + 1, dtype=np.int64)
        np.cumsum(np.bincount(mesh.face, minlength=len(faces)), out=start[1:])
        return cls(
            origin=np.array([g.origin for g in faces]).reshape(-1, 3),
            eu=np.array([g.eu for g in faces]).reshape(-1, 3),
            ev=np.array([g.ev for g in faces]).reshape(-1, 3),
            wu=np.array([g.wu for g in faces], dtype=np.float64),
            wv=np.array([g.wv for g in faces], dtype=np.float64),
            nu=np.array([g.nu for g in faces], dtype=np.int64),
            nv=np.array([g.nv for g in faces], dtype=np.int64),
            offset=np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64),
            nodes=np.concatenate([g.node_index.ravel() for g in faces]) if faces else np.zeros(0, np.int64),
            point_start=start,
        )


# --------------------------------------------------------------------------
# building the mesh
# --------------------------------------------------------------------------


def build_mesh(scene: Scene, width: float | None = None, plans: list[FacePlan] | None = None) -> Mesh:
    """Mesh the faces of a scene that reflect light (paper §3.4).

    width: W of eq. (10) in metres; default `scene.mesh.width`, else
    `default_width(scene)`; a width that is not a positive number is
    refused as ``mesh.width`` is (`MeshSettings`).  plans: the faces' plans
    when they are not the uniform ones at `width` (`nishita_jax.refine`:
    tiles of several widths; `width` is then their coarsest).  What was
    skipped is in `Mesh.stats` (`MeshStats`).
    """
    if width is None:
        width = scene.mesh.width
    if width is None:
        width = default_width(scene)
    width = MeshSettings(width=width).width
    assert width is not None
    uniform, dark = plan_faces(scene, width)
    if plans is None:
        plans = uniform
    else:
        check_nodes(plans, width)
    ctx = MeshContext.of(scene, width)
    blocks: list[tuple[FacePlan, FaceBlock]] = []
    tallies: list[FaceTally] = []
    covered: list[tuple[int, int]] = []
    for plan in plans:
        block, tally = mesh_face(plan, ctx)
        if tally is not None:
            tallies.append(tally)
        if block is None:
            covered.append((plan.surface, plan.face))
        else:
            blocks.append((plan, block))
    # a face cut into tiles is meshed if any tile is, covered if none is
    meshed = {(p.surface, p.face) for p, _ in blocks}
    covered = sorted(set(covered) - meshed)
    stats = _stats(width, int(scene.face_offsets()[-1]), len(meshed), dark, covered, tallies)
    return _assemble(blocks, tuple(sorted(scene.materials)), width, stats)


def _stats(width: float, global_faces: int, meshed: int, dark: list[tuple[int, int]], covered: list[tuple[int, int]],
           tallies: list[FaceTally]) -> MeshStats:
    totals: dict[str, float] = {f.name: 0 for f in dataclasses.fields(FaceTally)}
    for f in ("area_dark", "area_covered"):
        totals[f] = 0.0
    # face by face, in order: the areas' rounding is part of the public summary
    for tally in tallies:
        for f in totals:
            totals[f] += getattr(tally, f)
    return MeshStats(width=width, global_faces=global_faces, faces_meshed=meshed, faces_dark=tuple(dark),
                     faces_covered=tuple(covered), **totals)  # type: ignore[arg-type]


def _pad_cat(polys: list[NDArray]) -> NDArray:
    # padded polygons of several faces into one array, padding by repeating vertex 0
    k = max(p.shape[1] for p in polys)
    return np.concatenate([np.concatenate([p, np.repeat(p[:, :1], k - p.shape[1], axis=1)], axis=1) for p in polys])


def _assemble(blocks: list[tuple[FacePlan, FaceBlock]], material_names: tuple[str, ...], width: float, stats: MeshStats) -> Mesh:
    """The faces' points into one `Mesh`: point indices made global, one `FaceGrid` per face."""
    none_i, none_f = np.zeros(0, np.int64), np.zeros(0)
    if not blocks:
        return Mesh(
            points=np.zeros((0, 3)), normals=np.zeros((0, 3)), area=none_f, material=none_i,
            material_names=material_names, face=none_i, surface=none_i, node=np.zeros((0, 2), np.int64),
            cell_polygons=np.zeros((0, 3, 3)), cell_counts=none_i, cell_size=none_f,
            faces=(), width=width, stats=stats,
            piece_polygons=np.zeros((0, 3, 3)), piece_counts=none_i, piece_owner=none_i,
        )
    starts = np.cumsum([0] + [b.n for _, b in blocks])
    grids = tuple(
        FaceGrid(
            surface=p.surface, face=p.face, global_face=p.global_face, polygon=p.polygon, normal=p.normal,
            origin=p.origin, eu=p.eu, ev=p.ev, wu=p.wu, wv=p.wv, nu=p.nu, nv=p.nv,
            node_index=np.where(b.node_index >= 0, b.node_index + start, -1), material=p.tags[0],
        )
        for (p, b), start in zip(blocks, starts)
    )

    def cat(name: str) -> NDArray:
        return np.concatenate([getattr(b, name) for _, b in blocks])

    return Mesh(
        points=cat("points"),
        normals=np.ascontiguousarray(np.concatenate([np.broadcast_to(p.normal, (b.n, 3)) for p, b in blocks])),
        area=cat("area"),
        material=cat("material"),
        material_names=material_names,
        face=np.concatenate([np.full(b.n, k, np.int64) for k, (_, b) in enumerate(blocks)]),
        surface=np.concatenate([np.full(b.n, p.surface, np.int64) for p, b in blocks]),
        node=cat("node"),
        cell_polygons=_pad_cat([b.cell_polygons for _, b in blocks]),
        cell_counts=cat("cell_counts"),
        cell_size=np.concatenate([np.full(b.n, max(p.wu, p.wv)) for p, b in blocks]),
        faces=grids,
        width=width,
        stats=stats,
        piece_polygons=_pad_cat([b.piece_polygons for _, b in blocks]),
        piece_counts=cat("piece_counts"),
        piece_owner=np.concatenate([b.piece_owner + start for (_, b), start in zip(blocks, starts)]),
    )


# --------------------------------------------------------------------------
# lookup (§3.5)
# --------------------------------------------------------------------------


def interpolation_cells(
    mesh: Mesh, face: Int[NDArray, " N"], points: Float[NDArray, "N 3"]
) -> tuple[Int[NDArray, "N 4"], Float[NDArray, " N"], Float[NDArray, " N"]]:
    """The subsurface of eq. (12) around each point and its alpha, beta of eq. (13).

    Returns the point indices of nodes (i,j), (i+1,j), (i,j+1), (i+1,j+1),
    -1 where a node carries no point (covered, dark), and alpha, beta.
    """
    face = np.asarray(face).astype(np.int64, copy=False).reshape(-1)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(face) != len(points):
        raise ArgumentError(f"interpolation_cells: {len(face)} faces for {len(points)} points")
    if np.any((face < 0) | (face >= len(mesh.faces))):
        raise ArgumentError(f"interpolation_cells: a face index is outside [0, {len(mesh.faces)})")
    if not np.all(np.isfinite(points)):
        raise ArgumentError("interpolation_cells: a point is not finite")
    look = mesh._lookup
    rel = points - look.origin[face]
    nu, nv = look.nu[face], look.nv[face]

    def axis(t, n):
        r = np.round(t)
        t = np.where(np.abs(t - r) < TOL.node_snap, r, t)
        i = np.clip(np.floor(t), 0, n - 1).astype(np.int64)
        return i, np.clip(t - i, 0.0, 1.0)

    i, a = axis(np.einsum("nk,nk->n", rel, look.eu[face]) / look.wu[face], nu)
    j, b = axis(np.einsum("nk,nk->n", rel, look.ev[face]) / look.wv[face], nv)
    stride = nv + 1
    base = look.offset[face] + i * stride + j
    flat = base[:, None] + np.stack([np.zeros_like(stride), stride, np.ones_like(stride), stride + 1], axis=1)
    return look.nodes[flat], a, b


def interpolation_weights(
    mesh: Mesh, face: Int[NDArray, " N"], points: Float[NDArray, "N 3"]
) -> tuple[Int[NDArray, "N 4"], Float[NDArray, "N 4"]]:
    """Bilinear weights of eqs. (11)-(13) on the nodes around each point.

    face: (N,) int, index into `mesh.faces` of the face each point lies on.
    Returns (N, 4) int64 point indices, on nodes (i,j), (i+1,j), (i,j+1),
    (i+1,j+1), and (N, 4) float64 weights that are >= 0 and sum to 1.  ``t``
    is snapped to an integer within ``TOL.node_snap`` (so a node returns itself with
    weight 1); ``i`` is clamped to [0, nu-1] and ``a`` to [0, 1] (a point
    off the face's rectangle takes the value at its edge).  Nodes without a
    point are dropped and the rest renormalised; where none has weight, the
    nearest point of the face is used.  A dropped slot holds a valid index
    with weight 0.
    """
    face = np.asarray(face).astype(np.int64, copy=False).reshape(-1)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    idx, a, b = interpolation_cells(mesh, face, points)
    look = mesh._lookup
    w = np.stack([(1 - a) * (1 - b), a * (1 - b), (1 - a) * b, a * b], axis=1)
    w = np.where(idx >= 0, w, 0.0)
    total = w.sum(axis=1)
    ok = total > 0.0
    w = np.where(ok[:, None], w / np.where(ok, total, 1.0)[:, None], 0.0)
    # a slot without a point borrows the index of the row's heaviest slot (weight 0)
    heavy = np.take_along_axis(idx, np.argmax(w, axis=1)[:, None], axis=1)
    idx = np.where(idx >= 0, idx, heavy)
    bad = np.nonzero(~ok)[0]
    if len(bad):
        start = look.point_start
        nearest = np.empty(len(bad), np.int64)
        for f in np.unique(face[bad]):
            rows = face[bad] == f
            cand = mesh.points[start[f] : start[f + 1]]
            d = np.linalg.norm(points[bad[rows], None, :] - cand[None], axis=2)
            nearest[rows] = start[f] + np.argmin(d, axis=1)
        idx[bad] = nearest[:, None]
        w[bad] = np.array([1.0, 0.0, 0.0, 0.0])
    return idx, w


def mesh_face_of(mesh: Mesh, global_face: Int[NDArray, " N"], points: Float[NDArray, "N 3"] | None = None) -> Int[NDArray, " N"]:
    """(N,) int64: index into `mesh.faces` of each global face id, or -1 where that face carries no points.

    A refined face has one `FaceGrid` per tile (`nishita_jax.refine`): with
    `points` (on their faces), each gets the tile that holds it, or the
    nearest; without, the face's first tile.
    """
    gf = np.asarray(global_face).astype(np.int64, copy=False)
    first, count = mesh._face_of_global
    if np.any((gf < 0) | (gf >= len(first))):
        raise ArgumentError(f"mesh_face_of: a global face id is outside [0, {len(first)})")
    out = first[gf]
    if points is None:
        return out
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    many = np.flatnonzero(count[gf] > 1)
    for g in np.unique(gf[many]):
        rows = many[gf[many] == g]
        tiles = range(first[g], first[g] + count[g])
        gap = np.stack([_outside(mesh.faces[k], pts[rows]) for k in tiles], axis=1)
        out[rows] = first[g] + np.argmin(gap, axis=1)
    return out


def _outside(grid: FaceGrid, points: Float[NDArray, "N 3"]) -> Float[NDArray, " N"]:
    """How far each point lies outside the grid's rectangle, in its plane (0 inside)."""
    rel = points - grid.origin
    u, v = rel @ grid.eu, rel @ grid.ev
    du = np.maximum(np.maximum(-u, u - grid.nu * grid.wu), 0.0)
    dv = np.maximum(np.maximum(-v, v - grid.nv * grid.wv), 0.0)
    return np.hypot(du, dv)
