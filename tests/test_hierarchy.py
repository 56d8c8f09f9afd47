"""Hierarchical links (hierarchy.py): the tree, the exact limit, the adjoint, the shaft test, and the solve."""

import dataclasses

import numpy as np
import pytest

from nishita_jax import hierarchy
from nishita_jax.errors import SceneError
from nishita_jax.formfactor import mesh_operator
from nishita_jax.hierarchy import build_tree, hierarchical_links, hierarchical_operator, links_of
from nishita_jax.mesh import build_mesh
from nishita_jax.nearfield import mesh_positions
from nishita_jax.pipeline import solve_scene
from nishita_jax.scenefile import loads_scene, scene_from_dict, scene_to_dict
from nishita_jax.visibility import Occluders, PackedVisibility, segments_visible, visibility_matrix

# a room with a desk (top and a modesty panel) and a cabinet against a wall: shadows, a knee space, contact
ROOM = """
[materials]
wall = 0.6
wood = 0.4

[room]
min = [0, 0, 0]
max = [4, 3, 2.6]
material = "wall"

[[solid]]
min = [1.0, 1.0, 0.70]
max = [2.6, 1.8, 0.75]
material = "wood"

[[solid]]
min = [1.0, 1.75, 0.0]
max = [2.6, 1.8, 0.70]
material = "wood"

[[solid]]
min = [3.4, 0.0, 0.0]
max = [4.0, 1.2, 1.9]
material = "wood"

[[light]]
type = "point"
position = [2.0, 1.5, 2.4]
intensity = 800

[[sensor]]
name = "desk top"
position = [1.8, 1.3, 0.75]
normal = [0, 0, 1]

[[sensor]]
name = "knee space floor"
position = [1.8, 1.5, 0.0]
normal = [0, 0, 1]

[[sensor]]
name = "cabinet side"
position = [3.4, 0.6, 1.0]
normal = [-1, 0, 0]

[[sensor]]
name = "ceiling corner"
position = [0.1, 0.1, 2.6]
normal = [0, 0, -1]
"""


@pytest.fixture(scope="module")
def scene():
    return loads_scene(ROOM)


@pytest.fixture(scope="module")
def mesh(scene):
    return build_mesh(scene, 0.3)


@pytest.fixture(scope="module")
def occluders(scene):
    return Occluders([s.polyhedron for s in scene.solids])


@pytest.fixture(scope="module")
def hier(mesh, occluders):
    return hierarchical_operator(mesh, occluders)


@pytest.fixture(scope="module")
def dense(scene, mesh, occluders):
    vis = visibility_matrix(occluders, mesh_positions(mesh), mesh.normals, length_scale=scene.length_scale)
    return mesh_operator(mesh, vis)


def test_tree_nodes_are_contiguous_coplanar_and_hold_their_members(mesh):
    pos = mesh_positions(mesh)
    tree = build_tree(pos, mesh.normals, mesh.area, mesh.cell_size, mesh.face)
    assert sorted(tree.order.tolist()) == list(range(mesh.n))
    for k in range(tree.size):
        members = tree.order[tree.start[k]:tree.stop[k]]
        assert len(set(mesh.face[members].tolist())) == 1
        assert np.isclose(tree.area[k], mesh.area[members].sum(), rtol=1e-12)
        reach = np.linalg.norm(pos[members] - tree.centre[k], axis=1)
        assert np.all(reach <= tree.radius[k] + 1e-12) or len(members) == 1
        kids = tree.children[k]
        if kids[0] >= 0:
            assert tree.start[kids[0]] == tree.start[k] and tree.stop[kids[1]] == tree.stop[k]
            assert tree.stop[kids[0]] == tree.start[kids[1]]
        else:
            assert len(members) == 1 and tree.point[k] == members[0]
    node, point = tree.memberships()
    assert np.allclose(np.bincount(node, mesh.area[point], minlength=tree.size)[tree.point < 0], tree.area[tree.point < 0])


