"""Is a stored reference's direct light right?  Mitsuba at reflectance 0 against an independent quadrature.

    .venv/bin/python tools/reference_direct.py ROOM [--seeds 4] [--spp 1048576] [--samples 65536] [--show 12]

The stored references (`nishita_jax/examples/references/ROOM.json`) are
Mitsuba 3 runs of the room's peer-compatible export, in which a linear source
is a Lambertian cylinder of radius 1e-3 of the scene's length scale (thinner
tubes give fireflies).  A cylinder is not a line where a receiving plane
passes within a few radii of it: seen from such a plane the tube's top is
nearer than its axis, by r in h (the plane's distance from the axis), and
its light falls as about (1 - r/h)^2 (a ceiling corner 0.15 m above a tube
read 13 % low for r = 9.5 mm, and converged to the line as r fell).  This
tool measures that share of Mitsuba's error: it makes the room's direct
part (`references.with_direct`: Mitsuba on the room with every reflectance
0, and the direct light by `quadrature`, which shares nothing with
nishita-jax's direct light but the parsed scene) and prints the points where
the two differ most, in Mitsuba's standard errors and as a share of
Mitsuba's total there.  The stored references take their direct light from
the quadrature (``nishita-jax bench references --direct``).
"""

from __future__ import annotations

import argparse
import tempfile

import numpy as np

from nishita_jax.bench.quadrature import QUADRATURE_SAMPLES
from nishita_jax.bench.references import DIRECT_SEEDS, DIRECT_SPP, load_reference, with_direct


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("room")
    ap.add_argument("--seeds", type=int, default=DIRECT_SEEDS)
    ap.add_argument("--spp", type=int, default=DIRECT_SPP, help="Mitsuba's paths per point per seed")
    ap.add_argument("--samples", type=int, default=QUADRATURE_SAMPLES, help="quadrature samples per source and point")
    ap.add_argument("--show", type=int, default=12)
    args = ap.parse_args()
    ref = load_reference(args.room)
    with tempfile.TemporaryDirectory(prefix="nj-direct-") as tmp:
        made = with_direct(ref, tmp, seeds=args.seeds, spp=args.spp, samples=args.samples)
    runs = made.direct_per_seed
    mitsuba = runs.mean(0)
    se = runs.std(0, ddof=1) / np.sqrt(len(runs))
    exact = made.direct_exact
    total = np.mean(ref.per_seed, axis=0)  # Mitsuba's own total, whatever the stored reference's direct part
    share = (mitsuba - exact) / np.maximum(np.abs(total), 1e-3 * np.abs(total).max())
    z = (mitsuba - exact) / np.maximum(se, 1e-12 * np.abs(exact).max())
    print(f"{args.room}: {len(exact)} points, Mitsuba {args.seeds} x {args.spp} paths at reflectance 0, quadrature {args.samples} samples per source")
    print(f"{'point':44s} {'quadrature':>11s} {'Mitsuba':>11s} {'+- se':>8s} {'z':>7s} {'of total':>9s}")
    for k in np.argsort(-np.abs(share))[: args.show]:
        print(f"{ref.names[k]:44s} {exact[k]:11.4f} {mitsuba[k]:11.4f} {se[k]:8.4f} {z[k]:+7.1f} {100 * share[k]:+8.2f}%")
    print(f"RMS of the direct error over the totals: {100 * np.sqrt(np.mean(share**2)):.3f} %; points beyond 4 se: "
          f"{int(np.sum(np.abs(z) > 4))} of {len(z)}")


if __name__ == "__main__":
    main()
