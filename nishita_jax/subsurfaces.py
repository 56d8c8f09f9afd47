"""A face's subsurfaces (paper §3.4, Fig. 3): the stages that mesh one face.

`nishita_jax.mesh` describes what the mesh is; this module computes it, face
by face, in stages over small frozen types:

1. `plan_faces`: every face that can reflect, its mesh axes and eq. (10)'s
   widths (`FacePlan`), so that a width too small is refused before any work;
2. `face_in_room`: the face's polygon in its own 2-D axes, less what pokes out
   of the room (or None: the face is covered, pressed against the room);
3. `face_cells`: each node's dual cell clipped to that polygon (`FaceCells`);
4. `material_regions`: each cell split into its materials' regions, a patch
   winning over the face and a later patch over an earlier one (Fig. 3b);
5. `uncovered`: those pieces less the footprints of the solids that cover
   the face (resting on it, or crossing it);
6. `node_points`: one point per node and material, where it stands and what
   it stands for (`FaceBlock`).

`mesh_face` runs 2-6 for one face and says what it skipped (`FaceTally`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ._tolerance import TOL
from ._types import Bool, Float, Int, NDArray
from .errors import SceneError
from .geometry import polygon_area
from .pieces import Pieces, area_2d, clip_polygon_2d, components, concat, intersect, subtract
from .scene import Scene, Surface

__all__ = [
    "TARGET_CELLS",
    "MAX_NODES",
    "FacePlan",
    "MeshContext",
    "FaceCells",
    "FaceBlock",
    "FaceTally",
    "patches_by_face",
    "default_width",
    "cells_along",
    "plan_faces",
    "check_nodes",
    "face_in_room",
    "face_cells",
    "material_regions",
    "uncovered",
    "node_points",
    "mesh_face",
]

#: `default_width` aims at about this many subsurfaces over all meshed faces.
TARGET_CELLS = 4000
#: a width so small that the grids would hold more nodes than this is refused.
MAX_NODES = 2_000_000
#: mantissas of the readable widths `default_width` rounds to.
_READABLE = (1.0, 1.2, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0)


@dataclasses.dataclass(frozen=True, eq=False)
class FacePlan:
    """One face to mesh: where it is, its axes and eq. (10)'s cells.

    polygon (m, 3) float64 counter-clockwise seen from the receiving side,
    normal (3,) that side's unit normal; node (i, j) sits at ``origin +
    i wu eu + j wv ev``.  Slot 0 of `tags` is the face's material, slot s >
    0 that of `patches[s - 1]` (the vertices of each patch on the face, in
    scene order); `bright` says which slots reflect (reflectance > 0).
    """

    surface: int
    face: int
    global_face: int
    polygon: Float[NDArray, "m 3"]
    normal: Float[NDArray, " 3"]
    origin: Float[NDArray, " 3"]
    eu: Float[NDArray, " 3"]
    ev: Float[NDArray, " 3"]
    nu: int
    nv: int
    wu: float
    wv: float
    tags: tuple[str, ...]
    bright: tuple[bool, ...]
    patches: tuple[Float[NDArray, "k 3"], ...]
    #: a tile of the face (`nishita_jax.refine`): only its rectangle [0, nu wu] x [0, nv wv] is meshed
    tile: bool = False

    @property
    def basis(self) -> Float[NDArray, "2 3"]:
        return np.stack([self.eu, self.ev])

    @property
    def n_nodes(self) -> int:
        return (self.nu + 1) * (self.nv + 1)


@dataclasses.dataclass(frozen=True, eq=False)
class MeshContext:
    """What every face of one scene's mesh shares.

    lift: how far a point is lifted off a face to ask what covers it
    (``TOL.ray_offset`` times the length scale); contact: a solid less than
    this above a face covers it as if it rested on it; tol: a point is on a
    plane (``TOL.on_surface`` times the length scale).  boxes (S, 2, 3) the
    surfaces' bounds; material_id maps a name to its index in the sorted names.
    """

    surfaces: tuple[Surface, ...]
    room: Surface | None
    boxes: Float[NDArray, "S 2 3"]
    is_room: Bool[NDArray, " S"]
    length: float
    lift: float
    contact: float
    tol: float
    material_id: dict[str, int]

    @classmethod
    def of(cls, scene: Scene, width: float) -> "MeshContext":
        length = scene.length_scale
        lift = TOL.ray_offset * length
        surfaces = scene.surfaces
        return cls(
            surfaces=surfaces,
            room=scene.room,
            boxes=np.array([s.polyhedron.bounds for s in surfaces]).reshape(-1, 2, 3),
            is_room=np.array([s.is_room for s in surfaces], dtype=bool),
            length=length,
            lift=lift,
            # a solid hovering less than this above a face covers it as if it rested on
            # it: light cannot get under it beyond a sliver far narrower than a cell,
            # and a node under it would feed its darkness into the bilinear lookup of
            # points just outside its foot
            contact=max(lift, TOL.contact * width),
            tol=TOL.on_surface * length,
            material_id={name: k for k, name in enumerate(sorted(scene.materials))},
        )


@dataclasses.dataclass(frozen=True, eq=False)
class FaceCells:
    """The dual cells of a face's nodes, clipped to the face (in the room).

    centres (N, 2) node positions in the face's axes, node k = (ii[k], jj[k])
    with j fastest; cells: the clipped cells (one piece per node that keeps
    area, relative to its node); area (N,) each node's share of the face;
    min_area: less is rounding (``TOL.cell_area`` of a cell).
    """

    ii: Int[NDArray, " N"]
    jj: Int[NDArray, " N"]
    centres: Float[NDArray, "N 2"]
    cells: Pieces
    area: Float[NDArray, " N"]
    min_area: float


@dataclasses.dataclass(frozen=True)
class FaceTally:
    """What meshing one face skipped (summed into `nishita_jax.mesh.MeshStats`)."""

    nodes: int = 0
    nodes_off_face: int = 0
    nodes_dark: int = 0
    nodes_covered: int = 0
    points_moved: int = 0
    points_split: int = 0
    area_dark: float = 0.0
    area_covered: float = 0.0


@dataclasses.dataclass(frozen=True, eq=False)
class FaceBlock:
    """The points of one face; indices are local to the face (its first point is 0).

    points (m, 3), area (m,), material (m,) index into the sorted material
    names, node (m, 2) (i, j); cell_polygons (m, K, 3) and cell_counts (m,):
    each point's clipped dual cell (shared by a node's points); pieces
    (P, K2, 3), piece_counts (P,), piece_owner (P,): exactly what each point
    stands for; node_index (nu+1, nv+1): the point the lookup reads at each
    node, -1 for none.
    """

    points: Float[NDArray, "m 3"]
    area: Float[NDArray, " m"]
    material: Int[NDArray, " m"]
    node: Int[NDArray, "m 2"]
    cell_polygons: Float[NDArray, "m K 3"]
    cell_counts: Int[NDArray, " m"]
    piece_polygons: Float[NDArray, "P K2 3"]
    piece_counts: Int[NDArray, " P"]
    piece_owner: Int[NDArray, " P"]
    node_index: Int[NDArray, "nu1 nv1"]

    @property
    def n(self) -> int:
        return int(self.points.shape[0])


# --------------------------------------------------------------------------
# faces, frames and widths
# --------------------------------------------------------------------------


def patches_by_face(scene: Scene) -> list[list[int]]:
    """For each global face, the indices of the patches lying on it (`Patch.faces`), in scene order."""
    out: list[list[int]] = [[] for _ in range(int(scene.face_offsets()[-1]))]
    for p, patch in enumerate(scene.patches):
        for g in patch.faces:
            out[g].append(p)
    return out


def _receiving_face(surface: Surface, k: int) -> tuple[Float[NDArray, "m 3"], Float[NDArray, " 3"]]:
    """The face polygon, CCW seen from the side that receives light, and that side's unit normal."""
    poly = surface.polyhedron.face_polygon(k)
    normal = surface.polyhedron.planes[k, :3].copy()
    if surface.is_room:
        return poly[::-1].copy(), -normal
    return poly.copy(), normal


