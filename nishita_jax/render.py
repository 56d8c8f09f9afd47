"""The camera's view: hidden-surface removal and illuminance at every pixel.

Steps (7) and (8) of the paper's procedure (§2), and §3.5.  The paper scans
the screen after sorting faces by priority (refs. [10, 11]); here every pixel
is one or more rays from a pinhole camera (`nishita_jax.rays`: camera rays and
the nearest surface each meets, by Cyrus-Beck against the convex polyhedra),
vectorised over rays in chunks that bound memory.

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
of its samples (a regular sub-grid: supersampling for anti-aliasing), by
default only where its centre does not stand for it (`nishita_jax.supersample`);
a sample that meets nothing contributes 0.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import os
import time
from typing import Callable, Protocol, Sequence, runtime_checkable

import numpy as np

from ._tolerance import TOL
from .budget import Progress
from .colour import luminance
from ._types import Float, Int, NDArray
from .errors import ArgumentError
from .geometry import inside_polygon, polygon_normal
from . import mesh as mesh_lookup
from . import pictures
from .lights import DirectResult, Light, direct_illuminance
from .volumes import VolumeStore
from .mesh import Mesh
from .rays import DEFAULT_CHUNK, Hit, camera_rays, cast_rays
from .scene import Camera, Scene
from .supersample import EDGES_FROM_RAYS, SUPERSAMPLE, beside, edge_pixels, floors, mixed_pixels

__all__ = [
    "Picture",
    "VIEWS",
    "face_reflectance",
    "interpolate_indirect",
    "emitted_luminance",
    "render",
]

#: the views `render` composes, and that `pictures.write_image` writes as 8-bit.
VIEWS = ("luminance", "illuminance", "panels")

#: ray chunks shaded together (the direct light's per-call work, paid once per 4 chunks:
#: 262 144 samples, about 0.2 GB of work arrays in the exact path; the shadow volumes are
#: built once per picture, in its `VolumeStore`)
SHADE_CHUNKS = 4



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
    luminance_rgb: (H, W, 3) cd/m² per linear sRGB channel where the scene has
                 colour (`nishita_jax.colour`; `luminance` is then its Y), else None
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
    luminance_rgb: Float[NDArray, "H W 3"] | None = None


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


def _hit_reflectance(scene: Scene, hit: Hit, face_rho: NDArray, of_material: Callable[[str], object] | None = None) -> NDArray:
    """(N,) reflectance at each hit: its face's, or that of the patch it lies in (on one of
    the patch's faces, within ``TOL.on_face``), the later patch winning where patches overlap.
    With face_rho (F, 3) and `of_material` a material's (3,) value: (N, 3), per channel."""
    value = (lambda m: float(scene.materials[m])) if of_material is None else of_material
    hit_mask = hit.hit.reshape(hit.hit.shape + (1,) * (face_rho.ndim - 1))
    rho = np.where(hit_mask, face_rho[np.where(hit.hit, hit.global_face, 0)], 0.0)
    tol = TOL.on_face * scene.length_scale
    for patch in scene.patches:
        on = np.flatnonzero(np.isin(hit.global_face, patch.faces))
        if len(on):
            inside = _inside_polygon(hit.point[on], patch.vertices, tol)
            rho[on[inside]] = value(patch.material)
    return rho


