"""What a fit found, and how well the readings determine it.

At the optimum of a fit (`nishita_jax.fit`) the Jacobian J of the (weighted)
residuals is taken with respect to the reflectances and scales themselves
(not their unbounded logit and log), and the usual asymptotic covariance is

    cov = s^2 (J^T J)^-1,   s^2 = RSS / (m - p),

m readings, p unknowns.  A free material that no sensor sees (directly or
through interreflection) has a zero column in J; it is left at its starting
value, named in the warnings, and given the standard error 1/sqrt(12) of a
reflectance known only to lie in [0, 1] (a light scale: its own value), as is
every parameter in a direction where J^T J is numerically singular.  The
thresholds are `TOL.fit_unseen`, `TOL.fit_ill_conditioned` and
`TOL.fit_singular`.

NumPy only: `FitResult` can be read and written (`report`) without importing
the solver.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ._tolerance import TOL
from ._types import Float, NDArray
from .stats import JSONValue, plain

__all__ = ["FitResult", "PRIOR_STD", "correlation", "parameter_uncertainty"]

#: standard deviation of a reflectance known only to lie in [0, 1]: what an
#: unidentifiable reflectance is reported with.
PRIOR_STD = 1.0 / math.sqrt(12.0)


@dataclasses.dataclass(frozen=True, eq=False)
class FitResult:
    """What a fit found; the attributes `report.fit_summary` and `write_fit_json` read.

    message:       how the solver ended ("converged in N steps" or the solver's reason)
    reflectance:   material -> fitted reflectance (free materials, in the order asked)
    start:         material -> starting value
    std_error:     material, and 'scale <light>' for fitted light scales -> standard
                   error (see the module docstring)
    light_scale:   light name -> fitted scale (empty unless scales were fitted)
    rms_residual:  lux, root mean square of model - measured over the readings
    residuals:     sensor name -> model - measured, lux
    warnings:      unseen materials, ill-conditioning, a non-converged solve, ...
    seconds:       'prepare' (0 when handed a Prepared), 'fit' (compilation included
                   on first use), 'total'
    steps:         solver steps taken
    converged:     the solver reported success
    parameter_names, covariance: the p unknowns and their (p, p) covariance
    jacobian:      (m, p) d(weighted residual)/d(parameter) at the optimum
    measured, model: (m,) readings and model values at the optimum, lux
    sensor_names:  (m,) the sensors with readings, in scene order
    """

    message: str
    reflectance: dict[str, float]
    start: dict[str, float]
    std_error: dict[str, float]
    light_scale: dict[str, float]
    rms_residual: float
    residuals: dict[str, float]
    warnings: list[str]
    seconds: dict[str, float]
    steps: int
    converged: bool
    solver: str
    parameter_names: tuple[str, ...]
    covariance: Float[NDArray, "p p"]
    jacobian: Float[NDArray, "m p"]
    measured: Float[NDArray, " m"]
    model: Float[NDArray, " m"]
    sensor_names: tuple[str, ...]

    def summary(self) -> dict[str, JSONValue]:
        """The JSON of `nishita-jax fit --json` (contract keys first; a NaN is refused)."""
        out = plain({
            "reflectance": dict(self.reflectance),
            "rms_residual": float(self.rms_residual),
            "seconds": dict(self.seconds),
            "std_error": dict(self.std_error),
            "start": dict(self.start),
            "light_scale": dict(self.light_scale),
            "residuals": dict(self.residuals),
            "warnings": list(self.warnings),
            "steps": int(self.steps),
            "converged": bool(self.converged),
            "message": self.message,
            "solver": self.solver,
            "readings": int(len(self.measured)),
            "correlation": correlation(self.covariance).tolist(),
            "parameters": list(self.parameter_names),
        })
        assert isinstance(out, dict)
        return out


def correlation(cov: Float[NDArray, "p p"]) -> Float[NDArray, "p p"]:
    """The correlation matrix of `cov`; 1 on the diagonal and 0 off it for a parameter of variance 0."""
    d = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    ok = d > 0
    outer = np.outer(np.where(ok, d, 1.0), np.where(ok, d, 1.0))
    return np.where(np.outer(ok, ok), cov / outer, np.eye(len(d)))


def _seen(J: NDArray, names: tuple[str, ...], values: NDArray, n_rho: int, weighted_readings: NDArray) -> tuple[NDArray, list[str]]:
    """(p,) bool: the parameter moves the sensor values at all; and a warning for each that does not."""
    col = np.linalg.norm(J, axis=0)
    ref = np.linalg.norm(weighted_readings) if len(weighted_readings) else 1.0
    # a reflectance spans [0, 1]; a scale about its value
    span = np.array([1.0] * n_rho + list(values[n_rho:]))
    seen = col * span > TOL.fit_unseen * max(ref, 1e-300)
    warnings = [f"{names[k]}: no sensor sees it (directly or by interreflection); its value is not determined and stays at the start"
                for k in np.flatnonzero(~seen)]
    return seen, warnings


def parameter_uncertainty(J: Float[NDArray, "m p"], weighted_resid: Float[NDArray, " m"], names: tuple[str, ...],
                          values: Float[NDArray, " p"], n_rho: int, weighted_readings: Float[NDArray, " m"]
                          ) -> tuple[Float[NDArray, "p p"], dict[str, float], list[str]]:
    """cov = s^2 (J^T J)^-1 on the identifiable parameters; capped standard errors; warnings.

    The first `n_rho` parameters are reflectances, the rest light scales
    (`values` their fitted values).
    """
    m, p = J.shape
    cap = np.array([PRIOR_STD] * n_rho + list(values[n_rho:]))
    col = np.linalg.norm(J, axis=0)
    seen, warnings = _seen(J, names, values, n_rho, weighted_readings)
    dof = m - p
    rss = float(weighted_resid @ weighted_resid)
    s2 = rss / dof if dof > 0 else 0.0
    if dof <= 0:
        warnings.append(
            f"as many readings as unknowns ({m}): no residual is left to estimate the noise; "
            "standard errors are not determined"
        )
    cov = np.zeros((p, p))
    undetermined = ~seen | (dof <= 0)
    idx = np.flatnonzero(seen)
    if len(idx):
        Js = J[:, idx] / col[idx]
        _, sv, vt = np.linalg.svd(Js, full_matrices=False)
        cond = sv[0] / sv[-1] if sv[-1] > 0 else np.inf
        if cond > TOL.fit_ill_conditioned:
            involved = [names[idx[k]] for k in np.flatnonzero(np.abs(vt[-1]) > TOL.fit_weak_component)]
            kind = "singular" if cond > TOL.fit_singular else "ill-conditioned"
            verb = "cannot separate" if kind == "singular" else "barely separate"
            warnings.append(
                f"J^T J is {kind} (condition number of the scaled Jacobian {cond:.3g}): the readings {verb} "
                f"{', '.join(involved)}; their standard errors are large or not determined"
            )
        good = sv > sv[0] / TOL.fit_singular
        inv = (vt[good].T / sv[good] ** 2) @ vt[good]
        cov[np.ix_(idx, idx)] = s2 * inv / np.outer(col[idx], col[idx])
        null = vt[~good]
        if len(null):
            undetermined[idx[np.any(np.abs(null) > TOL.fit_null_component, axis=0)]] = True
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    # a reflectance's error is never worse than knowing only that it lies in [0, 1]
    std = np.where(np.arange(p) < n_rho, np.minimum(std, cap), std)
    std = np.where(undetermined | ~np.isfinite(std), cap, std)
    return cov, {n: float(s) for n, s in zip(names, std)}, warnings