def _face_frame(
    poly: Float[NDArray, "m 3"], normal: Float[NDArray, " 3"]
) -> tuple[Float[NDArray, " 3"], Float[NDArray, " 3"], Float[NDArray, " 3"], float, float]:
    """Mesh axes along the longest edge, and the bounding rectangle in them.

    Near-ties between longest edges (``TOL.edge_tie``) are broken by the
    smaller bounding rectangle, then by order, so that a rigid motion (which
    changes lengths by rounding only) picks the same edge.
    """
    edges = np.roll(poly, -1, axis=0) - poly
    length = np.linalg.norm(edges, axis=1)
    candidates = np.nonzero(length >= (1.0 - TOL.edge_tie) * length.max())[0]
    best = None
    for k in candidates:
        eu = edges[k] / length[k]
        ev = np.cross(normal, eu)
        ev /= np.linalg.norm(ev)
        rel = poly - poly[k]
        s, t = rel @ eu, rel @ ev
        box = (s.max() - s.min()) * (t.max() - t.min())
        if best is None or box < best[0] * (1.0 - TOL.edge_tie):
            best = (box, k, eu, ev, s, t)
    _, k, eu, ev, s, t = best
    origin = poly[k] + s.min() * eu + t.min() * ev
    return origin, eu, ev, float(s.max() - s.min()), float(t.max() - t.min())


