"""Points per second of the unshadowed direct illuminance, per source kind.

    /tmp/venv/bin/python benchmarks/bench_direct.py [--points 100000] [--repeat 3]

Receivers are random points on the floor of a 8 x 6 x 3 m room, facing up;
the sources are those of the scene format's example.  Prints the best of
`repeat` runs.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from nishita_jax.direct import (
    point_illuminance,
    polygon_illuminance,
    polyhedron_illuminance,
    segment_illuminance,
)
from nishita_jax.geometry import box_polyhedron
from nishita_jax.ies import ies_candela_toward, load_ies


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    pts = rng.uniform([0, 0, 0], [8, 6, 0.8], size=(args.points, 3))
    nrm = np.broadcast_to([0.0, 0.0, 1.0], pts.shape).copy()
    from importlib.resources import files

    photometry = load_ies(files("nishita_jax") / "examples" / "downlight.ies")
    square = np.array([[3, 2, 2.99], [3, 2.6, 2.99], [4.2, 2.6, 2.99], [4.2, 2, 2.99]])
    box = box_polyhedron([5, 3, 2.6], [5.6, 3.3, 2.8])
    kinds = {
        "point": lambda: point_illuminance(pts, nrm, [4, 3, 2.9], 1000.0),
        "ies": lambda: point_illuminance(
            pts, nrm, [4, 3, 2.9], ies_candela_toward(photometry, [0, 0, -1], [1, 0, 0], 1.0, [4, 3, 2.9], pts)
        ),
        "linear": lambda: segment_illuminance(pts, nrm, [2, 1, 2.95], [2, 5, 2.95], 250.0),
        "area (4 vertices)": lambda: polygon_illuminance(pts, nrm, square, 3000.0),
        "polyhedron (box)": lambda: polyhedron_illuminance(pts, nrm, box, 2000.0),
    }
    print(f"{args.points} points, best of {args.repeat}")
    for name, fn in kinds.items():
        best = np.inf
        for _ in range(args.repeat):
            t = time.perf_counter()
            e = fn()
            best = min(best, time.perf_counter() - t)
        assert np.all(np.isfinite(e))
        print(f"{name:20s} {args.points / best:12.3e} points/s   ({best * 1e3:.1f} ms, mean E {e.mean():.4g} lx)")


if __name__ == "__main__":
    main()
