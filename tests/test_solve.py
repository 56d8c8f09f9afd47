"""The bounce series and the linear solve, against NumPy written here."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import FormfactorVisibility, formfactor_box_room, formfactor_furnished_room, unchecked

from nishita_jax.errors import ArgumentError
from nishita_jax import solve as solve_mod
from nishita_jax.formfactor import AbstractFormFactors, DenseFormFactors, FormFactorStats, make_operator
from nishita_jax.nearfield import near_field
from nishita_jax.solve import (
    RESULTS,
    InterreflectionSolution,
    LinearSolve,
    Series,
    result_name,
    solve_interreflection,
)


def build(m, vis=None, kind="dense", pieces=False, dtype=None, **kw):
    n = len(m["area"])
    vis = FormfactorVisibility.ones(n) if vis is None else vis
    poly, count, owner = m["pieces"] if pieces else (m["cell_polygons"], m["cell_counts"], None)
    nf = near_field(m["positions"], m["normals"], m["area"], poly, count, m["cell_size"], vis, cell_owner=owner)
    return make_operator(m["positions"], m["normals"], m["area"], vis, nf, kind=kind, dtype=dtype, **kw)


def point_light_e0(m, position=(1.3, 1.1, 2.4), intensity=800.0):
    d = np.asarray(position) - m["points"]
    r2 = (d * d).sum(1)
    cos = np.maximum((d * m["normals"]).sum(1), 0) / np.sqrt(r2)
    return intensity * cos / r2


@pytest.fixture(scope="module")
def room():
    m, v = formfactor_furnished_room((0, 0, 0), (4, 3, 2.5), (1, 1, 0), (2.5, 2, 0.75), 0.45)
    vis = FormfactorVisibility.from_dense(v)
    dense = build(m, vis, pieces=True)
    tiled = build(m, vis, kind="tiled", pieces=True, tile=48)
    rng = np.random.default_rng(7)
    rho = rng.uniform(0.2, 0.8, len(m["area"]))
    return m, dense, tiled, rho, point_light_e0(m)


def explicit_series(G, rho, e0, k):
    e, total, terms = e0.copy(), e0.copy(), []
    for _ in range(k):
        e = G @ (rho * e)
        terms.append(e)
        total = total + e
    return total, np.array(terms)


def test_fixed_bounces_equal_explicit_sum(room):
    m, dense, tiled, rho, e0 = room
    G = np.asarray(dense.matrix)
    ref, terms = explicit_series(G, rho, e0, 6)
    for op in (dense, tiled):
        sol = solve_interreflection(op, rho, e0, method=Series(bounces=6), return_bounces=True)
        assert isinstance(sol, InterreflectionSolution)
        np.testing.assert_allclose(np.asarray(sol.total), ref, rtol=1e-12)
        np.testing.assert_allclose(np.asarray(sol.per_bounce), terms, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.asarray(sol.indirect), ref - e0, rtol=1e-12, atol=1e-12)
        assert int(sol.bounces_used) == 6 and result_name(sol.result) == "successful"
    zero = solve_interreflection(dense, rho, e0, method=Series(bounces=0))
    np.testing.assert_array_equal(np.asarray(zero.total), e0)


def test_series_equals_linear_solve(room):
    m, dense, tiled, rho, e0 = room
    G = np.asarray(dense.matrix)
    ref = np.linalg.solve(np.eye(len(rho)) - G * rho[None, :], e0)
    for op in (dense, tiled):
        lin = solve_interreflection(op, rho, e0, method=LinearSolve())
        ser = solve_interreflection(op, rho, e0, method=Series(rtol=1e-12, max_bounces=1000))
        np.testing.assert_allclose(np.asarray(lin.total), ref, rtol=1e-9)
        np.testing.assert_allclose(np.asarray(ser.total), ref, rtol=1e-10)
        assert int(lin.bounces_used) == -1 and int(ser.bounces_used) < 1000
    # physics: indirect light is positive and the series shrinks every bounce
    sol = solve_interreflection(dense, rho, e0, method=Series(bounces=12), return_bounces=True)
    norms = np.abs(np.asarray(sol.per_bounce)).max(1)
    assert np.all(np.asarray(sol.indirect) > 0)
    assert np.all(norms[1:] < norms[:-1] * rho.max())


def test_auto_stopping_rule(room):
    """The stop is where E_k / (1 - q) first falls below rtol E at every point (written out here)."""
    m, dense, _, rho, e0 = room
    G = np.asarray(dense.matrix)
    exact = np.linalg.solve(np.eye(len(rho)) - G * rho[None, :], e0)
    for rtol in (1e-2, 1e-3, 1e-6):
        e, total, prev, k = e0, e0.copy(), np.abs(e0).max(), 0
        while True:
            k += 1
            e = G @ (rho * e)
            total = total + e
            a = np.abs(e).max()
            q = a / prev
            prev = a
            worst = np.max(np.abs(e) / np.maximum(np.abs(total), 1e-6 * np.abs(total).max()))
            if q < 1 and worst <= rtol * (1 - q):
                break
        sol = solve_interreflection(dense, rho, e0, method=Series(rtol=rtol))
        assert int(sol.bounces_used) == k
        np.testing.assert_allclose(np.asarray(sol.total), total, rtol=1e-12)
        assert np.max(np.abs(np.asarray(sol.total) - exact) / exact) <= 1.5 * rtol


def test_auto_holds_dim_points_beside_a_hot_spot(room):
    """A hot spot a thousand times the room's light sets no tolerance for the rest.

    Regression: "auto" compared each bounce with the brightest point's total,
    so a lamp 1 cm under the ceiling (its spot 9,400 lux, the room 10-50 lux)
    stopped the series after 4 bounces, every other point 3-8 % low and 3 % of
    the flux unaccounted for.
    """
    m, dense, _, rho, e0 = room
    G = np.asarray(dense.matrix)
    hot = e0.copy()
    hot[np.argmax(e0)] *= 1e4
    exact = np.linalg.solve(np.eye(len(rho)) - G * rho[None, :], hot)
    sol = solve_interreflection(dense, rho, hot, method=Series(rtol=1e-3))
    assert result_name(sol.result) == "successful"
    assert np.max(np.abs(np.asarray(sol.total) - exact) / exact) <= 1.5e-3


def test_reflectance_near_one(room):
    m, dense, tiled, _, e0 = room
    rho = np.full(len(e0), 0.999)
    G = np.asarray(dense.matrix)
    ref = np.linalg.solve(np.eye(len(rho)) - G * rho[None, :], e0)
    assert ref.mean() > 100 * e0.mean()  # a very bright room: a slow series
    for op in (dense, tiled):
        lin = solve_interreflection(op, rho, e0, method=LinearSolve())
        np.testing.assert_allclose(np.asarray(lin.total), ref, rtol=1e-8)
    # auto with room to converge
    sol = solve_interreflection(dense, rho, e0, method=Series(max_bounces=30000))
    assert result_name(sol.result) == "successful"
    assert np.abs(np.asarray(sol.total) - ref).max() <= 2e-3 * ref.max()
    # the default budget is not enough: a result code, finite values, an error only if asked
    short = solve_interreflection(dense, rho, e0, method=Series(), throw=False)
    assert result_name(short.result) == "max_bounces_reached" and int(short.bounces_used) == 200
    assert np.all(np.isfinite(np.asarray(short.total)))
    with pytest.raises(RuntimeError, match="max_bounces"):
        solve_interreflection(dense, rho, e0, method=Series())


def _op_from_matrix(matrix):
    stats = FormFactorStats("dense", matrix.shape[0], str(matrix.dtype), matrix.shape[0], 0, 0.0, 0.0, 0, 0.0, 0.0, 0)
    return DenseFormFactors(matrix=jnp.asarray(matrix), info=stats)


def test_diverging_and_nonfinite():
    n = 50
    op = _op_from_matrix(np.full((n, n), 1.5 / n))  # rows sum to 1.5
    rho = np.full(n, 0.9)
    e0 = np.linspace(1, 2, n)
    ser = solve_interreflection(op, rho, e0, method=Series(), throw=False)
    lin = solve_interreflection(op, rho, e0, method=LinearSolve(), throw=False)
    assert result_name(ser.result) == "diverging" and result_name(lin.result) == "diverging"
    assert np.all(np.isfinite(np.asarray(ser.total)))
    with pytest.raises(RuntimeError, match="no physical solution"):
        solve_interreflection(op, rho, e0, method=Series())
    ok = _op_from_matrix(np.full((n, n), 0.5 / n))
    bad = e0.copy()
    bad[3] = np.nan
    for method in (Series(), Series(bounces=4), LinearSolve()):
        sol = solve_interreflection(ok, rho, bad, method=method, throw=False)
        assert result_name(sol.result) == "nonfinite"
        with pytest.raises(RuntimeError, match="NaN or an infinity"):
            solve_interreflection(ok, rho, bad, method=method)


def test_per_bounce_flag(room):
    m, dense, _, rho, e0 = room
    sol = solve_interreflection(dense, rho, e0, method=Series(rtol=1e-4, max_bounces=60), return_bounces=True)
    k = int(sol.bounces_used)
    pb = np.asarray(sol.per_bounce)
    assert pb.shape == (60, len(e0)) and 0 < k < 60
    assert np.all(pb[k:] == 0) and np.all(pb[:k].max(1) > 0)
    np.testing.assert_allclose(pb.sum(0), np.asarray(sol.indirect), rtol=1e-12)
    assert solve_interreflection(dense, rho, e0, method=Series(bounces=3)).per_bounce is None
    with pytest.raises(ArgumentError, match="only for Series"):
        solve_interreflection(dense, rho, e0, method=LinearSolve(), return_bounces=True)


def _fd_check(f, rho, u, h=1e-6):
    g = jax.grad(f)(jnp.asarray(rho))
    fd = (f(jnp.asarray(rho + h * u)) - f(jnp.asarray(rho - h * u))) / (2 * h)
    return float(jnp.dot(g, u)), float(fd)


@pytest.mark.parametrize(
    "kind, method",
    [("dense", Series(bounces=8)), ("dense", Series(rtol=1e-9)), ("dense", LinearSolve()),
     ("tiled", Series(bounces=8)), ("tiled", LinearSolve())],
    ids=["dense-K8", "dense-auto", "dense-solve", "tiled-K8", "tiled-solve"],
)
def test_gradients_against_finite_differences(room, kind, method):
    m, dense, tiled, rho, e0 = room
    op = dense if kind == "dense" else tiled
    w = jnp.asarray(np.random.default_rng(3).random(len(rho)))
    u = np.random.default_rng(4).normal(size=len(rho))

    def f(r, e):
        return jnp.dot(w, solve_interreflection(op, r, e, method=method).total)

    g_rho, g_e0 = jax.grad(f, argnums=(0, 1))(jnp.asarray(rho), jnp.asarray(e0))
    h = 1e-6
    fd = (f(jnp.asarray(rho + h * u), e0) - f(jnp.asarray(rho - h * u), e0)) / (2 * h)
    assert float(jnp.dot(g_rho, u)) == pytest.approx(float(fd), rel=1e-6)
    # forward mode as well (a fit by Gauss-Newton uses it)
    _, tangent = jax.jvp(lambda r: f(r, e0), (jnp.asarray(rho),), (jnp.asarray(u),))
    assert float(tangent) == pytest.approx(float(jnp.dot(g_rho, u)), rel=1e-9)
    # linear in E0: the gradient is exactly the adjoint solution
    fd_e = (f(rho, jnp.asarray(e0 + u)) - f(rho, jnp.asarray(e0 - u))) / 2
    assert float(jnp.dot(g_e0, u)) == pytest.approx(float(fd_e), rel=1e-8)


def test_new_reflectance_or_tolerance_does_not_retrace(room):
    m, dense, tiled, rho, e0 = room
    for op in (dense, tiled):
        for method in (Series(rtol=1e-3), LinearSolve()):
            solve_interreflection(op, rho, e0, method=method)
            before = eqx.debug.get_num_traces(solve_mod._solve)
            for scale in (0.5, 0.9, 1.1):
                solve_interreflection(op, rho * scale, e0 * scale, method=method)
            if isinstance(method, Series):
                solve_interreflection(op, rho, e0, method=Series(rtol=1e-5))
            assert eqx.debug.get_num_traces(solve_mod._solve) == before


def test_inside_a_user_jit(room):
    m, dense, tiled, rho, e0 = room

    @eqx.filter_jit
    def f(op, r):
        return solve_interreflection(op, r, e0, method=Series(bounces=5)).total

    np.testing.assert_allclose(np.asarray(f(dense, rho)), np.asarray(f(tiled, rho)), rtol=1e-12)


def test_without_shadow_functions_is_an_all_visible_operator():
    m, v = formfactor_furnished_room((0, 0, 0), (4, 3, 2.5), (1, 1, 0), (2.5, 2, 0.75), 0.5)
    n = len(m["area"])
    free = build(m, FormfactorVisibility.ones(n), pieces=True)
    ones = build(m, FormfactorVisibility.from_dense(np.ones((n, n), bool)), pieces=True)
    shadowed = build(m, FormfactorVisibility.from_dense(v), pieces=True)
    np.testing.assert_array_equal(np.asarray(free.matrix), np.asarray(ones.matrix))
    rho, e0 = np.full(n, 0.6), point_light_e0(m)
    a = np.asarray(solve_interreflection(free, rho, e0).indirect)
    b = np.asarray(solve_interreflection(shadowed, rho, e0).indirect)
    assert np.abs(a - b).max() > 0.05 * b.max()


def test_float32_against_float64_on_a_2000_point_room():
    m = formfactor_box_room((0, 0, 0), (6, 4, 2.8), 0.25)
    n = len(m["area"])
    assert 1800 < n < 2300
    e0 = point_light_e0(m, (2.0, 1.5, 2.7), 1000.0)
    rho = np.where(m["normals"][:, 2] > 0.5, 0.3, np.where(m["normals"][:, 2] < -0.5, 0.85, 0.6))
    err = {}
    for method in (Series(rtol=1e-7), LinearSolve()):
        t64 = np.asarray(solve_interreflection(build(m), rho, e0, method=method).indirect)
        op32 = build(m, dtype=jnp.float32)
        sol32 = solve_interreflection(op32, rho, e0, method=method)
        assert sol32.total.dtype == jnp.float32
        err[type(method).__name__] = np.abs(np.asarray(sol32.indirect, np.float64) - t64).max() / t64.max()
    assert max(err.values()) < 1e-4, err  # measured: 2.9e-5 (series), 2.4e-5 (solve)


def test_option_checks():
    with unchecked(), pytest.raises(ArgumentError, match="bounces"):
        Series(bounces=-1)
    with unchecked(), pytest.raises(ArgumentError, match="max_bounces"):
        Series(max_bounces=0)
    with unchecked(), pytest.raises(ArgumentError, match="rtol"):
        Series(rtol=0.0)
    with unchecked(), pytest.raises(ArgumentError, match="rtol"):
        LinearSolve(rtol=2.0)
    op = _op_from_matrix(np.zeros((4, 4)))
    with unchecked(), pytest.raises(ArgumentError, match="rho must have shape"):
        solve_interreflection(op, np.zeros(3), np.zeros(4))
    with unchecked(), pytest.raises(ArgumentError, match="method"):
        solve_interreflection(op, np.zeros(4), np.zeros(4), method="series")
    assert issubclass(ArgumentError, ValueError)
    assert RESULTS[RESULTS.successful] == ""


class _MatrixFree(AbstractFormFactors):
    """An operator of the one type that only multiplies (as a hierarchical one would)."""

    inner: DenseFormFactors

    @property
    def n(self):
        return self.inner.n

    @property
    def dtype(self):
        return self.inner.dtype

    @property
    def kind(self):
        return "matrix-free"

    @property
    def stats(self):
        return self.inner.stats

    def matvec(self, x):
        return self.inner.matvec(x)

    def rmatvec(self, y):
        return self.inner.rmatvec(y)

    def row_sums(self):
        return self.inner.row_sums()


def test_linear_solve_dispatches_on_the_operator_class(room):
    """LU for a dense G, GMRES for the tiled one and for any other operator class."""
    m, dense, tiled, rho, e0 = room
    assert solve_mod.solve_linear.dispatch(type(dense)) is not solve_mod.solve_linear.dispatch(object)
    assert solve_mod.solve_linear.dispatch(type(tiled)) is solve_mod.solve_linear.dispatch(object)
    sols = {op.kind: solve_interreflection(op, rho, e0, method=LinearSolve())
            for op in (dense, tiled, _MatrixFree(inner=dense))}
    assert int(sols["dense"].steps) == 1
    assert int(sols["tiled"].steps) > 1 and int(sols["matrix-free"].steps) > 1
    for kind in ("tiled", "matrix-free"):
        assert result_name(sols[kind].result) == "successful"
        np.testing.assert_allclose(np.asarray(sols[kind].total), np.asarray(sols["dense"].total), rtol=1e-8)
