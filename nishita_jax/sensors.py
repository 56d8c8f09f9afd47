"""Sensors and grid points: where they are, and how they read the mesh.

A sensor gathers its indirect illuminance from every mesh point it can see,
with the same form factors as the mesh itself (exact near field included): a
final gather, exact for the mesh's radiosities.  A grid point that lies on a
meshed face reads that face's indirect illuminance by bilinear interpolation
of the face's mesh points (the paper's eqs. 11-13), which costs 4 products
instead of n; any other grid point (in the air, on a face of reflectance 0, on
a covered part, in a cell with a corner missing, or within `NEAR_SURFACE_CELLS`
mesh widths of another surface) gathers like a sensor.  Both are linear maps
computed once from the geometry.

Why sensors gather: the indirect illuminance is not bilinear within a cell
where the hemisphere changes fast, at the foot of a solid.  In the day room a
desk-top sensor 5 cm from a terminal read 8 % high by interpolation (at a
0.12 m mesh; 4 % at 0.25 m) and 0.3 % off by the gather, against Mitsuba 3
and against a Monte Carlo gather of nishita-jax's own mesh values; the RMS
over the room's 31 sensors fell from 1.9 % to 0.55 %.  The same holds for
grid points next to another surface (a floor point beside a desk, a wall point
in a room corner), which is where nearly all of the lookup's error lies: on the
W2 surfaces of the bench at a 0.12 m mesh, the 11 % of points within one mesh
width of another surface had 0.86 % RMS error by the lookup and 0.43 % by the
gather, the others 0.24 % either way.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Sequence

import numpy as np

from ._tolerance import TOL
from ._types import Bool, Float, Int, NDArray
from .gather import mesh_gather_matrix, visible_fraction
from .lights import DirectResult, direct_illuminance
from .volumes import VolumeStore
from .linear import LINEAR_REACH, linear_near_field
from .geometry import inside_polygon, points_inside
from .mesh import Mesh, interpolation_cells, interpolation_weights, mesh_face_of
from .scene import Scene, Surface
from .visibility import Occluders, visibility_to_points

__all__ = ["NEAR_SURFACE_CELLS", "TargetLight", "Targets", "scene_targets", "target_light", "targets_on_faces", "target_weights", "near_other_surface"]

#: a grid point closer than this many mesh widths (of its face) to another
#: surface gathers instead of interpolating (see the module docstring).  One
#: width already takes nearly all of the gain (0.365 % -> 0.271 % RMS over the
#: W2 subset at 0.12 m); 1.5 keeps a margin for points beside a solid's corner.
NEAR_SURFACE_CELLS = 1.5


@dataclasses.dataclass(frozen=True, eq=False)
class Targets:
    """Sensors then grid points (grid by grid, i along u fastest): the rows of the CSV."""

    names: tuple[str, ...]
    points: Float[NDArray, "T 3"]
    normals: Float[NDArray, "T 3"]
    n_sensors: int
    grid_slices: tuple[tuple[str, slice], ...]


def scene_targets(scene: Scene, *, read: bool = True) -> Targets:
    """The sensors, then each grid's points: the rows of the CSV and of every export.

    Normals are unit vectors (`Sensor` and `Grid` normalise theirs).  With
    read False, none: for a job that reads no target (a picture).
    """
    if not read:
        return Targets((), np.zeros((0, 3)), np.zeros((0, 3)), 0, ())
    names = [s.name for s in scene.sensors]
    # arrays per grid, joined once: a grid of millions of points is not a list of rows
    pts = [np.asarray([s.position for s in scene.sensors], dtype=np.float64).reshape(-1, 3)]
    nrm = [np.asarray([s.normal for s in scene.sensors], dtype=np.float64).reshape(-1, 3)]
    slices = []
    start = len(names)
    for g in scene.grids:
        p = g.points()
        names.extend([f"{g.name}[{i},{j}]" for i, j in g.indices().tolist()])
        pts.append(p)
        nrm.append(np.broadcast_to(np.asarray(g.normal, dtype=np.float64), p.shape))
        slices.append((g.name, slice(start, start + len(p))))
        start += len(p)
    return Targets(
        names=tuple(names),
        points=np.concatenate(pts).astype(np.float64, copy=False),
        normals=np.concatenate(nrm).astype(np.float64, copy=False),
        n_sensors=len(scene.sensors),
        grid_slices=tuple(slices),
    )


@dataclasses.dataclass(frozen=True, eq=False)
class TargetLight:
    """The targets and their direct light, which no mesh changes: one per `pipeline.prepare`, for all its passes;
    store: the sources' shadow volumes built for it, which every pass's direct light uses again."""

    targets: Targets
    direct: DirectResult
    seconds: float
    store: VolumeStore

    def charged(self, seconds: dict[str, float]) -> dict[str, float]:
        """A pass's seconds with this direct light's added to its direct stage."""
        return {**seconds, "direct": seconds.get("direct", 0.0) + self.seconds}


def target_light(scene: Scene, *, read: bool) -> TargetLight:
    """Direct illuminance with shadows (Appendix) at the targets (none unless `read`, `scene_targets`)."""
    t0 = time.perf_counter()
    targets = scene_targets(scene, read=read)
    _, owner, _ = targets_on_faces(scene, None, targets)
    occluders = [s.polyhedron for s in scene.solids]
    store = VolumeStore.spanning(occluders, scene.length_scale)
    direct = direct_illuminance(targets.points, targets.normals, scene.lights, occluders, owner=owner,
                                length_scale=scene.length_scale, shadows=scene.solve.shadows, store=store)
    return TargetLight(targets, direct, time.perf_counter() - t0, store)


def targets_on_faces(scene: Scene, mesh: Mesh | None, targets: Targets) -> tuple[Int[NDArray, " T"], Int[NDArray, " T"], Bool[NDArray, " T"]]:
    """(mesh face index or -1, owner solid or -1, covered) of each target: a target lies on a
    face when it is on the face's plane and inside its polygon (within ``TOL.on_face``)
    and its normal looks the same way as the face's receiving side.  Without a mesh
    every mesh face index is -1 (the owners and covers are the geometry's alone).

    A target that looks into a solid (the floor under a desk, a sensor facing
    into a desk top) is `covered`: no light reaches it, and it must not
    interpolate the uncovered mesh points nearby.
    """
    T = len(targets.points)
    face = -np.ones(T, dtype=np.int64)
    owner = -np.ones(T, dtype=np.int64)
    tol = TOL.on_face * scene.length_scale
    offset = 1 if scene.room is not None else 0
    offsets = scene.face_offsets()
    lifted = targets.points + TOL.covered_lift * scene.length_scale * targets.normals
    covered = np.zeros(T, dtype=bool)
    for solid in scene.solids:
        covered |= points_inside(lifted, solid.polyhedron.planes)
    for s_idx, surface in enumerate(scene.surfaces):
        poly = surface.polyhedron
        sign = -1.0 if surface.is_room else 1.0
        for k in range(len(poly.faces)):
            n = sign * poly.planes[k, :3]
            dist = (targets.points - poly.vertices[poly.faces[k][0]]) @ n
            cand = (np.abs(dist) <= tol) & (targets.normals @ n > 1.0 - TOL.same_side)
            if not cand.any():
                continue
            inside = cand & inside_polygon(targets.points, poly.face_polygon(k), poly.planes[k, :3], tol)
            if not inside.any():
                continue
            if s_idx >= offset:
                owner[inside] = s_idx - offset
            rows = np.flatnonzero(inside & ~covered)
            if mesh is not None:
                face[rows] = mesh_face_of(mesh, np.full(len(rows), offsets[s_idx] + k), targets.points[rows])
    return face, owner, covered


def _at_node(mesh: Mesh, idx: Int[NDArray, "... 4"]) -> Bool[NDArray, "... 4"]:
    """idx (..., 4) point indices (-1: none): the point exists and stands at its own node."""
    safe = np.maximum(idx, 0)
    grids = mesh.faces
    f = mesh.face[safe]
    origin = np.array([g.origin for g in grids])[f]
    eu = np.array([g.eu * g.wu for g in grids])[f]
    ev = np.array([g.ev * g.wv for g in grids])[f]
    node = origin + mesh.node[safe][..., :1] * eu + mesh.node[safe][..., 1:] * ev
    size = np.array([max(g.wu, g.wv) for g in grids])[f]
    return (idx >= 0) & (np.linalg.norm(mesh.points[safe] - node, axis=-1) <= TOL.at_node * size)


def off_edges(surfaces: Sequence[Surface], points: Float[NDArray, "T 3"], normals: Float[NDArray, "T 3"], *,
              length_scale: float) -> Float[NDArray, "T 3"]:
    """`points` moved ``TOL.edge_step`` of the length scale off every face plane through them but their own.

    A point exactly on an edge lies in the plane of the adjacent face, which
    it then sees edge-on: the gather's exact factor of that face is 0 there
    and jumps to its full value a micron away (a floor sensor in a room corner
    read 97 lux instead of 148).  The step goes to the free side of each such
    plane (into the room, out of a solid), where the limit is taken.
    """
    pts = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    tol = TOL.on_surface * length_scale
    move = np.zeros_like(pts)
    for surf in surfaces:
        planes = surf.polyhedron.planes
        f = pts @ planes[:, :3].T + planes[:, 3]
        # a face's plane counts only where the point is on the surface itself (for a
        # solid: not outside it), not where the plane merely extends through it
        on = np.all(f <= tol, axis=1, keepdims=True)
        through = on & (np.abs(f) <= tol) & (np.abs(nrm @ planes[:, :3].T) < 1.0 - TOL.parallel_normal)
        free = -planes[:, :3] if surf.is_room else planes[:, :3]
        move += through.astype(np.float64) @ free
    return pts + TOL.edge_step * length_scale * move


def near_other_surface(surfaces: Sequence[Surface], points: Float[NDArray, "T 3"], reach: Float[NDArray, " T"], *,
                       length_scale: float) -> Bool[NDArray, " T"]:
    """Is each point closer than `reach` to a surface other than the one(s) it lies on?

    The distance to a convex solid is bounded below by its largest plane
    distance, and a point inside the convex room is as far from a face as from
    its plane, so the test errs only towards "near" (beside a solid's corner),
    which costs a gather and nothing in accuracy.
    """
    pts = np.asarray(points, dtype=np.float64)
    tol = TOL.on_face * length_scale
    near = np.zeros(len(pts), dtype=bool)
    for surf in surfaces:
        planes = surf.polyhedron.planes
        f = pts @ planes[:, :3].T + planes[:, 3]
        if surf.is_room:
            d = -f
            d = np.where(np.abs(d) <= tol, np.inf, d)  # the face it lies on (and, on an edge, its neighbour)
            near |= d.min(axis=1) < reach
        else:
            d = f.max(axis=1)
            near |= (np.abs(d) > tol) & (d < reach)
    return near


def target_weights(mesh: Mesh, positions: Float[NDArray, "n 3"], targets: Targets, target_face: Int[NDArray, " T"],
                   covered: Bool[NDArray, " T"], occluders: Occluders, *, length_scale: float, shadows: bool = True,
                   gather_sensors: bool = True, surfaces: Sequence[Surface] | None = None
                   ) -> tuple[Int[NDArray, "T 4"], Float[NDArray, "T 4"], Int[NDArray, " Tg"], Float[NDArray, "Tg n"]]:
    """The two linear maps from mesh values to target indirect illuminance.

    Returns (index (T,4), weight (T,4)): bilinear weights on the indirect
    illuminance of the mesh points, zero rows for gathered targets; and
    (gather_targets (Tg,), rows (Tg, n)): for the sensors (unless
    gather_sensors=False, the paper's lookup) and the grid points off the
    meshed faces or next to another surface, indirect = rows @ (rho * E)
    over the mesh points they see.
    """
    T = len(targets.points)
    idx = np.zeros((T, 4), dtype=np.int64)
    w = np.zeros((T, 4))
    on_face = target_face >= 0
    if gather_sensors:
        # a sensor is one point, read once per evaluation: the final gather costs
        # n products, not 4, and is exact for the mesh's radiosities where
        # the bilinear lookup is not (at the foot of a solid the indirect falls
        # within a cell: +8 % at a desk top 5 cm from a terminal, bilinear)
        on_face[: targets.n_sensors] = False
    if on_face.any() and surfaces is not None:
        rows = np.flatnonzero(on_face)
        grids = mesh.faces
        size = np.array([max(g.wu, g.wv) for g in grids])[target_face[rows]]
        near = near_other_surface(surfaces, targets.points[rows], NEAR_SURFACE_CELLS * size, length_scale=length_scale)
        on_face[rows[near]] = False
    if on_face.any():
        # eq. (11) needs all four corners of the subsurface at their nodes; where
        # one is missing or was moved off its node (covered by a solid, or dark)
        # the interpolation would extrapolate across the gap: gather instead
        rows = np.flatnonzero(on_face)
        corners, _, _ = interpolation_cells(mesh, target_face[rows], targets.points[rows])
        on_face[rows[~np.all(_at_node(mesh, corners), axis=1)]] = False
    if on_face.any():
        idx[on_face], w[on_face] = interpolation_weights(mesh, target_face[on_face], targets.points[on_face])
    gather_targets = np.nonzero(~on_face)[0]
    if len(gather_targets) and mesh.n:
        at = targets.points[gather_targets]
        if surfaces is not None:
            at = off_edges(surfaces, at, targets.normals[gather_targets], length_scale=length_scale)
        if shadows:
            visible = visibility_to_points(occluders, at, positions, mesh.normals, length_scale=length_scale)
            boundary, fraction = visible_fraction(occluders, at, mesh, visible, length_scale=length_scale)
        else:
            visible = np.ones((len(gather_targets), mesh.n), dtype=bool)
            boundary, fraction = np.zeros_like(visible), visible.astype(np.float64)
        hidden = covered[gather_targets, None]
        seen = (visible | boundary) & ~hidden
        rows = mesh_gather_matrix(at, targets.normals[gather_targets], mesh, seen)
        rows *= np.where(boundary, fraction, 1.0)
        rows = linear_near_field(rows, at, targets.normals[gather_targets], mesh, seen, occluders if shadows else None,
                                 length_scale=length_scale, c=LINEAR_REACH)
    else:
        rows = np.zeros((len(gather_targets), mesh.n))
    return idx, w, gather_targets, rows