def cells_along(extent: float, width: float) -> tuple[int, float]:
    """Eq. (10): the number of cells and their width along one axis."""
    n = max(1, int(math.floor(extent / width + 0.5)))
    return n, extent / n


def _readable(x: float) -> float:
    """x rounded (in log scale) to 1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6 or 8 times a power of ten."""
    e = math.floor(math.log10(x))
    m = x / 10.0**e
    best = min(_READABLE, key=lambda r: abs(math.log(m / r)))
    # through the decimal string, so that 0.3 is 0.3 and not 3 * 0.1
    return float(f"{best:g}e{e}")


def _bright_area(scene: Scene, patches_of: list[list[int]]) -> float:
    """Area that would be meshed if nothing were covered: faces of reflectance > 0, plus bright patches on dark faces."""
    total = 0.0
    g = 0
    for surface in scene.surfaces:
        for k, name in enumerate(surface.face_materials):
            if scene.materials.get(name, 0.0) > 0.0:
                total += polygon_area(surface.polyhedron.face_polygon(k))
            else:
                total += sum(
                    polygon_area(scene.patches[p].vertices) for p in patches_of[g]
                    if scene.materials.get(scene.patches[p].material, 0.0) > 0.0
                )
            g += 1
    return total


def default_width(scene: Scene) -> float:
    """W of eq. (10) for a scene: about `TARGET_CELLS` subsurfaces over all meshed faces.

    W = sqrt(A / TARGET_CELLS), with A the area of the faces of reflectance
    above zero (and of bright patches on dark faces; covered parts are not
    subtracted), rounded in log scale to 1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6 or 8
    times a power of ten.  A scene with nothing to mesh gets a twentieth of
    its length scale, rounded alike.
    """
    area = _bright_area(scene, patches_by_face(scene))
    if area > 0.0:
        return _readable(math.sqrt(area / TARGET_CELLS))
    return _readable(scene.length_scale / 20.0)


def plan_faces(scene: Scene, width: float) -> tuple[list[FacePlan], list[tuple[int, int]]]:
    """Every face to mesh, and the (surface, face) of those that are dark (reflectance 0, no bright patch).

    Raises SceneError naming ``mesh.width`` when the grids would hold more
    than `MAX_NODES` nodes: before any other work.
    """
    materials = scene.materials
    patches_of = patches_by_face(scene)
    offsets = scene.face_offsets()
    plans, dark = [], []
    for si, surface in enumerate(scene.surfaces):
        for k in range(len(surface.polyhedron.faces)):
            g = int(offsets[si] + k)
            on = patches_of[g]
            tags = (surface.face_materials[k],) + tuple(scene.patches[p].material for p in on)
            bright = tuple(float(materials[m]) > 0.0 for m in tags)
            if not any(bright):
                dark.append((si, k))
                continue
            poly, normal = _receiving_face(surface, k)
            origin, eu, ev, w_u, w_v = _face_frame(poly, normal)
            nu, wu = cells_along(w_u, width)
            nv, wv = cells_along(w_v, width)
            plans.append(FacePlan(
                surface=si, face=k, global_face=g, polygon=poly, normal=normal, origin=origin, eu=eu, ev=ev,
                nu=int(nu), nv=int(nv), wu=float(wu), wv=float(wv), tags=tags, bright=bright,
                patches=tuple(scene.patches[p].vertices for p in on),
            ))
    check_nodes(plans, width)
    return plans, dark


def check_nodes(plans: list[FacePlan], width: float) -> None:
    """Refuse (SceneError naming ``mesh.width``) grids of more than `MAX_NODES` nodes, before any work."""
    total_nodes = sum(p.n_nodes for p in plans)
    if total_nodes > MAX_NODES:
        raise SceneError(
            f"mesh.width: {width:g} m would give {float(min(total_nodes, 10**300)):.3g} mesh nodes (at most {MAX_NODES}); choose a larger width"
        )


