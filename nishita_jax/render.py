"""The camera's view: hidden-surface removal and illuminance at every pixel.

Steps (7) and (8) of the paper's procedure (§2), and §3.5.  The paper scans
the screen after sorting faces by priority (refs. [10, 11]); here every pixel
is one or more rays from a pinhole camera, cast against the scene's convex
polyhedra held as plane sets (`ConvexPolyhedron.planes`).  A ray
``o + t d`` meets the half-space ``F(S, P) <= 0`` of plane ``S`` for ``t``
beyond (``d . n < 0``, *entering*) or before (``d . n > 0``, *leaving*)
``t_S = -F(S, o) / (d . n)``; the ray is inside a convex polyhedron for
``max(entering t) < t < min(leaving t)`` (Cyrus-Beck).  A solid is seen from
outside, at its entry point (the face that gives the largest entering t); the
room is seen from inside, at its exit point (the face that gives the smallest
leaving t), so a camera outside the room looks through the near walls into it
(back-face culling).  The nearest of these over all surfaces is the visible
point.  Everything is vectorised over rays, in chunks that bound memory.

At each visible point the illuminance is

* direct: exact, with umbrae and penumbrae, from every light (the paper's
  Appendix), by `nishita_jax.lights.direct_illuminance` (or the function
  passed as ``direct_fn``);
* indirect: bilinear interpolation of the interreflected illuminance solved
  at the mesh points of the face it lies on (eqs. 11-13), by
  `nishita_jax.mesh.interpolation_weights`.  A face that carries no mesh
  points (reflectance 0, or fully covered) gets indirect illuminance 0: it
  reflects nothing, so its luminance is 0 anyway, but the illuminance view
  then shows its direct part only.

The luminance of a Lambertian surface is ``rho E / pi`` (cd/m²), with rho of
the face's material or of the patch the point lies in; where a sample sees an
area or polyhedron source in front of (or flush with) the surface, the
source's own luminance is added (so luminaires show in the luminance view;
the illuminance views show the surface behind them).  A pixel is the mean
of its samples (a regular sub-grid: supersampling for anti-aliasing); a
sample that meets nothing contributes 0.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from typing import Any, Callable, Sequence

import numpy as np

from ._tolerance import TOL
from ._types import Float, Int, NDArray
from .errors import ArgumentError
from .geometry import inside_polygon, polygon_normal, ray_polyhedron_hits
from .lights import Light
from .scene import Camera, Scene, Surface, face_offsets

__all__ = [
    "Hit",
    "Picture",
    "VIEWS",
    "camera_rays",
    "cast_rays",
    "face_reflectance",
    "interpolate_indirect",
    "emitted_luminance",
    "render",
]

#: the views `render` composes, and that `pictures.write_image` writes as 8-bit.
VIEWS = ("luminance", "illuminance", "panels")

#: rays per chunk: bounds the (rays x planes) work arrays to tens of MB.
DEFAULT_CHUNK = 1 << 16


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


@dataclasses.dataclass(frozen=True, eq=False)
class Picture:
    """A rendered view; every array is (H, W) unless said otherwise.

    luminance:   cd/m², rho E / pi averaged over the pixel's samples, plus
                 the luminance of any area or polyhedron source they see
    illuminance: lux, direct + indirect
    direct:      lux, direct with shadows
    indirect:    lux, interpolated interreflection (0 on faces without mesh points)
    face_id:     int, the global face seen by most of the pixel's samples, -1 none
    depth:       m, mean distance from the eye to the points the samples hit
                 (along the ray, not along the view axis), 0 where none
    unshadowed:  lux, direct and indirect both computed without shadows (the
                 lower-left panel of Fig. 5e); None unless render was given
                 ``indirect_unshadowed`` (which the "panels" view needs)
    rgb:         (H', W', 3) float in [0, 1], the composed image of `view`
    view:        "luminance", "illuminance" or "panels"
    metadata:    scene name, camera, samples, colour scale, seconds per stage
    """

    luminance: Float[NDArray, "H W"]
    illuminance: Float[NDArray, "H W"]
    direct: Float[NDArray, "H W"]
    indirect: Float[NDArray, "H W"]
    face_id: Int[NDArray, "H W"]
    depth: Float[NDArray, "H W"]
    rgb: Float[NDArray, "Hp Wp 3"]
    view: str
    metadata: dict
    unshadowed: Float[NDArray, "H W"] | None = None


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


def camera_rays(camera: Camera, samples: int) -> tuple[Float[NDArray, "R 3"], Float[NDArray, "R 3"]]:
    """Pinhole rays, R = height * width * samples, pixel-major.

    Ray ``(r * width + c) * samples + s`` goes through sample ``s`` of the
    pixel in row ``r`` (0 at the top) and column ``c`` (0 at the left).  The
    field of view ``camera.fov`` (degrees) spans the image's width; pixels are
    square.  The samples of a pixel sit at the centres of a regular
    ``k x m`` sub-grid (``k * m = samples``, as square as possible), so one
    sample is the pixel's centre.  Directions are unit vectors.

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
    col = np.arange(width)[None, :, None] + ox[None, None, :]
    row = np.arange(height)[:, None, None] + oy[None, None, :]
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
    chunk = max(1, int(chunk))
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


