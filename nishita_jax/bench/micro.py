"""Micro-benchmarks of the stages: ``nishita-jax bench direct|shadows|visibility|solve|fit|render``.

Each suite prints its figures as tables (they also go to bench.md and
bench.json); ``--quick`` runs each at a small size.  They run only when
named: the default suites are the ones against the peers.

* ``direct``: points per second of the unshadowed direct illuminance, per
  source kind (the sources of the scene format's example), on random floor
  points of an 8 x 6 x 3 m room;
* ``shadows``: direct light with shadows in the shipped computer room: how
  many point-light pairs the shadow volumes settle, and the rate of the
  exact penumbra path;
* ``visibility``: shadow functions v_ij in a furnished room: segment queries
  per second and `visibility_matrix` seconds, Embree and NumPy;
* ``solve``: the form-factor kernel's pairs per second; seconds per bounce,
  dense and tiled, at 1 000 - 20 000 points (each case in its own process);
  the point formula against the exact factor and the row sums against the
  near-field radius; float32 against float64;
* ``fit``: a fit of the survey's five materials to its 40 readings (cold and
  warm) and batch throughput against a Python loop of single solves;
* ``render``: rays per second at the camera's view, split by stage.
"""

from __future__ import annotations

import dataclasses
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from .._tolerance import TOL
from .._types import NDArray
from ..batch import default_chunk, solve_batch
from ..examples import example_path, load_example
from ..formfactor import make_operator, mesh_operator, pair_factors
from ..geometry import ConvexPolyhedron, box_polyhedron
from ..lights import direct_illuminance
from ..mesh import build_mesh
from ..pipeline import evaluate, method_for, prepare
from ..render import render
from ..scene import AreaLight
from ..scenefile import scene_from_dict
from ..nearfield import mesh_positions, near_field
from .. import penumbra
from ..penumbra import visible_polygon_illuminance
from ..volumes import classify_points, shadow_volumes
from ..solve import LinearSolve, Series, solve_interreflection
from ..stats import stage_summary
from ..visibility import HAVE_EMBREE, Occluders, PackedVisibility, segments_visible, visibility_matrix
from .core import Bench
from .kernels import random_bits, room_mesh, timeit
from .measure import spawn

__all__ = ["suite_direct", "suite_shadows", "suite_visibility", "suite_solve", "suite_fit", "suite_render", "furnished_room"]


# ----------------------------------------------------------------------------- direct


def _direct_sources() -> dict:
    """One light of each kind, as the scene format writes them (the IES file is the shipped downlight)."""
    ies = os.path.join(os.path.dirname(example_path("computer-room")), "downlight.ies")
    lights = [
        {"type": "point", "position": [4, 3, 2.9], "intensity": 1000.0},
        {"type": "point", "position": [4, 3, 2.9], "ies": ies, "aim": [0, 0, -1], "c0": [1, 0, 0]},
        {"type": "linear", "start": [2, 1, 2.95], "end": [2, 5, 2.95], "intensity": 250.0},
        {"type": "area", "vertices": [[3, 2, 2.99], [3, 2.6, 2.99], [4.2, 2.6, 2.99], [4.2, 2, 2.99]], "luminance": 3000.0},
        {"type": "polyhedron", "min": [5, 3, 2.6], "max": [5.6, 3.3, 2.8], "luminance": 2000.0},
    ]
    scene = scene_from_dict({"light": lights})
    names = ("point", "ies", "linear", "area (4 vertices)", "polyhedron (box)")
    return dict(zip(names, scene.lights))


def suite_direct(bench: Bench) -> None:
    """Points per second of the unshadowed direct light, per source kind (best of the repeats)."""
    n, repeat = (20_000, 1) if bench.quick else (100_000, 3)
    rng = np.random.default_rng(0)
    pts = rng.uniform([0, 0, 0], [8, 6, 0.8], size=(n, 3))
    nrm = np.broadcast_to([0.0, 0.0, 1.0], pts.shape).copy()
    rows = []
    for name, light in _direct_sources().items():
        best = np.inf
        for _ in range(repeat):
            t = time.perf_counter()
            e = np.asarray(light.illuminance(pts, nrm))
            best = min(best, time.perf_counter() - t)
        rows.append({"source": name, "points": n, "points/s": n / best, "ms": best * 1e3, "mean E lx": float(e.mean()),
                     "finite": bool(np.all(np.isfinite(e)))})
    bench.table(f"direct light without shadows, points per second (best of {repeat})", rows)


