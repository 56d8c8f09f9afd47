"""The two-grid coarse solution of the error estimate (twogrid.py): its stencils, its operator
against P R G built by hand, and a coarse pass that builds no geometry and compiles once."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import fit_room_toml
from nishita_jax import enable_float64, loads_scene
from nishita_jax import model, pipeline
from nishita_jax.solve import LinearSolve
from nishita_jax.twogrid import AggregatedFormFactors, coarse_space

# the fit tests' furnished room (helpers), at another width, with a poster of its own material on a
# wall (a stencil must not cross it) and a sensor in a ceiling corner
ROOM = fit_room_toml(materials={"wall": 0.6, "floor": 0.3, "ceiling": 0.7, "desk": 0.5, "poster": 0.8},
                     sensors=[("floor", (0.5, 1.0, 0.0), (0, 0, 1), None),
                              ("ceiling corner", (0.05, 0.05, 2.5), (0, 0, -1), None)],
                     extra='[[patch]]\nvertices = [[0.0, 0.5, 0.8], [0.0, 1.4, 0.8], [0.0, 1.4, 1.9], [0.0, 0.5, 1.9]]\n'
                           'material = "poster"\n').replace("width = 0.5", "width = 0.45")


@pytest.fixture(scope="module")
def prepared():
    enable_float64()
    return pipeline.prepare(loads_scene(ROOM), error_estimate=True)


def _dense(space, n):
    """P (n, g) and R (g, n) from the definitions, entry by entry."""
    P = np.zeros((n, space.nodes))
    for p in range(n):
        for k in range(4):
            P[p, space.index[p, k]] += space.prolong[p, k]
    R = np.zeros((space.nodes, n))
    for p in range(n):
        for k in range(4):
            R[space.index[p, k], p] += space.restrict[p, k]
    return P, R


def test_the_coarse_nodes_are_the_even_grid_nodes_and_the_stencils_are_convex(prepared):
    mesh = prepared.mesh
    space = coarse_space(mesh)
    P, R = _dense(space, mesh.n)
    assert np.all(P >= 0.0) and np.allclose(P.sum(axis=1), 1.0, rtol=0, atol=1e-14)
    assert np.all(R >= 0.0) and np.allclose(R.sum(axis=1), 1.0, rtol=0, atol=1e-14)
    # R is P's area-weighted transpose (full weighting)
    np.testing.assert_allclose(R, (P * mesh.area[:, None]).T / (P * mesh.area[:, None]).sum(axis=0)[:, None], rtol=1e-13, atol=0)
    nu = np.array([g.nu for g in mesh.faces])[mesh.face]
    nv = np.array([g.nv for g in mesh.faces])[mesh.face]
    i, j = mesh.node.T
    on_coarse = ((i % 2 == 0) | (i == nu)) & ((j % 2 == 0) | (j == nv))
    # a point at a coarse node reads only itself; every coarse node is read with weight 1 by its point
    assert np.all(P[on_coarse].max(axis=1) == 1.0)
    assert space.nodes <= on_coarse.sum() + (P.max(axis=1) == 1.0).sum()
    assert 0.15 * mesh.n < space.nodes < 0.5 * mesh.n
    # no stencil crosses a face or a material (the poster is its own material on the wall)
    assert np.any(mesh.material == mesh.material_names.index("poster"))
    for k in range(4):
        reads = P[np.arange(mesh.n), space.index[:, k]] > 0
        node_point = np.argmax(P == 1.0, axis=0)[space.index[:, k]]
        assert np.all(mesh.face[node_point][reads] == mesh.face[reads])
        assert np.all(mesh.material[node_point][reads] == mesh.material[reads])


def test_the_operator_is_P_R_G(prepared):
    op = prepared.coarse.operator
    assert isinstance(op, AggregatedFormFactors) and op.inner is prepared.operator
    n = prepared.mesh.n
    P, R = _dense(coarse_space(prepared.mesh), n)
    G = np.asarray(prepared.operator.matrix)
    A = P @ R @ G
    rng = np.random.default_rng(1)
    x, y = rng.uniform(0, 1, n), rng.uniform(-1, 1, n)
    np.testing.assert_allclose(np.asarray(op.matvec(x)), A @ x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(op.rmatvec(y)), A.T @ y, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(op.row_sums()), A.sum(axis=1), rtol=1e-12, atol=1e-12)
    # a mean of rows that sum to at most 1 sums to at most 1
    assert float(np.max(A.sum(axis=1))) <= float(np.max(G.sum(axis=1))) + 1e-14
    # and a constant is a coarse function: P R 1 = 1
    np.testing.assert_allclose(P @ (R @ np.ones(n)), 1.0, rtol=0, atol=1e-14)


def test_the_coarse_pass_builds_no_geometry_and_compiles_once(prepared, monkeypatch):
    coarse = prepared.coarse
    assert coarse.mesh is prepared.mesh and coarse.targets is prepared.targets and coarse.arrays is prepared.arrays
    assert coarse.coarse is None and coarse.basis is None
    traced = []
    real = model.solve_interreflection  # what the jitted model calls: once per trace

    def counting(*args, **kwargs):
        traced.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(model, "solve_interreflection", counting)
    one = pipeline.evaluate(prepared, {"wall": 0.61})
    first = len(traced)
    two = pipeline.evaluate(prepared, {"wall": 0.55, "floor": 0.2})
    assert len(traced) == first <= 2  # the final kernel and the coarse one, each at most once, then none
    assert np.all(np.isfinite(one.target_error)) and np.all(two.target_error > 0.0)
    # the coarse pass is a solution of its own equation: E = E0 + P R G rho E at the mesh points
    c = pipeline.evaluate(coarse, {"wall": 0.55, "floor": 0.2}, method=LinearSolve())  # GMRES on P R G
    rho = prepared.mesh.reflectance({**prepared.scene.materials, "wall": 0.55, "floor": 0.2})
    lhs = c.mesh_total
    rhs = c.mesh_direct + np.asarray(coarse.operator.matvec(rho * c.mesh_total))
    np.testing.assert_allclose(lhs, rhs, rtol=1e-7, atol=1e-9 * lhs.max())