# ---------------------------------------------------------------------------
# reflectance and indirect light at hit points


def _inside_polygon(points: NDArray, polygon: NDArray, tol: float) -> NDArray:
    """(N,) bool: points (in the polygon's plane) inside the closed convex polygon, within tol (m)."""
    return inside_polygon(points, polygon, polygon_normal(polygon), tol)


def face_reflectance(scene: Scene) -> Float[NDArray, " F"]:
    """Reflectance of every global face of ``scene.surfaces`` (patches not included)."""
    rho = []
    for surf in scene.surfaces:
        for name in surf.face_materials:
            if name not in scene.materials:
                raise ArgumentError(f"materials: no reflectance for {name!r} (surface {surf.name!r})")
            rho.append(float(scene.materials[name]))
    return np.asarray(rho, dtype=np.float64)


def _hit_reflectance(scene: Scene, hit: Hit, face_rho: NDArray) -> NDArray:
    """(N,) reflectance at each hit: its face's, or that of the patch it lies in (on one of
    the patch's faces, within ``TOL.on_face``), the later patch winning where patches overlap."""
    rho = np.where(hit.hit, face_rho[np.where(hit.hit, hit.global_face, 0)], 0.0)
    tol = TOL.on_face * scene.length_scale
    for patch in scene.patches:
        on = np.flatnonzero(np.isin(hit.global_face, patch.faces))
        if len(on):
            inside = _inside_polygon(hit.point[on], patch.vertices, tol)
            rho[on[inside]] = float(scene.materials[patch.material])
    return rho


def _mesh_api() -> Any:
    try:
        from . import mesh as mesh_module
    except ImportError as exc:  # pragma: no cover - until nishita_jax.mesh exists
        raise ArgumentError(f"indirect light needs nishita_jax.mesh ({exc}); pass lookup=") from None
    return mesh_module


def interpolate_indirect(
    mesh: Any,
    values: Float[NDArray, " n"],
    global_face: Int[NDArray, " N"],
    points: Float[NDArray, "N 3"],
    *,
    lookup: Any = None,
) -> Float[NDArray, " N"]:
    """Indirect illuminance at points by eqs. (11)-(13) on their face's mesh.

    mesh:        a `nishita_jax.mesh.Mesh`
    values:      (n,) float, the illuminance at the mesh points
    global_face: (N,) int, the global face each point lies on (-1: none)
    points:      (N, 3) float
    lookup:      provides ``mesh_face_of`` and ``interpolation_weights``
                 (default: `nishita_jax.mesh`)

    Points on a face without mesh points (or on none) get 0.
    """
    api = _mesh_api() if lookup is None else lookup
    values = np.asarray(values, dtype=np.float64)
    global_face = np.asarray(global_face, dtype=np.int64)
    out = np.zeros(len(global_face))
    mf = np.asarray(api.mesh_face_of(mesh, global_face), dtype=np.int64)
    on = np.flatnonzero((global_face >= 0) & (mf >= 0))
    if len(on):
        idx, w = api.interpolation_weights(mesh, mf[on], np.asarray(points)[on])
        out[on] = np.sum(np.asarray(w) * values[np.asarray(idx)], axis=1)
    return out


