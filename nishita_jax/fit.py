"""Fitting reflectances (and lamp outputs) to illuminance meter readings.

The lighting engineer's inverse problem: a room has been surveyed with a lux
meter at a few points, the geometry and the luminaires are known, and the
reflectances of some materials are not (the paint of the walls, the carpet),
nor, often, the lamps' real output (ageing, dirt: the maintenance factor).
Because every sensor value of the paper's model is a smooth function of the
reflectances and linear in each light's output,

    E_s(rho, c) = sum_l c_l E0_s,l + (indirect part of eqs. 8-9 or the linear solve),

the unknowns are found by nonlinear least squares on the readings m_s,

    min over (rho_free, c)   sum_s w_s^2 (E_s(rho, c) - m_s)^2,

with `optimistix.least_squares` (Levenberg-Marquardt or Gauss-Newton).  The
Jacobian the solver needs comes from JAX autodiff straight through the bounce
series or the linear solve of `nishita_jax.pipeline.illuminance_model`; the
geometry (direct illuminance per light, form factors, shadow bits, sensor
weights) is prepared once by `pipeline.prepare` and passed to the compiled
solver as arguments, never closed over (jax#16278), so that a second fit on
the same prepared scene (other readings, other starting guess) runs the same
compiled code.

Derivatives.  The solver's Jacobian (and `sensor_jacobian`, dE_s/drho_m and
dE_s/dc_l for any use) is built in forward mode: the p directions go through
the bounce series (eqs. 8-9) or the linear solve (eqs. 4-5) together, which
for a handful of unknowns and tens of sensors is far cheaper than reverse
mode, and it never keeps the operator once per bounce (see `_residual`).

Warm start.  Each evaluation's series starts from the Galerkin guess of
`nishita_jax.warmstart` where the prepared scene has its basis (a `Scene`
given here is prepared with it; ``prepare(scene, warm_start=True)``
otherwise): 2-3 products with G instead of ~10.  Its derivatives are those
of the guess and the bounces taken, which sum the guess's residual to the
series' tolerance.  Fitted to readings of the converged sum (a linear
solve) in the furnished room of ``tests/test_fit.py``, the reflectances land
within 9e-5 of the truth, the cold series' within 1.4e-3 (that test pins it).

Bounds.  A reflectance must stay in (0, 1) and a light scale above 0; the
solver works on unbounded variables z = logit(rho) and u = log(c), and the
reported values are sigmoid(z) and exp(u).

Uncertainty.  The covariance of the fitted parameters and the warnings about
those no sensor sees or the readings cannot separate: `nishita_jax.uncertainty`,
which also holds `FitResult`.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import time
from functools import partial
from typing import Literal, Mapping, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ._tolerance import TOL
from ._types import Array, Float, Int, NDArray
from .devices import Devices, replicate
from .errors import ArgumentError, InternalError, SceneError
from .formfactor import AbstractFormFactors
from .pipeline import Method, ModelArrays, Prepared, illuminance_model, method_for, prepare
from .scene import Scene
from .solve import RESULTS, InterreflectionSolution, result_name
from .uncertainty import PRIOR_STD, FitResult, parameter_uncertainty
from .warmstart import ReflectanceBasis

__all__ = ["FitResult", "SensorJacobian", "fit", "fit_scene", "sensor_jacobian", "SOLVERS", "PRIOR_STD"]

#: the least-squares solvers `fit` accepts.
SOLVERS = ("levenberg-marquardt", "gauss-newton")

Solver = optx.LevenbergMarquardt | optx.GaussNewton


# ----------------------------------------------------------------------------- the model


class _FitArgs(eqx.Module):
    """Everything the residual reads; a PyTree of arrays passed through `args`."""

    arrays: ModelArrays
    operator: AbstractFormFactors
    base_rho: Float[Array, " M"]
    free_index: Int[Array, " F"]
    scale_map: Float[Array, "L P"]  # light l gets scale_map[l] @ c, or 1 where the row is zero
    measured: Float[Array, " S"]  # one per sensor, 0 where there is no reading
    weight: Float[Array, " S"]  # 0 for a sensor without a reading
    basis: ReflectanceBasis | None = None  # the warm start of each evaluation's series


def _light_scale(scale_map: Float[Array, "L P"], c: Float[Array, " P"]) -> Float[Array, " L"]:
    return scale_map @ c + (1.0 - scale_map.sum(axis=1))


def _model(method: Method, rho_free: Float[Array, " F"], c: Float[Array, " P"], args: _FitArgs
           ) -> tuple[Float[Array, " S"], InterreflectionSolution]:
    """(total at every sensor (S,), the interreflection solution) at rho_free and scales c."""
    rho = args.base_rho.at[args.free_index].set(rho_free)
    scale = _light_scale(args.scale_map, c)
    _, _, direct_t, indirect_t, sol = illuminance_model(args.arrays, args.operator, rho, scale, method, args.basis)
    # the sensors are the first targets (pipeline.Targets)
    return (direct_t + indirect_t)[: args.measured.shape[0]], sol


def _weighted_residual(method: Method, rho_free: Float[Array, " F"], c: Float[Array, " P"], args: _FitArgs) -> Float[Array, " S"]:
    values, _ = _model(method, rho_free, c, args)
    return args.weight * (values - args.measured)


def _unbounded_residual(method: Method, y: tuple[Float[Array, " F"], Float[Array, " P"]], args: _FitArgs) -> Float[Array, " S"]:
    z, u = y
    return _weighted_residual(method, jax.nn.sigmoid(z), jnp.exp(u), args)


@eqx.filter_custom_jvp
def _residual(y, args: _FitArgs, *, method: Method):
    """The solver's residual in unbounded variables (logit of rho, log of c).

    Its derivative rule builds the (m, p) Jacobian in forward mode, the p
    directions pushed through the bounce series together, and applies it to
    the tangent.  Without the rule the solver would `jax.linearize` the
    series, whose partial evaluation keeps the operator's arrays once per bounce
    of the scan (seconds per step instead of milliseconds).  The geometry in
    `args` is a constant of the fit and gets no tangent.
    """
    return _unbounded_residual(method, y, args)


@_residual.def_jvp
def _residual_jvp(primals, tangents, *, method: Method):
    y, args = primals
    t_y, _ = tangents
    r, (j_z, j_u) = _value_and_jacobian(partial(_unbounded_residual, method, args=args), y[0], y[1], pack=True)
    t_z, t_u = (None, None) if t_y is None else t_y
    t_out = jnp.zeros_like(r)
    if t_z is not None:
        t_out = t_out + j_z @ t_z
    if t_u is not None:
        t_out = t_out + j_u @ t_u
    return r, t_out


def _value_and_jacobian(f, a, b, *, pack: bool = False):
    """f and its forward-mode Jacobian in (a, b); with pack, f takes the tuple (a, b).

    One pass: the value rides along as the auxiliary output.  Called once and returned twice:
    `lambda x, y: (g(x, y), g(x, y))` traced the series a second time for the value, which XLA
    does not merge, and each product with G reads all of G whether it carries one vector or
    the value and every direction of the Jacobian together (the survey's warm fit took
    0.66-0.83 s so, 0.38-0.45 s now).
    """
    g = (lambda x, y: f((x, y))) if pack else f

    def value_twice(x: Float[Array, " F"], y: Float[Array, " P"]) -> tuple[Float[Array, " S"], Float[Array, " S"]]:
        v = g(x, y)
        return v, v

    (j_a, j_b), value = jax.jacfwd(value_twice, argnums=(0, 1), has_aux=True)(a, b)
    return value, (j_a, j_b)


class _FitOutput(eqx.Module):
    """What the compiled fit returns: the optimum, the model and J there, and how the solves ended."""

    rho: Float[Array, " F"]
    scale: Float[Array, " P"]
    values: Float[Array, " S"]
    jac: Float[Array, "S p"]
    result: optx.RESULTS
    steps: Int[Array, ""]
    inter_result: RESULTS


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)  # counted, not limited: the tests read the count
def _fit_kernel(y0: tuple[Float[Array, " F"], Float[Array, " P"]], args: _FitArgs, solver: Solver, method: Method,
                max_steps: int) -> _FitOutput:
    """The whole fit in one compiled function: the solve, then J and the model at the optimum."""
    sol = optx.least_squares(partial(_residual, method=method), solver, y0, args=args, max_steps=max_steps, throw=False)
    z, u = sol.value
    rho_free, c = jax.nn.sigmoid(z), jnp.exp(u)
    # the model, its solve's result and J at the optimum from one forward-mode pass: the primal
    # rides along as the auxiliary output (a separate evaluation would run the series once more)
    def weighted(r: Float[Array, " F"], s: Float[Array, " P"]) -> tuple[Float[Array, " S"], tuple[Float[Array, " S"], RESULTS]]:
        values, inter = _model(method, r, s, args)
        return args.weight * (values - args.measured), (values, inter.result)

    (j_rho, j_c), (values, inter_result) = jax.jacfwd(weighted, argnums=(0, 1), has_aux=True)(rho_free, c)
    return _FitOutput(rho=rho_free, scale=c, values=values, jac=jnp.concatenate([j_rho, j_c], axis=1), result=sol.result,
                      steps=sol.stats["num_steps"], inter_result=inter_result)


# ----------------------------------------------------------------------------- inputs


#: the readings: a dict sensor name -> lux, or one value (or None) per sensor
Readings = Mapping[str, float] | Sequence[float | None] | Float[NDArray, " S"]


def _readings(prepared: Prepared, measured: Readings | None) -> tuple[NDArray, NDArray, tuple[str, ...]]:
    """(sensor indices, readings, unique names) of the sensors that have a reading."""
    sensors = prepared.scene.sensors
    if measured is None:
        values = [s.measured for s in sensors]
    elif isinstance(measured, Mapping):
        names = [s.name for s in sensors]
        for key in measured:
            if key not in names:
                raise SceneError(f"sensor[*].measured: no sensor named {key!r}")
            if names.count(key) > 1:
                raise SceneError(f"sensor[*].measured: sensor name {key!r} is not unique; give the readings as a list")
        values = [measured.get(n) for n in names]
    else:
        values = list(measured)
        if len(values) != len(sensors):
            raise SceneError(f"sensor[*].measured: {len(values)} readings given for {len(sensors)} sensors")
    index = [k for k, v in enumerate(values) if v is not None]
    m = np.array([float(values[k]) for k in index], dtype=np.float64)
    if not np.all(np.isfinite(m)) or np.any(m < 0):
        raise SceneError("sensor[*].measured: readings must be finite and >= 0 lux")
    raw = [sensors[k].name for k in index]
    seen = collections.Counter(raw)
    names = tuple(n if seen[n] == 1 else f"{n} [sensor {k}]" for n, k in zip(raw, index))
    return np.asarray(index, dtype=np.int64), m, names


def _scale_map(n_lights: int, light_scale: bool | str | None) -> tuple[NDArray, tuple[str, ...]]:
    if light_scale in (False, None):
        return np.zeros((n_lights, 0)), ()
    if light_scale is True or light_scale == "per-light":
        return np.eye(n_lights), tuple(f"light[{k}]" for k in range(n_lights))
    if light_scale == "common":
        return np.ones((n_lights, 1 if n_lights else 0)), ("all lights",) if n_lights else ()
    raise ArgumentError(f"light_scale must be True, False, 'per-light' or 'common', got {light_scale!r}")


def _solver(name: str, rtol: float, atol: float) -> Solver:
    if name == "levenberg-marquardt":
        return optx.LevenbergMarquardt(rtol=rtol, atol=atol)
    if name == "gauss-newton":
        return optx.GaussNewton(rtol=rtol, atol=atol)
    raise ArgumentError(f"solver must be one of {', '.join(SOLVERS)}, got {name!r}")


def _check_free(scene: Scene, free: tuple[str, ...]) -> None:
    if scene.has_colour:
        # the model below is one grey solve; fitting a colour scene by its grey stand-ins would be silently wrong
        what = "materials " + ", ".join(map(repr, scene.material_colours)) if scene.material_colours else "light colours"
        raise SceneError(f"fit: the scene has colour ({what}); fit works on grey scenes: give each material one "
                         "reflectance and drop the lights' colour")
    if not free:
        raise SceneError("fit.free: no free material; list the materials whose reflectance is unknown")
    unknown = [m for m in free if m not in scene.materials]
    if unknown:
        raise SceneError(f"fit.free: unknown material {', '.join(map(repr, unknown))} (known: {', '.join(sorted(scene.materials))})")
    if len(set(free)) != len(free):
        raise SceneError("fit.free: lists a material twice")


def _prepared(prepared_or_scene: Prepared | Scene, free: Sequence[str] | None, start: Mapping[str, float] | None,
              devices: Devices = None, max_memory: int | None = None) -> tuple[Prepared, tuple[str, ...], dict[str, float], float]:
    """(prepared scene, free materials, materials prepared at 0.5 instead of 0, seconds prepare took)."""
    t0 = time.perf_counter()
    if isinstance(prepared_or_scene, Scene):
        scene = prepared_or_scene
        free_names = tuple(scene.fit.free if free is None else free)
        _check_free(scene, free_names)
        # a material of reflectance 0 is not meshed (mesh.py): prepare with a start above 0
        zero = {m: 0.5 for m in free_names if scene.materials.get(m, 0.0) <= 0.0 and (start or {}).get(m) is None}
        # the warm start's basis (0.1 s in the survey room) makes each evaluation 2-3 products with G
        # instead of ~10, and the fit closer to the converged sum's (`warmstart`)
        job = scene.with_reflectances(zero) if zero else scene
        if job.grids and not job.mesh.refine:
            # the fit reads sensors only: a grid's direct light, lookups and gathers (0.6-0.8 s of the survey's
            # prepare, whose workplane grid gathers at every point) are work nobody reads.  The mesh does not
            # depend on the targets unless they steer its refinement, which keeps them
            job = dataclasses.replace(job, grids=())
        prepared = prepare(job, devices=devices, max_memory=max_memory, warm_start=True)
        return prepared, free_names, zero, time.perf_counter() - t0
    if isinstance(prepared_or_scene, Prepared):
        if devices is not None or max_memory is not None:
            raise ArgumentError("devices, max_memory: give them to pipeline.prepare (a Prepared keeps the devices it was prepared on)")
        free_names = tuple(prepared_or_scene.scene.fit.free if free is None else free)
        _check_free(prepared_or_scene.scene, free_names)
        return prepared_or_scene, free_names, {}, 0.0
    raise ArgumentError(f"fit needs a Scene or a pipeline.Prepared, got {type(prepared_or_scene).__name__}")


def _check_options(weights: str, max_steps: int) -> None:
    if weights not in ("absolute", "relative"):
        raise ArgumentError(f"weights must be 'absolute' or 'relative', got {weights!r}")
    if not isinstance(max_steps, int) or max_steps < 1:
        raise ArgumentError(f"max_steps must be a positive integer, got {max_steps!r}")


def _check_readings(readings: NDArray, names: tuple[str, ...], weights: str) -> None:
    if len(readings) < len(names):
        raise SceneError(
            f"sensor[*].measured: {len(readings)} sensor readings for {len(names)} unknowns "
            f"({', '.join(names)}); give at least as many readings as unknowns"
        )
    if weights == "relative" and np.any(readings <= 0):
        raise SceneError("sensor[*].measured: relative weights need every reading above 0 lux")


def _starts(prepared: Prepared, free_names: tuple[str, ...], start: Mapping[str, float] | None, zero: dict[str, float]
            ) -> tuple[dict[str, float], list[str]]:
    """(start value per free material, warnings about materials that cannot be fitted)."""
    scene = prepared.scene
    starts = {m: float((start or {}).get(m, scene.materials[m])) for m in free_names}
    for m, v in starts.items():
        if not (math.isfinite(v) and 0.0 <= v < 1.0):
            raise ArgumentError(f"start: reflectance of {m!r} must be in [0, 1), got {v!r}")
    warnings: list[str] = [f"{m}: start 0 is not meshed; prepared and started at 0.5" for m in zero]
    starts.update(zero)
    missing = [m for m in free_names if m not in prepared.material_names]
    if missing:
        raise SceneError(f"fit.free: {', '.join(missing)} not among the prepared materials ({', '.join(prepared.material_names)})")
    carried = np.unique(np.asarray(prepared.mesh.material))
    for m in free_names:
        if prepared.material_names.index(m) not in carried:
            warnings.append(f"{m}: no mesh point carries it (a face of reflectance 0 is not meshed, and a material "
                            "may be on no surface); prepare the scene with a start above 0 to fit it")
    return starts, warnings


def _fit_args(prepared: Prepared, free_names: tuple[str, ...], scale_map: NDArray, sensor_index: NDArray, readings: NDArray,
              row_weight: NDArray) -> _FitArgs:
    dtype = prepared.arrays.direct_targets.dtype
    n_sensors = prepared.targets.n_sensors
    all_readings = np.zeros(n_sensors)
    all_readings[sensor_index] = readings
    all_weights = np.zeros(n_sensors)
    all_weights[sensor_index] = row_weight
    return _FitArgs(
        arrays=prepared.arrays,
        operator=prepared.operator,
        base_rho=jnp.asarray(prepared.reflectance_vector(), dtype),
        free_index=jnp.asarray([prepared.material_names.index(m) for m in free_names], jnp.int32),
        scale_map=jnp.asarray(scale_map, dtype),
        # every sensor is a row, weight 0 where there is no reading: another set of
        # readings on the same scene keeps the shapes and reuses the compiled fit
        measured=jnp.asarray(all_readings, dtype),
        weight=jnp.asarray(all_weights, dtype),
        basis=prepared.basis,
    )


# ----------------------------------------------------------------------------- fit


def fit(
    prepared_or_scene: Prepared | Scene,
    *,
    free: Sequence[str] | None = None,
    light_scale: bool | str | None = None,
    solver: str = "levenberg-marquardt",
    rtol: float = 1e-8,
    atol: float = 1e-8,
    max_steps: int = 256,
    measured: Readings | None = None,
    start: Mapping[str, float] | None = None,
    weights: Literal["absolute", "relative"] = "absolute",
    method: Method | None = None,
    devices: Devices = None,
    max_memory: int | None = None,
) -> FitResult:
    """Fit the free materials' reflectances (and optionally light scales) to meter readings.

    prepared_or_scene: a `Scene` (prepared here, timed as 'prepare') or a `Prepared`
    free:        materials to fit (default ``scene.fit.free``); the others keep
                 their ``[materials]`` values
    light_scale: also fit a factor on each light's output: True / "per-light"
                 (one per light), "common" (one for all), False; default
                 ``scene.fit.light_scale``
    solver:      "levenberg-marquardt" or "gauss-newton" (optimistix)
    rtol, atol:  the solver's step tolerances, on logit(rho) and log(scale)
    max_steps:   the solver's step limit (not converged: a warning, not an error)
    measured:    readings to use instead of the sensors' ``measured``: a dict
                 sensor name -> lux, or one value (or None) per sensor
    start:       starting reflectances instead of the ``[materials]`` values
    weights:     "absolute" (every reading counts alike, in lux) or "relative"
                 (residuals divided by the reading: meter error in per cent)
    method:      the interreflection method (default from ``scene.solve``)
    devices, max_memory: with a `Scene`, as for `pipeline.prepare` (the operator's
                 rows over that many devices: the Jacobian's directions go through
                 the sharded product together; the bytes the job may take)

    Raises `SceneError` naming ``fit.free`` when nothing is free or a name is
    unknown, and ``sensor[*].measured`` when there are fewer readings than unknowns.
    """
    prepared, free_names, zero, prep_seconds = _prepared(prepared_or_scene, free, start, devices, max_memory)
    scene = prepared.scene
    t_fit = time.perf_counter()
    light_scale = scene.fit.light_scale if light_scale is None else light_scale
    _check_options(weights, max_steps)
    solver_obj = _solver(solver, float(rtol), float(atol))
    method = method_for(scene) if method is None else method
    sensor_index, readings, sensor_names = _readings(prepared, measured)
    scale_map, scale_names = _scale_map(len(scene.lights), light_scale)
    names = tuple(free_names) + tuple(f"scale {n}" for n in scale_names)
    _check_readings(readings, names, weights)
    starts, warnings = _starts(prepared, free_names, start, zero)
    row_weight = 1.0 / readings if weights == "relative" else np.ones_like(readings)
    args = _fit_args(prepared, free_names, scale_map, sensor_index, readings, row_weight)
    dtype = prepared.arrays.direct_targets.dtype
    rho0 = np.clip(np.array([starts[m] for m in free_names]), TOL.fit_edge, 1.0 - TOL.fit_edge)
    y0 = (jnp.asarray(np.log(rho0) - np.log1p(-rho0), dtype), jnp.zeros(scale_map.shape[1], dtype))
    y0, args = replicate((y0, args), prepared.device_mesh)
    out = _fit_kernel(y0, args, solver_obj, method, int(max_steps))
    values = np.asarray(out.values, np.float64)[sensor_index]
    J = np.asarray(out.jac, np.float64)[sensor_index]
    rho_fit, c_fit = np.asarray(out.rho, np.float64), np.asarray(out.scale, np.float64)
    message, converged, more = _solver_messages(out, solver)
    warnings.extend(more)
    if not (np.all(np.isfinite(values)) and np.all(np.isfinite(J)) and np.all(np.isfinite(rho_fit)) and np.all(np.isfinite(c_fit))):
        raise InternalError("the fit produced non-finite values; this is a bug, please report it")
    resid = values - readings
    cov, std, more = parameter_uncertainty(J, row_weight * resid, names, np.concatenate([rho_fit, c_fit]), len(free_names),
                                           row_weight * readings)
    warnings.extend(more)
    fit_seconds = time.perf_counter() - t_fit
    scale_out = _fitted_scales(prepared.light_names, scale_names, c_fit, std)
    return FitResult(
        message=message, reflectance={m: float(r) for m, r in zip(free_names, rho_fit)},
        start={m: float(starts[m]) for m in free_names}, std_error=std, light_scale=scale_out,
        rms_residual=float(np.sqrt(np.mean(resid**2))), residuals={n: float(r) for n, r in zip(sensor_names, resid)},
        warnings=warnings, seconds={"prepare": prep_seconds, "fit": fit_seconds, "total": prep_seconds + fit_seconds},
        steps=int(np.asarray(out.steps)), converged=converged, solver=solver, parameter_names=names, covariance=cov, jacobian=J,
        measured=readings, model=values, sensor_names=sensor_names,
    )


def _solver_messages(out: _FitOutput, solver: str) -> tuple[str, bool, list[str]]:
    """(how the solver ended, whether it converged, warnings: not converged, the interreflection's result)."""
    steps = int(np.asarray(out.steps))
    converged = bool(np.asarray(out.result == optx.RESULTS.successful))
    warnings = []
    if converged:
        message = f"converged in {steps} steps ({solver})"
    else:
        message = f"not converged after {steps} steps ({solver}): {optx.RESULTS[out.result]}"
        warnings.append(message)
    inter = out.inter_result
    if not bool(np.asarray(inter == RESULTS.successful)):
        warnings.append(f"interreflection at the optimum: {result_name(inter)}: {RESULTS[inter]}")
    return message, converged, warnings


def _fitted_scales(light_names: tuple[str, ...], scale_names: tuple[str, ...], c_fit: NDArray, std: dict[str, float]
                   ) -> dict[str, float]:
    """light name -> fitted scale; a common scale is given to every light (and its error too, in `std`)."""
    if scale_names == ("all lights",):
        shared = std.pop("scale all lights")
        std.update({f"scale {n}": shared for n in light_names})
        return {n: float(c_fit[0]) for n in light_names}
    return {light_names[k]: float(c_fit[k]) for k in range(len(scale_names))}


def fit_scene(scene: Scene, *, devices: Devices = None, max_memory: int | None = None) -> FitResult:
    """`fit` with the scene's own settings: what ``nishita-jax fit [--devices N] [--max-memory SIZE]`` runs."""
    return fit(scene, devices=devices, max_memory=max_memory)


# ----------------------------------------------------------------------------- gradients


@dataclasses.dataclass(frozen=True, eq=False)
class SensorJacobian:
    """Sensor illuminance and its derivatives, all in lux.

    values:      (S,) total illuminance at each sensor
    reflectance: (S, M) dE_s / d rho_m, materials in `material_names` order
    light_scale: (S, L) dE_s / d c_l (equal to each light's share of E_s)
    """

    sensor_names: tuple[str, ...]
    material_names: tuple[str, ...]
    light_names: tuple[str, ...]
    values: Float[NDArray, " S"]
    reflectance: Float[NDArray, "S M"]
    light_scale: Float[NDArray, "S L"]


def _sensor_values(method: Method, rho: Float[Array, " M"], scale: Float[Array, " L"], arrays: ModelArrays, operator: AbstractFormFactors,
                   n_sensors: int) -> Float[Array, " S"]:
    _, _, d, i, _ = illuminance_model(arrays, operator, rho, scale, method)
    return (d + i)[:n_sensors]


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)  # counted, not limited: the tests read the count
def _jacobian_kernel(rho: Float[Array, " M"], scale: Float[Array, " L"], arrays: ModelArrays, operator: AbstractFormFactors,
                     method: Method, n_sensors: int, mode: str) -> tuple[Float[Array, " S"], Float[Array, "S M"], Float[Array, "S L"]]:
    f = partial(_sensor_values, method)
    if mode == "fwd":
        v, (j_rho, j_scale) = _value_and_jacobian(lambda r, s: f(r, s, arrays, operator, n_sensors), rho, scale)
        return v, j_rho, j_scale
    j_rho, j_scale = jax.jacrev(f, argnums=(0, 1))(rho, scale, arrays, operator, n_sensors)
    return f(rho, scale, arrays, operator, n_sensors), j_rho, j_scale