# ----------------------------------------------------------------------------- shadows


def suite_shadows(bench: Bench, example: str = "computer-room") -> None:
    """The shipped computer room: the pairs the shadow volumes settle, and the exact path's rate."""
    width = 0.25 if bench.quick else 0.1
    scene = load_example(example)
    mesh = build_mesh(scene, width)
    offset = 1 if scene.room is not None else 0
    owner = np.where(mesh.surface >= offset, mesh.surface - offset, -1)
    solids = [s.polyhedron for s in scene.solids]
    scale = scene.length_scale
    clock = time.perf_counter()
    res = direct_illuminance(mesh.points, mesh.normals, scene.lights, solids, owner=owner, length_scale=scale)
    total = time.perf_counter() - clock
    st = stage_summary(res.stats)
    rows = [{"light": k, "lit": s["lit"], "umbra": s["umbra"], "exact": s["penumbra"], "skipped": s["skipped"], "seconds": s["seconds"]}
            for k, s in enumerate(st["lights"])]
    bench.table(f"shadows, {example}: {mesh.n} mesh points at {width} m, {len(solids)} solids", rows)
    bench.say(f"shadows: settled without the exact path {st['settled_share']:.1%} of point-light pairs; direct_illuminance {total:.2f} s")
    exact = []
    for k, light in enumerate(scene.lights):
        if not isinstance(light, AreaLight):
            continue
        v = np.asarray(light.vertices)
        vol = shadow_volumes(v, solids, reach=scale, length_scale=scale)
        um, near = classify_points(mesh.points, vol, owner, TOL.ray_offset * scale)
        reached = light.illuminance(mesh.points, mesh.normals) > 0.0
        go = np.flatnonzero(~um & near.any(axis=1) & reached)
        seconds, values = [], []
        # the shipped split beside the line arrangement alone (INCLUSION_MAX 0: the path before
        # inclusion-exclusion), in the same run
        for most in (penumbra.INCLUSION_MAX, 0):
            shipped, penumbra.INCLUSION_MAX = penumbra.INCLUSION_MAX, most
            try:
                clock = time.perf_counter()
                values.append(visible_polygon_illuminance(mesh.points[go], mesh.normals[go], v, light.luminance, vol.occluders,
                                                          near[go], length_scale=scale))
                seconds.append(time.perf_counter() - clock)
            finally:
                penumbra.INCLUSION_MAX = shipped
        dt, dt_arr = seconds
        exact.append({"light": k, "points": len(go), "seconds": dt, "points/s": len(go) / dt if dt > 0 else None,
                      "arrangement only, s": dt_arr, "max difference, lux": float(np.abs(values[0] - values[1]).max(initial=0.0)),
                      "occluders near a point, mean": float(near[go].sum(axis=1).mean()) if len(go) else 0.0,
                      "max": int(near[go].sum(axis=1).max()) if len(go) else 0})
    bench.table("shadows: the exact penumbra path alone", exact)


# ----------------------------------------------------------------------------- visibility

ROOM = ([0.0, 0.0, 0.0], [8.0, 6.0, 3.0])