def test_a_tiny_opening_angle_is_the_dense_operator(scene, occluders):
    """Every link a single point: the same kernel, near field and shadow functions as the dense G."""
    mesh = build_mesh(scene, 0.5)
    vis = visibility_matrix(occluders, mesh_positions(mesh), mesh.normals, length_scale=scene.length_scale)
    dense = mesh_operator(mesh, vis)
    op, _ = hierarchical_operator(mesh, occluders, theta=1e-6)
    x = np.random.default_rng(1).uniform(0.2, 2.0, mesh.n)
    assert np.allclose(np.asarray(op.matvec(x)), np.asarray(dense.matvec(x)), rtol=1e-12, atol=1e-14)
    assert abs(op.stats["row_sum_max"] - dense.stats["row_sum_max"]) < 1e-12


def test_rmatvec_is_the_transpose(mesh, hier):
    op, _ = hier
    rng = np.random.default_rng(2)
    x, y = rng.normal(size=mesh.n), rng.normal(size=mesh.n)
    lhs, rhs = float(y @ np.asarray(op.matvec(x))), float(np.asarray(op.rmatvec(y)) @ x)
    assert abs(lhs - rhs) <= 1e-12 * abs(lhs)


def test_the_default_angle_stays_close_to_dense_and_keeps_rows_within_one(mesh, hier, dense):
    op, vis = hier
    assert vis["far_links"] > 0 and vis["links"] < mesh.n * (mesh.n - 1)
    a, b = np.asarray(dense.row_sums()), np.asarray(op.row_sums())
    assert np.all(b <= 1.0 + 1e-12)
    assert np.max(np.abs(b - a)) < 1e-4


def test_far_links_are_exact_for_radiosity_linear_over_a_cluster(mesh, hier, dense):
    """The first moments: x linear in position is reproduced to second order in radius / distance."""
    pos = mesh_positions(mesh)
    x = 1.0 + pos @ np.array([0.3, -0.2, 0.5])
    a, b = np.asarray(dense.matvec(x)), np.asarray(hier[0].matvec(x))
    assert np.max(np.abs(b / a - 1.0)) < 1e-3


def test_far_links_are_wholly_visible(scene, mesh, occluders):
    """The shaft test is conservative: every member of a cluster taken whole sees the receiver."""
    pos = mesh_positions(mesh)
    tree = build_tree(pos, mesh.normals, mesh.area, mesh.cell_size, mesh.face)
    links = links_of(tree, pos, mesh.normals, mesh.cell_size, occluders, length_scale=scene.length_scale, theta=0.5)
    far = np.flatnonzero(tree.point[links.node] < 0)
    assert len(far) > 100
    i = np.repeat(links.rows[far], tree.stop[links.node[far]] - tree.start[links.node[far]])
    j = np.concatenate([tree.order[tree.start[k]:tree.stop[k]] for k in links.node[far]])
    assert np.all(segments_visible(occluders, pos[i], pos[j], length_scale=scene.length_scale))


@pytest.mark.parametrize("members", [0, 16, 64])
def test_links_cover_once_the_pairs_the_dense_operator_sees(scene, mesh, occluders, members, monkeypatch):
    """Expanded to their members, the links are the facing pairs whose v_ij is 1 in the dense
    visibility, each once, whichever nodes are decided by the shaft test (members = 0: all of
    them) and which by a ray to each member."""
    monkeypatch.setattr(hierarchy, "MEMBERS", members)
    pos = mesh_positions(mesh)
    tree = build_tree(pos, mesh.normals, mesh.area, mesh.cell_size, mesh.face)
    links = links_of(tree, pos, mesh.normals, mesh.cell_size, occluders, length_scale=scene.length_scale, theta=0.5)
    size = tree.stop[links.node] - tree.start[links.node]
    i = np.repeat(links.rows, size)
    j = np.concatenate([tree.order[tree.start[k]:tree.stop[k]] for k in links.node])
    covered = np.zeros((mesh.n, mesh.n), np.int64)
    np.add.at(covered, (i, j), 1)
    vis = visibility_matrix(occluders, pos, mesh.normals, length_scale=scene.length_scale).dense()
    d = pos[None, :, :] - pos[:, None, :]
    # j above i's horizon, and i in front of j's plane by more than rounding (a point of the floor
    # met by a panel's face lies on that face's plane)
    facing = (np.einsum("ik,ijk->ij", mesh.normals, d) > 0) & (np.einsum("jk,ijk->ij", mesh.normals, -d) > 1e-9)
    assert covered.max() == 1
    assert np.array_equal(covered == 1, vis & facing)
    assert (size > 1).sum() > 100