def sensor_jacobian(
    prepared: Prepared,
    reflectance: Mapping[str, float] | None = None,
    light_scale: Float[NDArray, " L"] | Sequence[float] | None = None,
    *,
    method: Method | None = None,
    mode: Literal["fwd", "rev"] = "fwd",
) -> SensorJacobian:
    """dE/drho and dE/dscale at every sensor, by autodiff through the interreflection.

    reflectance: overrides of the scene's materials; light_scale: (L,) factors
    (default 1); method: default from the scene; mode: "fwd" (default: M + L
    directions through the solve together) or "rev" (one backward pass per
    sensor; through the bounce series it keeps every bounce, so it is slower).
    """
    scene = prepared.scene
    method = method_for(scene) if method is None else method
    if mode not in ("fwd", "rev"):
        raise ArgumentError(f"mode must be 'fwd' or 'rev', got {mode!r}")
    operator = prepared.operator
    dtype = prepared.arrays.direct_targets.dtype
    rho = jnp.asarray(prepared.reflectance_vector(dict(reflectance or {})), dtype)
    n_lights = len(scene.lights)
    scale = jnp.ones(n_lights, dtype) if light_scale is None else jnp.asarray(light_scale, dtype)
    if scale.shape != (n_lights,):
        raise ArgumentError(f"light_scale must have one value per light ({n_lights}), got shape {scale.shape}")
    n_s = prepared.targets.n_sensors
    v, jr, js = _jacobian_kernel(rho, scale, prepared.arrays, operator, method, n_s, mode)
    return SensorJacobian(
        sensor_names=prepared.targets.names[:n_s],
        material_names=prepared.material_names,
        light_names=prepared.light_names,
        values=np.asarray(v, np.float64),
        reflectance=np.asarray(jr, np.float64),
        light_scale=np.asarray(js, np.float64),
    )