def emitted_luminance(
    lights: Sequence[Light],
    origins: Float[NDArray, "N 3"],
    directions: Float[NDArray, "N 3"],
    t_surface: Float[NDArray, " N"],
    *,
    length_scale: float,
) -> Float[NDArray, " N"]:
    """Luminance (cd/m²) of the sources the rays see before (or flush with) the surface they hit.

    Each light says what the rays see of it (`Light.seen`): an area source is
    seen from its emitting side, a polyhedron source on the face the ray
    enters; point and linear sources have no area and are never seen.  A
    source flush with a surface (a luminaire in the ceiling) is seen in front
    of it.  Where none is seen: 0.
    """
    origins = np.asarray(origins, dtype=np.float64)
    directions = np.asarray(directions, dtype=np.float64)
    out = np.zeros(len(origins))
    nearest = np.asarray(t_surface, dtype=np.float64) * (1.0 + TOL.flush) + TOL.on_surface * length_scale
    for light in lights:
        seen = light.seen(origins, directions, nearest, length_scale=length_scale)
        out[seen.rows] = seen.luminance
        nearest[seen.rows] = seen.t  # a nearer source hides a farther one
    return out


# ---------------------------------------------------------------------------
# render


def _default_direct() -> Callable[..., Any]:
    try:
        from .lights import direct_illuminance
    except ImportError as exc:  # pragma: no cover - until nishita_jax.shadows exists
        raise ArgumentError(f"direct light needs nishita_jax.shadows ({exc}); pass direct_fn=") from None
    return direct_illuminance


def _pixel_mode(f: NDArray) -> NDArray:
    """The most frequent value along the last axis (first one on ties)."""
    counts = np.zeros(f.shape, dtype=np.int64)
    for j in range(f.shape[-1]):
        counts += f == f[..., j : j + 1]
    return np.take_along_axis(f, np.argmax(counts, axis=-1)[..., None], axis=-1)[..., 0]


def _show_progress(progress: bool | None) -> bool:
    if progress is None:
        try:
            return sys.stderr.isatty()
        except (AttributeError, ValueError):
            return False
    return bool(progress)