# --------------------------------------------------------------------------
# the stages of one face
# --------------------------------------------------------------------------


def _plane_lines(
    planes: Float[NDArray, "F 4"], plan: FacePlan, lift: float
) -> tuple[Float[NDArray, "L 3"], Float[NDArray, " Q"]]:
    """A convex solid's (or room's) half-spaces F <= 0 restricted to a face's plane.

    Returns the 2-D half-planes ``a s + b t + c <= 0`` (unit (a, b)) of the
    planes that cross the face's plane, and for the planes parallel to it
    (``TOL.parallel_plane``) the value of F at a point of the face lifted by
    `lift` to the receiving side.  Crossing planes are taken at the face
    itself: the footprint of a solid that straddles or rests on a face is
    its cross-section there, and the lift only decides on which side a
    parallel face lies.
    """
    a = planes[:, :3]
    g = np.stack([a @ plan.eu, a @ plan.ev], axis=1)
    c = a @ plan.origin + planes[:, 3]
    gn = np.hypot(g[:, 0], g[:, 1])
    parallel = gn <= TOL.parallel_plane
    lifted = c[parallel] + lift * (a[parallel] @ plan.normal)
    lines = np.concatenate([g[~parallel], c[~parallel, None]], axis=1) / gn[~parallel, None]
    return lines, lifted


def _rests_on(lifted_lo: Float[NDArray, " Q"], lifted_hi: Float[NDArray, " Q"], span: float, tol: float) -> bool | np.bool_:
    """Is the face's plane, lifted by some lambda in [lo, lo + span], strictly inside all a solid's parallel planes?

    lifted_lo/hi: the planes' values F at the two lifts (`_plane_lines`); F is
    linear in lambda, so the lifts inside form an interval.
    """
    if span <= 0.0:
        return bool(np.all(lifted_lo < -tol))
    slope = (lifted_hi - lifted_lo) / span
    room = -tol - lifted_lo  # F < -tol  <=>  slope * x < room, x in [0, span]
    lo, hi = 0.0, span
    for s_, r_ in zip(slope, room):
        if s_ > 0.0:
            hi = min(hi, r_ / s_)
        elif s_ < 0.0:
            lo = max(lo, r_ / s_)
        elif r_ <= 0.0:
            return False
    return lo < hi or (lo == hi and bool(np.all(slope * lo < room)))


def _rectangle_lines(a: float, b: float) -> Float[NDArray, "4 3"]:
    """[0, a] x [0, b] as half-planes ``s x + t y + c <= 0``."""
    return np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, -a], [0.0, -1.0, 0.0], [0.0, 1.0, -b]])


def face_in_room(plan: FacePlan, ctx: MeshContext) -> Float[NDArray, "m 2"] | None:
    """The face's polygon in its 2-D axes, less what lies outside the room; None if nothing is left.

    A solid's face that pokes through a wall keeps its part inside; one
    pressed against the room's boundary from inside (a bookcase's back) or
    lying outside the room at some lift up to ``contact`` is covered.
    """
    q = (plan.polygon - plan.origin) @ plan.basis.T
    if plan.tile:
        # a tile's own rectangle; its border cells are clipped to it, so the tiles share the face's area
        q = clip_polygon_2d(q, _rectangle_lines(plan.nu * plan.wu, plan.nv * plan.wv))
        if q is None or area_2d(q) <= TOL.area * ctx.length**2:
            return None
    if ctx.room is None or ctx.surfaces[plan.surface].is_room:
        return q
    rp = ctx.room.polyhedron.planes
    f = plan.polygon @ rp[:, :3].T + rp[:, 3]
    if np.all(f <= ctx.tol):
        # inside the room, unless pressed against its boundary (a bookcase's back)
        on = np.all(np.abs(f) <= max(ctx.tol, ctx.contact), axis=0)
        clipped = None if np.any(on & (rp[:, :3] @ plan.normal > 0.0)) else q
    else:
        lines, lifted = _plane_lines(rp, plan, ctx.lift)
        # F is linear in the lift: outside at some lift up to `contact` iff outside at an end
        outside = np.any(lifted > ctx.tol) or np.any(_plane_lines(rp, plan, ctx.contact)[1] > ctx.tol)
        clipped = None if outside else clip_polygon_2d(q, lines)
    if clipped is None or area_2d(clipped) <= TOL.area * ctx.length**2:
        return None
    return clipped


