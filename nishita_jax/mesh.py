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
import math

import numpy as np

from ._tolerance import TOL
from ._types import Bool, Float, Int, NDArray
from .errors import ArgumentError, SceneError
from .geometry import polygon_area, polygon_normal
from .scene import Scene, Surface

__all__ = [
    "TARGET_CELLS",
    "MAX_NODES",
    "FaceGrid",
    "Mesh",
    "face_offsets",
    "default_width",
    "build_mesh",
    "interpolation_cells",
    "interpolation_weights",
    "mesh_face_of",
]

#: `default_width` aims at about this many subsurfaces over all meshed faces.
TARGET_CELLS = 4000
#: a width so small that the grids would hold more nodes than this is refused.
MAX_NODES = 2_000_000
#: mantissas of the readable widths `default_width` rounds to.
_READABLE = (1.0, 1.2, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0)
#: relative to a cell's area: less than this is rounding, not area.
_AREA_REL = 1e-12
#: edges within this fraction of the longest count as equally long.
_TIE_REL = 1e-9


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
    stats:           what was skipped and why (see `build_mesh`).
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
    stats: dict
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
    def _lookup(self) -> dict:
        # stacked per-face arrays, so that lookups over many faces vectorize
        faces = self.faces
        sizes = np.array([(g.nu + 1) * (g.nv + 1) for g in faces], dtype=np.int64)
        start = np.zeros(len(faces) + 1, dtype=np.int64)
        np.cumsum(np.bincount(self.face, minlength=len(faces)), out=start[1:])
        return {
            "origin": np.array([g.origin for g in faces]).reshape(-1, 3),
            "eu": np.array([g.eu for g in faces]).reshape(-1, 3),
            "ev": np.array([g.ev for g in faces]).reshape(-1, 3),
            "wu": np.array([g.wu for g in faces], dtype=np.float64),
            "wv": np.array([g.wv for g in faces], dtype=np.float64),
            "nu": np.array([g.nu for g in faces], dtype=np.int64),
            "nv": np.array([g.nv for g in faces], dtype=np.int64),
            "offset": np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64),
            "nodes": np.concatenate([g.node_index.ravel() for g in faces]) if faces else np.zeros(0, np.int64),
            "point_start": start,
        }

    @functools.cached_property
    def _face_of_global(self) -> Int[NDArray, " G"]:
        table = -np.ones(int(self.stats["global_faces"]), dtype=np.int64)
        for k, g in enumerate(self.faces):
            table[g.global_face] = k
        return table


# --------------------------------------------------------------------------
# convex pieces in a face's plane, vectorized
# --------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class _Pieces:
    """A batch of convex polygons in 2-D, each relative to its owner node.

    verts (P, K, 2), counter-clockwise, padded by repeating vertex 0 (so that
    sums over all K slots with wrap-around give exact areas); count (P,);
    owner (P,) node; tag (P,) material slot.
    """

    verts: Float[NDArray, "P K 2"]
    count: Int[NDArray, " P"]
    owner: Int[NDArray, " P"]
    tag: Int[NDArray, " P"]

    def __len__(self) -> int:
        return int(self.count.shape[0])

    def select(self, mask: Bool[NDArray, " P"]) -> "_Pieces":
        return _Pieces(self.verts[mask], self.count[mask], self.owner[mask], self.tag[mask])

    def areas(self) -> Float[NDArray, " P"]:
        x, y = self.verts[..., 0], self.verts[..., 1]
        xn, yn = _next(x), _next(y)
        return 0.5 * np.sum(x * yn - xn * y, axis=1)

    def centroids(self) -> Float[NDArray, "P 2"]:
        x, y = self.verts[..., 0], self.verts[..., 1]
        xn, yn = _next(x), _next(y)
        cross = x * yn - xn * y
        a = 0.5 * np.sum(cross, axis=1)
        safe = np.where(a > 0.0, a, 1.0)
        c = np.stack([np.sum((x + xn) * cross, axis=1), np.sum((y + yn) * cross, axis=1)], axis=1) / (6.0 * safe[:, None])
        # an empty piece has no centroid; its first vertex is as good as any
        return np.where((a > 0.0)[:, None], c, self.verts[:, 0])

    def bbox(self) -> Float[NDArray, "P 4"]:
        lo = self.verts.min(axis=1)
        hi = self.verts.max(axis=1)
        return np.concatenate([lo, hi], axis=1)

    def contain_origin(self, tol: float) -> Bool[NDArray, " P"]:
        """(P,) bool: the owner node (the local origin) lies in the closed piece, within tol."""
        v = self.verts
        d = _next(v) - v
        # cross(d, 0 - v) >= -tol |d|; padding edges have d = 0 and pass
        cross = -(d[..., 0] * v[..., 1] - d[..., 1] * v[..., 0])
        return np.all(cross >= -tol * np.hypot(d[..., 0], d[..., 1]), axis=1) & (self.count >= 3)