def furnished_room(n: int, seed: int = 0) -> tuple[list[ConvexPolyhedron], NDArray, NDArray, float]:
    """(solids, n points spread by area over the room's inner and the solids' outer faces, their normals, length scale):
    an 8 x 6 x 3 m room with two desks, a monitor on each, a cabinet, two chairs and a tilted box."""
    rng = np.random.default_rng(seed)
    room = box_polyhedron(*ROOM)
    solids = [
        box_polyhedron([1.0, 1.0, 0.0], [2.6, 1.8, 0.72]),  # desks
        box_polyhedron([4.0, 1.0, 0.0], [5.6, 1.8, 0.72]),
        box_polyhedron([1.6, 1.3, 0.72], [2.1, 1.5, 1.1]),  # monitors resting on them
        box_polyhedron([4.6, 1.3, 0.72], [5.1, 1.5, 1.1]),
        box_polyhedron([7.4, 2.0, 0.0], [8.0, 4.0, 2.0]),  # cabinet against the wall x = 8
        box_polyhedron([1.5, 2.1, 0.0], [2.0, 2.6, 0.45]),  # chairs
        box_polyhedron([4.5, 2.1, 0.0], [5.0, 2.6, 0.45]),
        box_polyhedron([-0.4, -0.3, -0.5], [0.4, 0.3, 0.5]).transformed(
            np.array([[0.8, -0.6, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]]), [3.0, 4.5, 0.5]
        ),
    ]
    faces = []
    for poly, sign in [(room, -1.0)] + [(s, 1.0) for s in solids]:
        for k, f in enumerate(poly.faces):
            faces.append((poly.vertices[f], sign * poly.planes[k, :3]))
    quads = np.array([v for v, _ in faces])
    normals = np.array([m for _, m in faces])
    areas = np.linalg.norm(np.cross(quads[:, 1] - quads[:, 0], quads[:, 3] - quads[:, 0]), axis=1)
    which = rng.choice(len(faces), size=n, p=areas / areas.sum())
    u, v = rng.random((2, n, 1))
    q = quads[which]
    points = q[:, 0] + u * (q[:, 1] - q[:, 0]) + v * (q[:, 3] - q[:, 0])
    return solids, points, normals[which], float(np.linalg.norm(np.subtract(*ROOM)))


def _segment_rate(occ: Occluders, n: int, length_scale: float, rng: np.random.Generator) -> tuple[float, float]:
    """Queries per second for random segments between surface points, and the fraction blocked."""
    _, pts, _, _ = furnished_room(4000, seed=1)
    a = pts[rng.integers(0, len(pts), n)]
    b = pts[rng.integers(0, len(pts), n)]
    segments_visible(occ, a[:100], b[:100], length_scale=length_scale)  # builds the Embree scene
    t0 = time.perf_counter()
    vis = segments_visible(occ, a, b, length_scale=length_scale)
    return n / (time.perf_counter() - t0), float(np.mean(~vis))


def suite_visibility(bench: Bench) -> None:
    """Segment queries per second and `visibility_matrix` at each size, per backend."""
    sizes, numpy_max, segments = ((1000,), 1000, 100_000) if bench.quick else ((1000, 5000, 20000), 5000, 1_000_000)
    rng = np.random.default_rng(0)
    solids, _, _, scale = furnished_room(10)
    backends = [True, False] if HAVE_EMBREE else [False]
    rows = []
    for use in backends:
        occ = Occluders(solids, use_embree=use)
        m = segments if use else segments // 5
        rate, blocked = _segment_rate(occ, m, scale, rng)
        rows.append({"backend": occ.backend, "segments": m, "M segments/s": rate / 1e6, "blocked": blocked})
    bench.table(f"segments_visible, furnished room ({len(solids)} solids, embreex {'found' if HAVE_EMBREE else 'missing'})", rows)
    rows = []
    for n in sizes:
        solids, p, nrm, scale = furnished_room(n)
        dense = None
        for use in backends:
            if not use and n > numpy_max:
                continue
            v = visibility_matrix(Occluders(solids, use_embree=use), p, nrm, length_scale=scale)
            agree = None
            if n <= 5000:
                d = v.dense()
                dense, agree = (d, None) if dense is None else (dense, bool(np.array_equal(d, dense)))
            rows.append({"n": n, "backend": v.backend, "seconds": v.seconds, "pairs": v.pairs_total, "facing": v.pairs_facing,
                         "tested": v.pairs_tested, "blocked": v.pairs_blocked, "exact": v.pairs_exact,
                         "M tested/s": v.pairs_tested / max(v.seconds, 1e-9) / 1e6, "MiB": v.nbytes / 2**20, "agrees with embree": agree})
    bench.table("visibility_matrix", rows)