def test_unshadowed_links_match_the_unshadowed_dense_operator(mesh, occluders):
    dense = mesh_operator(mesh, PackedVisibility.all_ones(mesh.n))
    op, _ = hierarchical_operator(mesh, occluders, shadows=False)
    x = np.ones(mesh.n)
    a, b = np.asarray(dense.matvec(x)), np.asarray(op.matvec(x))
    assert np.mean(np.abs(b - a)) < 1e-3


def test_links_are_deterministic(mesh, occluders, hier):
    a, _ = hier
    b, _ = hierarchical_operator(mesh, occluders)
    assert np.array_equal(np.asarray(a.link_cols), np.asarray(b.link_cols))
    assert np.array_equal(np.asarray(a.link_g), np.asarray(b.link_g))


def test_a_solve_with_hierarchical_links_agrees_with_all_pairs(scene):
    def solved(links):
        sc = dataclasses.replace(scene, mesh=dataclasses.replace(scene.mesh, links=links))
        r = solve_scene(sc, width=0.3, error_estimate=False)
        return r, r.target_direct + r.target_indirect

    r_all, all_pairs = solved("all")
    r_h, hier = solved("hierarchical")
    assert r_all.operator_kind != "hierarchical" and r_h.operator_kind == "hierarchical"
    assert np.all(np.isfinite(hier))
    assert np.max(np.abs(hier / all_pairs - 1.0)) < 3e-3
    # the same direct light: only the interreflection's links differ
    assert np.array_equal(r_h.target_direct, r_all.target_direct)


def test_links_key_reads_writes_and_refuses():
    text = ROOM.replace("[room]", "[mesh]\nlinks = \"hierarchical\"\n\n[room]")
    scene = loads_scene(text)
    assert scene.mesh.links == "hierarchical"
    assert scene_from_dict(scene_to_dict(scene)).mesh.links == "hierarchical"
    assert loads_scene(ROOM).mesh.links == "all"
    with pytest.raises(SceneError, match="mesh.links"):
        loads_scene(ROOM.replace("[room]", "[mesh]\nlinks = \"some\"\n\n[room]"))
    with pytest.raises(SceneError, match="mesh.links"):
        loads_scene(ROOM.replace("[room]", "[mesh]\nlinks = 3\n\n[room]"))


def test_links_hierarchically_only_when_asked():
    assert hierarchical_links("hierarchical") and not hierarchical_links("all")


def test_the_budget_counts_links_not_pairs_when_hierarchical():
    from nishita_jax.budget import estimate_job

    flat = estimate_job("solve", points=60_000, targets=10, gathering=10, lights=2, dense_limit=10**9)
    tree = estimate_job("solve", points=60_000, targets=10, gathering=10, lights=2, dense_limit=10**9, hierarchical=True)
    assert tree.pairs < flat.pairs / 10
    # each link costs far more to build than a pair of all pairs (the shaft test, NumPy): measured
    # here, hierarchical links are slower at every size up to 10^4 points, and the estimate says so
    assert tree.seconds > flat.seconds
    # the links are held (about 64 bytes each while built), the tiled operator only n^2 bits
    assert tree.memory > 64 * tree.pairs
    assert "hierarchical links" in tree.describe()