def _next(a: NDArray) -> NDArray:
    # the next vertex along axis 1, wrapping round (np.roll, without its overhead)
    return np.concatenate((a[:, 1:], a[:, :1]), axis=1)


def _empty_pieces() -> _Pieces:
    return _Pieces(np.zeros((0, 3, 2)), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64))


def _concat(parts: list[_Pieces]) -> _Pieces:
    parts = [p for p in parts if len(p)]
    if not parts:
        return _empty_pieces()
    k = max(p.verts.shape[1] for p in parts)
    verts = []
    for p in parts:
        pad = k - p.verts.shape[1]
        verts.append(np.concatenate([p.verts, np.repeat(p.verts[:, :1], pad, axis=1)], axis=1) if pad else p.verts)
    return _Pieces(
        np.concatenate(verts),
        np.concatenate([p.count for p in parts]),
        np.concatenate([p.owner for p in parts]),
        np.concatenate([p.tag for p in parts]),
    )


def _clip(pieces: _Pieces, lines: Float[NDArray, "P 3"]) -> _Pieces:
    """Each piece's part with a x + b y + c <= 0 (Sutherland-Hodgman, all pieces at once).

    Empty results are dropped.
    """
    if not len(pieces):
        return pieces
    v, count = pieces.verts, pieces.count
    s = v[..., 0] * lines[:, :1] + v[..., 1] * lines[:, 1:2] + lines[:, 2:3]
    # padding repeats vertex 0, so it never adds an outside vertex
    cut = np.any(s > 0.0, axis=1)
    if not np.any(cut):
        return pieces
    if not np.all(cut):
        return _concat([pieces.select(~cut), _clip_all(pieces.select(cut), s[cut])])
    return _clip_all(pieces, s)


def _clip_all(pieces: _Pieces, s: Float[NDArray, "P K"]) -> _Pieces:
    v, count = pieces.verts, pieces.count
    p, k = v.shape[:2]
    slot = np.arange(k)
    valid = slot[None, :] < count[:, None]
    nxt = np.where(slot[None, :] + 1 < count[:, None], slot[None, :] + 1, 0)
    s_n = np.take_along_axis(s, nxt, axis=1)
    v_n = np.take_along_axis(v, nxt[..., None], axis=1)
    keep = valid & (s <= 0.0)
    cross = valid & (((s < 0.0) & (s_n > 0.0)) | ((s > 0.0) & (s_n < 0.0)))
    denom = np.where(cross, s - s_n, 1.0)
    t = np.where(cross, s / denom, 0.0)
    x = v + t[..., None] * (v_n - v)
    emit = keep.astype(np.int64) + cross
    total = emit.sum(axis=1)
    live = total >= 3
    if not np.any(live):
        return _empty_pieces()
    start = np.cumsum(emit, axis=1) - emit
    k_out = int(total.max())
    out = np.zeros((p, k_out, 2))
    pi, ki = np.nonzero(keep)
    out[pi, start[pi, ki]] = v[pi, ki]
    pi, ki = np.nonzero(cross)
    out[pi, start[pi, ki] + keep[pi, ki]] = x[pi, ki]
    pad = np.arange(k_out)[None, :] >= total[:, None]
    out = np.where(pad[..., None], out[:, :1], out)
    res = _Pieces(out, total, pieces.owner, pieces.tag).select(live)
    k_used = int(res.count.max())
    return dataclasses.replace(res, verts=res.verts[:, :k_used])


