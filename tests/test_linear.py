"""The linear radiosity of the near field (linear.py), checked against quadrature written here."""

import numpy as np
import pytest

from nishita_jax.gather import mesh_gather_matrix, visible_fraction
from nishita_jax.linear import linear_near_field, linear_reconstruction
from nishita_jax.mesh import build_mesh
from nishita_jax.nearfield import mesh_positions
from nishita_jax.scenefile import loads_scene
from nishita_jax.visibility import Occluders

ROOM = """
[materials]
wall = 0.5

[room]
min = [0, 0, 0]
max = [3, 2, 2.5]
material = "wall"
"""


@pytest.fixture(scope="module")
def mesh():
    return build_mesh(loads_scene(ROOM), 0.25)


def _wall_quadrature(target, normal, field, k=400):
    """Midpoint rule of (1/pi) cos cos / r^2 * field over the wall x = 3 (0 <= y <= 2, 0 <= z <= 2.5)."""
    y = (np.arange(k) + 0.5) * 2.0 / k
    z = (np.arange(k) + 0.5) * 2.5 / k
    yy, zz = np.meshgrid(y, z, indexing="ij")
    p = np.stack([np.full(yy.size, 3.0), yy.ravel(), zz.ravel()], axis=1)
    d = p - target
    r2 = (d * d).sum(axis=1)
    ci = np.maximum(d @ normal, 0.0)
    cj = np.maximum(d[:, 0], 0.0) / np.sqrt(r2)  # the wall faces -x, towards the target
    ci = ci / np.sqrt(r2)
    return float(np.sum(ci * cj / (np.pi * r2) * field(p)) * (2.0 / k) * (2.5 / k))


