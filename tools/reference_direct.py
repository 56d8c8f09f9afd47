"""Is a stored reference's direct light right?  Mitsuba at reflectance 0 against an independent quadrature.

    .venv/bin/python tools/reference_direct.py ROOM [--seeds 4] [--spp 1048576] [--samples 65536] [--show 12]

The stored references (`nishita_jax/examples/references/ROOM.json`) are
Mitsuba 3 runs of the room's peer-compatible export, in which a linear source
is a Lambertian cylinder of radius 1e-3 of the scene's length scale (thinner
tubes give fireflies).  A cylinder is not a line where a receiving plane
passes within a few radii of it: seen from such a plane the tube's top is
nearer than its axis, by r in h (the plane's distance from the axis), and
its light falls as about (1 - r/h)^2 (a ceiling corner 0.15 m above a tube
read 13 % low for r = 9.5 mm, and converged to the line as r fell).  This
tool measures that share of a reference's error: it runs Mitsuba on the room
with every reflectance 0 (direct light only) and compares it, point by point,
with the direct light integrated here over each source (stratified samples:
uniform along a tube, uniform over each triangle of a polygon; visibility by
clipping every segment against every solid's planes).  Neither side uses
nishita-jax's direct light; it shares only the scene's parsed geometry.
Prints the points where the two differ most (in Mitsuba's standard errors
and as a share of the reference's total there) and what replacing the
reference's direct part would do to its totals.
"""

from __future__ import annotations

import argparse
import os
import tempfile

import numpy as np

from nishita_jax.bench.measure import spawn
from nishita_jax.bench.references import llvm_env, load_reference, mitsuba_image_variant, reference_scene
from nishita_jax.export import export_mitsuba
from nishita_jax.lights import AreaLight, LinearLight, PointLight
from nishita_jax.sensors import scene_targets


def _clear(p: np.ndarray, q: np.ndarray, planes: list[np.ndarray]) -> np.ndarray:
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


def direct_by_quadrature(scene, points: np.ndarray, normals: np.ndarray, samples: int, seed: int = 1) -> np.ndarray:
    """(T,) lux: the direct light at each point from every source, sampled and shadowed here."""
    rng = np.random.default_rng(seed)
    planes = [s.polyhedron.planes for s in scene.solids]
    out = np.zeros(len(points))
    for t, (p, n) in enumerate(zip(points, normals)):
        p = p + 1e-9 * n
        for light in scene.lights:
            if type(light) is PointLight:
                q = light.position[None, :]
                dv = q - p
                r = np.linalg.norm(dv, axis=1)
                out[t] += float(np.sum(light.intensity * np.maximum(dv @ n, 0) / r**3 * _clear(p, q, planes)))
            elif isinstance(light, LinearLight):
                length = float(np.linalg.norm(light.end - light.start))
                axis = (light.end - light.start) / length
                u = (np.arange(samples) + rng.random(samples)) / samples
                q = light.start + u[:, None] * (light.end - light.start)
                dv = q - p
                r = np.linalg.norm(dv, axis=1)
                sin_psi = np.linalg.norm(np.cross(dv / r[:, None], axis), axis=1)
                out[t] += float(np.mean(light.intensity * sin_psi * np.maximum(dv @ n, 0) / r**3 * _clear(p, q, planes)) * length)
            elif isinstance(light, AreaLight):
                v = light.vertices
                side = int(np.sqrt(samples))
                for k in range(1, len(v) - 1):
                    a, b, c = v[0], v[k], v[k + 1]
                    cr = np.cross(b - a, c - a)
                    area = 0.5 * np.linalg.norm(cr)
                    ns = light.normal
                    # stratified over the unit square, folded onto the triangle
                    g = (np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2) + rng.random((side * side, 2))) / side
                    s1, s2 = g[:, 0], g[:, 1]
                    sq = np.sqrt(s1)
                    q = (1 - sq)[:, None] * a + (sq * (1 - s2))[:, None] * b + (sq * s2)[:, None] * c
                    dv = q - p
                    r = np.linalg.norm(dv, axis=1)
                    cos_s = np.maximum(-(dv @ ns), 0) / r
                    out[t] += float(np.mean(light.luminance * cos_s * np.maximum(dv @ n, 0) / r**3 * _clear(p, q, planes)) * area)
            else:
                raise SystemExit(f"reference_direct: no quadrature for a {type(light).__name__} (point, linear and area only)")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("room")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--spp", type=int, default=1 << 20, help="Mitsuba's paths per point per seed")
    ap.add_argument("--samples", type=int, default=1 << 16, help="quadrature samples per source and point")
    ap.add_argument("--show", type=int, default=12)
    args = ap.parse_args()
    ref = load_reference(args.room)
    scene, _ = reference_scene(args.room)
    dark = scene.with_reflectances({m: 0.0 for m in scene.materials})
    targets = scene_targets(dark)
    with tempfile.TemporaryDirectory(prefix="nj-direct-") as tmp:
        xml = os.path.join(tmp, "scene.xml")
        export_mitsuba(dark, xml)
        res = spawn("mitsuba_seeds", {"xml": xml, "spp": args.spp, "seeds": list(range(1, args.seeds + 1)),
                                      "variant": mitsuba_image_variant()}, timeout=7200, env=llvm_env())
    per_seed = np.asarray(res["per_seed"])
    mitsuba = per_seed.mean(0)
    se = per_seed.std(0, ddof=1) / np.sqrt(len(per_seed))
    exact = direct_by_quadrature(dark, targets.points, targets.normals, args.samples)
    total = ref.mean
    share = (mitsuba - exact) / np.maximum(np.abs(total), 1e-3 * np.abs(total).max())
    z = (mitsuba - exact) / np.maximum(se, 1e-12 * np.abs(exact).max())
    print(f"{args.room}: {len(exact)} points, Mitsuba {args.seeds} x {args.spp} paths at reflectance 0, quadrature {args.samples} samples per source")
    print(f"{'point':44s} {'quadrature':>11s} {'Mitsuba':>11s} {'+- se':>8s} {'z':>7s} {'of total':>9s}")
    for k in np.argsort(-np.abs(share))[: args.show]:
        print(f"{targets.names[k]:44s} {exact[k]:11.4f} {mitsuba[k]:11.4f} {se[k]:8.4f} {z[k]:+7.1f} {100 * share[k]:+8.2f}%")
    print(f"RMS of the direct error over the totals: {100 * np.sqrt(np.mean(share**2)):.3f} %; points beyond 4 se: "
          f"{int(np.sum(np.abs(z) > 4))} of {len(z)}")


if __name__ == "__main__":
    main()
