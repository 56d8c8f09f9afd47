"""nishita_jax.warmstart: the Galerkin guess only saves bounces, it never changes what the series converges to."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import fit_room_toml, unchecked
from nishita_jax.errors import ArgumentError
from nishita_jax import pipeline
from nishita_jax.formfactor import mesh_operator
from nishita_jax.scenefile import loads_scene
from nishita_jax.visibility import PackedVisibility
from nishita_jax.solve import LinearSolve, Series, solve_interreflection
from nishita_jax.warmstart import basis_guess, reflectance_basis

GRID = '[[grid]]\nname = "workplane"\norigin = [0.5, 0.5, 0.8]\nu = [3, 0, 0]\nv = [0, 2, 0]\nnu = 4\nnv = 3\n'


@pytest.fixture(scope="module")
def scene():
    return loads_scene(fit_room_toml(extra=GRID))


@pytest.fixture(scope="module")
def cold(scene):
    return pipeline.prepare(scene)


@pytest.fixture(scope="module")
def warm(scene):
    return pipeline.prepare(scene, warm_start=True)


def _random_sets(prepared, size, seed, spread=0.3):
    rng = np.random.default_rng(seed)
    base = prepared.reflectance_vector()
    return [dict(zip(prepared.material_names, np.clip(base * rng.uniform(1 - spread, 1 + spread, base.shape), 0.01, 0.95)))
            for _ in range(size)]


def test_warm_start_reaches_the_exact_sum_in_fewer_bounces(cold, warm):
    assert warm.basis is not None and warm.stats.warm_start.basis_vectors > 0
    for rho in _random_sets(cold, 6, 1):
        exact = pipeline.evaluate(cold, rho, method=LinearSolve())
        c = pipeline.evaluate(cold, rho)
        w = pipeline.evaluate(warm, rho)
        assert w.method == "Series (warm start)" and w.result_code == "successful"
        assert w.bounces < c.bounces
        # both stop within the series' tolerance (rtol 1e-3 of the largest E, max norm) of the exact sum
        for r in (c, w):
            np.testing.assert_allclose(r.mesh_total, exact.mesh_total, rtol=0, atol=1e-3 * exact.mesh_total.max())
        # and the warm start lands closer: its first residual is already small, so the tail estimate is sharp
        err = [np.abs(r.target_total - exact.target_total).max() for r in (c, w)]
        assert err[1] <= err[0]
        assert err[1] <= 1e-3 * exact.target_total.max()


def test_at_its_own_reflectances_the_guess_is_nearly_the_answer(cold, warm):
    exact = pipeline.evaluate(cold, method=LinearSolve())
    a = warm.arrays
    scale = jnp.ones(a.direct_mesh.shape[0])
    e0 = scale @ a.direct_mesh
    guess = np.asarray(basis_guess(warm.basis, jnp.asarray(warm.reflectance_vector()), scale, e0))
    indirect = exact.mesh_total - np.asarray(e0)
    assert np.abs(guess - exact.mesh_total).max() < 1e-2 * indirect.max()


def test_a_useless_guess_still_converges(cold):
    # a basis built at very different reflectances and with one light off, used with others
    a = cold.arrays
    far = reflectance_basis(cold.operator, a.point_material, a.direct_mesh, jnp.full(len(cold.material_names), 0.05),
                            light_scale=jnp.array([0.0, 1.0]), bounces=2)
    prepared = pipeline.Prepared(*[getattr(cold, f) for f in ("scene", "mesh", "targets", "arrays", "operator", "operator_unshadowed",
                                                             "material_names", "light_names", "seconds", "stats")], basis=far)
    rho = _random_sets(cold, 1, 5)[0]
    exact = pipeline.evaluate(cold, rho, light_scale=[2.0, 0.5], method=LinearSolve())
    w = pipeline.evaluate(prepared, rho, light_scale=[2.0, 0.5])
    c = pipeline.evaluate(cold, rho, light_scale=[2.0, 0.5])
    assert w.result_code == "successful"
    # the series' own criterion (max norm over the mesh), as for a cold start
    for r in (c, w):
        np.testing.assert_allclose(r.mesh_total, exact.mesh_total, rtol=0, atol=1e-3 * exact.mesh_total.max())


def test_fixed_bounces_and_linear_solve_ignore_the_guess(cold, warm):
    rho = _random_sets(cold, 1, 2)[0]
    for method in (Series(bounces=3), LinearSolve()):
        np.testing.assert_array_equal(pipeline.evaluate(warm, rho, method=method).target_total,
                                      pipeline.evaluate(cold, rho, method=method).target_total)


def test_new_reflectances_compile_nothing(warm, caplog):
    sets = _random_sets(warm, 3, 3)
    pipeline.evaluate(warm, sets[0])
    with jax.log_compiles(True), caplog.at_level("WARNING"):
        for rho in sets[1:]:
            pipeline.evaluate(warm, rho, light_scale=[0.7, 1.3])
    assert not [r for r in caplog.records if "Compiling" in r.getMessage()]


def test_float32_form_factors(scene, cold):
    w32 = pipeline.prepare(scene, dtype=jnp.float32, warm_start=True)
    for rho in _random_sets(cold, 3, 4):
        exact = pipeline.evaluate(cold, rho, method=LinearSolve())
        w = pipeline.evaluate(w32, rho)
        assert np.all(np.isfinite(w.target_total))
        np.testing.assert_allclose(w.target_total, exact.target_total, rtol=0, atol=1e-3 * exact.target_total.max())


def test_series_guess_is_checked_and_does_not_move_the_sum(cold):
    a = cold.arrays
    op = cold.operator
    rho = jnp.asarray(cold.reflectance_vector())[a.point_material]
    e0 = a.direct_mesh.sum(axis=0)
    with unchecked(), pytest.raises(ValueError, match="guess must have shape"):
        solve_interreflection(op, rho, e0, guess=jnp.zeros(3))
    exact = np.asarray(solve_interreflection(op, rho, e0, method=LinearSolve()).total)
    tight = Series(rtol=1e-9)
    for guess in (jnp.asarray(exact), jnp.zeros_like(e0), 3.0 * e0):
        sol = solve_interreflection(op, rho, e0, method=tight, guess=guess)
        np.testing.assert_allclose(np.asarray(sol.total), exact, rtol=1e-7)
        assert int(sol.steps) == int(sol.bounces_used) + 1  # the residual's product counts
    # started at the answer, the series stops after its first bounce
    assert int(solve_interreflection(op, rho, e0, method=tight, guess=jnp.asarray(exact)).bounces_used) == 1


def test_tiled_form_factors_are_refused(cold):
    m = cold.mesh
    tiled = mesh_operator(m, PackedVisibility.all_ones(m.n), kind="tiled")
    with pytest.raises(ArgumentError, match="dense"):
        reflectance_basis(tiled, cold.arrays.point_material, cold.arrays.direct_mesh, jnp.asarray(cold.reflectance_vector()))
