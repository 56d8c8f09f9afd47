"""Direct light with shadows in the shipped computer room: how many points the
shadow volumes settle, and how fast the exact penumbra path runs.

    /tmp/venv/bin/python benchmarks/bench_shadows.py [--width W] [--example NAME]

Prints, per light, the points settled as lit / umbra / skipped and those that
took the exact path, the share settled without it, and the exact path's rate
in points per second (timed alone, on the penumbra points of each source).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from nishita_jax.lights import direct_illuminance
from nishita_jax.mesh import build_mesh
from nishita_jax.scene import AreaLight
from nishita_jax.scenefile import load_scene
from nishita_jax.penumbra import visible_polygon_illuminance
from nishita_jax.shadows import classify_points, shadow_volumes
from nishita_jax._tolerance import TOL


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--example", default="computer-room")
    ap.add_argument("--width", type=float, default=0.1)
    args = ap.parse_args()
    here = os.path.dirname(__file__)
    scene = load_scene(os.path.join(here, "..", "nishita_jax", "examples", f"{args.example}.toml"))
    mesh = build_mesh(scene, args.width)
    offset = 1 if scene.room is not None else 0
    owner = np.where(mesh.surface >= offset, mesh.surface - offset, -1)
    solids = [s.polyhedron for s in scene.solids]
    scale = scene.length_scale
    print(f"{args.example}: {len(mesh.points)} mesh points, {len(solids)} solids, {len(scene.lights)} lights, width {args.width} m")

    clock = time.perf_counter()
    res = direct_illuminance(mesh.points, mesh.normals, scene.lights, solids, owner=owner, length_scale=scale)
    total = time.perf_counter() - clock
    for k, s in enumerate(res.stats["lights"]):
        print(f"  light {k}: lit {s['lit']}, umbra {s['umbra']}, exact {s['penumbra']}, skipped {s['skipped']}, {s['seconds']:.2f} s")
    st = res.stats
    print(f"settled without the exact path: {100 * st['settled_share']:.1f} % of point-light pairs; direct_illuminance {total:.2f} s")

    for k, light in enumerate(scene.lights):
        if not isinstance(light, AreaLight):
            continue
        v = np.asarray(light.vertices)
        vol = shadow_volumes(v, solids, reach=scale, length_scale=scale)
        um, near = classify_points(mesh.points, vol, owner, TOL.ray_offset * scale)
        reached = light.illuminance(mesh.points, mesh.normals) > 0.0
        go = np.flatnonzero(~um & near.any(axis=1) & reached)
        clock = time.perf_counter()
        visible_polygon_illuminance(mesh.points[go], mesh.normals[go], v, light.luminance, vol.occluders, near[go], length_scale=scale)
        dt = time.perf_counter() - clock
        print(f"  exact path, light {k}: {len(go)} points in {dt:.2f} s = {len(go) / dt:.0f} points/s "
              f"(occluders near a point: mean {near[go].sum(axis=1).mean():.2f}, max {near[go].sum(axis=1).max()})")


if __name__ == "__main__":
    main()
