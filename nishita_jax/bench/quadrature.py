"""The direct light at a room's targets by quadrature over each source: the references' independent direct part.

Mitsuba has no line source, so the stored references' export makes a tube a
Lambertian cylinder of radius 1e-3 of the scene (thinner ones give
fireflies: at 1e-5 of the scene a floor corner's mean spread by 16 % over
four seeds of 2^20 paths, 0.1 % at 1e-3).  A
cylinder is not a line where a receiving plane passes within a few radii of
it: seen from that plane the tube's top is nearer than its axis, and its
light falls as about (1 - r/h)^2 for a plane h from the axis (office-uplit's
ceiling corner 0.15 m above its cove tube: 13 % of the tube's light).  So a
reference's direct light is taken from here instead (`references.Reference`:
Mitsuba's total, less Mitsuba's run of the same room at reflectance 0, plus
this), and Mitsuba keeps what it is good at, the interreflection.

Written for the references alone and sharing nothing with nishita-jax's
direct light but the parsed scene: stratified samples, uniform along a tube
and over each triangle of a polygon (a jittered grid on the unit square,
folded onto the triangle), visibility by clipping every sample's segment
against every solid's planes.  Point, linear and area sources; a room with
another kind has no direct part (its reference stays Mitsuba's alone).
"""

from __future__ import annotations

import numpy as np

from .._types import Float, NDArray
from ..lights import AreaLight, LinearLight, PointLight
from ..scene import Scene

__all__ = ["QUADRATURE_SAMPLES", "supports_quadrature", "direct_by_quadrature"]

#: samples per source and point: a penumbra's error falls as about samples^-3/4 (2e-4 of the source's part here)
QUADRATURE_SAMPLES = 1 << 16


def supports_quadrature(scene: Scene) -> bool:
    """Whether every source of `scene` is one the quadrature integrates (isotropic point, linear, area)."""
    return all(type(light) is PointLight or isinstance(light, (LinearLight, AreaLight)) for light in scene.lights)


def _clear(p: Float[NDArray, " 3"], q: Float[NDArray, "m 3"], planes: list[Float[NDArray, "k 4"]]) -> NDArray:
    """(m,) bool: whether the open segment from p (3,) to each q (m, 3) misses every solid (planes (k, 4), inside < 0)."""
    d = q - p
    clear = np.ones(len(q), dtype=bool)
    for pl in planes:
        f0 = p @ pl[:, :3].T + pl[:, 3]  # (k,)
        df = d @ pl[:, :3].T  # (m, k)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -f0 / df
        lo = np.where(df < 0, t, -np.inf).max(axis=1)  # entering
        hi = np.where(df > 0, t, np.inf).min(axis=1)  # leaving
        parallel_out = np.any((df == 0) & (f0 >= 0), axis=1)
        clear &= ~((np.maximum(lo, 0.0) < np.minimum(hi, 1.0)) & ~parallel_out)
    return clear


def _point(light: PointLight, p: Float[NDArray, " 3"], n: Float[NDArray, " 3"], planes: list[Float[NDArray, "k 4"]],
           rng: np.random.Generator, samples: int) -> float:
    q = light.position[None, :]
    dv = q - p
    r = np.linalg.norm(dv, axis=1)
    return float(np.sum(light.intensity * np.maximum(dv @ n, 0.0) / r**3 * _clear(p, q, planes)))


def _tube(light: LinearLight, p: Float[NDArray, " 3"], n: Float[NDArray, " 3"], planes: list[Float[NDArray, "k 4"]],
          rng: np.random.Generator, samples: int) -> float:
    length = float(np.linalg.norm(light.end - light.start))
    axis = (light.end - light.start) / length
    u = (np.arange(samples) + rng.random(samples)) / samples
    q = light.start + u[:, None] * (light.end - light.start)
    dv = q - p
    r = np.linalg.norm(dv, axis=1)
    sin_psi = np.linalg.norm(np.cross(dv / r[:, None], axis), axis=1)
    return float(np.mean(light.intensity * sin_psi * np.maximum(dv @ n, 0.0) / r**3 * _clear(p, q, planes)) * length)


def _panel(light: AreaLight, p: Float[NDArray, " 3"], n: Float[NDArray, " 3"], planes: list[Float[NDArray, "k 4"]],
           rng: np.random.Generator, samples: int) -> float:
    v, ns = light.vertices, light.normal
    side = max(1, int(np.sqrt(samples)))
    cells = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)
    total = 0.0
    for k in range(1, len(v) - 1):
        a, b, c = v[0], v[k], v[k + 1]
        area = 0.5 * float(np.linalg.norm(np.cross(b - a, c - a)))
        g = (cells + rng.random(cells.shape)) / side
        root = np.sqrt(g[:, 0])
        q = (1 - root)[:, None] * a + (root * (1 - g[:, 1]))[:, None] * b + (root * g[:, 1])[:, None] * c
        dv = q - p
        r = np.linalg.norm(dv, axis=1)
        cos_source = np.maximum(-(dv @ ns), 0.0) / r
        total += float(np.mean(light.luminance * cos_source * np.maximum(dv @ n, 0.0) / r**3 * _clear(p, q, planes)) * area)
    return total


def direct_by_quadrature(scene: Scene, points: Float[NDArray, "T 3"], normals: Float[NDArray, "T 3"],
                         samples: int = QUADRATURE_SAMPLES, seed: int = 1) -> Float[NDArray, " T"]:
    """(T,) lux: the direct light at each point from every source, sampled and shadowed here (fixed `seed`)."""
    if not supports_quadrature(scene):
        kinds = sorted({type(light).__name__ for light in scene.lights})
        raise ValueError(f"direct_by_quadrature: point, linear and area sources only, this scene has {', '.join(kinds)}")
    rng = np.random.default_rng(seed)
    solids = [s.polyhedron for s in scene.solids]
    boxes = np.array([np.asarray(s.bounds) for s in solids]).reshape(-1, 2, 3)
    parts = {PointLight: _point, LinearLight: _tube, AreaLight: _panel}
    out = np.zeros(len(points))
    for t, (p, n) in enumerate(zip(np.asarray(points, dtype=np.float64), np.asarray(normals, dtype=np.float64))):
        for light in scene.lights:
            kind = next(k for k in parts if isinstance(light, k))
            # only the solids whose box meets the box of the point and the source can cut a segment between them
            ends = np.asarray(light.bounds())
            lo, hi = np.minimum(ends[0], p), np.maximum(ends[1], p)
            near = np.all((boxes[:, 0] <= hi) & (boxes[:, 1] >= lo), axis=1)
            out[t] += parts[kind](light, p, n, [solids[i].planes for i in np.flatnonzero(near)], rng, samples)
    return out