def _polygon_lines(poly: Float[NDArray, "m 2"]) -> Float[NDArray, "m 3"]:
    """Half-planes a x + b y + c <= 0 (unit (a, b)) whose intersection is a CCW convex polygon."""
    d = np.roll(poly, -1, axis=0) - poly
    length = np.hypot(d[:, 0], d[:, 1])
    ok = length > 0.0
    d, q, length = d[ok], poly[ok], length[ok]
    n = np.stack([d[:, 1], -d[:, 0]], axis=1) / length[:, None]
    return np.concatenate([n, -(n * q).sum(axis=1, keepdims=True)], axis=1)


def _local_lines(line: Float[NDArray, " 3"], centres: Float[NDArray, "P 2"]) -> Float[NDArray, "P 3"]:
    # a line in face coordinates, seen from each piece's owner node
    out = np.empty((len(centres), 3))
    out[:, :2] = line[:2]
    out[:, 2] = line[2] + centres @ line[:2]
    return out


def _clip_polygon_2d(poly: Float[NDArray, "m 2"], lines: Float[NDArray, "L 3"]) -> Float[NDArray, "k 2"] | None:
    pieces = _Pieces(poly[None], np.array([len(poly)]), np.zeros(1, np.int64), np.zeros(1, np.int64))
    for line in lines:
        pieces = _clip(pieces, line[None])
        if not len(pieces):
            return None
    return pieces.verts[0, : pieces.count[0]]


def _intersect(pieces: _Pieces, poly: Float[NDArray, "m 2"], centres: Float[NDArray, "N 2"]) -> _Pieces:
    """Pieces clipped to a convex polygon (face coordinates); pieces off its bounding box are dropped."""
    pieces = pieces.select(_overlaps(pieces, poly, centres))
    for line in _polygon_lines(poly):
        pieces = _clip(pieces, _local_lines(line, centres[pieces.owner]))
    return pieces


def _subtract(pieces: _Pieces, poly: Float[NDArray, "m 2"], centres: Float[NDArray, "N 2"], min_area: float) -> _Pieces:
    """Pieces minus a convex polygon, as disjoint convex pieces.

    P minus H is the union over H's edges k of P clipped to the outside of
    edge k and the inside of edges 0..k-1.
    """
    hit = _overlaps(pieces, poly, centres)
    if not np.any(hit):
        return pieces
    out = [pieces.select(~hit)]
    current = pieces.select(hit)
    for line in _polygon_lines(poly):
        lines = _local_lines(line, centres[current.owner])
        outside = _clip(current, -lines)
        out.append(outside.select(outside.areas() > min_area))
        current = _clip(current, lines)
        if not len(current):
            break
    return _concat(out)


def _overlaps(pieces: _Pieces, poly: Float[NDArray, "m 2"], centres: Float[NDArray, "N 2"]) -> Bool[NDArray, " P"]:
    box = pieces.bbox()
    c = centres[pieces.owner]
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    return np.all(box[:, :2] + c < hi, axis=1) & np.all(box[:, 2:] + c > lo, axis=1)


def _area_2d(poly: Float[NDArray, "m 2"]) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


# --------------------------------------------------------------------------
# faces, frames and widths
# --------------------------------------------------------------------------


