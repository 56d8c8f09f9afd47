"""Shadow functions v_ij: segment queries per second and visibility_matrix seconds.

A stand-in for a furnished room until the real mesh is wired in: an 8 x 6 x 3 m
room (not an occluder) with two desks, a monitor on each, a cabinet against a
wall, two chairs and a tilted box, and n points spread uniformly by area over
the room's inner faces and the solids' outer faces.

    /tmp/venv/bin/python benchmarks/bench_visibility.py [--sizes 1000 5000 20000] [--numpy-max 5000]

Prints one line per measurement.  Set OPENBLAS_NUM_THREADS=1 on a busy machine.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from nishita_jax.geometry import box_polyhedron
from nishita_jax.visibility import HAVE_EMBREE, Occluders, segments_visible, visibility_matrix

ROOM = ([0.0, 0.0, 0.0], [8.0, 6.0, 3.0])


def furnished_room(n: int, seed: int = 0):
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


def segment_rate(occ: Occluders, n: int, length_scale: float, rng) -> tuple[float, float]:
    """Queries per second for random segments between surface points, and the fraction blocked."""
    _, pts, _, _ = furnished_room(4000, seed=1)
    a = pts[rng.integers(0, len(pts), n)]
    b = pts[rng.integers(0, len(pts), n)]
    segments_visible(occ, a[:100], b[:100], length_scale=length_scale)  # build the Embree frame
    t0 = time.perf_counter()
    vis = segments_visible(occ, a, b, length_scale=length_scale)
    return n / (time.perf_counter() - t0), float(np.mean(~vis))


def raw_embree_rate(occ: Occluders, n: int, length_scale: float, rng) -> float:
    """Queries per second of one Embree pass alone, on the same kind of segments."""
    _, pts, _, _ = furnished_room(4000, seed=1)
    a = pts[rng.integers(0, len(pts), n)]
    b = pts[rng.integers(0, len(pts), n)]
    frame = occ.frame(length_scale)
    t0 = time.perf_counter()
    frame.hits(frame.grown, a, b - a, np.ones(n))
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 5000, 20000])
    ap.add_argument("--numpy-max", type=int, default=5000, help="largest n timed with the NumPy backend")
    ap.add_argument("--segments", type=int, default=1_000_000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    solids, _, _, scale = furnished_room(10)
    backends = [True, False] if HAVE_EMBREE else [False]
    print(f"furnished room: {len(solids)} solids, length scale {scale:.3f} m, embreex {'found' if HAVE_EMBREE else 'missing'}")
    for use in backends:
        occ = Occluders(solids, use_embree=use)
        m = args.segments if use else args.segments // 5
        rate, blocked = segment_rate(occ, m, scale, rng)
        print(f"segments_visible  backend={occ.backend:6s} {m:>9d} segments  {rate / 1e6:7.2f} M/s  blocked {blocked:.1%}")
        if use:
            print(f"  raw Embree occluded queries (float32, one mesh, no classification): {raw_embree_rate(occ, m, scale, rng) / 1e6:.2f} M/s")
    for n in args.sizes:
        solids, p, nrm, scale = furnished_room(n)
        dense = None
        for use in backends:
            if not use and n > args.numpy_max:
                continue
            occ = Occluders(solids, use_embree=use)
            v = visibility_matrix(occ, p, nrm, length_scale=scale)
            agree = ""
            if n <= 5000:
                d = v.dense()
                if dense is None:
                    dense = d
                else:
                    agree = f"  agrees with embree: {bool(np.array_equal(d, dense))}"
            print(
                f"visibility_matrix n={n:6d} backend={v.backend:6s} {v.seconds:8.2f} s  "
                f"pairs {v.pairs_total:>10d} facing {v.pairs_facing:>10d} tested {v.pairs_tested:>10d} "
                f"blocked {v.pairs_blocked:>10d} exact {v.pairs_exact:>8d}  "
                f"{v.pairs_tested / max(v.seconds, 1e-9) / 1e6:5.2f} M tested/s  {v.nbytes / 2**20:7.1f} MiB{agree}"
            )


if __name__ == "__main__":
    main()
