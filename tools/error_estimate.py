"""How honest `total_error` is: its coverage of the true error against the stored independent references.

    python tools/error_estimate.py                    # every room with a stored reference
    python tools/error_estimate.py open-plan --timing

For each room at its default width: the share of points whose true error (against the
stored Mitsuba reference, `nishita-jax bench references`) is within the estimate, the
shares that the change alone and the floor alone would cover, and the median ratio of
estimate to error; beside them the same for the estimate from a second `prepare` at twice
the width (what `solve` did before `twogrid.py`).  With --timing, the seconds of both
coarse solutions in this process (the two-grid one traced here for the first time, as in a
cold `solve`).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import nishita_jax as nj
from nishita_jax.bench.accuracy import accuracy_figures
from nishita_jax.bench.references import REFERENCE_ROOMS, load_reference, reference_scene
from nishita_jax.pipeline import ERROR_FLOOR, error_estimate_of, evaluate, prepare


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("rooms", nargs="*", default=list(REFERENCE_ROOMS))
    ap.add_argument("--timing", action="store_true", help="time both coarse solutions")
    args = ap.parse_args()
    nj.enable_float64()
    print("| room | mesh points | estimate | covered | change alone | floor alone | median estimate / error | coarse s |")
    print("|---|---|---|---|---|---|---|---|")
    for room in args.rooms:
        ref = load_reference(room)
        scene, _ = reference_scene(room)
        p = prepare(scene, error_estimate=True)
        final = evaluate(p)
        t_two = p.seconds["coarse"] + final.seconds["error_estimate"]
        t = time.perf_counter()
        second = evaluate(prepare(scene, width=2.0 * p.mesh.width))
        t_second = time.perf_counter() - t
        names = list(p.targets.names)
        pick = np.array([names.index(n) for n in ref.names])
        err = np.abs(final.target_total[pick] - ref.mean)
        floor = ERROR_FLOOR * np.abs(final.target_indirect[pick])
        for label, coarse_total, seconds in (("two-grid", evaluate(p.coarse).target_total, t_two),
                                             ("second prepare at 2W", second.target_total, t_second)):
            est = error_estimate_of(final.target_total, coarse_total, final.target_indirect)[pick]
            covered = accuracy_figures(final.target_total[pick], ref, error=est)["covered"]  # as the bench counts it
            change = est - floor
            ratio = est / np.maximum(err, 1e-300)
            print(f"| {room} | {p.mesh.n} | {label} | {covered:.3f} | {np.mean(err <= change):.3f} | "
                  f"{np.mean(err <= floor):.3f} | {np.median(ratio):.1f} | {f'{seconds:.2f}' if args.timing else '-'} |", flush=True)


if __name__ == "__main__":
    main()
