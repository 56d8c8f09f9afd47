"""One room with a stored reference, uniform and refined, scored against the reference.

    .venv/bin/python tools/refine_accuracy.py ROOM [--width W] [--uniform] [--least L] [--budget B] [--sensors-only] [--worst N]

Prints the mesh points, the pairs (n^2) and the RMS and worst relative error
of the totals (the bench's `relative_errors`: dark points floored at 1e-3 of
the brightest) against `nishita_jax/examples/references/ROOM.json`, which is
a converged Mitsuba 3 run: nishita-jax never votes in its own reference.
`--uniform` scores the uniform mesh (``[mesh] refine = false``) instead;
`--least` and `--budget` replace those of `refine.REFINEMENT` (the README's
"Accuracy" table is this tool's output at the defaults); `--sensors-only`
drops the room's grids, so that the importance is the sensors' alone; `--worst N`
lists the N worst points, each with the reference's standard error there.  In float64, as
the bench's accuracy suite.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

import nishita_jax.pipeline as pipeline
from nishita_jax import enable_float64, solve_scene
from nishita_jax.bench.accuracy import reference_values
from nishita_jax.bench.metrics import relative_errors
from nishita_jax.bench.references import load_reference, reference_scene


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("room")
    ap.add_argument("--width", type=float, help="the uniform default's width W (default: the scene's)")
    ap.add_argument("--uniform", action="store_true", help="the uniform mesh, not the refined one")
    ap.add_argument("--least", type=int, default=pipeline.REFINEMENT.least)
    ap.add_argument("--budget", type=float, default=pipeline.REFINEMENT.budget)
    ap.add_argument("--sensors-only", action="store_true")
    ap.add_argument("--worst", type=int, default=0, help="list this many of the worst points")
    args = ap.parse_args()
    enable_float64()  # as the bench's accuracy suite
    ref = load_reference(args.room)
    scene, _ = reference_scene(args.room)
    if args.sensors_only:
        scene = dataclasses.replace(scene, grids=())
    scene = dataclasses.replace(scene, mesh=dataclasses.replace(scene.mesh, refine=not args.uniform, width=args.width))
    # prepare reads the module's settings: the one place refinement is decided
    pipeline.REFINEMENT = dataclasses.replace(pipeline.REFINEMENT, least=args.least, budget=args.budget)
    t0 = time.perf_counter()
    result = solve_scene(scene)
    seconds = time.perf_counter() - t0
    names = list(result.prepared.targets.names)
    mean, stderr = reference_values(ref, names)
    rel = relative_errors(np.asarray(result.target_total), mean)
    worst = int(np.argmax(np.abs(rel)))
    n = result.prepared.mesh.n
    mode = "uniform" if args.uniform else f"refine least={args.least} budget={args.budget}"
    print(f"{args.room} ({mode}, {len(names)} targets): {n} mesh points, {n * n:.3g} pairs, {seconds:.1f} s; "
          f"RMS {100 * np.sqrt(np.mean(rel ** 2)):.3f} %, worst {100 * rel[worst]:+.2f} % at {names[worst]}")
    for i in np.argsort(-np.abs(rel))[: args.worst]:
        print(f"  {100 * rel[i]:+6.2f} %  (reference stderr {100 * stderr[i] / abs(mean[i]):.2f} %)  {names[i]}")


if __name__ == "__main__":
    main()
