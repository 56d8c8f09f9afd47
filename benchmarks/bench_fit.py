"""Fit and batch timings on the shipped computer-room survey (40 readings, 5 free materials).

    python benchmarks/bench_fit.py [--batches 1 10 100 1000] [--loop 20]

Prints: the preparation (geometry, once); a fit of the five free
reflectances to the 40 readings, cold (compilation included) and warm (a
second fit on the same prepared scene: other readings, nothing recompiled);
and batch throughput, solves per second, of `batch.solve_batch` for each batch
size against a Python loop of single `pipeline.evaluate` calls (timed over
--loop sets; the loop's rate does not depend on the batch size).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 10, 100, 1000])
    parser.add_argument("--loop", type=int, default=20, help="single solves timed for the loop's rate")
    parser.add_argument("--chunk", type=int, default=None, help="members vmapped together (default: batch.default_chunk)")
    args = parser.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    from nishita_jax import batch, fit, pipeline
    from nishita_jax.cli import example_path
    from nishita_jax.scenefile import load_scene

    scene = load_scene(example_path("computer-room-survey"))
    t0 = time.perf_counter()
    prepared = pipeline.prepare(scene)
    t_prep = time.perf_counter() - t0
    n = prepared.mesh.n
    print(f"computer-room-survey: {n} mesh points ({prepared.operator.kind} form factors), "
          f"{sum(s.measured is not None for s in scene.sensors)} readings, free {', '.join(scene.fit.free)}")
    print(f"prepare (geometry, once): {t_prep:.2f} s")

    t0 = time.perf_counter()
    res = fit.fit(prepared)
    cold = time.perf_counter() - t0
    readings = np.array([s.measured for s in scene.sensors]) * 1.01
    t0 = time.perf_counter()
    res2 = fit.fit(prepared, measured=readings)
    warm = time.perf_counter() - t0
    print(f"fit, cold (with compilation): {cold:.2f} s, {res.steps} steps; {res.message}")
    print(f"fit, warm (same prepared scene, other readings): {warm:.2f} s, {res2.steps} steps")
    print("  " + ", ".join(f"{m} {v:.4f} +- {res.std_error[m]:.4f}" for m, v in res.reflectance.items())
          + f"; rms residual {res.rms_residual:.2f} lux")

    method = pipeline.method_for(scene)
    rng = np.random.default_rng(0)
    base = prepared.reflectance_vector()
    pipeline.evaluate(prepared)
    k = max(1, args.loop)
    sets = np.clip(base * rng.uniform(0.7, 1.3, (k, len(base))), 0.0, 0.95)
    t0 = time.perf_counter()
    for r in sets:
        pipeline.evaluate(prepared, dict(zip(prepared.material_names, r)), method=method)
    loop_rate = k / (time.perf_counter() - t0)
    print(f"python loop of single solves: {loop_rate:.1f} solves/s (over {k})")
    print(f"{'batch':>6} {'chunk':>6} {'cold s':>8} {'warm s':>8} {'solves/s':>10} {'vs loop':>8}")
    for b in args.batches:
        rho = np.clip(base * rng.uniform(0.7, 1.3, (b, len(base))), 0.0, 0.95)
        chunk = min(b, args.chunk or batch.default_chunk(n))
        t0 = time.perf_counter()
        batch.solve_batch(prepared, rho, method=method, chunk=chunk)
        t_cold = time.perf_counter() - t0
        t0 = time.perf_counter()
        out = batch.solve_batch(prepared, rho[::-1].copy(), method=method, chunk=chunk)
        t_warm = time.perf_counter() - t0
        rate = b / t_warm
        print(f"{b:6d} {chunk:6d} {t_cold:8.2f} {t_warm:8.2f} {rate:10.1f} {rate / loop_rate:7.2f}x"
              f"   (bounces {out.bounces.min()}-{out.bounces.max()})")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
