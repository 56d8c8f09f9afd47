"""Render speed: pixels per second at 640 x 480 with 4 samples, split by stage.

    /tmp/venv/bin/python benchmarks/bench_render.py [--example computer-room] [--width 640 --height 480 --samples 4]

Stages (from `Picture.metadata["seconds"]`): ray casting (camera rays and
hidden-surface removal), direct light (with shadows), indirect lookup
(eqs. 11-13 on the mesh), shading (reflectance, patches) and composing the
image.  The direct light is `nishita_jax.lights.direct_illuminance` when it
exists; otherwise the unshadowed `Light.illuminance` summed over the lights
stands in for it (said in the output).  The indirect values
at the mesh points are a smooth made-up field, so that only the lookup is
timed, not the interreflection solve.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import os
import sys
import time
from types import SimpleNamespace

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from nishita_jax import render as R  # noqa: E402
from nishita_jax.scenefile import load_scene  # noqa: E402


def _direct_function():
    if importlib.util.find_spec("nishita_jax.lights") is not None:
        from nishita_jax.lights import direct_illuminance

        return direct_illuminance, "lights.direct_illuminance (with shadows)"

    def unshadowed(points, normals, lights, occluders, *, owner=None, length_scale, shadows=True):
        per = np.array([light.illuminance(points, normals) for light in lights]).reshape(len(lights), len(points))
        return SimpleNamespace(total=per.sum(axis=0), per_light=per)

    return unshadowed, "Light.illuminance (UNSHADOWED stand-in: lights.py not there yet)"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--example", default="computer-room")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--samples", type=int, default=4)
    args = ap.parse_args(argv)

    from nishita_jax import mesh as M

    here = os.path.dirname(os.path.abspath(R.__file__))
    scene = load_scene(os.path.join(here, "examples", f"{args.example}.toml"))
    scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=args.width, height=args.height))
    direct_fn, direct_name = _direct_function()
    t0 = time.perf_counter()
    mesh = M.build_mesh(scene)
    t_mesh = time.perf_counter() - t0
    values = 20.0 + 5.0 * np.sin(mesh.points @ np.array([0.7, 0.4, 1.1]))

    # warm up (imports, first-call costs) on a thumbnail
    small = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=32, height=24))
    R.render(small, mesh, values, samples=1, direct_fn=direct_fn, progress=False)

    pic = R.render(scene, mesh, values, samples=args.samples, direct_fn=direct_fn, progress=False)
    sec = pic.metadata["seconds"]
    pixels = args.width * args.height
    rays = pixels * args.samples
    print(f"scene {scene.name!r}: {len(scene.surfaces)} surfaces, {sum(len(s.polyhedron.faces) for s in scene.surfaces)} faces, "
          f"{len(scene.lights)} lights, mesh {mesh.n} points (built in {t_mesh:.3f} s)")
    print(f"{args.width} x {args.height} pixels x {args.samples} samples = {rays} rays; direct: {direct_name}")
    for stage in ("rays", "direct", "indirect", "shading", "compose"):
        s = sec[stage]
        print(f"  {stage:9s} {s:8.3f} s   {rays / max(s, 1e-12):12.0f} rays/s")
    print(f"  {'total':9s} {sec['total']:8.3f} s   {pixels / sec['total']:12.0f} pixels/s")
    hit = np.mean(pic.face_id >= 0)
    print(f"pixels with a surface: {hit:.1%}; illuminance min/mean/max {pic.illuminance.min():.1f} / {pic.illuminance.mean():.1f} / {pic.illuminance.max():.1f} lux")


if __name__ == "__main__":
    main()
