"""Figures for the interreflection core (nishita_jax.formfactor, nishita_jax.nearfield, nishita_jax.solve).

    python benchmarks/bench_solve.py                 # everything below, n = 1000 5000 20000
    python benchmarks/bench_solve.py --sizes 1000 5000
    python benchmarks/bench_solve.py --near-field    # only the near-field table
    python benchmarks/bench_solve.py --kernel        # only the kernel's pairs/s
    python benchmarks/bench_solve.py --one 5000 tiled float64   # one case (used internally)

Prints: pairs/s of the form-factor kernel; seconds per bounce, dense and
tiled, at each n (each case in its own process, so that its peak memory is
its own); the ratio of a tiled bounce to a dense n x n mat-vec; the point
formula's error by distance and the row sums of a closed room against the
near-field radius c; float32 against float64 on a ~2000-point room.

Meshes are the package's own (`build_mesh` of an empty box room, 8 x 6 x 3 m);
shadow bits are random (10% blocked, symmetric) so that the tiled product
pays for unpacking them.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

os.environ.setdefault("JAX_ENABLE_X64", "1")

import numpy as np  # noqa: E402


def _room_mesh(n_target: int):
    from nishita_jax.geometry import box_polyhedron
    from nishita_jax.mesh import build_mesh
    from nishita_jax.scene import Scene, Surface

    room = Surface("room", box_polyhedron([0, 0, 0], [8, 6, 3]), ("wall",) * 6, is_room=True)
    scene = Scene(materials={"wall": 0.6}, room=room)
    area = 2 * (8 * 6 + 8 * 3 + 6 * 3)
    width = np.sqrt(area / n_target)
    return build_mesh(scene, width)


def _random_bits(n: int, blocked: float, seed: int = 0):
    """A visibility.PackedVisibility of random shadow bits (a fraction `blocked` of pairs)."""
    from nishita_jax.visibility import PackedVisibility

    rng = np.random.default_rng(seed)
    # row blocks, so that no n x n bool matrix exists at n = 20000
    bits = np.concatenate([
        np.packbits(rng.random((min(2000, n - i0), n), dtype=np.float32) >= blocked, axis=1, bitorder="little")
        for i0 in range(0, n, 2000)
    ])
    return PackedVisibility(n, bits, False, n * (n - 1) // 2, None, 0, 0, 0.0, "random", bitorder="little")


def _timeit(f, reps: int) -> float:
    f()  # compile
    t = time.perf_counter()
    for _ in range(reps):
        f()
    return (time.perf_counter() - t) / reps


def one_case(n_target: int, kind: str, dtype_name: str) -> dict:
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from nishita_jax.formfactor import mesh_operator
    from nishita_jax.solve import Series, solve_interreflection

    dtype = jnp.float64 if dtype_name == "float64" else jnp.float32
    mesh = _room_mesh(n_target)
    n = mesh.n
    t0 = time.perf_counter()
    vis = _random_bits(n, 0.1)
    t_vis = time.perf_counter() - t0
    t0 = time.perf_counter()
    op = mesh_operator(mesh, vis, kind=kind, dtype=dtype)
    jax.block_until_ready(jax.tree_util.tree_leaves(op))
    t_build = time.perf_counter() - t0
    rss_build = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    x = jnp.asarray(np.random.default_rng(1).random(n), dtype)
    mv = eqx.filter_jit(lambda o, v: o.matvec(v))
    reps = 3 if n > 10000 else 10
    t_mv = _timeit(lambda: mv(op, x).block_until_ready(), reps)
    rho = jnp.full(n, 0.6, dtype)
    bounces = 4 if n > 10000 else 10
    t_series = _timeit(lambda: solve_interreflection(op, rho, x, method=Series(bounces=bounces)).total.block_until_ready(), 1)
    return {
        "n": n, "kind": kind, "dtype": dtype_name, "tile": op.stats["tile"], "near_pairs": op.stats["near_pairs"],
        "build_s": t_build, "bits_s": t_vis, "matvec_s": t_mv, "bounce_s": t_series / bounces,
        "pairs_per_s": n * n / t_mv, "rows_scaled": op.stats["rows_scaled"],
        "row_sum_max": op.stats["row_sum_max"], "row_sum_min": op.stats["row_sum_min"],
        "rss_build_mb": rss_build,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "operator_mb": op.stats["memory_bytes"] / 2**20,
        "device": str(jax.devices()[0]),
    }


def _run_case(n: int, kind: str, dtype: str) -> dict | None:
    out = subprocess.run([sys.executable, __file__, "--one", str(n), kind, dtype], capture_output=True, text=True)
    if out.returncode != 0:
        print(f"  n={n} {kind} {dtype}: failed ({out.stderr.strip().splitlines()[-1] if out.stderr else out.returncode})")
        return None
    return json.loads(out.stdout.strip().splitlines()[-1])


def kernel_pairs_per_second() -> None:
    import jax
    import jax.numpy as jnp

    from nishita_jax.formfactor import pair_factors

    t_rows, n = 128, 16384  # one row tile against every column, as in the tiled product
    rng = np.random.default_rng(0)
    p = rng.normal(size=(n, 3))
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    area = rng.uniform(0.01, 0.1, n)
    r2 = np.full(n, 1e-4)
    print(f"form-factor kernel, a {t_rows} x {n} block fused with its mat-vec ({jax.devices()[0]}):")
    for dt in (jnp.float32, jnp.float64):
        rows = tuple(jnp.asarray(a[:t_rows], dt) for a in (*p.T, *nrm.T, r2))
        cols = tuple(jnp.asarray(a, dt) for a in (*p.T, *nrm.T, area, r2))
        x = jnp.asarray(rng.random(n), dt)
        f = jax.jit(lambda r, c, x: pair_factors(r, c) @ x)
        t = _timeit(lambda: f(rows, cols, x).block_until_ready(), 20)
        P, N, A = (jnp.asarray(a, dt) for a in (p, nrm, area))

        def aos(P, N, A, x):
            # array of structures, for comparison: (t, n, 3) differences
            d = P[None, :, :] - P[:t_rows, None, :]
            r2_ = jnp.maximum((d * d).sum(-1), 1e-4)
            ci = jnp.maximum((N[:t_rows, None, :] * d).sum(-1), 0)
            cj = jnp.maximum(-(N[None, :, :] * d).sum(-1), 0)
            return (ci * cj * A[None, :] / (jnp.pi * r2_ * r2_)) @ x

        g = jax.jit(aos)
        t_aos = _timeit(lambda: g(P, N, A, x).block_until_ready(), 5)
        print(f"  {jnp.dtype(dt).name}: {t_rows * n / t / 1e6:6.0f} M pairs/s structure of arrays, "
              f"{t_rows * n / t_aos / 1e6:5.0f} M pairs/s (t, n, 3) arrays: x{t_aos / t:.0f}")


def near_field_table() -> None:
    import jax.numpy as jnp  # noqa: F401

    from nishita_jax.formfactor import make_operator
    from nishita_jax.nearfield import mesh_positions, near_field
    from nishita_jax.visibility import PackedVisibility

    mesh = _room_mesh(1100)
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
    print(f"point formula against the exact factor, {mesh.n}-point box room, pairs off a common plane:")
    print("  distance/width   pairs   max rel err   median   worst row error")
    for lo, hi in [(0, 1), (1, 1.5), (1.5, 2), (2, 2.5), (2.5, 3), (3, 4), (4, 5), (5, 6), (6, 8)]:
        s = (d >= lo) & (d < hi) & pos_ex
        if not s.any():
            continue
        row_err = np.bincount(nf.rows[s], weights=(ker - nf.exact)[s], minlength=mesh.n)
        print(f"  [{lo:3.1f}, {hi:3.1f})  {s.sum():9d}   {rel[s].max():10.4f}   {np.median(rel[s]):6.4f}   {np.abs(row_err).max():10.5f}")
    print("row sums of G (uncapped) against the near-field radius c:")
    for c in (0.0, 1.0, 2.0, 3.0, 4.0, 6.0):
        t = time.perf_counter()
        nf = near_field(pos, mesh.normals, area, poly, mesh.cell_counts, size, vis, c=c)
        op = make_operator(pos, mesh.normals, area, vis, nf, kind="dense", cap_row_sums=False)
        rs = np.asarray(op.row_sums())
        print(f"  c = {c:3.1f}: pairs {nf.pairs:7d}  min {rs.min():.4f}  max {rs.max():.4f}  mean {rs.mean():.5f}"
              f"  rows > 1: {(rs > 1).mean() * 100:4.1f}%  ({time.perf_counter() - t:.2f} s)")


def float32_error() -> None:
    import jax.numpy as jnp

    from nishita_jax.formfactor import mesh_operator
    from nishita_jax.solve import LinearSolve, Series, solve_interreflection

    mesh = _room_mesh(2000)
    vis = _random_bits(mesh.n, 0.1)
    d = np.array([4.0, 3.0, 2.9]) - mesh.points
    r2 = (d * d).sum(1)
    e0 = 1000 * np.maximum((d * mesh.normals).sum(1), 0) / r2**1.5
    rho = np.full(mesh.n, 0.7)
    print(f"float32 against float64, {mesh.n} points, rho = 0.7, a point source:")
    for method in (Series(rtol=1e-7), LinearSolve()):
        out = {}
        for dt in (jnp.float64, jnp.float32):
            op = mesh_operator(mesh, vis, dtype=dt)
            out[dt] = np.asarray(solve_interreflection(op, rho, e0, method=method).indirect, np.float64)
        err = np.abs(out[jnp.float32] - out[jnp.float64])
        print(f"  {type(method).__name__:11s}: max |error| / max indirect = {err.max() / out[jnp.float64].max():.2e},"
              f" median relative = {np.median(err / np.maximum(out[jnp.float64], 1e-300)):.2e}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[1000, 5000, 20000])
    ap.add_argument("--near-field", action="store_true")
    ap.add_argument("--kernel", action="store_true", help="only the kernel's pairs/s")
    ap.add_argument("--one", nargs=3, metavar=("N", "KIND", "DTYPE"))
    ap.add_argument("--dtype", default="float64")
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one_case(int(args.one[0]), args.one[1], args.one[2])))
        return
    if args.near_field:
        near_field_table()
        return
    if args.kernel:
        kernel_pairs_per_second()
        return
    kernel_pairs_per_second()
    print(f"seconds per bounce ({args.dtype}), each case in its own process:")
    print("      n  kind    tile  build s   bounce s   mat-vec s   M pairs/s  tiled/dense  operator MB  RSS MB (built, peak)  rows capped")
    for n in args.sizes:
        dense = _run_case(n, "dense", args.dtype)
        tiled = _run_case(n, "tiled", args.dtype)
        for r in (dense, tiled):
            if r is None:
                continue
            ratio = r["matvec_s"] / dense["matvec_s"] if dense else float("nan")
            print(f"  {r['n']:6d}  {r['kind']:5s} {r['tile']:6d}  {r['build_s']:7.2f}  {r['bounce_s']:9.4f}  {r['matvec_s']:10.4f}"
                  f"  {r['pairs_per_s'] / 1e6:10.0f}  {ratio:11.1f}  {r['operator_mb']:11.0f}  {r['rss_build_mb']:8.0f} {r['peak_rss_mb']:8.0f}"
                  f"     {r['rows_scaled']}")
    near_field_table()
    float32_error()


if __name__ == "__main__":
    main()
