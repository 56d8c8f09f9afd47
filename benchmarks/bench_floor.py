"""The issue's 2,000 m^2 floor (`examples.rooms.floor_dict`) solved as a user would, or its direct light alone.

    python benchmarks/bench_floor.py 1.0 --max-memory 8GiB   # check's estimate, then nishita-jax solve: wall, peak, stages
    python benchmarks/bench_floor.py 1.0 --direct 16          # the direct light of the first 16 sources at the mesh points

The floor is written to a scene file with ``[mesh] width`` and ``links =
"hierarchical"``; ``nishita-jax check`` and ``nishita-jax solve`` run on it in
child processes, so that the peak resident memory printed (the child's
``ru_maxrss``) is the solve's own.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

from nishita_jax.examples.builders import scene_toml
from nishita_jax.examples.rooms import floor_dict
from nishita_jax.scenefile import scene_from_dict


def floor_scene(width: float):
    d = floor_dict()
    d["mesh"] = {**d.get("mesh", {}), "width": width, "links": "hierarchical"}
    return scene_from_dict(d)


def direct(width: float, lights: int) -> None:
    from nishita_jax.lights import direct_illuminance
    from nishita_jax.mesh import build_mesh
    from nishita_jax.nearfield import mesh_positions
    from nishita_jax.pipeline import _owner_of_points
    from nishita_jax.volumes import VolumeStore

    scene = floor_scene(width)
    mesh = build_mesh(scene)
    solids = [s.polyhedron for s in scene.solids]
    t = time.perf_counter()
    store = VolumeStore.spanning(solids, scene.length_scale)
    res = direct_illuminance(mesh_positions(mesh), mesh.normals, scene.lights[:lights], solids, owner=_owner_of_points(scene, mesh.surface),
                             length_scale=scene.length_scale, store=store)
    total = np.asarray(res.total)
    print(f"floor at {width} m: {mesh.n} points, {len(solids)} solids, {lights} sources: direct light {time.perf_counter() - t:.2f} s, "
          f"sum {total.sum():.10g} lux")


def solve(width: float, max_memory: str | None) -> None:
    exe = [sys.executable, "-m", "nishita_jax.cli"]
    limit = ["--max-memory", max_memory] if max_memory else []
    with tempfile.TemporaryDirectory(prefix="nj-floor-") as tmp:
        path = os.path.join(tmp, "floor.toml")
        with open(path, "w") as fh:
            fh.write(scene_toml(floor_scene(width)))
        check = subprocess.run([*exe, "check", path, *limit], capture_output=True, text=True)
        print((check.stdout + check.stderr).strip().splitlines()[-1])
        if check.returncode != 0:
            return
        t = time.perf_counter()
        run = subprocess.run([*exe, "solve", path, *limit, "--csv", os.path.join(tmp, "floor.csv"), "--json", os.path.join(tmp, "floor.json")],
                             capture_output=True, text=True)
        wall = time.perf_counter() - t
        if run.returncode != 0:
            print(f"solve failed (exit {run.returncode}): {run.stderr.strip()[-800:]}")
            return
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 2**20
        with open(os.path.join(tmp, "floor.json")) as fh:
            out = json.load(fh)
        stages = {k: round(v, 1) for k, v in out.get("seconds", {}).items()}
        print(f"solve: {wall:.1f} s wall, peak {peak:.2f} GiB (of the processes run), stages {stages}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("width", type=float, help="mesh width in m")
    ap.add_argument("--max-memory", default=None)
    ap.add_argument("--direct", type=int, default=0, help="time the direct light of this many sources instead")
    args = ap.parse_args()
    if args.direct:
        direct(args.width, args.direct)
    else:
        solve(args.width, args.max_memory)


if __name__ == "__main__":
    main()