def face_cells(plan: FacePlan, keep: Float[NDArray, "m 2"]) -> FaceCells:
    """Each node's dual cell (the wu x wv rectangle around it) clipped to `keep`."""
    ii, jj = np.meshgrid(np.arange(plan.nu + 1), np.arange(plan.nv + 1), indexing="ij")
    ii, jj = ii.ravel(), jj.ravel()
    wu, wv = plan.wu, plan.wv
    centres = np.stack([ii * wu, jj * wv], axis=1)
    n_nodes = len(centres)
    half = np.array([0.5 * wu, 0.5 * wv])
    lo, hi = keep.min(axis=0), keep.max(axis=0)
    # a face that fills its rectangle (the usual wall or desk top) clips its cells by clamping
    filled = abs(area_2d(keep) - np.prod(hi - lo)) <= TOL.fills_rectangle * np.prod(hi - lo)
    a = np.maximum(-half, lo - centres) if filled else np.broadcast_to(-half, centres.shape)
    b = np.minimum(half, hi - centres) if filled else np.broadcast_to(half, centres.shape)
    rect = np.stack([a, np.stack([b[:, 0], a[:, 1]], axis=1), b, np.stack([a[:, 0], b[:, 1]], axis=1)], axis=1)
    cells = Pieces(rect, np.full(n_nodes, 4, np.int64), np.arange(n_nodes, dtype=np.int64), np.zeros(n_nodes, np.int64))
    if not filled:
        cells = intersect(cells, keep, centres)
    min_area = TOL.cell_area * (wu * wv)
    cells = cells.select(cells.areas() > min_area)
    area = np.bincount(cells.owner, cells.areas(), minlength=n_nodes)
    return FaceCells(ii=ii, jj=jj, centres=centres, cells=cells, area=area, min_area=min_area)


def material_regions(plan: FacePlan, cells: FaceCells) -> Pieces:
    """The cells split by material (Fig. 3b): each bright slot's region, its patch less the
    later patches; a piece's ``tag`` is its slot.  Dark slots leave holes."""
    patch2d = []
    for verts in plan.patches:
        p2 = (verts - plan.origin) @ plan.basis.T
        patch2d.append(p2[::-1].copy() if area_2d(p2) < 0.0 else p2)
    parts = []
    for slot in range(len(plan.tags)):
        if not plan.bright[slot]:
            continue
        region = cells.cells if slot == 0 else intersect(cells.cells, patch2d[slot - 1], cells.centres)
        region = dataclasses.replace(region, tag=np.full(len(region), slot, np.int64))
        for later in range(slot + 1, len(plan.tags)):
            region = subtract(region, patch2d[later - 1], cells.centres, cells.min_area)
        parts.append(region)
    return concat(parts)


def uncovered(plan: FacePlan, ctx: MeshContext, keep: Float[NDArray, "m 2"], cells: FaceCells, pieces: Pieces) -> Pieces:
    """The pieces less the footprint (cross-section with the face's plane) of every solid that covers the face."""
    poly = plan.polygon
    near = np.all(ctx.boxes[:, 0] <= poly.max(axis=0) + ctx.contact, axis=1)
    near &= np.all(ctx.boxes[:, 1] >= poly.min(axis=0) - ctx.contact, axis=1)
    near &= ~ctx.is_room
    near[plan.surface] = False
    for sj in np.nonzero(near)[0]:
        planes = ctx.surfaces[sj].polyhedron.planes
        lines, lifted = _plane_lines(planes, plan, ctx.lift)
        if not _rests_on(lifted, _plane_lines(planes, plan, ctx.contact)[1], ctx.contact - ctx.lift, ctx.tol):
            continue
        foot = clip_polygon_2d(keep, lines)
        if foot is None or area_2d(foot) <= cells.min_area:
            continue
        pieces = subtract(pieces, foot, cells.centres, cells.min_area)
    return pieces


