"""Rays of the camera and the nearest surface each meets (render's hidden-surface removal).

A pinhole camera's rays, a regular sub-grid per pixel, and Cyrus-Beck
against the scene's convex polyhedra held as plane sets
(`ConvexPolyhedron.planes`): a ray ``o + t d`` meets the half-space
``F(S, P) <= 0`` of plane ``S`` for ``t`` beyond (``d . n < 0``, *entering*)
or before (``d . n > 0``, *leaving*) ``t_S = -F(S, o) / (d . n)``; it is
inside a convex polyhedron for ``max(entering t) < t < min(leaving t)``.  A
solid is seen from outside, at its entry point; the room from inside, at its
exit point, so a camera outside the room looks through the near walls into
it (back-face culling).  The nearest of these over all surfaces is the
visible point.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from ._types import Float, Int, NDArray
from .errors import ArgumentError
from .geometry import ray_polyhedron_hits
from .scene import Camera, Surface, face_offsets

__all__ = ["Hit", "camera_rays", "cast_rays", "DEFAULT_CHUNK"]

#: rays per chunk: bounds the (rays x planes) work arrays to tens of MB.
DEFAULT_CHUNK = 1 << 16
#: rays `cast_rays` works on at once, whatever its chunk
_CAST_BLOCK = 1 << 14


@dataclasses.dataclass(frozen=True, eq=False)
class Hit:
    """The nearest surface point along each ray.

    t:           (N,) float, distance along the unit direction; inf for a miss
    point:       (N, 3) float, the hit point (zeros for a miss)
    normal:      (N, 3) float, the receiving-side unit normal: outward for a
                 solid, inward for the room (zeros for a miss)
    surface:     (N,) int, index into the surfaces cast against, -1 for a miss
    face:        (N,) int, face index in that polyhedron, -1 for a miss
    global_face: (N,) int, offsets[surface] + face (see
                 `nishita_jax.scene.face_offsets`), -1 for a miss
    """

    t: Float[NDArray, " N"]
    point: Float[NDArray, "N 3"]
    normal: Float[NDArray, "N 3"]
    surface: Int[NDArray, " N"]
    face: Int[NDArray, " N"]
    global_face: Int[NDArray, " N"]

    @property
    def hit(self) -> NDArray:
        """(N,) bool: the ray met a surface."""
        return self.surface >= 0


# ---------------------------------------------------------------------------
# rays


def _subgrid(samples: int) -> tuple[int, int]:
    """Columns x rows of the per-pixel sample grid: the most nearly square factorisation."""
    rows = max(r for r in range(1, int(np.sqrt(samples)) + 1) if samples % r == 0)
    return samples // rows, rows


def _camera_frame(camera: Camera) -> tuple[NDArray, NDArray, NDArray]:
    eye = np.asarray(camera.eye, dtype=np.float64)
    forward = np.asarray(camera.target, dtype=np.float64) - eye
    length = np.linalg.norm(forward)
    if not (np.all(np.isfinite(forward)) and length > 0.0):
        raise ArgumentError("camera: eye and target must be distinct finite points")
    forward = forward / length
    right = np.cross(forward, np.asarray(camera.up, dtype=np.float64))
    rlength = np.linalg.norm(right)
    if not (np.isfinite(rlength) and rlength > 1e-9):
        raise ArgumentError("camera: up must not be parallel to the view direction (target - eye)")
    right = right / rlength
    return forward, right, np.cross(right, forward)


def camera_rays(camera: Camera, samples: int, pixels: Int[NDArray, " P"] | None = None
                ) -> tuple[Float[NDArray, "R 3"], Float[NDArray, "R 3"]]:
    """Pinhole rays, R = height * width * samples, pixel-major.

    Ray ``(r * width + c) * samples + s`` goes through sample ``s`` of the
    pixel in row ``r`` (0 at the top) and column ``c`` (0 at the left).  The
    field of view ``camera.fov`` (degrees) spans the image's width; pixels are
    square.  The samples of a pixel sit at the centres of a regular
    ``k x m`` sub-grid (``k * m = samples``, as square as possible): one
    sample is the pixel's centre when k and m are odd.  Directions are unit
    vectors.  With `pixels` (indices ``r * width + c``), the rays of those
    pixels only, in that order: R = len(pixels) * samples, the same rays as
    the full set's.

    Returns origins (R, 3) (all the eye) and directions (R, 3).
    """
    samples = int(samples)
    if samples < 1:
        raise ArgumentError(f"samples must be a positive integer, got {samples}")
    width, height = int(camera.width), int(camera.height)
    if width < 1 or height < 1:
        raise ArgumentError(f"camera: width and height must be positive, got {width} x {height}")
    if not 0.0 < float(camera.fov) < 180.0:
        raise ArgumentError(f"camera: fov must lie strictly between 0 and 180 degrees, got {camera.fov}")
    forward, right, up = _camera_frame(camera)
    half = np.tan(np.radians(float(camera.fov)) / 2.0)
    k, m = _subgrid(samples)
    ox = (np.arange(samples) % k + 0.5) / k
    oy = (np.arange(samples) // k + 0.5) / m
    if pixels is None:
        col = np.arange(width)[None, :, None] + ox[None, None, :]
        row = np.arange(height)[:, None, None] + oy[None, None, :]
    else:
        pixels = np.asarray(pixels, dtype=np.int64)
        col = (pixels % width)[:, None] + ox[None, :]
        row = (pixels // width)[:, None] + oy[None, :]
    sx = (2.0 * col / width - 1.0) * half
    sy = (1.0 - 2.0 * row / height) * half * (height / width)
    sx, sy = np.broadcast_arrays(sx, sy)
    d = forward + sx.reshape(-1, 1) * right + sy.reshape(-1, 1) * up
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.broadcast_to(np.asarray(camera.eye, dtype=np.float64), d.shape).copy()
    return o, d


# ---------------------------------------------------------------------------
# ray casting


def _miss(n: int) -> Hit:
    return Hit(
        t=np.full(n, np.inf),
        point=np.zeros((n, 3)),
        normal=np.zeros((n, 3)),
        surface=np.full(n, -1, dtype=np.int64),
        face=np.full(n, -1, dtype=np.int64),
        global_face=np.full(n, -1, dtype=np.int64),
    )


def _bounding_spheres(surfaces: Sequence[Surface]) -> tuple[NDArray, NDArray]:
    centres = np.array([s.polyhedron.vertices.mean(axis=0) for s in surfaces])
    radii = np.array([np.linalg.norm(s.polyhedron.vertices - c, axis=1).max() for s, c in zip(surfaces, centres)])
    return centres, radii


def cast_rays(
    surfaces: Sequence[Surface],
    origins: Float[NDArray, "N 3"],
    directions: Float[NDArray, "N 3"],
    *,
    t_min: float = 0.0,
    chunk: int = DEFAULT_CHUNK,
) -> Hit:
    """The nearest visible surface point along each ray ``o + t d``, t > t_min.

    surfaces:   the room (``is_room``, seen from inside, hit where the ray
                leaves it) and the solids (seen from outside, hit where the ray
                enters them), in the order global faces are numbered
    origins:    (N, 3) float
    directions: (N, 3) float, need not be unit (t is then in units of |d|)

    A ray that starts inside a solid never hits that solid (it would only
    see its faces from behind); a ray that meets nothing is a miss (t = inf,
    indices -1).  Polyhedra are closed sets: a ray running in the plane of a
    face hits the next face at its edge.  Where two surfaces are hit at the
    same t, the first in the sequence wins.  Hit points are projected onto
    the plane of the face they lie on.

    Each solid is tested only against the rays that pass through its
    bounding sphere, so the cost grows with the rays that come near it.
    """
    origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    directions = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    if origins.shape != directions.shape:
        raise ArgumentError(f"origins {origins.shape} and directions {directions.shape} differ in shape")
    n = len(origins)
    if not surfaces or n == 0:
        return _miss(n)
    offsets = face_offsets(surfaces)
    planes = np.concatenate([s.polyhedron.planes for s in surfaces])
    plane_surface = np.repeat(np.arange(len(surfaces)), np.diff(offsets))
    flip = np.where(np.array([s.is_room for s in surfaces])[plane_surface], -1.0, 1.0)
    centres, radii = _bounding_spheres(surfaces)
    t = np.full(n, np.inf)
    gf = np.full(n, -1, dtype=np.int64)
    # at most _CAST_BLOCK at once: a picture's 65,536-ray chunks cast 1.5x slower (fresh pages), same hits
    chunk = max(1, min(int(chunk), _CAST_BLOCK))
    solid = ~np.array([s.is_room for s in surfaces])
    # relative to the scene's middle, so that far-off coordinates lose no digits in the cull
    ref = centres.mean(axis=0)
    centres = centres - ref
    cc = np.einsum("ij,ij->i", centres, centres)
    r2 = (radii * (1.0 + 1e-6)) ** 2  # generous: the cull must never drop a hit
    for lo in range(0, n, chunk):
        sl = slice(lo, min(n, lo + chunk))
        o, d = origins[sl], directions[sl]
        t_best, g_best = t[sl], gf[sl]  # views: updated in place
        orel = o - ref
        # bounding-sphere cull of all solids at once, by dot products only:
        # |c - o|^2, (c - o).d and the squared distance of c from the ray's line
        dd = np.einsum("ij,ij->i", d, d)
        occ = cc[None, :] - 2.0 * (orel @ centres.T) + np.einsum("ij,ij->i", orel, orel)[:, None]
        along = d @ centres.T - np.einsum("ij,ij->i", orel, d)[:, None]
        miss2 = occ - along**2 / np.where(dd > 0.0, dd, 1.0)[:, None]
        near = ((miss2 <= r2[None, :]) & ((along > 0.0) | (occ <= r2[None, :])) & (dd > 0.0)[:, None]).T
        for s, surf in enumerate(surfaces):
            idx = np.flatnonzero(near[s]) if solid[s] else np.arange(len(o))
            if not len(idx):
                continue
            th, fh = ray_polyhedron_hits(surf.polyhedron.planes, o[idx], d[idx], from_inside=surf.is_room)
            better = (th > t_min) & (th < t_best[idx])
            t_best[idx[better]] = th[better]
            g_best[idx[better]] = offsets[s] + fh[better]
    hit = gf >= 0
    t = np.where(hit, t, np.inf)
    g = np.where(hit, gf, 0)
    surface = np.where(hit, plane_surface[g], -1)
    face = np.where(hit, g - offsets[:-1][np.where(hit, surface, 0)], -1)
    point = np.where(hit[:, None], origins + np.where(hit, t, 0.0)[:, None] * directions, 0.0)
    plane = planes[g]
    # back onto the face's plane: the rounding of o + t d is off it by ~|o| eps
    off_plane = np.einsum("ij,ij->i", point, plane[:, :3]) + plane[:, 3]
    point = np.where(hit[:, None], point - off_plane[:, None] * plane[:, :3], 0.0)
    normal = np.where(hit[:, None], flip[g][:, None] * plane[:, :3], 0.0)
    return Hit(t=t, point=point, normal=normal, surface=surface, face=face, global_face=gf)
