"""Error metrics of the benchmark: references, relative errors, and what 'RMS error' means here.

Errors are of the sensor totals: RMS and max over points of (E - E_ref) / E_ref
(`relative_errors`, `rms`, `max_abs`); references are closed forms
(`sphere_reference`) or the per-point median of the systems' finest settings
(`median_reference`); `time_at_error` and `setting_for_error` read a system's
ladder of (error, seconds) or (setting, error).
"""

from __future__ import annotations

import math
from typing import Iterable

import numpy as np

from .._types import Float, NDArray
from ..errors import ArgumentError
from ..sensors import scene_targets
from ..scene import PointLight, Scene

__all__ = ["RADIANCE_Y", "MITSUBA_Y", "relative_errors", "rms", "max_abs", "sphere_reference", "median_reference", "time_at_error",
           "setting_for_error"]

#: RGB weights of Radiance's luminance (`export` uses the same)
RADIANCE_Y = (0.265, 0.670, 0.065)
#: linear sRGB luminance weights: Mitsuba's RGB to luminance
MITSUBA_Y = (0.2126, 0.7152, 0.0722)


# ----------------------------------------------------------------------------- errors and references


def relative_errors(values: Float[NDArray, " T"], reference: Float[NDArray, " T"]) -> Float[NDArray, " T"]:
    """(E - E_ref) / E_ref, the denominator floored at 1e-3 of the largest reference (dark points)."""
    ref = np.asarray(reference, dtype=np.float64)
    floor = 1e-3 * float(np.max(np.abs(ref))) if ref.size else 1.0
    return (np.asarray(values, dtype=np.float64) - ref) / np.maximum(np.abs(ref), max(floor, 1e-300))


def rms(rel: NDArray) -> float:
    """Root mean square (0 for no points)."""
    return float(np.sqrt(np.mean(rel**2))) if rel.size else 0.0


def max_abs(rel: NDArray) -> float:
    """Largest absolute value (0 for no points)."""
    return float(np.max(np.abs(rel))) if rel.size else 0.0


def sphere_reference(scene: Scene) -> tuple[Float[NDArray, " T"], str]:
    """Closed form at every target of a uniform closed polyhedron with point sources and no solids.

    E = sum_l I_l max(0, n . (s_l - p)) / |s_l - p|^3 + rho Phi / ((1 - rho) A): the
    indirect part is the flux balance of a closed enclosure of uniform
    reflectance, exact for the mean and uniform on a sphere.
    """
    rhos = {scene.materials[m] for m in scene.room.face_materials}
    if len(rhos) != 1 or scene.solids or not all(isinstance(l, PointLight) for l in scene.lights):
        raise ArgumentError("sphere_reference: needs one reflectance, no solids and point sources only")
    rho = rhos.pop()
    targets = scene_targets(scene)
    p, n = targets.points, targets.normals
    direct = np.zeros(len(p))
    for light in scene.lights:
        d = light.position - p
        r = np.linalg.norm(d, axis=1)
        direct += light.intensity * np.maximum(np.einsum("ij,ij->i", n, d), 0.0) / r**3
    area = float(scene.room.polyhedron.face_areas().sum())
    phi = sum(l.flux() for l in scene.lights)
    return direct + rho * phi / ((1.0 - rho) * area), f"closed form: I cos/d^2 + rho Phi/((1-rho) A), A = {area:.4g} m^2"


def median_reference(finest: dict[str, NDArray]) -> tuple[NDArray, dict]:
    """Per-point median of the finest results of the systems, and their spread about it.

    The spread also holds each pair of systems against each other: a system's
    error against the median is lowered by its own vote in it, its error
    against another system is not.
    """
    names = sorted(finest)
    stack = np.stack([np.asarray(finest[k], dtype=np.float64) for k in names])
    ref = np.median(stack, axis=0)
    spread = {f"{k} vs reference (RMS)": rms(relative_errors(stack[i], ref)) for i, k in enumerate(names)}
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            spread[f"{names[i]} vs {names[j]} (RMS)"] = rms(relative_errors(stack[i], stack[j]))
    spread["max - min (RMS over points)"] = rms((stack.max(axis=0) - stack.min(axis=0)) / np.maximum(np.abs(ref), 1e-3 * np.abs(ref).max()))
    return ref, spread


def time_at_error(points: Iterable[tuple[float, float]], error: float, *, monte_carlo: bool = True) -> tuple[float | None, str]:
    """Seconds a system needs to reach `error`, from its (error, seconds) ladder.

    Log-log interpolation on the lower envelope of the ladder (the best
    error reached by each time); below the cheapest point and past the
    finest one, a Monte Carlo peer is extrapolated as error ~ time^-1/2
    (flagged), a deterministic one is "not reached" past its finest.
    """
    pts = sorted((t, e) for e, t in points if t is not None and e is not None and e > 0 and t > 0)
    if not pts:
        return None, "no points"
    env, best = [], math.inf
    for t, e in pts:
        if e < best:
            env.append((t, e))
            best = e
    if env[0][1] <= error:
        t0, e0 = env[0]
        if monte_carlo:
            return t0 * (e0 / error) ** 2, "extrapolated below the cheapest setting"
        return t0, "reached by the cheapest setting (an upper bound)"
    for (t0, e0), (t1, e1) in zip(env, env[1:]):
        if e1 <= error < e0:
            f = (math.log(error) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return math.exp(math.log(t0) + f * (math.log(t1) - math.log(t0))), "interpolated"
    t1, e1 = env[-1]
    if monte_carlo:
        return t1 * (e1 / error) ** 2, "extrapolated past the finest setting"
    return None, "not reached"


def setting_for_error(ladder: Iterable[tuple[float, float]], error: float) -> tuple[int, str]:
    """The sample count (spp, -ad) a Monte Carlo peer needs for `error`, from its (setting, error) ladder.

    Error ~ setting^-1/2: from the dearest setting still above `error`,
    capped by the cheapest one that reaches it; past the finest, extrapolated.
    """
    pts = sorted((float(s), float(e)) for s, e in ladder if e is not None)
    if not pts:
        raise ArgumentError("setting_for_error: an empty ladder")
    reach = [(s, e) for s, e in pts if e <= error]
    if reach:
        hi = min(reach)[0]
        below = [(s, e) for s, e in pts if s < hi and e > error]
        if not below:
            return int(hi), "the cheapest setting reaches it"
        s0, e0 = max(below)
        return int(math.ceil(min(s0 * (e0 / error) ** 2, hi))), "interpolated as error ~ setting^-1/2"
    s0, e0 = max(pts)
    return int(math.ceil(s0 * (e0 / error) ** 2)), "extrapolated past the finest setting"