def render(
    scene: Scene,
    mesh: Any,
    indirect_at_points: Float[NDArray, " n"] | None,
    *,
    view: str = "luminance",
    samples: int | None = None,
    direct_fn: Callable[..., Any] | None = None,
    progress: bool | None = None,
    indirect_unshadowed: Float[NDArray, " n"] | None = None,
    lookup: Any = None,
    chunk: int = DEFAULT_CHUNK,
    isolux: bool = False,
) -> Picture:
    """Render the scene's camera view.

    scene:               a validated `Scene` with a camera
    mesh:                the `nishita_jax.mesh.Mesh` the interreflection was
                         solved on, or None for direct light only
    indirect_at_points:  (mesh.n,) float, indirect illuminance at the mesh
                         points in lux (None with mesh None)
    view:                the composed ``rgb``: "luminance" (tone mapped),
                         "illuminance" (false colour with legend) or "panels"
                         (Fig. 5e, needs ``indirect_unshadowed``)
    samples:             rays per pixel (default ``scene.camera.samples``)
    direct_fn:           ``f(points, normals, lights, occluders, *, owner,
                         length_scale, shadows) -> obj with .total (N,)``
                         (default `nishita_jax.lights.direct_illuminance`)
    progress:            tqdm bar over ray chunks; None: when stderr is a terminal
    indirect_unshadowed: (mesh.n,) float, indirect illuminance solved without
                         shadow functions; with it the picture also holds
                         ``unshadowed`` = unshadowed direct + this
    lookup:              the mesh lookup functions (default `nishita_jax.mesh`)
    chunk:               rays per chunk (memory bound)
    """
    if view not in VIEWS:
        raise ArgumentError(f"view must be one of {', '.join(VIEWS)}; got {view!r}")
    camera = scene.camera
    if camera is None:
        raise ArgumentError("camera: the scene has no [camera] table to render")
    samples = int(camera.samples if samples is None else samples)
    if view == "panels" and indirect_unshadowed is None:
        raise ArgumentError("view 'panels' needs indirect_unshadowed (the interreflection solved without shadows)")
    if mesh is not None:
        for name, arr in (("indirect_at_points", indirect_at_points), ("indirect_unshadowed", indirect_unshadowed)):
            if arr is None and name == "indirect_at_points":
                raise ArgumentError("indirect_at_points is required when a mesh is given")
            if arr is not None:
                a = np.asarray(arr, dtype=np.float64)
                if a.shape != (mesh.n,) or not np.all(np.isfinite(a)):
                    raise ArgumentError(f"{name} must be {mesh.n} finite values (one per mesh point), got shape {a.shape}")
    direct_fn = _default_direct() if direct_fn is None else direct_fn
    if mesh is not None and lookup is None:
        lookup = _mesh_api()

    t_start = time.perf_counter()
    seconds = {"rays": 0.0, "direct": 0.0, "indirect": 0.0, "shading": 0.0}
    t0 = time.perf_counter()
    origins, directions = camera_rays(camera, samples)
    seconds["rays"] += time.perf_counter() - t0
    surfaces = scene.surfaces
    face_rho = face_reflectance(scene) if surfaces else np.zeros(0)
    occluders = [s.polyhedron for s in scene.solids]
    first_solid = 1 if scene.room is not None else 0
    length_scale = scene.length_scale
    want_free = indirect_unshadowed is not None

    r = len(origins)
    direct = np.zeros(r)
    indirect = np.zeros(r)
    free = np.zeros(r) if want_free else None
    rho = np.zeros(r)
    depth = np.zeros(r)
    gface = np.full(r, -1, dtype=np.int64)
    glow = np.zeros(r)

    starts = range(0, r, max(1, int(chunk)))
    from tqdm.auto import tqdm

    for lo in tqdm(starts, desc="render", unit="chunk", disable=not _show_progress(progress)):
        sl = slice(lo, min(r, lo + chunk))
        t0 = time.perf_counter()
        hit = cast_rays(surfaces, origins[sl], directions[sl], chunk=chunk)
        glow[sl] = emitted_luminance(scene.lights, origins[sl], directions[sl], hit.t, length_scale=length_scale)
        seconds["rays"] += time.perf_counter() - t0
        on = np.flatnonzero(hit.hit)
        idx = lo + on
        gface[sl] = hit.global_face
        depth[idx] = hit.t[on]
        if not len(on):
            continue
        p, nrm = hit.point[on], hit.normal[on]
        owner = np.where(hit.surface[on] >= first_solid, hit.surface[on] - first_solid, -1)
        t0 = time.perf_counter()
        if scene.lights:
            res = direct_fn(p, nrm, scene.lights, occluders, owner=owner, length_scale=length_scale, shadows=True)
            direct[idx] = np.asarray(res.total, dtype=np.float64)
            if want_free:
                # Fig. 5(e) lower left: the same (shadowed) direct light, with the
                # interreflection solved without shadow functions (v_ij = 1)
                free[idx] = direct[idx]
        seconds["direct"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        if mesh is not None:
            gf = hit.global_face[on]
            indirect[idx] = interpolate_indirect(mesh, indirect_at_points, gf, p, lookup=lookup)
            if want_free:
                free[idx] += interpolate_indirect(mesh, indirect_unshadowed, gf, p, lookup=lookup)
        seconds["indirect"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        rho[idx] = _hit_reflectance(scene, hit, face_rho)[on]
        seconds["shading"] += time.perf_counter() - t0

    t0 = time.perf_counter()
    h, w = int(camera.height), int(camera.width)
    shape = (h, w, samples)

    def mean(a: NDArray) -> NDArray:
        return a.reshape(shape).mean(axis=-1)

    total = direct + indirect
    hits = (gface >= 0).reshape(shape)
    nhit = hits.sum(axis=-1)
    pixel_depth = np.where(nhit > 0, depth.reshape(shape).sum(axis=-1) / np.maximum(nhit, 1), 0.0)
    fields = dict(
        luminance=mean(rho * total / np.pi + glow),
        illuminance=mean(total),
        direct=mean(direct),
        indirect=mean(indirect),
        face_id=_pixel_mode(gface.reshape(shape)),
        depth=pixel_depth,
        unshadowed=mean(free) if want_free else None,
    )
    from . import pictures

    rgb, scale = pictures.compose(fields, view, isolux=isolux)
    seconds["compose"] = time.perf_counter() - t0
    seconds["total"] = time.perf_counter() - t_start
    metadata = {
        "scene": scene.name,
        "camera": {
            "eye": [float(x) for x in camera.eye],
            "target": [float(x) for x in camera.target],
            "up": [float(x) for x in camera.up],
            "fov": float(camera.fov),
            "width": w,
            "height": h,
        },
        "samples": samples,
        "view": view,
        "scale": scale,
        "seconds": seconds,
    }
    return Picture(rgb=rgb, view=view, metadata=metadata, **fields)
