"""The direct light of a cell as its mean over the cell (celldirect), checked against quadrature written here."""

import dataclasses

import numpy as np
import pytest

from nishita_jax import celldirect
from nishita_jax.bench.known import absorbed_flux
from nishita_jax.celldirect import cell_means, cell_samples, cell_triangles, varying_cells
from nishita_jax.mesh import build_mesh
from nishita_jax.pipeline import evaluate, prepare
from nishita_jax.scenefile import loads_scene

ROOM = """
[materials]
wall = 0.6
desk = 0.4

[room]
min = [0, 0, 0]
max = [4, 3, 2.5]
material = "wall"

[[solid]]
name = "desk"
min = [1.0, 1.0, 0.7]
max = [2.6, 1.8, 0.74]
material = "desk"

[[light]]
type = "point"
position = [1.8, 1.4, 2.45]
intensity = 300

[[light]]
type = "area"
vertices = [[3.0, 0.5, 2.5], [3.0, 1.1, 2.5], [3.6, 1.1, 2.5], [3.6, 0.5, 2.5]]
luminance = 2000
"""


@pytest.fixture(scope="module")
def scene():
    return loads_scene(ROOM)


def test_triangles_tile_every_piece_and_keep_its_side(scene):
    mesh = build_mesh(scene, 0.3)
    tri, owner, area = cell_triangles(mesh, np.ones(mesh.n, bool), level=1)
    assert np.allclose(np.bincount(owner, area, minlength=mesh.n), mesh.area, rtol=1e-12, atol=1e-15)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(np.einsum("ij,ij->i", normal, mesh.normals[owner]) > 0.0)
    # grouped by owner, as the gather's and the operator's lookups assume
    assert np.all(np.diff(owner) >= 0)


def test_mean_of_a_linear_field_is_its_value_at_the_centroid(scene):
    mesh = build_mesh(scene, 0.5)
    pts, owner, w = cell_samples(mesh, np.ones(mesh.n, bool), level=2)
    f = lambda x: 3.0 + x @ np.array([0.7, -1.1, 2.3])  # noqa: E731
    means = cell_means(np.zeros((1, mesh.n)), f(pts)[None], owner, w)[0]
    # the area centroid of what each point stands for
    tri, o2, a2 = cell_triangles(mesh, np.ones(mesh.n, bool), level=0)
    centroid = np.stack([np.bincount(o2, a2 * tri.mean(axis=1)[:, k], minlength=mesh.n) for k in range(3)], 1) / mesh.area[:, None]
    assert np.allclose(means, f(centroid), rtol=1e-12)


def test_varying_cells_flag_a_shadow_edge_and_not_a_flat_field(scene):
    mesh = build_mesh(scene, 0.3)
    flat = np.full(mesh.n, 100.0)
    assert not varying_cells(mesh, flat, 1.0).any()
    x = mesh.points[:, 0]
    edge = np.where(x < 2.0, 100.0, 0.0)
    hit = varying_cells(mesh, edge, 1.0)
    assert hit.any()
    # flagged points lie next to the edge (within a cell and a half)
    assert np.all(np.abs(x[hit] - 2.0) < 1.5 * mesh.cell_size[hit])


def test_cell_mean_restores_the_flux_balance_of_a_coarse_closed_room(scene, monkeypatch):
    # a closed room absorbs what its sources emit: at a coarse mesh one sample per
    # cell misses the hot spot under a lamp 5 cm below the ceiling
    emitted = sum(light.flux() for light in scene.lights)
    coarse = dataclasses.replace(scene, mesh=dataclasses.replace(scene.mesh, width=0.6))
    mean = absorbed_flux(evaluate(prepare(coarse))) / emitted - 1.0
    monkeypatch.setattr(celldirect, "VARIES", np.inf)
    centroid = absorbed_flux(evaluate(prepare(coarse))) / emitted - 1.0
    assert abs(mean) < 0.5 * abs(centroid)
    assert abs(mean) < 0.02