def face_offsets(scene: Scene) -> Int[NDArray, " S1"]:
    """(len(scene.surfaces)+1,) int64: global face id = offsets[surface] + face."""
    counts = [len(s.polyhedron.faces) for s in scene.surfaces]
    return np.concatenate([[0], np.cumsum(counts, dtype=np.int64)]).astype(np.int64)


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

    Near-ties between longest edges are broken by the smaller bounding
    rectangle, then by order, so that a rigid motion (which changes lengths
    by rounding only) picks the same edge.
    """
    edges = np.roll(poly, -1, axis=0) - poly
    length = np.linalg.norm(edges, axis=1)
    candidates = np.nonzero(length >= (1.0 - _TIE_REL) * length.max())[0]
    best = None
    for k in candidates:
        eu = edges[k] / length[k]
        ev = np.cross(normal, eu)
        ev /= np.linalg.norm(ev)
        rel = poly - poly[k]
        s, t = rel @ eu, rel @ ev
        box = (s.max() - s.min()) * (t.max() - t.min())
        if best is None or box < best[0] * (1.0 - _TIE_REL):
            best = (box, k, eu, ev, s, t)
    _, k, eu, ev, s, t = best
    origin = poly[k] + s.min() * eu + t.min() * ev
    return origin, eu, ev, float(s.max() - s.min()), float(t.max() - t.min())


def _cells(extent: float, width: float) -> tuple[int, float]:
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


def _patch_faces(scene: Scene) -> list[list[tuple[int, int, Float[NDArray, "m 3"]]]]:
    """For each global face, the patches lying on its plane and overlapping it: (patch index, surface, vertices)."""
    surfaces = scene.surfaces
    offsets = face_offsets(scene)
    out: list[list] = [[] for _ in range(int(offsets[-1]))]
    if not scene.patches:
        return out
    length = scene.length_scale
    planes = np.concatenate([s.polyhedron.planes for s in surfaces]) if surfaces else np.zeros((0, 4))
    for p, patch in enumerate(scene.patches):
        verts = np.asarray(patch.vertices, dtype=np.float64)
        n = polygon_normal(verts)
        diam = float(np.max(np.linalg.norm(verts - verts[0], axis=1)))
        tol = 10.0 * max(TOL.on_surface * length, TOL.planar * diam)
        parallel = np.abs(planes[:, :3] @ n) >= 1.0 - 1e-6
        dist = np.max(np.abs(verts @ planes[:, :3].T + planes[:, 3]), axis=0)
        found = False
        for g in np.nonzero(parallel & (dist <= tol))[0]:
            si = int(np.searchsorted(offsets, g, side="right") - 1)
            k = int(g - offsets[si])
            face = surfaces[si].polyhedron.face_polygon(k)
            fn = surfaces[si].polyhedron.planes[k, :3]
            eu = face[1] - face[0]
            eu /= np.linalg.norm(eu)
            ev = np.cross(fn, eu)
            f2 = np.stack([(face - face[0]) @ eu, (face - face[0]) @ ev], axis=1)
            p2 = np.stack([(verts - face[0]) @ eu, (verts - face[0]) @ ev], axis=1)
            if _area_2d(p2) < 0.0:
                p2 = p2[::-1]
            inter = _clip_polygon_2d(p2, _polygon_lines(f2))
            if inter is not None and _area_2d(inter) > TOL.area * length**2:
                out[g].append((p, si, verts))
                found = True
        if not found:
            raise SceneError(f"patch[{p}]: lies on no face of the room or of a solid")
    return out


def _bright_area(scene: Scene, patches_of: list) -> float:
    """Area that would be meshed if nothing were covered: faces of reflectance > 0, plus bright patches on dark faces."""
    total = 0.0
    g = 0
    for surface in scene.surfaces:
        for k, name in enumerate(surface.face_materials):
            if scene.materials.get(name, 0.0) > 0.0:
                total += polygon_area(surface.polyhedron.face_polygon(k))
            else:
                total += sum(
                    polygon_area(v) for (p, _, v) in patches_of[g] if scene.materials.get(scene.patches[p].material, 0.0) > 0.0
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
    area = _bright_area(scene, _patch_faces(scene))
    if area > 0.0:
        return _readable(math.sqrt(area / TARGET_CELLS))
    return _readable(scene.length_scale / 20.0)


# --------------------------------------------------------------------------
# building the mesh
# --------------------------------------------------------------------------


def _plane_lines(
    planes: Float[NDArray, "F 4"], origin, eu, ev, normal, lift: float
) -> tuple[Float[NDArray, "L 3"], Float[NDArray, " Q"]]:
    """A convex solid's (or room's) half-spaces F <= 0 restricted to a face's plane.

    Returns the 2-D half-planes ``a s + b t + c <= 0`` (unit (a, b)) of the
    planes that cross the face's plane, and for the planes parallel to it the
    value of F at a point of the face lifted by `lift` to the receiving side.
    Crossing planes are taken at the face itself: the footprint of a solid
    that straddles or rests on a face is its cross-section there, and the
    lift only decides on which side a parallel face lies.
    """
    a = planes[:, :3]
    g = np.stack([a @ eu, a @ ev], axis=1)
    c = a @ origin + planes[:, 3]
    gn = np.hypot(g[:, 0], g[:, 1])
    parallel = gn <= 1e-9
    lifted = c[parallel] + lift * (a[parallel] @ normal)
    lines = np.concatenate([g[~parallel], c[~parallel, None]], axis=1) / gn[~parallel, None]
    return lines, lifted


def _rests_on(lifted_lo: Float[NDArray, " Q"], lifted_hi: Float[NDArray, " Q"], span: float, tol: float) -> bool:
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


def build_mesh(scene: Scene, width: float | None = None) -> Mesh:
    """Mesh the faces of a scene that reflect light (paper §3.4).

    width: W of eq. (10) in metres; default `scene.mesh.width`, else
    `default_width(scene)`.

    `stats` holds: ``width``; ``global_faces``; ``faces_meshed``;
    ``faces_dark`` and ``faces_covered``, lists of (surface, face) that carry
    no point because their reflectance is 0 (with no bright patch), or
    because nothing of them is uncovered; ``nodes``, the grid nodes
    examined; ``nodes_off_face``, ``nodes_dark`` and ``nodes_covered``, nodes
    dropped because their dual cell misses the face, is all of reflectance
    0, or is all covered; ``points_moved``, points placed at a centroid
    because their node lies off the face, in a dark patch, in a covered
    part or outside their material's pieces; ``points_split``, points added
    because a patch edge crosses a cell (one point per node and material);
    ``area_covered`` and ``area_dark`` in m^2.
    """
    if width is None:
        width = scene.mesh.width
    if width is None:
        width = default_width(scene)
    width = float(width)
    if not (math.isfinite(width) and width > 0.0):
        raise SceneError(f"mesh.width: must be a positive number of metres, got {width!r}")

    surfaces = scene.surfaces
    offsets = face_offsets(scene)
    material_names = tuple(sorted(scene.materials))
    material_id = {name: k for k, name in enumerate(material_names)}
    reflect = dict(scene.materials)
    length = scene.length_scale
    lift = TOL.ray_offset * length
    # a solid hovering less than this above a face covers it as if it rested on
    # it: light cannot get under it beyond a sliver far narrower than a cell,
    # and a node under it would feed its darkness into the bilinear lookup of
    # points just outside its foot
    contact = max(lift, TOL.contact * width)
    tol = TOL.on_surface * length
    patches_of = _patch_faces(scene)
    room = scene.room

    stats: dict = {
        "width": width,
        "global_faces": int(offsets[-1]),
        "faces_meshed": 0,
        "faces_dark": [],
        "faces_covered": [],
        "nodes": 0,
        "nodes_off_face": 0,
        "nodes_dark": 0,
        "nodes_covered": 0,
        "points_moved": 0,
        "points_split": 0,
        "area_covered": 0.0,
        "area_dark": 0.0,
    }

    def rho(name: str) -> float:
        if name not in reflect:
            raise SceneError(f"materials: no reflectance for material {name!r}")
        return float(reflect[name])

    # plan every face first, so that a too small width is refused before any work
    plans = []
    total_nodes = 0
    for si, surface in enumerate(surfaces):
        for k in range(len(surface.polyhedron.faces)):
            g = int(offsets[si] + k)
            name = surface.face_materials[k]
            patches = patches_of[g]
            tags = [name] + [scene.patches[p].material for (p, _, _) in patches]
            bright = [rho(m) > 0.0 for m in tags]
            if not any(bright):
                stats["faces_dark"].append((si, k))
                continue
            poly, normal = _receiving_face(surface, k)
            origin, eu, ev, w_u, w_v = _face_frame(poly, normal)
            nu, wu = _cells(w_u, width)
            nv, wv = _cells(w_v, width)
            total_nodes += (nu + 1) * (nv + 1)
            plans.append((si, k, g, poly, normal, origin, eu, ev, nu, nv, wu, wv, tags, bright, patches))
    if total_nodes > MAX_NODES:
        raise SceneError(
            f"mesh.width: {width:g} m would give {total_nodes} mesh nodes (at most {MAX_NODES}); choose a larger width"
        )

    boxes = np.array([s.polyhedron.bounds for s in surfaces]).reshape(-1, 2, 3)
    is_room = np.array([s.is_room for s in surfaces], dtype=bool)
    blocks = []
    grids = []
    n_points = 0
    for si, k, g, poly, normal, origin, eu, ev, nu, nv, wu, wv, tags, bright, patches in plans:
        basis = np.stack([eu, ev])
        q = (poly - origin) @ basis.T
        # keep the face's part inside the room (solids poking through a wall)
        keep = q
        if room is not None and not surfaces[si].is_room:
            rp = room.polyhedron.planes
            f = poly @ rp[:, :3].T + rp[:, 3]
            if np.all(f <= tol):
                # inside the room, unless pressed against its boundary (a bookcase's back)
                on = np.all(np.abs(f) <= max(tol, contact), axis=0)
                clipped = None if np.any(on & (rp[:, :3] @ normal > 0.0)) else q
            else:
                lines, lifted = _plane_lines(rp, origin, eu, ev, normal, lift)
                # F is linear in the lift: outside at some lift up to `contact` iff outside at an end
                outside = np.any(lifted > tol) or np.any(_plane_lines(rp, origin, eu, ev, normal, contact)[1] > tol)
                clipped = None if outside else _clip_polygon_2d(q, lines)
            if clipped is None or _area_2d(clipped) <= TOL.area * length**2:
                stats["faces_covered"].append((si, k))
                continue
            keep = clipped

        ii, jj = np.meshgrid(np.arange(nu + 1), np.arange(nv + 1), indexing="ij")
        ii, jj = ii.ravel(), jj.ravel()
        centres = np.stack([ii * wu, jj * wv], axis=1)
        n_nodes = len(centres)
        stats["nodes"] += n_nodes
        half = np.array([0.5 * wu, 0.5 * wv])
        lo, hi = keep.min(axis=0), keep.max(axis=0)
        # a face that fills its rectangle (the usual wall or desk top) clips its cells by clamping
        filled = abs(_area_2d(keep) - np.prod(hi - lo)) <= 1e-13 * np.prod(hi - lo)
        a = np.maximum(-half, lo - centres) if filled else np.broadcast_to(-half, centres.shape)
        b = np.minimum(half, hi - centres) if filled else np.broadcast_to(half, centres.shape)
        rect = np.stack([a, np.stack([b[:, 0], a[:, 1]], axis=1), b, np.stack([a[:, 0], b[:, 1]], axis=1)], axis=1)
        cells = _Pieces(rect, np.full(n_nodes, 4, np.int64), np.arange(n_nodes, dtype=np.int64), np.zeros(n_nodes, np.int64))
        if not filled:
            cells = _intersect(cells, keep, centres)
        cell_area = wu * wv
        min_area = _AREA_REL * cell_area
        cells = cells.select(cells.areas() > min_area)
        area_face = np.bincount(cells.owner, cells.areas(), minlength=n_nodes)

        # each material's region: its patch minus the later patches (Fig. 3b)
        patch2d = []
        for p, _, verts in patches:
            p2 = (verts - origin) @ basis.T
            patch2d.append(p2[::-1].copy() if _area_2d(p2) < 0.0 else p2)
        parts = []
        for slot in range(len(tags)):
            if not bright[slot]:
                continue
            region = cells if slot == 0 else _intersect(cells, patch2d[slot - 1], centres)
            region = dataclasses.replace(region, tag=np.full(len(region), slot, np.int64))
            for later in range(slot + 1, len(tags)):
                region = _subtract(region, patch2d[later - 1], centres, min_area)
            parts.append(region)
        pieces = _concat(parts)
        area_bright = np.bincount(pieces.owner, pieces.areas(), minlength=n_nodes)

        # covering solids: their cross-section with the face's plane
        near = np.all(boxes[:, 0] <= poly.max(axis=0) + contact, axis=1) & np.all(boxes[:, 1] >= poly.min(axis=0) - contact, axis=1)
        near &= ~is_room
        near[si] = False
        for sj in np.nonzero(near)[0]:
            other = surfaces[sj]
            lines, lifted = _plane_lines(other.polyhedron.planes, origin, eu, ev, normal, lift)
            if not _rests_on(lifted, _plane_lines(other.polyhedron.planes, origin, eu, ev, normal, contact)[1], contact - lift, tol):
                continue
            foot = _clip_polygon_2d(keep, lines)
            if foot is None or _area_2d(foot) <= min_area:
                continue
            pieces = _subtract(pieces, foot, centres, min_area)
        areas = pieces.areas()
        area_node = np.bincount(pieces.owner, areas, minlength=n_nodes)

        has_face = area_face > min_area
        has_bright = area_bright > min_area
        kept = area_node > min_area
        stats["nodes_off_face"] += int(np.sum(~has_face))
        stats["nodes_dark"] += int(np.sum(has_face & ~has_bright))
        stats["nodes_covered"] += int(np.sum(has_bright & ~kept))
        stats["area_dark"] += float(np.sum(area_face - area_bright))
        stats["area_covered"] += float(np.sum(area_bright - area_node))
        if not np.any(kept):
            stats["faces_covered"].append((si, k))
            continue

        # where each point stands and which material it takes: one point per
        # node and material, so that a cell straddling a patch edge reflects
        # each material over its own area (one material per node put half a
        # row of cells on the wrong side of every edge on a node line: the
        # window of the computer room read 12 % too large at a 0.1 m mesh)
        big = areas > min_area
        pieces, areas = pieces.select(big), areas[big]
        key = pieces.owner * len(tags) + pieces.tag
        units, unit_of = np.unique(key, return_inverse=True)
        unit_node, unit_tag = units // len(tags), units % len(tags)
        n_units = len(units)
        # the weight is the area of the pieces kept, so that they account for it exactly
        unit_area = np.bincount(unit_of, areas, minlength=n_units)
        inside = pieces.contain_origin(tol)
        at_node = np.zeros(n_units, dtype=bool)
        at_node[unit_of[inside]] = True
        order = np.lexsort((areas, unit_of))
        last = order[np.r_[unit_of[order][1:] != unit_of[order][:-1], True]]
        largest_at = np.zeros((n_units, 2))
        largest_at[unit_of[last]] = pieces.centroids()[last]
        moved = ~at_node
        stats["points_moved"] += int(np.sum(moved))
        stats["points_split"] += int(n_units - len(np.unique(unit_node)))
        local = np.where(moved[:, None], largest_at, 0.0)

        m = n_units
        pos2 = centres[unit_node] + local
        points = origin + pos2 @ basis
        mat = np.array([material_id[t] for t in tags], dtype=np.int64)[unit_tag]
        # the convex dual cell clipped to the face, for each point (shared by a node's points)
        cell_of = -np.ones(n_nodes, np.int64)
        cell_of[cells.owner] = np.arange(len(cells))
        cv = cells.verts[cell_of[unit_node]] + centres[unit_node][:, None, :]
        polys3 = origin + cv @ basis
        # the lookup reads a node's largest point: E is continuous across a patch edge
        by_area = np.lexsort((unit_area, unit_node))
        top = by_area[np.r_[unit_node[by_area][1:] != unit_node[by_area][:-1], True]]
        node_index = -np.ones((nu + 1, nv + 1), np.int64)
        node_index[ii[unit_node[top]], jj[unit_node[top]]] = n_points + top
        piece_owner = n_points + unit_of
        piece3 = origin + (pieces.verts + centres[pieces.owner][:, None, :]) @ basis
        face_id = len(grids)
        grids.append(
            FaceGrid(
                surface=si, face=k, global_face=g, polygon=poly, normal=normal, origin=origin,
                eu=eu, ev=ev, wu=float(wu), wv=float(wv), nu=int(nu), nv=int(nv),
                node_index=node_index, material=tags[0],
            )
        )
        blocks.append(
            dict(
                points=points,
                normals=np.broadcast_to(normal, (m, 3)),
                area=unit_area,
                material=mat,
                face=np.full(m, face_id, np.int64),
                surface=np.full(m, si, np.int64),
                node=np.stack([ii[unit_node], jj[unit_node]], axis=1),
                cell_polygons=polys3,
                piece_polygons=piece3,
                piece_counts=pieces.count,
                piece_owner=piece_owner,
                cell_counts=cells.count[cell_of[unit_node]],
                cell_size=np.full(m, max(wu, wv)),
            )
        )
        n_points += m
    stats["faces_meshed"] = len(grids)
    return _assemble(blocks, grids, material_names, width, stats)


def _pad_cat(polys: list[NDArray]) -> NDArray:
    # padded polygons of several faces into one array, padding by repeating vertex 0
    k = max(p.shape[1] for p in polys)
    return np.concatenate([np.concatenate([p, np.repeat(p[:, :1], k - p.shape[1], axis=1)], axis=1) for p in polys])


def _assemble(blocks: list[dict], grids: list[FaceGrid], material_names, width: float, stats: dict) -> Mesh:
    if not blocks:
        none_i, none_f = np.zeros(0, np.int64), np.zeros(0)
        return Mesh(
            points=np.zeros((0, 3)), normals=np.zeros((0, 3)), area=none_f, material=none_i,
            material_names=material_names, face=none_i, surface=none_i, node=np.zeros((0, 2), np.int64),
            cell_polygons=np.zeros((0, 3, 3)), cell_counts=none_i, cell_size=none_f,
            faces=(), width=width, stats=stats,
            piece_polygons=np.zeros((0, 3, 3)), piece_counts=none_i, piece_owner=none_i,
        )
    padded = ("cell_polygons", "piece_polygons")
    cat = {name: np.concatenate([b[name] for b in blocks]) for name in blocks[0] if name not in padded}
    return Mesh(
        points=cat["points"], normals=np.ascontiguousarray(cat["normals"]), area=cat["area"],
        material=cat["material"], material_names=material_names, face=cat["face"], surface=cat["surface"],
        node=cat["node"], cell_polygons=_pad_cat([b["cell_polygons"] for b in blocks]), cell_counts=cat["cell_counts"],
        cell_size=cat["cell_size"], faces=tuple(grids), width=width, stats=stats,
        piece_polygons=_pad_cat([b["piece_polygons"] for b in blocks]), piece_counts=cat["piece_counts"],
        piece_owner=cat["piece_owner"],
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
    rel = points - look["origin"][face]
    nu, nv = look["nu"][face], look["nv"][face]

    def axis(t, n):
        r = np.round(t)
        t = np.where(np.abs(t - r) < 1e-9, r, t)
        i = np.clip(np.floor(t), 0, n - 1).astype(np.int64)
        return i, np.clip(t - i, 0.0, 1.0)

    i, a = axis(np.einsum("nk,nk->n", rel, look["eu"][face]) / look["wu"][face], nu)
    j, b = axis(np.einsum("nk,nk->n", rel, look["ev"][face]) / look["wv"][face], nv)
    stride = nv + 1
    base = look["offset"][face] + i * stride + j
    flat = base[:, None] + np.stack([np.zeros_like(stride), stride, np.ones_like(stride), stride + 1], axis=1)
    return look["nodes"][flat], a, b


def interpolation_weights(
    mesh: Mesh, face: Int[NDArray, " N"], points: Float[NDArray, "N 3"]
) -> tuple[Int[NDArray, "N 4"], Float[NDArray, "N 4"]]:
    """Bilinear weights of eqs. (11)-(13) on the nodes around each point.

    face: (N,) int, index into `mesh.faces` of the face each point lies on.
    Returns (N, 4) int64 point indices, on nodes (i,j), (i+1,j), (i,j+1),
    (i+1,j+1), and (N, 4) float64 weights that are >= 0 and sum to 1.  ``t``
    is snapped to an integer within 1e-9 (so a node returns itself with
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
        start = look["point_start"]
        nearest = np.empty(len(bad), np.int64)
        for f in np.unique(face[bad]):
            rows = face[bad] == f
            cand = mesh.points[start[f] : start[f + 1]]
            d = np.linalg.norm(points[bad[rows], None, :] - cand[None], axis=2)
            nearest[rows] = start[f] + np.argmin(d, axis=1)
        idx[bad] = nearest[:, None]
        w[bad] = np.array([1.0, 0.0, 0.0, 0.0])
    return idx, w


def mesh_face_of(mesh: Mesh, global_face: Int[NDArray, " N"]) -> Int[NDArray, " N"]:
    """(N,) int64: index into `mesh.faces` of each global face id, or -1 where that face carries no points."""
    gf = np.asarray(global_face).astype(np.int64, copy=False)
    table = mesh._face_of_global
    if np.any((gf < 0) | (gf >= len(table))):
        raise ArgumentError(f"mesh_face_of: a global face id is outside [0, {len(table)})")
    return table[gf]