def interpolate_indirect(
    mesh: MeshOfLookup,
    values: Float[NDArray, " n"],
    global_face: Int[NDArray, " N"],
    points: Float[NDArray, "N 3"],
    *,
    lookup: MeshLookup | None = None,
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
    api = mesh_lookup if lookup is None else lookup
    values = np.asarray(values, dtype=np.float64)
    global_face = np.asarray(global_face, dtype=np.int64)
    out = np.zeros(len(global_face))
    mf = np.asarray(api.mesh_face_of(mesh, global_face, points), dtype=np.int64)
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
    colours: Float[NDArray, "L 3"] | None = None,
) -> Float[NDArray, " N"] | Float[NDArray, "N 3"]:
    """Luminance (cd/m²) of the sources the rays see before (or flush with) the surface they hit
    (with `colours`, each light's factor per channel: (N, 3), per channel).

    Each light says what the rays see of it (`Light.seen`): an area source is
    seen from its emitting side, a polyhedron source on the face the ray
    enters; point and linear sources have no area and are never seen.  A
    source flush with a surface (a luminaire in the ceiling) is seen in front
    of it.  Where none is seen: 0.
    """
    origins = np.asarray(origins, dtype=np.float64)
    directions = np.asarray(directions, dtype=np.float64)
    out = np.zeros(len(origins)) if colours is None else np.zeros((len(origins), 3))
    nearest = np.asarray(t_surface, dtype=np.float64) * (1.0 + TOL.flush) + TOL.on_surface * length_scale
    for k, light in enumerate(lights):
        seen = light.seen(origins, directions, nearest, length_scale=length_scale)
        out[seen.rows] = seen.luminance if colours is None else np.asarray(seen.luminance)[..., None] * colours[k]
        nearest[seen.rows] = seen.t  # a nearer source hides a farther one
    return out


# ---------------------------------------------------------------------------
# render


def _pixel_mode(f: NDArray) -> NDArray:
    """The most frequent value along the last axis (first one on ties)."""
    counts = np.zeros(f.shape, dtype=np.int64)
    for j in range(f.shape[-1]):
        counts += f == f[..., j : j + 1]
    return np.take_along_axis(f, np.argmax(counts, axis=-1)[..., None], axis=-1)[..., 0]


#: a `Mesh` for the default lookup; for another `MeshLookup`, the mesh type it reads
MeshOfLookup = object


@runtime_checkable
class MeshLookup(Protocol):
    """What the indirect lookup reads of a mesh (`nishita_jax.mesh` provides it; tests pass their own)."""

    def mesh_face_of(self, mesh: Mesh, global_face: Int[NDArray, " N"], points: Float[NDArray, "N 3"] | None = None
                     ) -> Int[NDArray, " N"]: ...

    def interpolation_weights(self, mesh: Mesh, face: Int[NDArray, " N"], points: Float[NDArray, "N 3"]
                              ) -> tuple[Int[NDArray, "N 4"], Float[NDArray, "N 4"]]: ...


#: direct_fn(points, normals, lights, occluders, *, owner, length_scale, shadows) -> an object with .total (N,)
DirectFn = Callable[..., DirectResult]


@dataclasses.dataclass(frozen=True, eq=False)
class _Light:
    """What the shading of a chunk of rays needs besides the rays (see `render`)."""

    scene: Scene
    mesh: MeshOfLookup | None
    indirect: Float[NDArray, " n"] | None
    unshadowed: Float[NDArray, " n"] | None
    direct_fn: DirectFn
    lookup: MeshLookup
    face_rho: Float[NDArray, " F"]
    colour: "_Colour | None" = None


@dataclasses.dataclass(frozen=True, eq=False)
class _Colour:
    """What the shading per channel needs (a scene with colour, `nishita_jax.colour`)."""

    indirect: Float[NDArray, "3 n"] | None
    face_rho: Float[NDArray, "F 3"]
    #: (L, 3) each light's factor per channel
    lights: Float[NDArray, "L 3"]

    @classmethod
    def of(cls, scene: Scene, indirect: NDArray | None) -> "_Colour":
        rgb = [scene.material_colours.get(m, (scene.materials[m],) * 3) for s in scene.surfaces for m in s.face_materials]
        return cls(None if indirect is None else np.asarray(indirect, dtype=np.float64),
                   np.asarray(rgb, dtype=np.float64).reshape(-1, 3), scene.light_channels().T)