def _shaft_meets_box(p, c, r, lo, hi, eta, pieces):
    """The shaft test written out for one (point, disc, box): every piece, slab by slab."""
    d = c - p
    for k in range(pieces):
        t0, t1 = k / pieces, (k + 1) / pieces
        g = r * t1 + eta
        lo_t, hi_t = t0, t1
        for a in range(3):
            blo, bhi = lo[a] - g, hi[a] + g
            if d[a] == 0.0:
                if not (blo <= p[a] <= bhi):
                    lo_t, hi_t = np.inf, -np.inf
                continue
            ta, tb = (blo - p[a]) / d[a], (bhi - p[a]) / d[a]
            lo_t, hi_t = max(lo_t, min(ta, tb)), min(hi_t, max(ta, tb))
        if lo_t <= hi_t:
            return True
    return False


def test_the_shaft_test_is_every_piece_against_every_box(scene, mesh, occluders):
    """The pruned, axis-by-axis shaft test against every piece tested in full, one pair at a time."""
    from nishita_jax.shafts import SHAFT_PIECES, shaft_blockers, solid_groups

    pos = mesh_positions(mesh)
    tree = build_tree(pos, mesh.normals, mesh.area, mesh.cell_size, mesh.face)
    rng = np.random.default_rng(5)
    i, k = rng.integers(0, mesh.n, 300), rng.integers(0, tree.size, 300)
    p, c, r = pos[i], tree.centre[k], tree.radius[k]
    c[:40, 2] = p[:40, 2]  # flat along z: the slab's parallel case
    eta = 1e-7 * scene.length_scale
    maybe = np.ones((300, len(occluders)), bool)
    got = shaft_blockers(occluders, p, c - p, r, maybe, eta)
    want = np.array([[_shaft_meets_box(p[m], c[m], r[m], *occluders.bounds[s], eta, SHAFT_PIECES) for s in range(len(occluders))]
                     for m in range(300)])
    assert got.any() and not got.all()
    assert np.array_equal(got, want)
    # the groups' boxes first: the same verdicts, whatever the groups' size
    for size in (1, 2, 3):
        groups = solid_groups(occluders.bounds, size)
        assert sorted(groups.member) == list(range(len(occluders)))
        assert np.array_equal(shaft_blockers(occluders, p, c - p, r, maybe, eta, groups=groups), want)


def test_a_floor_of_solids_in_groups_keeps_the_shaft_verdicts():
    """Many solids, most of them far from a shaft: grouped, the test gives the same verdicts."""
    from nishita_jax.geometry import box_polyhedron
    from nishita_jax.shafts import shaft_blockers, solid_groups

    rng = np.random.default_rng(11)
    lo = rng.uniform(0, 20, (120, 3)) * [1, 1, 0.1]
    occ = Occluders([box_polyhedron(a, a + rng.uniform(0.1, 1.5, 3)) for a in lo])
    p = rng.uniform(0, 20, (400, 3)) * [1, 1, 0.15]
    c = rng.uniform(0, 20, (400, 3)) * [1, 1, 0.15]
    r = rng.uniform(0, 1, 400) * (rng.random(400) < 0.8)
    maybe = rng.random((400, 120)) < 0.9
    want = shaft_blockers(occ, p, c - p, r, maybe, 1e-9)
    groups = solid_groups(occ.bounds)
    assert len(groups.start) >= 15 and np.bincount(groups.group).max() <= 8
    got = shaft_blockers(occ, p, c - p, r, maybe, 1e-9, groups=groups)
    assert 0 < want.sum() < 0.5 * maybe.sum()
    assert np.array_equal(got, want)


def test_pairs_visible_is_segments_visible_with_the_ends_classified_once(scene, mesh, occluders):
    from nishita_jax.visibility import pairs_visible, point_ends

    pos = mesh_positions(mesh)
    rng = np.random.default_rng(6)
    i, j = rng.integers(0, mesh.n, 2000), rng.integers(0, mesh.n, 2000)
    ends = point_ends(occluders, pos, length_scale=scene.length_scale)
    got = pairs_visible(occluders, pos, i, j, length_scale=scene.length_scale, ends=ends)
    assert not got.all()
    assert np.array_equal(got, segments_visible(occluders, pos[i], pos[j], length_scale=scene.length_scale))