# ----------------------------------------------------------------------------- solve


def _kernel_pairs_per_second(bench: Bench) -> None:
    t_rows, n = 128, 4096 if bench.quick else 16384  # one row tile against every column, as in the tiled product
    rng = np.random.default_rng(0)
    p = rng.normal(size=(n, 3))
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    area = rng.uniform(0.01, 0.1, n)
    r2 = np.full(n, 1e-4)
    rows = []
    for dt in (jnp.float32, jnp.float64):
        block_rows = tuple(jnp.asarray(a[:t_rows], dt) for a in (*p.T, *nrm.T, r2))
        cols = tuple(jnp.asarray(a, dt) for a in (*p.T, *nrm.T, area, r2))
        x = jnp.asarray(rng.random(n), dt)
        f = jax.jit(lambda r, c, x: pair_factors(r, c) @ x)
        t = timeit(lambda: f(block_rows, cols, x).block_until_ready(), 20)
        P, N, A = (jnp.asarray(a, dt) for a in (p, nrm, area))

        def aos(P, N, A, x):
            # array of structures, for comparison: (t, n, 3) differences
            d = P[None, :, :] - P[:t_rows, None, :]
            r2_ = jnp.maximum((d * d).sum(-1), 1e-4)
            ci = jnp.maximum((N[:t_rows, None, :] * d).sum(-1), 0)
            cj = jnp.maximum(-(N[None, :, :] * d).sum(-1), 0)
            return (ci * cj * A[None, :] / (jnp.pi * r2_ * r2_)) @ x

        g = jax.jit(aos)
        t_aos = timeit(lambda: g(P, N, A, x).block_until_ready(), 5)
        rows.append({"dtype": jnp.dtype(dt).name, "M pairs/s (structure of arrays)": t_rows * n / t / 1e6,
                     "M pairs/s ((t, n, 3) arrays)": t_rows * n / t_aos / 1e6, "ratio": t_aos / t})
    bench.table(f"form-factor kernel, a {t_rows} x {n} block fused with its mat-vec ({jax.devices()[0]})", rows)


def _bounce_table(bench: Bench, sizes: tuple[int, ...]) -> None:
    rows = []
    for n in sizes:
        dense = None
        for kind in ("dense", "tiled"):
            try:
                r = spawn("solve_case", {"n": n, "kind": kind, "dtype": "float64"})
            except Exception as exc:  # noqa: BLE001 - a case that runs out of memory is itself a figure
                bench.say(f"  solve n={n} {kind}: failed ({exc})")
                continue
            dense = r if kind == "dense" else dense
            rows.append({"n": r["n"], "kind": kind, "tile": r["tile"], "build s": r["build_s"], "bounce s": r["bounce_s"],
                         "mat-vec s": r["matvec_s"], "M pairs/s": r["pairs_per_s"] / 1e6,
                         "tiled/dense": r["matvec_s"] / dense["matvec_s"] if dense else None, "operator MB": r["operator_mb"],
                         "RSS MB built": r["rss_build_mb"], "RSS MB peak": r["peak_rss_mb"], "rows capped": r["rows_scaled"]})
    bench.table("seconds per bounce (float64), each case in its own process", rows)