@dataclasses.dataclass(eq=False)
class _Samples:
    """Per ray sample: what it hit and the light there (filled chunk by chunk)."""

    direct: Float[NDArray, " R"]
    indirect: Float[NDArray, " R"]
    free: Float[NDArray, " R"] | None
    rho: Float[NDArray, " R"]
    depth: Float[NDArray, " R"]
    face: Int[NDArray, " R"]
    glow: Float[NDArray, " R"]
    #: (R, 3) luminance per channel (cd/m²), glow included, where the scene has colour
    colour: Float[NDArray, "R 3"] | None = None

    @classmethod
    def empty(cls, r: int, with_free: bool, with_colour: bool = False) -> "_Samples":
        return cls(np.zeros(r), np.zeros(r), np.zeros(r) if with_free else None, np.zeros(r), np.zeros(r),
                   np.full(r, -1, dtype=np.int64), np.zeros(r), np.zeros((r, 3)) if with_colour else None)

    def _arrays(self) -> dict[str, NDArray]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if getattr(self, f.name) is not None}

    def repeat(self, k: int) -> "_Samples":
        """Each sample k times in a row: a pixel's one sample standing for its k."""
        return dataclasses.replace(self, **{name: np.repeat(a, k, axis=0) for name, a in self._arrays().items()})

    def put(self, rows: Int[NDArray, " S"], other: "_Samples") -> None:
        """Samples `rows` of self become those of `other` (in order)."""
        for name, a in other._arrays().items():
            getattr(self, name)[rows] = a

    def seen(self) -> Float[NDArray, "R C"]:
        """What a pixel shows of each sample, one column per quantity the views compose:
        the luminance (per channel where there is colour), the illuminance, the unshadowed panel."""
        total = self.direct + self.indirect
        cols = [self.rho * total / np.pi + self.glow, total]
        if self.colour is not None:
            cols += list(self.colour.T)
        if self.free is not None:
            cols.append(self.free)
        return np.stack(cols, axis=1)


def _check_render(scene: Scene, mesh: MeshOfLookup | None, indirect_at_points: NDArray | None, view: str,
                  indirect_unshadowed: NDArray | None, indirect_rgb: NDArray | None = None) -> Camera:
    if view not in VIEWS:
        raise ArgumentError(f"view must be one of {', '.join(VIEWS)}; got {view!r}")
    if scene.camera is None:
        raise ArgumentError("camera: the scene has no [camera] table to render")
    if view == "panels" and indirect_unshadowed is None:
        raise ArgumentError("view 'panels' needs indirect_unshadowed (the interreflection solved without shadows)")
    if mesh is not None:
        if indirect_at_points is None:
            raise ArgumentError("indirect_at_points is required when a mesh is given")
        for name, arr in (("indirect_at_points", indirect_at_points), ("indirect_unshadowed", indirect_unshadowed)):
            if arr is not None:
                a = np.asarray(arr, dtype=np.float64)
                if a.shape != (mesh.n,) or not np.all(np.isfinite(a)):
                    raise ArgumentError(f"{name} must be {mesh.n} finite values (one per mesh point), got shape {a.shape}")
        if scene.has_colour:
            a = None if indirect_rgb is None else np.asarray(indirect_rgb, dtype=np.float64)
            if a is None or a.shape != (3, mesh.n) or not np.all(np.isfinite(a)):
                raise ArgumentError(f"indirect_rgb must be (3, {mesh.n}) finite values for a scene with colour (one row per "
                                    f"channel), got {'none' if a is None else f'shape {a.shape}'}")
    return scene.camera


