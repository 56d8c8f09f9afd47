"""The interreflection core's measured cases: a meshed box room, random shadow bits, one operator timed.

`solve_case` is run in a fresh process per case by the ``solve`` suite
(`micro.suite_solve`, through `measure.spawn`), so that each case's peak
memory is its own.
"""

from __future__ import annotations

import resource
import time
from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._types import NDArray
from ..formfactor import mesh_operator
from ..geometry import box_polyhedron
from ..mesh import Mesh, build_mesh
from ..scene import Scene, Surface
from ..solve import Series, solve_interreflection
from ..stats import stage_summary
from ..visibility import PackedVisibility

__all__ = ["room_mesh", "random_bits", "timeit", "solve_case"]


def room_mesh(n_target: int) -> Mesh:
    """The package's mesh of an empty 8 x 6 x 3 m box room at about `n_target` points."""
    room = Surface("room", box_polyhedron([0, 0, 0], [8, 6, 3]), ("wall",) * 6, is_room=True)
    scene = Scene(materials={"wall": 0.6}, room=room)
    area = 2 * (8 * 6 + 8 * 3 + 6 * 3)
    return build_mesh(scene, float(np.sqrt(area / n_target)))


def random_bits(n: int, blocked: float, seed: int = 0) -> PackedVisibility:
    """Random shadow bits (a fraction `blocked` of pairs), so that a tiled product pays for unpacking them."""
    rng = np.random.default_rng(seed)
    # row blocks, so that no n x n bool matrix exists at n = 20000
    bits = np.concatenate([
        np.packbits(rng.random((min(2000, n - i0), n), dtype=np.float32) >= blocked, axis=1, bitorder="little")
        for i0 in range(0, n, 2000)
    ])
    return PackedVisibility(n, bits, False, n * (n - 1) // 2, None, 0, 0, 0.0, "random", bitorder="little")


def timeit(f: Callable[[], object], reps: int) -> float:
    """Seconds per call of `f`, after one call that compiles."""
    f()
    t = time.perf_counter()
    for _ in range(reps):
        f()
    return (time.perf_counter() - t) / reps


def solve_case(n_target: int, kind: str, dtype_name: str) -> dict:
    """Build one operator (dense or tiled, float32 or float64) on `room_mesh`; time its product and a bounce."""
    dtype = jnp.float64 if dtype_name == "float64" else jnp.float32
    mesh = room_mesh(n_target)
    n = mesh.n
    t0 = time.perf_counter()
    vis = random_bits(n, 0.1)
    t_vis = time.perf_counter() - t0
    t0 = time.perf_counter()
    op = mesh_operator(mesh, vis, kind=kind, dtype=dtype)
    jax.block_until_ready(jax.tree_util.tree_leaves(op))
    t_build = time.perf_counter() - t0
    rss_build = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    x = jnp.asarray(np.random.default_rng(1).random(n), dtype)
    mv = eqx.filter_jit(lambda o, v: o.matvec(v))
    reps = 3 if n > 10000 else 10
    t_mv = timeit(lambda: mv(op, x).block_until_ready(), reps)
    rho = jnp.full(n, 0.6, dtype)
    bounces = 4 if n > 10000 else 10
    t_series = timeit(lambda: solve_interreflection(op, rho, x, method=Series(bounces=bounces)).total.block_until_ready(), 1)
    stats = stage_summary(op.stats)
    return {
        "n": n, "kind": kind, "dtype": dtype_name, "tile": stats["tile"], "near_pairs": stats["near_pairs"],
        "build_s": t_build, "bits_s": t_vis, "matvec_s": t_mv, "bounce_s": t_series / bounces,
        "pairs_per_s": n * n / t_mv, "rows_scaled": stats["rows_scaled"],
        "row_sum_max": stats["row_sum_max"], "row_sum_min": stats["row_sum_min"],
        "rss_build_mb": rss_build,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "operator_mb": stats["memory_bytes"] / 2**20,
        "device": str(jax.devices()[0]),
    }