def _near_field_tables(bench: Bench) -> None:
    mesh = room_mesh(1100)
    scale = 0.5  # a 4 x 3 x 1.5 m room
    pos = mesh_positions(mesh) * scale
    poly = mesh.cell_polygons * scale
    area, size = mesh.area * scale**2, mesh.cell_size * scale
    vis = PackedVisibility.all_ones(mesh.n)
    nf = near_field(pos, mesh.normals, area, poly, mesh.cell_counts, size, vis, c=8.0)
    d = np.linalg.norm(pos[nf.rows] - pos[nf.cols], axis=1) / size[nf.rows]
    ker = nf.exact - nf.correction
    pos_ex = nf.exact > 0
    rel = np.abs(ker - nf.exact) / np.where(pos_ex, nf.exact, 1)
    rows = []
    for lo, hi in [(0, 1), (1, 1.5), (1.5, 2), (2, 2.5), (2.5, 3), (3, 4), (4, 5), (5, 6), (6, 8)]:
        s = (d >= lo) & (d < hi) & pos_ex
        if s.any():
            row_err = np.bincount(nf.rows[s], weights=(ker - nf.exact)[s], minlength=mesh.n)
            rows.append({"distance/width": f"[{lo:g}, {hi:g})", "pairs": int(s.sum()), "max rel err": float(rel[s].max()),
                         "median": float(np.median(rel[s])), "worst row error": float(np.abs(row_err).max())})
    bench.table(f"point formula against the exact factor, {mesh.n}-point box room, pairs off a common plane", rows)
    rows = []
    for c in (0.0, 1.0, 2.0, 3.0, 4.0, 6.0):
        t = time.perf_counter()
        nf = near_field(pos, mesh.normals, area, poly, mesh.cell_counts, size, vis, c=c)
        op = make_operator(pos, mesh.normals, area, vis, nf, kind="dense", cap_row_sums=False)
        rs = np.asarray(op.row_sums())
        rows.append({"c": c, "pairs": nf.pairs, "min": float(rs.min()), "max": float(rs.max()), "mean": float(rs.mean()),
                     "rows > 1": float((rs > 1).mean()), "seconds": time.perf_counter() - t})
    bench.table("row sums of G (uncapped) against the near-field radius c", rows)


def _float32_error(bench: Bench) -> None:
    mesh = room_mesh(2000)
    vis = random_bits(mesh.n, 0.1)
    d = np.array([4.0, 3.0, 2.9]) - mesh.points
    r2 = (d * d).sum(1)
    e0 = 1000 * np.maximum((d * mesh.normals).sum(1), 0) / r2**1.5
    rho = np.full(mesh.n, 0.7)
    rows = []
    for method in (Series(rtol=1e-7), LinearSolve()):
        out = {}
        for dt in (jnp.float64, jnp.float32):
            op = mesh_operator(mesh, vis, dtype=dt)
            out[dt] = np.asarray(solve_interreflection(op, rho, e0, method=method).indirect, np.float64)
        err = np.abs(out[jnp.float32] - out[jnp.float64])
        rows.append({"method": type(method).__name__, "max |error| / max indirect": float(err.max() / out[jnp.float64].max()),
                     "median relative": float(np.median(err / np.maximum(out[jnp.float64], 1e-300)))})
    bench.table(f"float32 against float64, {mesh.n} points, rho = 0.7, a point source", rows)


def suite_solve(bench: Bench) -> None:
    """The interreflection core: kernel rate, seconds per bounce, near field, float32."""
    _kernel_pairs_per_second(bench)
    _bounce_table(bench, (1000,) if bench.quick else (1000, 5000, 20000))
    _near_field_tables(bench)
    _float32_error(bench)


# ----------------------------------------------------------------------------- fit