def _shade_chunk(light: _Light, origins: NDArray, directions: NDArray, lo: int, out: _Samples, seconds: dict[str, float],
                 chunk: int) -> None:
    """Cast one chunk of rays (starting at sample `lo`) and fill `out` for it."""
    scene = light.scene
    length_scale = scene.length_scale
    sl = slice(lo, lo + len(origins))
    t0 = time.perf_counter()
    hit = cast_rays(scene.surfaces, origins, directions, chunk=chunk)
    out.glow[sl] = emitted_luminance(scene.lights, origins, directions, hit.t, length_scale=length_scale)
    if light.colour is not None:
        glow_rgb = emitted_luminance(scene.lights, origins, directions, hit.t, length_scale=length_scale, colours=light.colour.lights)
        out.colour[sl] = glow_rgb
    seconds["rays"] += time.perf_counter() - t0
    on = np.flatnonzero(hit.hit)
    idx = lo + on
    out.face[sl] = hit.global_face
    out.depth[idx] = hit.t[on]
    if not len(on):
        return
    p, nrm = hit.point[on], hit.normal[on]
    first_solid = 1 if scene.room is not None else 0
    owner = np.where(hit.surface[on] >= first_solid, hit.surface[on] - first_solid, -1)
    t0 = time.perf_counter()
    if scene.lights:
        occluders = [s.polyhedron for s in scene.solids]
        res = light.direct_fn(p, nrm, scene.lights, occluders, owner=owner, length_scale=length_scale, shadows=True)
        out.direct[idx] = np.asarray(res.total, dtype=np.float64)
        if out.free is not None:
            # Fig. 5(e) lower left: the same (shadowed) direct light, with the
            # interreflection solved without shadow functions (v_ij = 1)
            out.free[idx] = out.direct[idx]
    seconds["direct"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    if light.mesh is not None:
        gf = hit.global_face[on]
        out.indirect[idx] = interpolate_indirect(light.mesh, light.indirect, gf, p, lookup=light.lookup)
        if out.free is not None:
            out.free[idx] += interpolate_indirect(light.mesh, light.unshadowed, gf, p, lookup=light.lookup)
    seconds["indirect"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    out.rho[idx] = _hit_reflectance(scene, hit, light.face_rho)[on]
    if light.colour is not None:
        _shade_colour(light, light.colour, hit, on, idx, res if scene.lights else None, out)
        out.colour[idx] += glow_rgb[on]
    seconds["shading"] += time.perf_counter() - t0


def _shade_colour(light: _Light, colour: _Colour, hit: Hit, on: NDArray, idx: NDArray, direct: DirectResult | None,
                  out: _Samples) -> None:
    """rho E / pi per channel at the hits `on` (samples `idx`): each light's direct light times its
    channel factor (its per-light values; white lights: the total), the indirect light of that channel."""
    scene = light.scene
    if direct is None:
        e = np.zeros((len(on), 3))
    elif np.all(colour.lights == 1.0):
        e = np.repeat(out.direct[idx][:, None], 3, axis=1)
    else:
        e = np.asarray(direct.per_light, dtype=np.float64).T @ colour.lights
    if light.mesh is not None and colour.indirect is not None:
        gf = hit.global_face[on]
        e += np.stack([interpolate_indirect(light.mesh, colour.indirect[k], gf, hit.point[on], lookup=light.lookup) for k in range(3)], axis=1)
    rgb = _hit_reflectance(scene, hit, colour.face_rho, lambda m: scene.material_colours.get(m, (scene.materials[m],) * 3))[on]
    out.colour[idx] = rgb * e / np.pi


def _pixels(out: _Samples, shape: tuple[int, int, int]) -> dict[str, NDArray | None]:
    """The per-pixel fields of a `Picture`: means over each pixel's samples."""

    def mean(a: NDArray) -> NDArray:
        return a.reshape(shape).mean(axis=-1)

    total = out.direct + out.indirect
    nhit = (out.face >= 0).reshape(shape).sum(axis=-1)
    rgb = None if out.colour is None else out.colour.reshape(shape + (3,)).mean(axis=-2)
    return dict(
        # with colour, the photometric luminance is the channels' Y (rho E is not linear in a grey rho)
        luminance=mean(out.rho * total / np.pi + out.glow) if rgb is None else luminance(rgb),
        luminance_rgb=rgb,
        illuminance=mean(total),
        direct=mean(out.direct),
        indirect=mean(out.indirect),
        face_id=_pixel_mode(out.face.reshape(shape)),
        depth=np.where(nhit > 0, out.depth.reshape(shape).sum(axis=-1) / np.maximum(nhit, 1), 0.0),
        unshadowed=mean(out.free) if out.free is not None else None,
    )


def _metadata(scene: Scene, camera: Camera, samples: int, view: str, scale: dict, seconds: dict[str, float]) -> dict:
    return {
        "scene": scene.name,
        "camera": {
            "eye": [float(x) for x in camera.eye],
            "target": [float(x) for x in camera.target],
            "up": [float(x) for x in camera.up],
            "fov": float(camera.fov),
            "width": int(camera.width),
            "height": int(camera.height),
        },
        "samples": samples,
        "view": view,
        "scale": scale,
        "seconds": seconds,
    }


def render(
    scene: Scene,
    mesh: MeshOfLookup | None,
    indirect_at_points: Float[NDArray, " n"] | None,
    *,
    view: str = "luminance",
    samples: int | None = None,
    direct_fn: DirectFn | None = None,
    progress: bool | None = None,
    indirect_unshadowed: Float[NDArray, " n"] | None = None,
    lookup: MeshLookup | None = None,
    chunk: int = DEFAULT_CHUNK,
    isolux: bool = False,
    indirect_rgb: Float[NDArray, "3 n"] | None = None,
    supersample: str | None = None,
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
    progress:            progress lines over ray chunks on stderr (`budget.Progress`):
                         True every chunk, False none, None while
                         `budget.show_progress` is on (the command line)
    indirect_unshadowed: (mesh.n,) float, indirect illuminance solved without
                         shadow functions; with it the picture also holds
                         ``unshadowed`` = unshadowed direct + this
    lookup:              the mesh lookup functions (default `nishita_jax.mesh`)
    indirect_rgb:        (3, mesh.n) float, indirect illuminance per channel (`colour.Channels`),
                         for a scene with colour (`Scene.has_colour`), whose picture then
                         also holds ``luminance_rgb`` (the luminance view in colour)
    supersample:         "edges" or "all" (default ``scene.camera.supersample``):
                         the sub-grid of `samples` only where the pixels' centres
                         show an edge (`edge_pixels`), or everywhere
    chunk:               rays per chunk (memory bound); up to SHADE_CHUNKS of them are
                         shaded together, slices on one thread per CPU
                         (``metadata["seconds"]`` sums the stages over the threads;
                         its ``total`` is wall time)
    """
    camera = _check_render(scene, mesh, indirect_at_points, view, indirect_unshadowed, indirect_rgb)
    samples = int(camera.samples if samples is None else samples)
    t_start = time.perf_counter()
    seconds = {"rays": 0.0, "direct": 0.0, "indirect": 0.0, "shading": 0.0}
    # the sources' shadow volumes once for the whole picture, not once per block of pixels
    store = VolumeStore.spanning([s.polyhedron for s in scene.solids], scene.length_scale)
    direct = functools.partial(direct_illuminance, store=store) if direct_fn is None else direct_fn
    light = _Light(scene, mesh, indirect_at_points, indirect_unshadowed, direct,
                   mesh_lookup if lookup is None else lookup, face_reflectance(scene) if scene.surfaces else np.zeros(0),
                   _Colour.of(scene, indirect_rgb) if scene.has_colour else None)
    shape = (int(camera.height), int(camera.width), samples)
    mode = camera.supersample if supersample is None else supersample
    if mode not in SUPERSAMPLE:
        raise ArgumentError(f"supersample must be one of {', '.join(SUPERSAMPLE)}; got {mode!r}")
    out, edges, rays = _shade_pixels(light, camera, shape, mode, seconds, max(1, int(chunk)), progress)
    t0 = time.perf_counter()
    fields = _pixels(out, shape)
    rgb, scale = pictures.compose(fields, view, isolux=isolux)
    seconds["compose"] = time.perf_counter() - t0
    seconds["total"] = time.perf_counter() - t_start
    metadata = {**_metadata(scene, camera, samples, view, scale, seconds), "supersample": mode, "supersampled_pixels": edges,
                "rays": rays}
    return Picture(rgb=rgb, view=view, metadata=metadata, **fields)


def _shade_pixels(light: _Light, camera: Camera, shape: tuple[int, int, int], mode: str, seconds: dict[str, float], chunk: int,
                  progress: bool | None) -> tuple[_Samples, int, int]:
    """Every pixel's samples (H * W * samples, pixel-major), how many pixels got their sub-grid, and the rays traced.

    "all" (and a picture of at most `EDGES_FROM_RAYS` rays): every
    sample traced.  "edges": the pixels' centres first, then the
    sub-grids of the pixels that `nishita_jax.supersample` marks, the same
    rays as "all" (so those pixels are the same to the bit); every other
    pixel's samples are its centre's.
    """
    h, w, samples = shape
    with_free, with_colour = light.unshadowed is not None, light.colour is not None
    if mode == "all" or samples == 1 or h * w * samples <= EDGES_FROM_RAYS:
        t0 = time.perf_counter()
        origins, directions = camera_rays(camera, samples)
        seconds["rays"] += time.perf_counter() - t0
        out = _Samples.empty(len(origins), with_free, with_colour)
        _shade_all(light, origins, directions, out, seconds, chunk, progress)
        return out, h * w if samples > 1 else 0, len(origins)
    t0 = time.perf_counter()
    origins, directions = camera_rays(camera, 1)  # one sample per pixel: its centre
    seconds["rays"] += time.perf_counter() - t0
    first = _Samples.empty(h * w, with_free, with_colour)
    _shade_all(light, origins, directions, first, seconds, chunk, progress)
    seen = first.seen()
    least = floors(seen)
    todo = edge_pixels(first.face.reshape(h, w), seen.reshape(h, w, -1))
    done = np.zeros((h, w), dtype=bool)
    out = first.repeat(samples)
    # an edge that passes between the centres of two pixels (a luminaire's rim
    # through a pixel's corner) shows in the sub-samples of a pixel beside it
    # only: the neighbours of every pixel whose sub-grid is not uniform get
    # theirs in the next round, until the edge's whole length is covered
    while todo.any():
        pixels = np.flatnonzero(todo)
        t0 = time.perf_counter()
        origins, directions = camera_rays(camera, samples, pixels)
        seconds["rays"] += time.perf_counter() - t0
        sub = _Samples.empty(len(origins), with_free, with_colour)
        _shade_all(light, origins, directions, sub, seconds, chunk, progress)
        out.put((pixels[:, None] * samples + np.arange(samples)).ravel(), sub)
        done |= todo
        mixed = np.zeros(h * w, dtype=bool)
        mixed[pixels] = mixed_pixels(first.face[pixels], seen[pixels], sub.face.reshape(-1, samples),
                                     sub.seen().reshape(len(pixels), samples, -1), least)
        todo = beside(mixed.reshape(h, w)) & ~done
    return out, int(done.sum()), h * w + int(done.sum()) * samples


def _shade_all(light: _Light, origins: NDArray, directions: NDArray, out: _Samples, seconds: dict[str, float], chunk: int,
               progress: bool | None) -> None:
    """Fill `out` for every ray, in slices (see `render`'s chunk), adding each stage's seconds."""
    r = len(origins)
    # the rays are cast `chunk` at a time (their work arrays are rays x planes), but shaded
    # up to SHADE_CHUNKS chunks at a time: each call of the direct light has costs per call,
    # not per point (the sorting of its points against all the volumes of the picture's store,
    # each light's set-up). Slices run on threads (NumPy releases the GIL), each writing only
    # its own samples
    workers = max(1, min(os.cpu_count() or 1, -(-r // chunk)))
    step = max(1, min(chunk * SHADE_CHUNKS, -(-r // workers)))
    # asked for: every slice; by default: as the command line shows stages longer than a second
    bar = None if progress is False else Progress(f"render of {r} rays", r, quiet=0.0 if progress else 1.0,
                                                   every=0.0 if progress else 1.0, show=progress)

    def shade(lo: int) -> dict[str, float]:
        own = dict.fromkeys(seconds, 0.0)
        _shade_chunk(light, origins[lo : lo + step], directions[lo : lo + step], lo, out, own, chunk)
        return own

    with concurrent.futures.ThreadPoolExecutor(workers) as pool:
        for lo, own in zip(range(0, r, step), pool.map(shade, range(0, r, step))):
            for name, value in own.items():
                seconds[name] += value  # summed over the threads: the stages' share, not wall time
            if bar is not None:
                bar.update(min(lo + step, r))
    if bar is not None:
        bar.close()