def node_points(plan: FacePlan, ctx: MeshContext, cells: FaceCells, pieces: Pieces) -> tuple[FaceBlock, int, int]:
    """One point per node and material among its pieces; also (points moved off their node, points split).

    One material per node put half a row of cells on the wrong side of every
    patch edge on a node line (the window of the computer room read 12 %
    too large at a 0.1 m mesh): a cell a patch edge crosses gives a point per
    material, each standing for its own pieces, whose total area is its
    weight.  A point stands at its node when the node lies in one of its
    pieces, else at the centroid of its largest piece.
    """
    n_tags = len(plan.tags)
    areas = pieces.areas()
    big = areas > cells.min_area
    pieces, areas = pieces.select(big), areas[big]
    key = pieces.owner * n_tags + pieces.tag
    # a solid resting across a cell cuts it in parts that see different light: one point per part
    part = components(pieces, key, TOL.piece_joint * max(plan.wu, plan.wv))
    # by node and material first (the order without such cuts), then by part
    units, first, unit_of = np.unique(key * max(len(part), 1) + part, return_index=True, return_inverse=True)
    unit_node, unit_tag = pieces.owner[first], pieces.tag[first]
    n_units = len(units)
    # the weight is the area of the pieces kept, so that they account for it exactly
    unit_area = np.bincount(unit_of, areas, minlength=n_units)
    at_node = np.zeros(n_units, dtype=bool)
    at_node[unit_of[pieces.contain_origin(ctx.tol)]] = True
    order = np.lexsort((areas, unit_of))
    last = order[np.r_[unit_of[order][1:] != unit_of[order][:-1], True]]
    largest_at = np.zeros((n_units, 2))
    largest_at[unit_of[last]] = pieces.centroids()[last]
    moved = ~at_node
    local = np.where(moved[:, None], largest_at, 0.0)

    basis, centres = plan.basis, cells.centres
    points = plan.origin + (centres[unit_node] + local) @ basis
    material = np.array([ctx.material_id[t] for t in plan.tags], dtype=np.int64)[unit_tag]
    # the convex dual cell clipped to the face, for each point (shared by a node's points)
    cell_of = -np.ones(len(centres), np.int64)
    cell_of[cells.cells.owner] = np.arange(len(cells.cells))
    cell_polygons = plan.origin + (cells.cells.verts[cell_of[unit_node]] + centres[unit_node][:, None, :]) @ basis
    # the lookup reads a node's largest point: E is continuous across a patch edge
    by_area = np.lexsort((unit_area, unit_node))
    top = by_area[np.r_[unit_node[by_area][1:] != unit_node[by_area][:-1], True]]
    node_index = -np.ones((plan.nu + 1, plan.nv + 1), np.int64)
    node_index[cells.ii[unit_node[top]], cells.jj[unit_node[top]]] = top
    block = FaceBlock(
        points=points,
        area=unit_area,
        material=material,
        node=np.stack([cells.ii[unit_node], cells.jj[unit_node]], axis=1),
        cell_polygons=cell_polygons,
        cell_counts=cells.cells.count[cell_of[unit_node]],
        piece_polygons=plan.origin + (pieces.verts + centres[pieces.owner][:, None, :]) @ basis,
        piece_counts=pieces.count,
        piece_owner=unit_of,
        node_index=node_index,
    )
    return block, int(np.sum(moved)), int(n_units - len(np.unique(unit_node)))


def mesh_face(plan: FacePlan, ctx: MeshContext) -> tuple[FaceBlock | None, FaceTally | None]:
    """Stages 2-6 for one face: its points (None if it keeps none) and what it skipped
    (None if it is covered before any node is examined)."""
    keep = face_in_room(plan, ctx)
    if keep is None:
        return None, None
    cells = face_cells(plan, keep)
    bright = material_regions(plan, cells)
    pieces = uncovered(plan, ctx, keep, cells, bright)
    n_nodes = len(cells.centres)
    area_face = cells.area
    area_bright = np.bincount(bright.owner, bright.areas(), minlength=n_nodes)
    area_node = np.bincount(pieces.owner, pieces.areas(), minlength=n_nodes)
    has_face = area_face > cells.min_area
    has_bright = area_bright > cells.min_area
    kept = area_node > cells.min_area
    counts = dict(
        nodes=n_nodes,
        nodes_off_face=int(np.sum(~has_face)),
        nodes_dark=int(np.sum(has_face & ~has_bright)),
        nodes_covered=int(np.sum(has_bright & ~kept)),
        area_dark=float(np.sum(area_face - area_bright)),
        area_covered=float(np.sum(area_bright - area_node)),
    )
    if not np.any(kept):
        return None, FaceTally(**counts)
    block, moved, split = node_points(plan, ctx, cells, pieces)
    return block, FaceTally(**counts, points_moved=moved, points_split=split)
