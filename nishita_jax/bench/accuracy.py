"""The accuracy suite: nishita-jax at default settings against the stored independent references.

For every room with a stored reference (`references`), nishita-jax solves the
reference's scene (the room's `peer_compatible` copy) in a fresh process at
the default mesh width (and at each ``--width`` asked for), and the suite
prints per room the RMS and the worst relative error of the sensor and grid
totals, the point where the worst is, the reference's own standard error
beside them (an error below about twice it is not resolved), the cold wall
time and the mesh points.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .._types import Float, NDArray
from ..errors import ArgumentError, UsageError
from .core import Bench, nishita_rows, score, write_scene
from .metrics import relative_errors, rms
from .references import REFERENCE_ROOMS, Reference, load_reference, reference_scene, relative_stderr

__all__ = ["accuracy_figures", "reference_values", "suite_accuracy"]


def reference_values(ref: Reference, names: Sequence[str]) -> tuple[Float[NDArray, " T"], Float[NDArray, " T"]]:
    """The reference's mean and standard error at the targets `names` (a subset of its own, any order)."""
    index = {n: k for k, n in enumerate(ref.names)}
    missing = [n for n in names if n not in index]
    if missing:
        raise UsageError(f"the reference for '{ref.room}' has no point named {missing[0]!r}")
    pick = np.array([index[n] for n in names], dtype=np.int64)
    return ref.mean[pick], ref.stderr[pick]


def accuracy_figures(values: Float[NDArray, " T"], ref: Reference, names: Sequence[str] | None = None,
                     error: Float[NDArray, " T"] | None = None) -> dict:
    """RMS and worst relative error of `values` against `ref` (at `names`, default all its points), and its stderr.

    Errors are `metrics.relative_errors` (dark points floored at 1e-3 of the
    brightest); ``resolved`` says whether the RMS error is above twice the
    RMS of the reference's relative standard error.  With `error` (lux, the
    `total_error` of each value), ``covered`` is the share of points whose
    error against the reference is within it (None without).
    """
    names = list(ref.names if names is None else names)
    values = np.asarray(values, dtype=np.float64)
    if values.shape != (len(names),) or not np.all(np.isfinite(values)):
        raise ArgumentError(f"accuracy_figures: need {len(names)} finite values, got shape {values.shape}")
    mean, stderr = reference_values(ref, names)
    rel = relative_errors(values, mean)
    rel_se = relative_stderr(ref)[[ref.names.index(n) for n in names]]
    worst = int(np.argmax(np.abs(rel)))
    covered = None
    if error is not None:
        error = np.asarray(error, dtype=np.float64)
        if error.shape != values.shape:
            raise ArgumentError(f"accuracy_figures: need {len(names)} error estimates, got shape {error.shape}")
        covered = float(np.mean(np.abs(values - mean) <= error))
    return {"rms": rms(rel), "worst": float(rel[worst]), "worst at": names[worst], "stderr rms": rms(rel_se), "covered": covered,
            "stderr median": float(np.median(rel_se)), "resolved": bool(rms(rel) > 2.0 * rms(rel_se)),
            "paths/point": ref.paths_per_point}


def suite_accuracy(bench: Bench) -> None:
    """nishita-jax at default settings (and ``--width`` ones) on every room with a stored reference."""
    table = []
    widths: list[float | None] = [None] + list(bench.options.get("widths") or [])
    for name in bench.options.get("rooms") or REFERENCE_ROOMS:
        try:
            ref = load_reference(name)
        except UsageError as exc:
            bench.say(f"  accuracy {name}: {exc}")
            continue
        scene, _ = reference_scene(name)
        path = write_scene(bench, f"accuracy-{name}", scene)
        rows = nishita_rows(bench, f"accuracy {name}", path, len(ref.names), widths, ["auto"], (True,), warm=0,
                            error_estimate=True)
        score(bench, f"accuracy {name}", rows, ref.mean)
        for r in rows:
            fig = accuracy_figures(np.asarray(r.lux), ref, error=np.asarray(r.extra["error"]))
            table.append({"room": name, "settings": r.settings, "points": len(ref.names), "mesh points": r.extra["mesh_points"],
                          "cold s": r.cold, "RMS %": 100.0 * fig["rms"], "worst %": 100.0 * fig["worst"], "worst at": fig["worst at"],
                          "estimate covers %": 100.0 * fig["covered"],
                          "ref stderr RMS %": 100.0 * fig["stderr rms"], "ref paths/point": fig["paths/point"], "resolved": fig["resolved"]})
    bench.table("accuracy against the stored references (relative errors of sensor and grid totals)", table)
