"""Benchmarks that print figures: accuracy against run time, against the peers, on the workloads users run.

Run ``nishita-jax bench [SUITE ...] [--quick] [--out DIR]`` (or ``python -m
nishita_jax.bench``).  With no SUITE every suite below but the
micro-benchmarks runs (with ``--quick``: peers, w1, w4 and skips, in under
two minutes); the micro-benchmarks of the stages (``direct``, ``shadows``,
``visibility``, ``solve``, ``fit``, ``render``, `micro`) run when named.  Tables go to stdout and to
``DIR/bench.md``, every measured point to ``DIR/bench.json``, the plot of time
against error to ``DIR/bench.png`` (if matplotlib is installed).

Suites on scenes with known answers (kept from the first version)
------------------------------------------------------------------
* ``energy``: closed room of uniform reflectance, point source: the flux
  absorbed by all surfaces, sum (1 - rho) E dA, against the flux emitted;
* ``convergence``: the computer room, night and day, at each mesh width
  against the finest;
* ``sphere``: integrating spheres: uniformity of the indirect illuminance,
  its mean against rho Phi / ((1 - rho) A);
* ``stages``: seconds per stage and peak memory at 1 000 - 20 000 mesh points.

``peers``: nishita-jax against Radiance and Mitsuba 3 on the same scene
-------------------------------------------------------------------------
Scenes: the computer room at night and by day, the closed room and the
integrating sphere.  nishita-jax sweeps the mesh width W (eq. 10) with
"auto" bounces, the number of bounces K = 1..8, "auto" and the linear solve
at the default width, in float64 and in float32 (a separate process with
``JAX_ENABLE_X64=0``).  Radiance runs ``rtrace -I`` (`export.run_radiance`)
with ``-ab 8 -aa 0`` and ``-ad`` 128..4096, again with ``-lw 1e-3`` (paths
end sooner: several times faster, biased low), and once with the ambient
cache (``-aa 0.2 -ad 1024``); Mitsuba 3 (`export.run_mitsuba`, ``scalar_rgb``,
which is as fast as ``llvm_ad_rgb`` for one-pixel sensors and needs no
libLLVM) a ladder of samples per point up to 2^18 (at 2^20 its float32
pixel sums read 0.4 % high in the integrating sphere: measured, not used).  Every setting runs in its own fresh
process: *cold* is the wall time from nothing to numbers (nishita-jax:
importing the package and JAX, reading the scene, `pipeline.prepare` and
`pipeline.evaluate` with JIT compilation, no persistent compilation cache;
Radiance: ``oconv`` + ``rtrace`` + ``rcalc``; Mitsuba: importing it, loading
the scene and rendering every point); *warm* is the best of the repeats in
that same process (nishita-jax: prepare again and evaluate compiled code;
Radiance: the same run again; Mitsuba: load and render again).  Peak memory
is the process's high-water mark (``VmHWM``; for Radiance that of its
largest child).  Errors are of the sensor totals: RMS and max over points of
(E - E_ref) / E_ref.

The peers do not model the shipped computer room as nishita-jax (and the
scene format) does.  Its luminaires lie flush in the ceiling and its day
window is an area source lying on the window's glass patch; sources neither
block nor reflect, so the ceiling behind a luminaire reflects.  Radiance
(``illum``, `export`) ends an ambient ray that meets a source's front as
black, and its patch lift puts the glass in front of the window source,
which then casts no light at all; Mitsuba's coplanar emitter and ceiling
triangles let indirect rays out of the room.  The comparison is therefore
made on `peer_compatible` copies: each area source that lies on a face is
moved 1e-4 of the scene size off it, into the room, and the face behind it
becomes black (a patch of reflectance 0), which all three systems model
alike; sensors that the moved source would cover are left out.  The shipped
scenes' own mismatch is measured and printed too.

References: ``integrating-sphere``: closed form at every point, the exact
direct illuminance I cos(theta) / d^2 plus rho Phi / ((1 - rho) A) for the
polyhedron's own area A (the flux balance of a closed uniform enclosure; the
indirect illuminance of the polyhedron is uniform to the spread printed).
Elsewhere no closed form gives the sensors: the reference is the room's
stored independent reference (``references``: Mitsuba 3 with null-BSDF
sources, 16 seeds, up to 2^22 paths per point, its standard error printed),
which none of the systems measured votes in.  For ``closed-room`` the mean is
also checked against the exact flux balance (absorbed = emitted).

Workloads (the targets of the issue are checked on these)
---------------------------------------------------------
* ``w1`` meter readings: the computer room's sensors from the command line,
  ``python -m nishita_jax.cli solve``, timed from outside (best of 3), once
  with an empty compilation cache and once with the cache warmed by a first
  run; against Radiance's cold time at the same RMS error (interpolated in
  log-log along its ``-ad`` ladder, extrapolated as error ~ time^-1/2 past
  it).  Target: 1 % RMS or better, cold time at most twice Radiance's.
* ``w2`` calculation surfaces: every room and solid face at 0.1 m spacing
  (cell centres) and a 0.25 m workplane grid at 0.8 m, tens of thousands of
  points, as grids in a scene dict.  nishita-jax solves all of them (points
  on a face by the bilinear lookup, those within 1.5 mesh widths of another
  surface or off the faces by a final gather, `sensors`); the peers solve a
  random subset of the points outside solids, and their time for all points
  is extrapolated linearly from it (their cost per point is
  constant with ``-aa 0`` and per-point sensors; a one-point run gives the
  fixed cost).  Target: at 1 % and at 0.3 % RMS at least 30 times faster
  than the faster peer.
* ``w3`` a picture: the camera view at 640 x 480.  nishita-jax: `render_scene`
  with the camera's samples; Mitsuba: a perspective sensor (``llvm_ad_rgb``
  when libLLVM is found, it is then faster); Radiance: ``rtrace`` over the
  camera rays of a random subset of pixels, time extrapolated to all pixels
  (``rpict -ab 8`` with the ambient cache did not finish a 160 x 120 picture
  in 5 minutes, and ``-aa 0`` over 307 200 pixels would take hours).  Errors
  of the luminance at interior pixels (a 3 x 3 block on one face and one
  material, no source seen) against rho E_ref / pi, E_ref as for the points.
* ``w4`` a fit: 50 evaluations of W1 with changed reflectances in one
  process: `pipeline.prepare` once, `pipeline.evaluate` 50 times, with G
  in float64; in float64 with the series warm-started (`warmstart`,
  ``prepare(scene, warm_start=True)``: 2-3 products with G instead of ~10);
  and in float32, warm-started (``dtype=jnp.float32`` halves the bytes of
  each memory-bound product).  The target is read on the last, its
  difference from float64 printed.  The peers
  are re-run 3 times with changed reflectances (scene written again and
  run) at the sample count that reaches nishita-jax's W1 error (from their
  W1 ladder, error ~ samples^-1/2), and 50 runs extrapolated from those.  Target: each
  re-evaluation after the first 100 times faster than re-running the faster
  peer.

``references``: the stored references of the rooms without a closed form
(`references`), checked against their scenes (a reference whose exported
scene has changed is refused as stale) and summarised; with
``--regenerate [--room NAME] [--seeds N] [--spp N]`` path-traced again,
with ``--extend --seeds N`` given more seeds up to N, with ``--direct``
their direct part made again (Mitsuba at reflectance 0 and the direct light
by quadrature, `quadrature`: the reference's direct light is the latter's).
``accuracy``: nishita-jax at its default settings (and ``--width W``, repeated
for a ladder) on every room with a stored reference: RMS and worst relative
error of sensor and grid totals, the reference's standard error beside,
cold wall time and mesh points (`accuracy`).

``skips``: what each stage skipped and what that saved, from
``Result.summary()["skipped"]``.  ``scale`` (only when named): time and peak memory against mesh points from
about 10^3 up, dense and tiled, the fitted exponents, and ``solve_batch`` of
10 000 reflectance sets on one against two forced host devices (`scale`).
``stress``: the slower variants of
``tests/test_stress.py`` (reflectance 0.999, 1 mm to 1 km, float32, edges
and corners, near-coincident faces, slivers, grazing sources, a source a
hair's breadth from a wall), each printing its error.

Timings on a shared machine are noisy: the load average is printed before
and after each suite and stored in the JSON.

Layout: `metrics` (references and error arithmetic), `references` (the
stored Mitsuba references), `accuracy` (the suite scored on them), `measure`
(fresh-process workers), `kernels` (the interreflection core's timed
cases), `known` (the closed-form suites), `core` (rows, ladders, scoring),
`peers`, `workloads` (W1-W4), `stress` (skips and stress), `micro` (the
stages' micro-benchmarks), `scale` (points and devices), `output` (tables, JSON, plot); this file holds
`main`.  The scenes are built by `nishita_jax.examples.builders`.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import traceback
from typing import Callable, Sequence

from ..precision import enable_float64
from .core import Bench, Row
from .known import absorbed_flux, convergence_table, energy_balance, sphere_scene, sphere_table, stage_table
from .measure import load_average, peers_available
from .metrics import median_reference, relative_errors, setting_for_error, sphere_reference, time_at_error
from .micro import suite_direct, suite_fit, suite_render, suite_shadows, suite_solve, suite_visibility
from .output import write_outputs
from .peers import suite_peers
from .accuracy import suite_accuracy
from .references import suite_references
from .scale import suite_scale
from .stress import (
    EDGE_SENSORS,
    edge_scene_pair,
    grazing_cases,
    grazing_errors,
    hemisphere_direct,
    stress_cases,
    stress_flux_balance,
    suite_skips,
    suite_stress,
)
from .workloads import suite_w1, suite_w2, suite_w3, suite_w4

__all__ = [
    "Bench",
    "EDGE_SENSORS",
    "Row",
    "absorbed_flux",
    "convergence_table",
    "edge_scene_pair",
    "energy_balance",
    "grazing_cases",
    "grazing_errors",
    "hemisphere_direct",
    "median_reference",
    "peers_available",
    "relative_errors",
    "setting_for_error",
    "sphere_reference",
    "sphere_scene",
    "sphere_table",
    "stage_table",
    "stress_cases",
    "stress_flux_balance",
    "suite_direct",
    "suite_fit",
    "suite_peers",
    "suite_accuracy",
    "suite_references",
    "suite_render",
    "suite_scale",
    "suite_shadows",
    "suite_skips",
    "suite_solve",
    "suite_stress",
    "suite_visibility",
    "suite_w1",
    "suite_w2",
    "suite_w3",
    "suite_w4",
    "time_at_error",
    "write_outputs",
    "main",
]

#: the suites a run without names runs (against the peers, the workloads, known answers)
SUITES = ("energy", "convergence", "sphere", "stages", "references", "accuracy", "peers", "w1", "w2", "w3", "w4", "skips", "stress")
#: the micro-benchmarks of the stages (`micro`): only when named
MICRO = ("direct", "shadows", "visibility", "solve", "fit", "render", "scale")
QUICK_DEFAULT = ("peers", "w1", "w4", "skips")

_SUITE_FUNCTIONS: dict[str, Callable[[Bench], None]] = {
    "references": suite_references, "accuracy": suite_accuracy, "peers": suite_peers, "w1": suite_w1, "w2": suite_w2, "w3": suite_w3, "w4": suite_w4, "skips": suite_skips, "stress": suite_stress,
    "direct": suite_direct, "shadows": suite_shadows, "visibility": suite_visibility, "solve": suite_solve, "fit": suite_fit,
    "render": suite_render, "scale": suite_scale,
}


def main(argv: Sequence[str] | None = None) -> int:
    """``nishita-jax bench [SUITE ...] [--quick] [--out DIR]`` (see the module docstring)."""
    enable_float64()
    p = argparse.ArgumentParser(prog="nishita-jax bench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("suite", nargs="*", help=f"any of {', '.join(SUITES + MICRO)} (default: {', '.join(SUITES)}; "
                                            f"with --quick: {', '.join(QUICK_DEFAULT)})")
    p.add_argument("--quick", action="store_true", help="small ladders and one peer setting each, no W2/W3: under two minutes")
    p.add_argument("--out", default="bench-out", help="folder for bench.md, bench.json and bench.png (default ./bench-out)")
    p.add_argument("--room", action="append", help="references, accuracy: only this room (repeat for more)")
    p.add_argument("--width", type=float, action="append", help="accuracy: also this mesh width, m (repeat for a ladder)")
    p.add_argument("--regenerate", action="store_true", help="references: path-trace the stored references again (long)")
    p.add_argument("--extend", action="store_true", help="references: add seeds to the stored references, up to --seeds in all")
    p.add_argument("--direct", action="store_true", help="references: make the stored references' direct part again "
                   "(Mitsuba at reflectance 0, and the direct light by quadrature)")
    p.add_argument("--seeds", type=int, help="references --regenerate: independent seeds per room (default 16)")
    p.add_argument("--spp", type=int, help="references --regenerate: paths per point per seed (default 2^18)")
    args = p.parse_args(argv)
    suites = args.suite or list(QUICK_DEFAULT if args.quick else SUITES)
    for s in suites:
        if s not in SUITES + MICRO:
            p.error(f"unknown suite {s} (choose from {', '.join(SUITES + MICRO)})")
    if args.quick and ({"w2", "w3"} & set(suites)):
        p.error("--quick leaves out W2 and W3 (they need minutes)")
    bench = Bench(out=os.path.abspath(args.out), quick=args.quick,
                  options={"rooms": args.room, "regenerate": args.regenerate, "extend": args.extend, "direct": args.direct, "seeds": args.seeds, "spp": args.spp,
                           "widths": args.width})
    started = datetime.datetime.now().isoformat(timespec="seconds")
    load_before = load_average()
    print(f"nishita-jax bench: {', '.join(suites)}{' (quick)' if args.quick else ''}; load {load_before} on {os.cpu_count()} CPUs; "
          f"peers {bench.peers}")
    q = args.quick
    for suite in suites:
        try:
            _run_suite(bench, suite, q)
        except Exception as exc:  # noqa: BLE001
            # one failed suite (a peer's crash, or a bug here) must not lose the figures of the others
            traceback.print_exc()
            bench.say(f"suite {suite} failed: {type(exc).__name__}: {exc}")
        write_outputs(bench, started, load_before, final=False)
    write_outputs(bench, started, load_before)
    if bench.targets:
        print("\n## targets")
        for t in bench.targets:
            state = "MET" if t["met"] else ("NOT MET" if t["met"] is not None else "stated")
            print(f"- {t['workload']}: {t['target']}: {state} -- {t['numbers']}")
    return 0


def _run_suite(bench: Bench, suite: str, q: bool) -> None:
    if suite == "energy":
        bench.table("energy balance, closed room (rho 0.5, point source)", energy_balance((0.8, 0.5) if q else (0.8, 0.5, 0.35, 0.25, 0.18)))
    elif suite == "convergence":
        for name in ("computer-room", "computer-room-day"):
            bench.table(f"convergence, {name} (reference: width {0.3 if q else 0.1} m)",
                        convergence_table(name, (0.6, 0.4) if q else (0.6, 0.4, 0.3, 0.2, 0.15), 0.3 if q else 0.1))
    elif suite == "sphere":
        bench.table("integrating sphere (rho 0.8, R 2 m)", sphere_table((1, 2) if q else (1, 2, 3)))
    elif suite == "stages":
        bench.table("seconds per stage, computer room", stage_table((1000,) if q else (1000, 5000, 20000)))
    else:
        _SUITE_FUNCTIONS[suite](bench)


if __name__ == "__main__":
    sys.exit(main())
