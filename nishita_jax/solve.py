"""The interreflection series and the linear solve (paper §3.1-3.3, eqs. 3-5, 8-9), in JAX.

With G the form-factor operator (`nishita_jax.formfactor`) and rho the
reflectance of each mesh point, eq. (3) reads

    E = E0 + A E,   A = G diag(rho)   (alpha_ij = G_ij rho_j, §3.2).

Two methods, each an immutable `equinox.Module` whose fields are its options:

* `Series(bounces=K)` sums eqs. (8)-(9): E_k = A E_{k-1}, E = E0 + E_1 + ... + E_K
  (eq. (9) as printed leaves out E0; the direct term belongs to the total).
  Only three vectors live at a time (§3.3), and the operator may recompute G
  in tiles at every bounce.  `bounces=None` ("auto") stops after bounce k when
  what it adds together with the geometric estimate of every later bounce,
  E_k / (1 - q), q = |E_k| / |E_{k-1}| (max norms), is below `rtol` times
  the running total at every point (points darker than 1e-6 of the brightest
  held to that floor); a plain "|E_k| < rtol |E|" would stop a slow series
  (rho near 1) far from its sum, and one max norm for the total would let the
  brightest point (a hot spot under a lamp) set the tolerance of the dim ones.
* `LinearSolve()` solves (I - G diag(rho)) E = E0 (eqs. 4-5) in one go:
  `solve_linear` dispatches on the operator's class, LU (lineax) for a
  `DenseFormFactors` (on one device or its rows over several, `devices`),
  restarted GMRES for every other operator.

`solve_interreflection` is the one entry point.  It is jitted, with the
operator's arrays, rho and E0 passed as arguments (never closed over), so a
new rho reuses the compiled code and never recomputes G or the shadow bits.
Both methods are differentiable with respect to rho and E0, in forward and
reverse mode: the series is a fixed-length scan (in "auto" the bounces after
convergence are skipped by a `lax.cond`, so that reverse mode works where a
while loop would not), lineax differentiates its LU and GMRES solves, and the
tiled operator's product is checkpointed so that no tile of G outlives its
use.  Failures are result codes (`RESULTS`), raised through `eqx.error_if`
only when `throw=True`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import equinox as eqx
import jax
from jax.custom_batching import custom_vmap
import jax.numpy as jnp
import lineax as lx

from ._tolerance import TOL
from ._types import AnyArray, Array, Bool, Float, Int
from .devices import ShardedDense, unsharded
from .errors import ArgumentError
from .formfactor import AbstractFormFactors, DenseFormFactors

__all__ = [
    "RESULTS",
    "result_name",
    "Series",
    "LinearSolve",
    "InterreflectionSolution",
    "solve_interreflection",
    "solve_linear",
]


class RESULTS(eqx.Enumeration):
    successful = ""
    max_bounces_reached = (
        "The interreflection did not converge: the bounce series within `max_bounces` "
        "bounces, or the iterative linear solve (tiled form factors) within `max_steps`. "
        "Each bounce only shrinks by about the largest reflectance times the largest row "
        "sum of the form factors, so reflectances close to 1 need many bounces: raise "
        "`max_bounces` (or `max_steps`), loosen `rtol`, or use `LinearSolve()`."
    )
    nonfinite = (
        "The interreflection produced a NaN or an infinity. Likely causes: a non-finite "
        "direct illuminance E0 or reflectance, or reflectances so close to 1 that "
        "(I - G diag(rho)) is singular."
    )
    diverging = (
        "The interreflection has no physical solution: the bounces grow instead of "
        "shrinking (or the linear solve gives negative illuminance). The reflectances "
        "times the form-factor row sums reach 1 or more; check for a reflectance >= 1, or "
        "an operator built with cap_row_sums=False whose rows sum above 1."
    )


_RESULT_NAMES = {RESULTS[getattr(RESULTS, k)]: k for k in ("successful", "max_bounces_reached", "nonfinite", "diverging")}


def result_name(result: RESULTS) -> str:
    """The name of a (concrete) result code: 'successful', 'max_bounces_reached', ..."""
    return _RESULT_NAMES[RESULTS[result]]


def _is_python_number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


class Series(eqx.Module):
    """The bounce series of eqs. (8)-(9).

    bounces:     K, the number of bounces summed; None: "auto", stop when the
                 bounces left add less than `rtol` of the total (see module doc)
    rtol:        relative tolerance of "auto" (max norm); a traced value, so
                 changing it does not recompile
    max_bounces: the most bounces "auto" may take
    """

    bounces: int | None = eqx.field(static=True, default=None)
    rtol: float = 1e-3
    max_bounces: int = eqx.field(static=True, default=200)

    def __check_init__(self):
        if self.bounces is not None and (not isinstance(self.bounces, int) or isinstance(self.bounces, bool) or self.bounces < 0):
            raise ArgumentError(f"Series: bounces must be None ('auto') or an int >= 0, got {self.bounces!r}")
        if not isinstance(self.max_bounces, int) or isinstance(self.max_bounces, bool) or self.max_bounces < 1:
            raise ArgumentError(f"Series: max_bounces must be an int >= 1, got {self.max_bounces!r}")
        if _is_python_number(self.rtol) and not (0.0 < self.rtol < 1.0):
            raise ArgumentError(f"Series: rtol must lie in (0, 1), got {self.rtol!r}")


class LinearSolve(eqx.Module):
    """(I - G diag(rho)) E = E0, every bounce at once (eqs. 4-5).

    A dense operator is factorised (LU); a tiled one is solved by restarted
    GMRES with these options: stop when the residual is below `rtol` times
    |E0| (max norm), after at most `max_steps` products, restarting every
    `restart`.
    """

    rtol: float = 1e-10
    max_steps: int = eqx.field(static=True, default=2000)
    restart: int = eqx.field(static=True, default=40)

    def __check_init__(self):
        if _is_python_number(self.rtol) and not (0.0 < self.rtol < 1.0):
            raise ArgumentError(f"LinearSolve: rtol must lie in (0, 1), got {self.rtol!r}")
        for name in ("max_steps", "restart"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ArgumentError(f"LinearSolve: {name} must be an int >= 1, got {v!r}")


class InterreflectionSolution(eqx.Module):
    """What `solve_interreflection` returns.

    total:        (n,) E = E0 + indirect, lux
    indirect:     (n,) E - E0
    bounces_used: () int, the bounces summed; -1 for a linear solve (all of them)
    result:       a `RESULTS` code; `result_name(sol.result)` gives its name
    per_bounce:   (L, n) E_1 .. E_L when asked for (L = bounces, or max_bounces
                  for "auto", rows past bounces_used are 0), else None
    steps:        () int, operator products taken (bounces, or GMRES steps)
    """

    total: Float[Array, " n"]
    indirect: Float[Array, " n"]
    bounces_used: Int[Array, ""]
    result: RESULTS
    per_bounce: Float[Array, "L n"] | None
    steps: Int[Array, ""]


# the number of bounces in a row that may grow before "auto" calls it diverging
_PATIENCE = 20
# "auto" holds every point to rtol of its own total, but none darker than this share of the brightest
_DARK = 1e-6


def _max_norm(x: Array) -> Array:
    return jnp.max(jnp.abs(x), initial=0.0)


@custom_vmap
def _all_members(flag: Array) -> Array:
    return flag


@_all_members.def_vmap
def _all_members_rule(axis_size, in_batched, flag):
    # Under vmap (batch solves) a per-member predicate would turn lax.cond into a
    # select that runs every bounce for every member and broadcasts G to (B, n, n);
    # skip only once all members are done, the others keeping their carry.
    return (jnp.all(flag) if in_batched[0] else flag), False


def _series(
    operator: AbstractFormFactors,
    rho: Float[Array, " n"],
    e0: Float[Array, " n"],
    method: Series,
    return_bounces: bool,
    guess: Float[Array, " n"] | None = None,
) -> tuple[Float[Array, " n"], Int[Array, ""], RESULTS, Float[Array, "L n"] | None, Int[Array, ""]]:
    auto = method.bounces is None
    length = method.max_bounces if auto else method.bounces
    dtype = e0.dtype
    zero_i = jnp.asarray(0, jnp.int32)
    # carry: E_{k-1}, running total, |E_{k-1}|, done, bounces used, growth streak, result
    if guess is None:
        init = (e0, e0, _max_norm(e0), jnp.asarray(False), zero_i, zero_i, RESULTS.successful)
    else:
        # E = guess + the bounces of its residual: E - guess = r + A (E - guess)
        r = e0 + operator.matvec(rho * guess) - guess
        init = (r, guess + r, _max_norm(r), jnp.asarray(False), zero_i, zero_i, RESULTS.successful)

    def bounce(carry):
        e_prev, total, a_prev, _, used, streak, _ = carry
        e = operator.matvec(rho * e_prev)
        total = total + e
        a = _max_norm(e)
        s = _max_norm(total)
        finite = jnp.isfinite(s) & jnp.isfinite(a)
        result = RESULTS.where(finite, RESULTS.successful, RESULTS.nonfinite)
        if auto:
            q = jnp.where(a_prev > 0, a / jnp.where(a_prev > 0, a_prev, 1.0), 0.0)
            # each point against its own total: against the brightest one, a lamp's hot
            # spot on the ceiling stopped the series after 4 bounces, 3 % of the flux short
            worst = _max_norm(e / jnp.maximum(jnp.abs(total), _DARK * s))
            converged = (a == 0) | ((q < 1) & (worst <= method.rtol * (1 - q)))
            streak = jnp.where(q >= 1, streak + 1, 0)
            diverging = streak >= _PATIENCE
            result = RESULTS.where(diverging & finite, RESULTS.diverging, result)
            done = converged | ~finite | diverging
        else:
            done = ~finite
        return (e, total, a, done, used + 1, streak, result), e

    def masked_bounce(carry):
        # members of a vmapped batch that are already done keep their carry
        new, e = bounce(carry)
        keep = carry[3]
        new = jax.tree_util.tree_map(lambda old, nw: jnp.where(keep, old, nw), carry, new)
        return new, jnp.where(keep, jnp.zeros_like(e), e)

    def skip(carry):
        return carry, jnp.zeros_like(e0)

    def step(carry, _):
        carry, e = jax.lax.cond(_all_members(carry[3]), skip, masked_bounce, carry)
        return carry, (e if return_bounces else None)

    carry, per_bounce = jax.lax.scan(step, init, None, length=length)
    _, total, _, done, used, _, result = carry
    if auto:
        result = RESULTS.where(done, result, RESULTS.max_bounces_reached)
    # a diverging sum can overflow before it is caught
    result = RESULTS.where(jnp.all(jnp.isfinite(total)), result, RESULTS.nonfinite)
    return total.astype(dtype), used, result, per_bounce, used + (0 if guess is None else 1)


def _gmres(
    fn: Callable[[Float[Array, " n"]], Float[Array, " n"]], b: Float[Array, " n"], method: LinearSolve
) -> tuple[Float[Array, " n"], Bool[Array, ""], Int[Array, ""]]:
    op = lx.FunctionLinearOperator(fn, jax.ShapeDtypeStruct(b.shape, b.dtype))
    solver = lx.GMRES(rtol=method.rtol, atol=0.0, restart=method.restart, max_steps=method.max_steps)
    sol = lx.linear_solve(op, b, solver, throw=False)
    # lineax reports stagnation once the residual sits at rounding level: judge
    # by the true residual instead
    residual = _max_norm(fn(sol.value) - b)
    ok = residual <= method.rtol * jnp.maximum(_max_norm(b), _max_norm(sol.value))
    return sol.value, ok, sol.stats["num_steps"]


@functools.singledispatch
def solve_linear(
    operator: AbstractFormFactors, rho: Float[Array, " n"], e0: Float[Array, " n"], method: LinearSolve
) -> tuple[Float[Array, " n"], Bool[Array, ""], Int[Array, ""]]:
    """(E, converged, products) solving (I - G diag(rho)) E = E0, by the best method for the operator's class.

    A verb registered per operator class (``@solve_linear.register(MyFormFactors)``),
    as lineax's `materialise`: this default, for any operator, is restarted
    GMRES on its products (`method`'s rtol, max_steps, restart); a
    `DenseFormFactors` is factorised (LU) instead.  Pure JAX, differentiable.
    """
    return _gmres(lambda x: x - operator.matvec(rho * x), e0, method)


@solve_linear.register(DenseFormFactors)
def _solve_dense(
    operator: DenseFormFactors, rho: Float[Array, " n"], e0: Float[Array, " n"], method: LinearSolve
) -> tuple[Float[Array, " n"], Bool[Array, ""], Int[Array, ""]]:
    g = operator.matrix
    a = jnp.eye(g.shape[0], dtype=g.dtype) - g * rho[None, :]
    sol = lx.linear_solve(lx.MatrixLinearOperator(a), e0, lx.LU(), throw=False)
    return sol.value, sol.result == lx.RESULTS.successful, jnp.asarray(1, jnp.int32)


@solve_linear.register(ShardedDense)
def _solve_sharded_dense(
    operator: ShardedDense, rho: Float[Array, " n"], e0: Float[Array, " n"], method: LinearSolve
) -> tuple[Float[Array, " n"], Bool[Array, ""], Int[Array, ""]]:
    # the same LU as on one device, on the gathered rows: a sharded solve gives the one-device answer
    return solve_linear(unsharded(operator), rho, e0, method)


def _linear_solve(
    operator: AbstractFormFactors, rho: Float[Array, " n"], e0: Float[Array, " n"], method: LinearSolve
) -> tuple[Float[Array, " n"], Int[Array, ""], RESULTS, None, Int[Array, ""]]:
    total, ok, steps = solve_linear(operator, rho, e0, method)
    finite = jnp.all(jnp.isfinite(total))
    # for E0 >= 0 and spectral radius of G diag(rho) below 1, (I - A)^-1 >= 0
    # (Perron-Frobenius): a clearly negative illuminance means no physical solution
    negative = jnp.all(e0 >= 0) & (jnp.min(total, initial=0.0) < -TOL.negative_illuminance * _max_norm(total))
    result = RESULTS.where(finite, RESULTS.successful, RESULTS.nonfinite)
    result = RESULTS.where(finite & negative, RESULTS.diverging, result)
    result = RESULTS.where(finite & ~negative & ~ok, RESULTS.max_bounces_reached, result)
    return total, jnp.asarray(-1, jnp.int32), result, None, jnp.asarray(steps, jnp.int32)


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)
def _solve(
    operator: AbstractFormFactors,
    rho: Float[Array, " n"],
    e0: Float[Array, " n"],
    method: Series | LinearSolve,
    return_bounces: bool,
    throw: bool,
    guess: Float[Array, " n"] | None = None,
) -> InterreflectionSolution:
    if isinstance(method, Series):
        total, used, result, per_bounce, steps = _series(operator, rho, e0, method, return_bounces, guess)
    else:
        total, used, result, per_bounce, steps = _linear_solve(operator, rho, e0, method)
    if throw:
        total = result.error_if(total, result != RESULTS.successful)
    return InterreflectionSolution(
        total=total,
        indirect=total - e0,
        bounces_used=used,
        result=result,
        per_bounce=per_bounce,
        steps=steps,
    )


def solve_interreflection(
    operator: AbstractFormFactors,
    rho: Float[AnyArray, " n"],
    E0: Float[AnyArray, " n"],
    *,
    method: Series | LinearSolve = Series(),
    return_bounces: bool = False,
    throw: bool = True,
    guess: Float[AnyArray, " n"] | None = None,
) -> InterreflectionSolution:
    """Total illuminance E = E0 + indirect at the mesh points.

    operator: an `AbstractFormFactors` (n points), dense or tiled; rho: (n,)
    reflectances in [0, 1); E0: (n,) direct illuminance, lux.  method:
    `Series(...)` or `LinearSolve(...)`.  return_bounces: also return the
    per-bounce contributions E_k (Series only).  throw: raise (through
    `eqx.error_if`) unless the result is successful; with throw=False inspect
    `solution.result`.  guess: a warm start for "auto" `Series` (`nishita_jax.warmstart`):
    the series then sums the bounces of the guess's residual, with the same
    stopping rule, and `bounces_used` counts those; per_bounce holds them.  A
    fixed K and a linear solve ignore it.  Works inside jit and under jax.grad w.r.t. rho and E0.
    """
    if not isinstance(method, (Series, LinearSolve)):
        raise ArgumentError(f"method must be Series(...) or LinearSolve(...), got {type(method).__name__}")
    if return_bounces and not isinstance(method, Series):
        raise ArgumentError("return_bounces: per-bounce contributions exist only for Series(...), not for a linear solve")
    n = operator.n
    dtype = operator.dtype
    rho = jnp.asarray(rho)
    E0 = jnp.asarray(E0)
    if rho.shape != (n,):
        raise ArgumentError(f"rho must have shape ({n},), got {rho.shape}")
    if E0.shape != (n,):
        raise ArgumentError(f"E0 must have shape ({n},), got {E0.shape}")
    if guess is not None:
        guess = jnp.asarray(guess)
        if guess.shape != (n,):
            raise ArgumentError(f"guess must have shape ({n},), got {guess.shape}")
        # a fixed K means the K-bounce sum itself, which a guess would change
        guess = guess.astype(dtype) if isinstance(method, Series) and method.bounces is None else None
    # a Python float option would be static under filter_jit: make it traced
    method = eqx.tree_at(lambda m: m.rtol, method, jnp.asarray(method.rtol, dtype))
    return _solve(operator, rho.astype(dtype), E0.astype(dtype), method, bool(return_bounces), bool(throw), guess)