def test_reconstruction_is_exact_for_a_linear_field_inside_a_face(mesh):
    pos = mesh_positions(mesh)
    field = lambda x: 2.0 + x @ np.array([0.3, -0.8, 1.7])  # noqa: E731
    e = field(pos)
    inner = np.flatnonzero(np.all(linear_reconstruction(mesh, np.arange(mesh.n))[0] >= 0, axis=1))
    nb, m = linear_reconstruction(mesh, inner)
    grid = [mesh.faces[f] for f in mesh.face[inner]]
    axes = np.stack([np.array([g.eu for g in grid]), np.array([g.ev for g in grid])], axis=1)
    rng = np.random.default_rng(0)
    offset = 0.2 * mesh.cell_size[inner, None] * (rng.random((len(inner), 2)) - 0.5)
    x = pos[inner] + np.einsum("ma,mac->mc", offset, axes)
    grad = np.einsum("mak,mk->ma", m, e[nb] - e[inner, None])
    value = e[inner] + np.einsum("ma,ma->m", grad, offset)
    assert len(inner) > 100
    assert np.allclose(value, field(x), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("target, normal", [
    ([2.9, 1.0, 0.0], [0.0, 0.0, 1.0]),  # floor beside the wall
    ([2.95, 0.05, 2.5], [0.0, 0.0, -1.0]),  # ceiling corner
    ([2.8, 2.0, 0.4], [0.0, -1.0, 0.0]),  # the side wall, beside it
])
def test_a_linear_wall_is_gathered_to_quadrature_accuracy_next_to_it(mesh, target, normal):
    # a sensor in a corner beside a wall whose light varies: the constant per cell is first
    # order in the width there, the linear near field second order
    target, normal = np.array([target]), np.array([normal])
    pos = mesh_positions(mesh)
    wall = np.abs(pos[:, 0] - 3.0) < 1e-9
    field = lambda x: (1.0 + 2.0 * x[:, 2]) * (np.abs(x[:, 0] - 3.0) < 1e-9)  # noqa: E731
    e = field(pos) * wall
    seen = np.ones((1, mesh.n), dtype=bool)
    rows = mesh_gather_matrix(target, normal, mesh, seen)
    lin = linear_near_field(rows, target, normal, mesh, seen, None, length_scale=3.0)
    truth = _wall_quadrature(target[0], normal[0], lambda p: 1.0 + 2.0 * p[:, 2])
    const_err = abs(float(rows[0] @ e) - truth) / truth
    lin_err = abs(float(lin[0] @ e) - truth) / truth
    assert lin_err < 2e-3
    assert lin_err < const_err


def test_visible_fraction_of_cells_behind_an_edge_against_quadrature():
    scene = loads_scene(ROOM + """
[[solid]]
name = "screen"
min = [1.5, 0.0, 0.0]
max = [1.55, 0.8, 0.6]
material = "wall"
""")
    mesh = build_mesh(scene, 0.25)
    occ = Occluders([s.polyhedron for s in scene.solids])
    target = np.array([[0.6, 0.4, 0.0]])
    normal = np.array([[0.0, 0.0, 1.0]])
    pos = mesh_positions(mesh)
    wall = np.abs(pos[:, 0] - 3.0) < 1e-9
    from nishita_jax.visibility import segments_visible, visibility_to_points

    vis = visibility_to_points(occ, target, pos, mesh.normals, length_scale=3.0)
    boundary, fraction = visible_fraction(occ, target, mesh, vis, length_scale=3.0)
    rows = mesh_gather_matrix(target, normal, mesh, vis | boundary) * np.where(boundary, fraction, 1.0)
    binary = mesh_gather_matrix(target, normal, mesh, vis)
    k = 300
    y = (np.arange(k) + 0.5) * 2.0 / k
    z = (np.arange(k) + 0.5) * 2.5 / k
    yy, zz = np.meshgrid(y, z, indexing="ij")
    p = np.stack([np.full(yy.size, 3.0), yy.ravel(), zz.ravel()], axis=1)
    seen = segments_visible(occ, np.repeat(target, len(p), axis=0), p, length_scale=3.0)
    d = p - target[0]
    r2 = (d * d).sum(axis=1)
    f = (d[:, 2] / np.sqrt(r2)) * (d[:, 0] / np.sqrt(r2)) / (np.pi * r2) * (2.0 / k) * (2.5 / k)
    truth = float(np.sum(f * seen))
    assert boundary[0, wall].any()
    frac_err = abs(float(rows[0, wall].sum()) - truth) / truth
    bin_err = abs(float(binary[0, wall].sum()) - truth) / truth
    assert frac_err < 0.01
    assert frac_err < bin_err


def test_linear_entries_in_small_blocks_are_the_whole_calls(mesh, monkeypatch):
    """The operator's near field and a gather of sensors near a wall built with `_entries` in blocks
    of a few (pair, triangle) rows, with a desk's shadows: the same entries, in the same order, as in
    one block (the blocks only bound the temporaries)."""
    import nishita_jax.linear as linear
    from nishita_jax.geometry import box_polyhedron
    from nishita_jax.nearfield import length_scale_of, mesh_cells, near_field
    from nishita_jax.shadowbits import PackedVisibility

    pos = mesh_positions(mesh)
    poly, count, owner = mesh_cells(mesh)
    nf = near_field(pos, mesh.normals, mesh.area, poly, count, mesh.cell_size, PackedVisibility.all_ones(mesh.n), cell_owner=owner)
    scale = length_scale_of(pos, poly)
    targets = np.array([[2.9, 1.0, 1.2], [2.95, 0.1, 0.1], [0.05, 1.9, 2.4]])
    normals = np.array([[-1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    occ = Occluders([box_polyhedron([2.0, 0.5, 0.0], [2.8, 1.5, 0.75])])
    g = np.zeros((3, mesh.n))
    candidate = np.ones((3, mesh.n), bool)
    whole = linear.linear_operator_near(mesh, nf, length_scale=scale)
    gathered = linear_near_field(g, targets, normals, mesh, candidate, occ, length_scale=scale)
    monkeypatch.setattr(linear, "_ROWS", 7)
    blocks = linear.linear_operator_near(mesh, nf, length_scale=scale)
    assert whole.pairs > nf.pairs > 100
    for field in ("rows", "cols", "correction", "exact"):
        np.testing.assert_array_equal(getattr(blocks, field), getattr(whole, field))
    np.testing.assert_array_equal(linear_near_field(g, targets, normals, mesh, candidate, occ, length_scale=scale), gathered)
    assert np.count_nonzero(gathered) > 50
