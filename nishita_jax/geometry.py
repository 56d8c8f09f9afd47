"""Convex polyhedra and convex polygons, in NumPy.

The paper works with scenes of convex polyhedra (§2, assumption 1).  A convex
polyhedron is held twice over, as the intersection of half-spaces (`planes`,
for inside tests, clipping and ray casting) and as a boundary (`vertices`,
`faces`, `edges`, for meshing, silhouettes and shadow volumes).

Conventions used everywhere in the package:

* a plane is a row ``(a, b, c, d)`` with ``(a, b, c)`` the unit outward normal;
  ``F(S, P) = a x + b y + c z + d`` is the paper's eq. (6), the signed
  distance of ``P`` from the plane, positive outside;
* a face's vertices run counter-clockwise seen from outside (from the side its
  normal points to);
* a polygon is an ``(m, 3)`` array of vertices in that order.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from ._lazy import convex_hull
from ._polyclip import clip_by_values
from ._tolerance import TOL
from ._types import ArrayLike, Bool, Float, Int, NDArray
from .errors import GeometryError
from .neighbours import pairs_within

__all__ = [
    "GeometryError",
    "ConvexPolyhedron",
    "box_polyhedron",
    "hull_polyhedron",
    "BOX_FACE_KEYS",
    "polygon_normal",
    "polygon_area",
    "polygon_plane_deviation",
    "polygon_is_convex",
    "clip_polygon",
    "plane_sides",
    "inside_polygon",
    "points_inside",
    "ray_polyhedron_hits",
    "segments_blocked",
    "plane_basis",
]

#: face order of `box_polyhedron`, and the keys of the scene file's `faces`.
BOX_FACE_KEYS = ("x-", "x+", "y-", "y+", "z-", "z+")


@dataclasses.dataclass(frozen=True, eq=False)
class ConvexPolyhedron:
    """A convex polyhedron, as half-spaces and as a boundary.

    vertices:   (V, 3) float64
    faces:      tuple of F int arrays, each the vertex indices of one face,
                counter-clockwise seen from outside
    planes:     (F, 4) float64, unit outward normal and offset per face
    edges:      (E, 2) int, vertex indices, each edge once
    edge_faces: (E, 2) int, the two faces meeting at each edge
    """

    vertices: Float[NDArray, "V 3"]
    faces: tuple[Int[NDArray, " _k"], ...]
    planes: Float[NDArray, "F 4"]
    edges: Int[NDArray, "E 2"]
    edge_faces: Int[NDArray, "E 2"]

    @classmethod
    def from_faces(
        cls, vertices: Float[NDArray, "V 3"], faces: Sequence[ArrayLike]
    ) -> "ConvexPolyhedron":
        vertices = np.asarray(vertices, dtype=np.float64)
        faces = tuple(np.asarray(f, dtype=np.int64) for f in faces)
        planes = np.empty((len(faces), 4))
        for k, f in enumerate(faces):
            n = polygon_normal(vertices[f])
            planes[k, :3] = n
            planes[k, 3] = -float(n @ vertices[f].mean(axis=0))
        edge_map: dict[tuple[int, int], list[int]] = {}
        for k, f in enumerate(faces):
            for a, b in zip(f, np.roll(f, -1)):
                edge_map.setdefault((min(a, b), max(a, b)), []).append(k)
        if any(len(v) != 2 for v in edge_map.values()):
            raise GeometryError("the faces do not close up into a polyhedron")
        edges = np.array(list(edge_map.keys()), dtype=np.int64).reshape(-1, 2)
        edge_faces = np.array(list(edge_map.values()), dtype=np.int64).reshape(-1, 2)
        return cls(vertices, faces, planes, edges, edge_faces)

    @property
    def normals(self) -> Float[NDArray, "F 3"]:
        return self.planes[:, :3]

    @property
    def bounds(self) -> Float[NDArray, "2 3"]:
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    @property
    def centroid(self) -> Float[NDArray, " 3"]:
        return self.vertices.mean(axis=0)

    def face_polygon(self, k: int | np.integer) -> Float[NDArray, "m 3"]:
        return self.vertices[self.faces[k]]

    def face_areas(self) -> Float[NDArray, " F"]:
        return np.array([polygon_area(self.face_polygon(k)) for k in range(len(self.faces))])

    def volume(self) -> float:
        c = self.centroid
        # pyramids from an inner point over every face
        return float(
            sum(
                polygon_area(self.face_polygon(k)) * -(self.planes[k, :3] @ c + self.planes[k, 3]) / 3.0
                for k in range(len(self.faces))
            )
        )

    def translated(self, offset: Float[NDArray, " 3"] | Sequence[float]) -> "ConvexPolyhedron":
        offset = np.asarray(offset, dtype=np.float64)
        planes = self.planes.copy()
        planes[:, 3] -= planes[:, :3] @ offset
        return dataclasses.replace(self, vertices=self.vertices + offset, planes=planes)

    def transformed(self, rotation: Float[NDArray, "3 3"] | Sequence[Sequence[float]], offset: Float[NDArray, " 3"] | Sequence[float], scale: float = 1.0) -> "ConvexPolyhedron":
        """x -> scale * R x + offset, R a proper rotation."""
        rotation = np.asarray(rotation, dtype=np.float64)
        vertices = scale * self.vertices @ rotation.T + np.asarray(offset, dtype=np.float64)
        return ConvexPolyhedron.from_faces(vertices, self.faces)

    def clipped(self, plane: Float[NDArray, " 4"]) -> "ConvexPolyhedron | None":
        """The part on the inner side (F <= 0) of `plane`, or None if empty or flat."""
        plane = np.asarray(plane, dtype=np.float64)
        inner, outer = plane_sides(self.vertices[None], plane)
        if inner[0]:
            return self
        if outer[0]:
            return None
        pieces = [clip_polygon(self.face_polygon(k), plane) for k in range(len(self.faces))]
        points = [p for p in pieces if p is not None and len(p) >= 3]
        if not points:
            return None
        try:
            return hull_polyhedron(np.concatenate(points))
        except GeometryError:
            return None


def plane_sides(vertices: Float[NDArray, "B V 3"], plane: Float[NDArray, " 4"]) -> tuple[Bool[NDArray, " B"], Bool[NDArray, " B"]]:
    """For each of B vertex sets (of solids), whether it lies wholly on the inner side (F <= 0) of
    `plane` and whether wholly on the outer side, within TOL.on_surface of the set's diagonal: the
    test `ConvexPolyhedron.clipped` makes before it clips, for many solids at once."""
    plane = np.asarray(plane, dtype=np.float64)
    tol = TOL.on_surface * np.linalg.norm(vertices.max(axis=1) - vertices.min(axis=1), axis=1)
    s = np.einsum("bvc,c->bv", vertices, plane[:3]) + plane[3]
    return np.all(s <= tol[:, None], axis=1), np.all(s >= -tol[:, None], axis=1)


def box_polyhedron(lo: Float[NDArray, " 3"] | Sequence[float], hi: Float[NDArray, " 3"] | Sequence[float]) -> ConvexPolyhedron:
    """An axis-aligned box; faces in the order of `BOX_FACE_KEYS`."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    if not np.all(hi > lo):
        raise GeometryError("max must exceed min along every axis")
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    vertices = np.array(
        [
            [x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
            [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1],
        ]
    )
    faces = [
        [0, 4, 7, 3],  # x-
        [1, 2, 6, 5],  # x+
        [0, 1, 5, 4],  # y-
        [3, 7, 6, 2],  # y+
        [0, 3, 2, 1],  # z-
        [4, 5, 6, 7],  # z+
    ]
    return ConvexPolyhedron.from_faces(vertices, faces)


def hull_polyhedron(points: Float[NDArray, "N 3"]) -> ConvexPolyhedron:
    """The convex hull of `points`, with coplanar hull triangles merged into faces."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 4:
        raise GeometryError("a solid needs at least 4 points in 3-D")
    if not np.all(np.isfinite(points)):
        raise GeometryError("a vertex is not finite")
    scale = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    if scale == 0.0:
        raise GeometryError("all the points coincide")
    points = _weld(points, TOL.on_surface * scale)
    centre = points.mean(axis=0)
    hull = convex_hull((points - centre) / scale)
    if hull is None:
        raise GeometryError("the points are flat or collinear: they enclose no volume")
    if hull.volume < TOL.hull_volume:
        raise GeometryError("the points enclose no volume")
    # merge hull facets that share a plane
    eq = hull.equations
    # (the first plane each facet matches, as a loop over the planes would find it, but one
    # array test per facet: the hull of 2 000 points has 4 000 facets, 32 s as a double loop)
    faces_of_plane: list[list[int]] = []
    planes = np.empty((len(eq), 4))
    count = 0
    for s, row in enumerate(eq):
        ref = planes[:count]
        match = np.flatnonzero((np.abs(ref[:, :3] @ row[:3] - 1.0) < TOL.hull_coplanar) & (np.abs(ref[:, 3] - row[3]) < TOL.hull_coplanar))
        if len(match):
            faces_of_plane[match[0]].append(s)
        else:
            planes[count] = row
            count += 1
            faces_of_plane.append([s])
    plane_rows = planes[:count]
    used = np.unique(hull.simplices)
    remap = -np.ones(len(points), dtype=np.int64)
    remap[used] = np.arange(len(used))
    vertices = points[used]
    faces = []
    for k, simplices in enumerate(faces_of_plane):
        idx = np.unique(hull.simplices[simplices])
        n = plane_rows[k][:3]
        p = points[idx]
        c = p.mean(axis=0)
        u, v = plane_basis(n)
        ang = np.arctan2((p - c) @ v, (p - c) @ u)
        order = idx[np.argsort(ang)]
        faces.append(remap[order])
    # drop vertices lying on a face edge (collinear): keep only corners
    clean = []
    for f in faces:
        keep = []
        m = len(f)
        for i in range(m):
            a, b, c = vertices[f[i - 1]], vertices[f[i]], vertices[f[(i + 1) % m]]
            if np.linalg.norm(np.cross(b - a, c - b)) > TOL.hull_collinear * scale**2:
                keep.append(f[i])
        if len(keep) >= 3:
            clean.append(keep)
    used2 = np.unique(np.concatenate([np.asarray(f) for f in clean]))
    remap2 = -np.ones(len(vertices), dtype=np.int64)
    remap2[used2] = np.arange(len(used2))
    return ConvexPolyhedron.from_faces(vertices[used2], [remap2[np.asarray(f)] for f in clean])


def _weld(points: Float[NDArray, "N 3"], tol: float) -> Float[NDArray, "M 3"]:
    """`points` without those closer than `tol` to an earlier one.

    A corner given twice (the faces of a clipped solid share their corners,
    and rounding can move the copies an ulp apart) makes qhull emit a
    zero-area facet through both copies, and a face that holds both loses the
    corner to the collinear test of `hull_polyhedron`.
    """
    pairs = pairs_within(points, tol)
    if not len(pairs):
        return points
    drop = np.zeros(len(points), dtype=bool)
    for i, j in pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]:
        if not drop[i]:
            drop[j] = True
    return points[~drop]


def plane_basis(normal: Float[NDArray, " 3"]) -> tuple[Float[NDArray, " 3"], Float[NDArray, " 3"]]:
    """Two unit vectors u, v with (u, v, normal) right-handed."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(helper, n)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    return u, v


def polygon_normal(vertices: Float[NDArray, "m 3"]) -> Float[NDArray, " 3"]:
    """Unit normal by Newell's method: the side from which the vertices run counter-clockwise."""
    p = np.asarray(vertices, dtype=np.float64)
    c = p - p.mean(axis=0)
    n = np.cross(c, np.roll(c, -1, axis=0)).sum(axis=0)
    length = np.linalg.norm(n)
    if not length > 0.0:
        raise GeometryError("the polygon has no area")
    return n / length


def polygon_area(vertices: Float[NDArray, "m 3"]) -> float:
    p = np.asarray(vertices, dtype=np.float64)
    if len(p) < 3:
        return 0.0
    c = p - p.mean(axis=0)
    return 0.5 * float(np.linalg.norm(np.cross(c, np.roll(c, -1, axis=0)).sum(axis=0)))


def polygon_plane_deviation(vertices: Float[NDArray, "m 3"]) -> float:
    """Largest distance of a vertex from the polygon's Newell plane."""
    p = np.asarray(vertices, dtype=np.float64)
    n = polygon_normal(p)
    return float(np.max(np.abs((p - p.mean(axis=0)) @ n)))


def polygon_is_convex(vertices: Float[NDArray, "m 3"], rel_tol: float = TOL.convex_turn) -> bool:
    """True if every turn goes the same way round the Newell normal (no reflex corner)."""
    p = np.asarray(vertices, dtype=np.float64)
    n = polygon_normal(p)
    e = np.roll(p, -1, axis=0) - p
    turns = np.cross(e, np.roll(e, -1, axis=0)) @ n
    scale = float(np.max(np.linalg.norm(e, axis=1))) ** 2
    if np.any(np.linalg.norm(e, axis=1) <= rel_tol * np.sqrt(scale)):
        return False
    return bool(np.all(turns > -rel_tol * scale))


def clip_polygon(polygon: Float[NDArray, "m 3"], plane: Float[NDArray, " 4"]) -> Float[NDArray, "k 3"] | None:
    """The part of a convex polygon with F(plane, x) <= 0 (Sutherland-Hodgman), or None.

    (m, 3) in, (k, 3) out; the clipping itself is `_polyclip.clip_by_values`,
    the package's one Sutherland-Hodgman.
    """
    p = np.asarray(polygon, dtype=np.float64)
    s = p @ plane[:3] + plane[3]
    if np.all(s <= 0.0):
        return p
    if np.all(s >= 0.0):
        return None
    out, count = clip_by_values(p[None], np.array([len(p)]), s[None])
    return out[0, : count[0]] if count[0] >= 3 else None


def inside_polygon(
    points: Float[NDArray, "N 3"], polygon: Float[NDArray, "m 3"], normal: Float[NDArray, " 3"], tol: float
) -> Bool[NDArray, " N"]:
    """(N,) bool: points (near the polygon's plane) inside the closed convex polygon, within tol.

    polygon: (m, 3), counter-clockwise about the unit `normal`; tol in metres,
    measured in the plane from each edge's line.  The one test of "this point
    is in that polygon" for patches on faces, targets on faces and ray hits
    in patches.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    edges = np.roll(polygon, -1, axis=0) - polygon
    inward = np.cross(normal, edges)
    inward /= np.linalg.norm(inward, axis=1, keepdims=True)
    depth = np.einsum("ek,nek->ne", inward, p[:, None, :] - polygon[None, :, :])
    return np.all(depth >= -tol, axis=1)


def points_inside(
    points: Float[NDArray, "N 3"], planes: Float[NDArray, "F 4"], margin: float = 0.0
) -> NDArray:
    """(N,) bool: F(S, P) < -margin for every face plane (strictly inside by `margin`)."""
    return np.all(points @ planes[:, :3].T + planes[:, 3] < -margin, axis=1)


def ray_polyhedron_hits(
    planes: Float[NDArray, "F 4"],
    origins: Float[NDArray, "N 3"],
    directions: Float[NDArray, "N 3"],
    *,
    from_inside: bool,
) -> tuple[Float[NDArray, " N"], Int[NDArray, " N"]]:
    """Cyrus-Beck against one convex polyhedron: (t, face) of the face each ray ``o + t d`` sees.

    Seen from outside, a ray sees the face where it enters the polyhedron;
    from inside (``from_inside``, the room), the face where it leaves it.
    t = inf where the ray misses (t may be negative: the caller decides what
    lies ahead).
    """
    normals = planes[:, :3]
    side = origins @ normals.T + planes[:, 3]  # (k, F): F(S, o), > 0 outside
    den = directions @ normals.T
    # double where: never divide by an exact zero
    t = -side / np.where(den != 0.0, den, 1.0)
    t_enter = np.where(den < 0.0, t, -np.inf)
    t_leave = np.where(den > 0.0, t, np.inf)
    f_in, f_out = np.argmax(t_enter, axis=1), np.argmin(t_leave, axis=1)
    rows = np.arange(len(origins))
    t_in, t_out = t_enter[rows, f_in], t_leave[rows, f_out]
    # parallel to a plane and outside it: the ray never enters the polyhedron
    never = np.any((den == 0.0) & (side > 0.0), axis=1)
    ok = (t_in < t_out) & ~never
    if from_inside:
        return np.where(ok, t_out, np.inf), f_out
    return np.where(ok, t_in, np.inf), f_in


def segments_blocked(
    starts: Float[NDArray, "N 3"], ends: Float[NDArray, "N 3"], planes: Float[NDArray, "F 4"], margin: float = 0.0
) -> NDArray:
    """(N,) bool: the open segment start->end passes through the interior of the polyhedron.

    The polyhedron is shrunk by `margin` first, so that segments that only
    graze its surface (or start or end on it) count as unblocked.
    """
    d = ends - starts
    num = -(starts @ planes[:, :3].T + planes[:, 3] + margin)  # (N, F): >0 where start is inside plane
    den = d @ planes[:, :3].T  # (N, F)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / den
    entering = den < 0.0
    leaving = den > 0.0
    t_in = np.max(np.where(entering, t, 0.0), axis=1, initial=0.0)
    t_out = np.min(np.where(leaving, t, 1.0), axis=1, initial=1.0)
    parallel_outside = np.any((den == 0.0) & (num <= 0.0), axis=1)
    return (t_in < t_out) & ~parallel_outside
