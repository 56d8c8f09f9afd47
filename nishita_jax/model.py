"""The JAX model of one prepared scene: its geometry-only arrays and the pure function of the
reflectances and light scales that `evaluate`, `fit` and `batch` run (jitted, vmapped,
differentiated).
"""
from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from ._types import Array, Float, Int
from .formfactor import AbstractFormFactors
from .solve import InterreflectionSolution, LinearSolve, Series, solve_interreflection
from .warmstart import ReflectanceBasis, basis_guess

__all__ = ["Method", "ModelArrays", "illuminance_model", "warm_started"]


#: how the interreflection is summed: the bounce series (eqs. 8-9) or the linear solve
Method = Series | LinearSolve


class ModelArrays(eqx.Module):
    """Geometry-only arrays the JAX model reads (passed as arguments, never closed over).

    direct_mesh (L, n) and direct_targets (L, T): lux per light; bilinear_index
    and bilinear_weight (T, 4): the lookup of eqs. 11-13; gather_rows (Tg, n):
    the final gather of the targets in gather_targets (Tg,); float arrays in
    `precision.default_float`, index arrays int32.
    """

    direct_mesh: Float[Array, "L n"]
    point_material: Int[Array, " n"]
    direct_targets: Float[Array, "L T"]
    bilinear_index: Int[Array, "T 4"]
    bilinear_weight: Float[Array, "T 4"]
    gather_rows: Float[Array, "Tg n"]
    gather_targets: Int[Array, " Tg"]


def warm_started(basis: ReflectanceBasis | None, method: Method) -> bool:
    """Does this solve start from the basis' guess?  Only an "auto" series: a fixed K is the
    K-bounce sum itself, and a linear solve needs no start."""
    return basis is not None and isinstance(method, Series) and method.bounces is None


def illuminance_model(arrays: ModelArrays, operator: AbstractFormFactors, rho_materials: Float[Array, " M"], light_scale: Float[Array, " L"],
                      method: Method, basis: ReflectanceBasis | None = None
                      ) -> tuple[Float[Array, " n"], Float[Array, " n"], Float[Array, " T"], Float[Array, " T"], InterreflectionSolution]:
    """Pure JAX: (E at mesh points, E0 at mesh points, direct, indirect at targets, solution).

    Everything geometric comes in through `arrays` and `operator`; only the
    reflectances and the light scales are variables.  basis: a
    `warmstart.ReflectanceBasis`, whose guess starts an "auto" series.
    """
    rho = rho_materials[arrays.point_material]
    e0 = light_scale @ arrays.direct_mesh
    guess = basis_guess(basis, rho_materials, light_scale, e0) if warm_started(basis, method) else None
    sol = solve_interreflection(operator, rho, e0, method=method, throw=False, guess=guess)
    indirect_mesh = sol.total - e0
    direct_t = light_scale @ arrays.direct_targets
    if arrays.bilinear_index.shape[1] and indirect_mesh.shape[0]:
        ind_t = jnp.sum(arrays.bilinear_weight * indirect_mesh[arrays.bilinear_index], axis=1)
    else:
        ind_t = jnp.zeros_like(direct_t)
    if arrays.gather_rows.shape[0]:
        ind_t = ind_t.at[arrays.gather_targets].set(arrays.gather_rows @ (rho * sol.total))
    return sol.total, e0, direct_t, ind_t, sol