def suite_fit(bench: Bench) -> None:
    """The survey's fit, cold and warm, and batch solves against a Python loop of single solves."""
    from ..fit import fit  # optimistix, slow to import: only this suite pays for it

    batches, loop = ((1, 10), 5) if bench.quick else ((1, 10, 100, 1000), 20)
    scene = load_example("computer-room-survey")
    t0 = time.perf_counter()
    prepared = prepare(scene, warm_start=True)  # as `fit` prepares a scene
    t_prep = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = fit(prepared)
    cold = time.perf_counter() - t0
    readings = np.array([s.measured for s in scene.sensors]) * 1.01
    t0 = time.perf_counter()
    res2 = fit(prepared, measured=readings)
    warm = time.perf_counter() - t0
    bench.table(f"fit of {', '.join(scene.fit.free)} to {len(readings)} readings ({prepared.mesh.n} mesh points, "
                f"{prepared.operator.kind} form factors)", [
        {"what": "prepare (geometry and the warm start's basis, once)", "seconds": t_prep, "steps": None, "result": None},
        {"what": "fit, cold (with compilation)", "seconds": cold, "steps": res.steps, "result": res.message},
        {"what": "fit, warm (same prepared scene, other readings)", "seconds": warm, "steps": res2.steps, "result": res2.message},
    ])
    bench.say("fit: " + ", ".join(f"{m} {v:.4f} +- {res.std_error[m]:.4f}" for m, v in res.reflectance.items())
              + f"; rms residual {res.rms_residual:.2f} lux")
    method = method_for(scene)
    rng = np.random.default_rng(0)
    base = prepared.reflectance_vector()
    evaluate(prepared)
    sets = np.clip(base * rng.uniform(0.7, 1.3, (loop, len(base))), 0.0, 0.95)
    t0 = time.perf_counter()
    for r in sets:
        evaluate(prepared, dict(zip(prepared.material_names, r)), method=method)
    loop_rate = loop / (time.perf_counter() - t0)
    rows = [{"batch": 1, "chunk": None, "cold s": None, "warm s": None, "solves/s": loop_rate, "vs loop": 1.0, "bounces": "python loop"}]
    for b in batches:
        rho = np.clip(base * rng.uniform(0.7, 1.3, (b, len(base))), 0.0, 0.95)
        chunk = min(b, default_chunk(prepared.mesh.n))
        t0 = time.perf_counter()
        solve_batch(prepared, rho, method=method, chunk=chunk)
        t_cold = time.perf_counter() - t0
        t0 = time.perf_counter()
        out = solve_batch(prepared, rho[::-1].copy(), method=method, chunk=chunk)
        t_warm = time.perf_counter() - t0
        rows.append({"batch": b, "chunk": chunk, "cold s": t_cold, "warm s": t_warm, "solves/s": b / t_warm, "vs loop": b / t_warm / loop_rate,
                     "bounces": f"{out.bounces.min()}-{out.bounces.max()}"})
    bench.table(f"batch solves (solve_batch) against a Python loop of single solves (over {loop})", rows)


# ----------------------------------------------------------------------------- render


def suite_render(bench: Bench, example: str = "computer-room") -> None:
    """Rays per second of `render.render` at the camera's view, by stage (a made-up smooth indirect field)."""
    width, height, samples = (160, 120, 1) if bench.quick else (640, 480, 4)
    scene = load_example(example)
    scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=width, height=height))
    t0 = time.perf_counter()
    mesh = build_mesh(scene)
    t_mesh = time.perf_counter() - t0
    # only the lookup is timed, not the interreflection
    values = 20.0 + 5.0 * np.sin(mesh.points @ np.array([0.7, 0.4, 1.1]))
    small = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=32, height=24))
    render(small, mesh, values, samples=1, progress=False)  # warms up imports and first-call costs
    pic = render(scene, mesh, values, samples=samples, progress=False)
    sec = pic.metadata["seconds"]
    # the rays traced: with supersample "edges", the centres and the sub-grids of the edge pixels
    rays = int(pic.metadata["rays"])
    rows = [{"stage": stage, "seconds": sec[stage], "rays/s": rays / max(sec[stage], 1e-12)} for stage in ("rays", "direct", "indirect", "shading", "compose")]
    rows.append({"stage": "total", "seconds": sec["total"], "rays/s": rays / sec["total"]})
    bench.table(f"render {example!r}: {width} x {height} x {samples} samples, {rays} rays traced (supersample {pic.metadata['supersample']!r}, "
                f"{pic.metadata['supersampled_pixels']} pixels supersampled), mesh {mesh.n} points (built in {t_mesh:.3f} s)", rows)
    bench.say(f"render: pixels with a surface {np.mean(pic.face_id >= 0):.1%}; illuminance min/mean/max {pic.illuminance.min():.1f} / "
              f"{pic.illuminance.mean():.1f} / {pic.illuminance.max():.1f} lux")
