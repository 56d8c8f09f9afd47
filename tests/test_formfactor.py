"""Form factors: the point formula, the exact near field, dense and tiled operators.

References written here: Gauss quadrature over clipped, subdivided triangles
for point-to-polygon factors; Howell's catalogue closed forms for parallel
and perpendicular rectangles; brute-force loops for pair lists and bits.
"""


import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import (
    FormfactorVisibility,
    formfactor_box_room,
    formfactor_concat,
    formfactor_furnished_room,
    formfactor_rect_mesh,
    unchecked,
)
from hypothesis import given, settings
from scipy.spatial.transform import Rotation

from nishita_jax.errors import ArgumentError
from nishita_jax import formfactor as ff
from nishita_jax import nearfield as nfm
from nishita_jax.formfactor import (
    AbstractFormFactors,
    DenseFormFactors,
    TiledFormFactors,
    make_operator,
    mesh_operator,
    pair_factors,
)
from nishita_jax.gather import gather_matrix, mesh_gather_matrix
from nishita_jax.nearfield import cell_centroids, near_field, point_polygon_factor
from nishita_jax.visibility import PackedVisibility

# ---------------------------------------------------------------------------
# independent references


def _clip_to_horizon(poly, p, n):
    """Part of a convex polygon with n.(x - p) >= 0 (plain loop)."""
    out = []
    m = len(poly)
    for k in range(m):
        a, b = poly[k], poly[(k + 1) % m]
        sa, sb = n @ (a - p), n @ (b - p)
        if sa >= 0:
            out.append(a)
        if (sa >= 0) != (sb >= 0):
            out.append(a + sa / (sa - sb) * (b - a))
    return np.array(out)


_GL_X, _GL_W = np.polynomial.legendre.leggauss(12)


def _triangle_rule(a, b, c):
    """Collapsed 12x12 Gauss-Legendre rule on triangles a, b, c (T, 3): points (T, Q, 3), weights (T, Q)."""
    u = 0.5 * (_GL_X + 1)
    wu = 0.5 * _GL_W
    uu, vv = np.meshgrid(u, u, indexing="ij")
    ww = np.outer(wu, wu)
    s = uu.ravel()
    t = (vv * (1 - uu)).ravel()
    w = (ww * (1 - uu)).ravel()
    pts = a[:, None, :] + s[None, :, None] * (b - a)[:, None, :] + t[None, :, None] * (c - a)[:, None, :]
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    return pts, w[None, :] * area2[:, None]


def _subdivide(a, b, c, levels):
    for _ in range(levels):
        ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
        a, b, c = (
            np.concatenate([a, ab, ca, ab]),
            np.concatenate([ab, b, bc, bc]),
            np.concatenate([ca, bc, c, ca]),
        )
    return a, b, c


def quad_factor(p, n, poly, levels=5):
    """(1/pi) integral of max(cos_i, 0) cos_j / r^2 over the polygon (front side only)."""
    p, n, poly = (np.asarray(x, float) for x in (p, n, poly))
    pn = np.cross(poly[1] - poly[0], poly[2] - poly[0])
    pn /= np.linalg.norm(pn)
    if pn @ (p - poly[0]) <= 0:
        return 0.0
    q = _clip_to_horizon(poly, p, n)
    if len(q) < 3:
        return 0.0
    a = np.repeat(q[:1], len(q) - 2, axis=0)
    a, b, c = _subdivide(a, q[1:-1], q[2:], levels)
    x, w = _triangle_rule(a, b, c)
    d = x - p
    r2 = (d * d).sum(-1)
    f = np.maximum(d @ n, 0) * (-(d @ pn)) / (np.pi * r2 * r2)
    return float((f * w).sum())


def howell_parallel(a, b, c):
    """Directly opposed parallel rectangles a x b at distance c (Howell C-11)."""
    X, Y = a / c, b / c
    return (2 / (np.pi * X * Y)) * (
        np.log(np.sqrt((1 + X * X) * (1 + Y * Y) / (1 + X * X + Y * Y)))
        + X * np.sqrt(1 + Y * Y) * np.arctan(X / np.sqrt(1 + Y * Y))
        + Y * np.sqrt(1 + X * X) * np.arctan(Y / np.sqrt(1 + X * X))
        - X * np.arctan(X)
        - Y * np.arctan(Y)
    )


def howell_perpendicular(l, w, h):
    """From a w x l rectangle to an h x l one at right angles, sharing the edge l (Howell C-14)."""
    H, W = h / l, w / l
    a = (1 + W * W) * (1 + H * H) / (1 + W * W + H * H)
    b = (W * W * (1 + W * W + H * H) / ((1 + W * W) * (W * W + H * H))) ** (W * W)
    c = (H * H * (1 + H * H + W * W) / ((1 + H * H) * (H * H + W * W))) ** (H * H)
    return (1 / (np.pi * W)) * (
        W * np.arctan(1 / W)
        + H * np.arctan(1 / H)
        - np.sqrt(H * H + W * W) * np.arctan(1 / np.sqrt(H * H + W * W))
        + 0.25 * np.log(a * b * c)
    )


def howell_element_corner(a, b, c):
    """Planar element parallel to an a x b rectangle at distance c, on the normal through a corner."""
    A, B = a / c, b / c
    return (1 / (2 * np.pi)) * (
        A / np.sqrt(1 + A * A) * np.arctan(B / np.sqrt(1 + A * A))
        + B / np.sqrt(1 + B * B) * np.arctan(A / np.sqrt(1 + B * B))
    )


def howell_element_perpendicular(a, b, c):
    """Planar element facing up at distance c from a vertical a x b rectangle standing on
    the element's plane, opposite one of its bottom corners."""
    return (1 / (2 * np.pi)) * (np.arctan(a / c) - c / np.hypot(c, b) * np.arctan(a / np.hypot(c, b)))


def dense_G(m, vis=None, c=nfm.NEAR_FIELD_CELLS, cap=False, kind="dense", dtype=None, pieces=False, **kw):
    n = len(m["area"])
    vis = FormfactorVisibility.ones(n) if vis is None else vis
    poly, count, owner = m["pieces"] if pieces else (m["cell_polygons"], m["cell_counts"], None)
    nf = near_field(m["positions"], m["normals"], m["area"], poly, count, m["cell_size"], vis, c=c, cell_owner=owner)
    op = make_operator(m["positions"], m["normals"], m["area"], vis, nf, kind=kind, cap_row_sums=cap, dtype=dtype, **kw)
    return op, nf


def _square(z=1.0, half=1.0):
    # emits downwards (counter-clockwise seen from below)
    return np.array([[-half, -half, z], [-half, half, z], [half, half, z], [half, -half, z]])


# ---------------------------------------------------------------------------
# exact point-to-polygon factor


def test_point_polygon_factor_matches_howell_corner_closed_form():
    for a, b, c in [(1.0, 2.0, 1.0), (0.1, 0.3, 2.0), (5.0, 0.2, 0.05), (1e3, 1e3, 1.0)]:
        poly = np.array([[0, 0, c], [0, b, c], [a, b, c], [a, 0, c]], float)
        f = point_polygon_factor(np.zeros((1, 3)), np.array([[0, 0, 1.0]]), poly[None], np.array([4]))
        assert f[0] == pytest.approx(howell_element_corner(a, b, c), rel=1e-12)


def test_point_polygon_factor_matches_quadrature(rng):
    """Random tilted receivers near and far, the horizon cutting the polygon, against quadrature."""
    hexagon = np.array([[np.cos(t), np.sin(t), 0.0] for t in np.linspace(0, 2 * np.pi, 7)[:-1]])
    cases = 0
    for _ in range(40):
        rot = Rotation.random(random_state=rng).as_matrix()
        poly = hexagon * rng.uniform(0.5, 2.0) @ rot.T + rng.normal(size=3)
        pn = np.cross(poly[1] - poly[0], poly[2] - poly[0])
        pn /= np.linalg.norm(pn)
        h = rng.choice([0.2, 1.0, 5.0])
        p = poly.mean(0) + rng.normal(size=3) * 1.2 + pn * h
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        ref = quad_factor(p, n, poly)
        got = point_polygon_factor(p[None], n[None], poly[None], np.array([6]))[0]
        assert got == pytest.approx(ref, rel=1e-8, abs=1e-13)
        cases += ref > 0
    assert cases > 15  # most cases are not trivially zero


def test_point_polygon_factor_zero_behind_and_in_plane():
    sq = _square()
    up = np.array([[0, 0, 1.0]])
    # behind the emitting side, in the polygon's plane (inside and outside it)
    for p in ([0, 0, 2.0], [0.2, 0.1, 1.0], [5.0, 0, 1.0]):
        assert point_polygon_factor(np.array([p]), up, sq[None], np.array([4]))[0] == 0.0
    # facing away: polygon wholly below the horizon
    assert point_polygon_factor(np.zeros((1, 3)), -up, sq[None], np.array([4]))[0] == 0.0
    # a big polygon fills the hemisphere
    f = point_polygon_factor(np.zeros((1, 3)), up, _square(1.0, 1e4)[None], np.array([4]))[0]
    assert f == pytest.approx(1.0, abs=1e-7)


def test_point_polygon_factor_bad_cases_finite():
    """Regression: points in the polygon's plane (on its edge, at its vertex), an epsilon
    in front of it, degenerate and padded polygons."""
    up = np.array([[0, 0, 1.0]])
    wall = np.array([[0, -1, 0], [0, 1, 0], [0, 1, 1], [0, -1, 1]], float)  # plane x = 0, emits towards +x
    assert np.cross(wall[1] - wall[0], wall[2] - wall[0])[0] > 0
    pts = np.array([[0, 0, 0.0], [1e-300, 0, 0], [0, 1, 0], [1e-7, 0.5, 0], [1e-3, 0.5, 0]])
    f = point_polygon_factor(pts, np.repeat(up, 5, 0), np.repeat(wall[None], 5, 0), np.full(5, 4))
    assert np.all(np.isfinite(f))
    assert f[0] == 0 and f[1] == 0 and f[2] == 0  # in the wall's plane (within TOL): seen edge-on
    # an epsilon in front of the wall's foot sees it fill half of the hemisphere
    assert f[3] == pytest.approx(0.5, abs=1e-6)
    for k in (3, 4):
        c = pts[k, 0]
        ref = howell_element_perpendicular(1.5, 1.0, c) + howell_element_perpendicular(0.5, 1.0, c)
        assert f[k] == pytest.approx(ref, rel=1e-9)
    # zero-area and padded polygons
    line = np.array([[0, 0, 1.0], [1, 0, 1], [2, 0, 1], [2, 0, 1]])
    tri = np.array([[-1, -1, 1.0], [-1, 1, 1], [1, 0, 1]])  # emits downwards
    tri_padded = np.concatenate([tri, tri[:1]])
    out = point_polygon_factor(np.zeros((2, 3)), np.repeat(up, 2, 0), np.stack([line, tri_padded]), np.array([4, 3]))
    assert out[0] == 0.0
    assert out[1] == pytest.approx(quad_factor(np.zeros(3), up[0], tri), rel=1e-9)


@settings(max_examples=20)
@given(st.integers(0, 2**31 - 1), st.floats(1e-3, 1e3))
def test_point_polygon_factor_rigid_motion_and_scale(seed, s):
    rng = np.random.default_rng(seed)
    rot = Rotation.random(random_state=rng).as_matrix()
    t = rng.normal(size=3) * 10
    poly = _square(rng.uniform(0.3, 2), rng.uniform(0.5, 2))
    p = rng.normal(size=(4, 3)) * 0.5
    n = rng.normal(size=(4, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    f0 = point_polygon_factor(p, n, np.repeat(poly[None], 4, 0), np.full(4, 4))
    f1 = point_polygon_factor(
        s * p @ rot.T + t, n @ rot.T, np.repeat((s * poly @ rot.T + t)[None], 4, 0), np.full(4, 4)
    )
    np.testing.assert_allclose(f1, f0, rtol=1e-9, atol=1e-12)


def test_cell_centroids_with_and_without_pieces():
    m = formfactor_rect_mesh((0, 0, 0), (2, 0, 0), (0, 1, 0), 0.5)
    np.testing.assert_allclose(cell_centroids(m["cell_polygons"], m["cell_counts"]), m["positions"], atol=1e-15)
    room, _ = formfactor_furnished_room((0, 0, 0), (4, 3, 2.5), (1, 1, 0), (2.5, 2, 0.75), 0.5)
    poly, count, owner = room["pieces"]
    np.testing.assert_allclose(cell_centroids(poly, count, owner, len(room["area"])), room["positions"], atol=1e-14)
    # a thin L of two pieces: its centroid (2.87, 2.87) lies in the notch, off the
    # surface; the position is then the largest piece's centroid
    ell = np.array([[[0, 0, 0], [10, 0, 0], [10, 1, 0], [0, 1, 0]], [[0, 1, 0], [1, 1, 0], [1, 10, 0], [0, 10, 0]]], float)
    np.testing.assert_allclose(cell_centroids(ell, np.array([4, 4]), np.array([0, 0]), 1), [[5, 0.5, 0]])
    fat = np.array([[[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]], [[0, 1, 0], [1, 1, 0], [1, 2, 0], [0, 2, 0]]], float)
    np.testing.assert_allclose(cell_centroids(fat, np.array([4, 4]), np.array([0, 0]), 1), [[2.5 / 3, 2.5 / 3, 0]])


# ---------------------------------------------------------------------------
# the point formula kernel


def _aos_reference(p, nrm, area, r2min):
    """cos_i cos_j A_j / (pi r^2) with the symmetric clamp, as (n, n, 3) arrays."""
    d = p[None, :, :] - p[:, None, :]
    r2 = (d * d).sum(-1)
    r = np.sqrt(np.maximum(r2, np.maximum(r2min[:, None], r2min[None, :])))
    cos_i = np.maximum((nrm[:, None, :] * d).sum(-1), 0) / r
    cos_j = np.maximum(-(nrm[None, :, :] * d).sum(-1), 0) / r
    return cos_i * cos_j * area[None, :] / (np.pi * r * r)


def _kernel(p, nrm, area, r2min):
    rows = tuple(jnp.asarray(a) for a in (*p.T, *nrm.T, r2min))
    cols = tuple(jnp.asarray(a) for a in (*p.T, *nrm.T, area, r2min))
    return np.asarray(pair_factors(rows, cols))


def test_kernel_matches_reference_and_is_reciprocal(rng):
    n = 300
    p = rng.normal(size=(n, 3))
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    area = rng.uniform(0.01, 0.1, n)
    r2min = rng.uniform(0, 0.01, n)
    g = _kernel(p, nrm, area, r2min)
    np.testing.assert_allclose(g, _aos_reference(p, nrm, area, r2min), rtol=1e-12, atol=1e-15)
    assert np.all(np.diag(g) == 0)
    # reciprocity of the point formula: A_i G_ij = A_j G_ji
    np.testing.assert_allclose(area[:, None] * g, (area[:, None] * g).T, rtol=1e-12, atol=1e-15)
    # the NumPy pair version used for the near-field correction is the same arithmetic
    i, j = rng.integers(0, n, 500), rng.integers(0, n, 500)
    pairs = nfm.point_factor_pairs(p[i], nrm[i], p[j], nrm[j], area[j], np.maximum(r2min[i], r2min[j]))
    np.testing.assert_allclose(pairs, g[i, j], rtol=1e-13, atol=1e-16)


def test_kernel_back_facing_coplanar_and_coincident():
    """Regression: zero for back-facing and coplanar pairs, finite for coincident points."""
    p = np.array([[0, 0, 0.0], [1, 0, 0], [0, 0, 1], [0, 0, 1], [0, 0, 0]])
    nrm = np.array([[0, 0, 1.0], [0, 0, 1], [0, 0, -1], [0, 0, 1], [1, 0, 0]])
    g = _kernel(p, nrm, np.ones(5), np.array([0.0, 0, 0, 0, 0]))
    assert np.all(np.isfinite(g))
    assert g[0, 1] == 0 and g[1, 0] == 0  # coplanar
    assert g[0, 3] == 0  # j faces away from i
    assert g[0, 2] == pytest.approx(1 / np.pi)  # facing at distance 1, unit area
    assert g[0, 4] == 0 and g[4, 0] == 0  # coincident points on a shared edge, no clamp at all
    grad = jax.grad(lambda z: pair_factors(
        (jnp.zeros(1), jnp.zeros(1), z[None], jnp.zeros(1), jnp.zeros(1), jnp.ones(1), jnp.zeros(1)),
        (jnp.zeros(1), jnp.zeros(1), jnp.zeros(1), jnp.ones(1), jnp.zeros(1), jnp.zeros(1), jnp.ones(1), jnp.zeros(1)),
    ).sum())(jnp.asarray(0.0))
    assert np.isfinite(float(grad))


def test_unpack_bits_both_orders(rng):
    v = rng.random((21, 21)) < 0.5
    for order in ("big", "little"):
        bits = np.packbits(v, axis=1, bitorder=order)
        got = np.asarray(ff._unpack_bits(jnp.asarray(bits), order))[:, :21]
        np.testing.assert_array_equal(got.astype(bool), v)
        i, j = np.nonzero(np.ones_like(v))
        vis = FormfactorVisibility(n=21, bits=bits, bitorder=order)
        np.testing.assert_array_equal(vis.pair_visible(i, j), v[i, j])
        np.testing.assert_array_equal(vis.dense(), v)


# ---------------------------------------------------------------------------
# near field


def test_near_field_pairs_match_brute_force():
    m = formfactor_box_room((0, 0, 0), (2, 1.5, 1), 0.25)
    n = len(m["area"])
    nf = near_field(m["positions"], m["normals"], m["area"], m["cell_polygons"], m["cell_counts"], m["cell_size"],
                    FormfactorVisibility.ones(n), c=3.0)
    p = m["positions"]
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    close = (d < 3.0 * m["cell_size"][0]) & ~np.eye(n, dtype=bool)
    got = set(zip(nf.rows.tolist(), nf.cols.tolist()))
    assert got <= set(zip(*np.nonzero(close)))
    # every close pair with a nonzero exact factor or kernel value is there
    for i, j in zip(*np.nonzero(close)):
        ex = point_polygon_factor(p[i][None], m["normals"][i][None], m["cell_polygons"][j][None], np.array([4]))[0]
        if ex > 1e-15:
            assert (i, j) in got
    # the correction is exact minus the kernel of the operator itself
    G0 = np.asarray(dense_G(m, c=0.0)[0].matrix)
    np.testing.assert_allclose(nf.exact - nf.correction, G0[nf.rows, nf.cols], rtol=1e-12, atol=1e-16)


def test_near_field_multiplied_by_visibility():
    m, v = formfactor_furnished_room((0, 0, 0), (4, 3, 2.5), (1, 1, 0), (2.5, 2, 0.75), 0.5)
    vis = FormfactorVisibility.from_dense(v)
    op, nf = dense_G(m, vis, pieces=True)
    G = np.asarray(op.matrix)
    assert np.all(G[~v] == 0)
    assert np.all(v[nf.rows, nf.cols])
    assert (~v).sum() > 1000


# ---------------------------------------------------------------------------
# catalogue form factors by meshing


def _mesh_factor(parts, width):
    m = formfactor_concat([formfactor_rect_mesh(o, U, V, width) for o, U, V in parts])
    G = np.asarray(dense_G(m)[0].matrix)
    one, two = m["face"] == 0, m["face"] == 1
    return (m["area"][one] @ G[np.ix_(one, two)].sum(1)) / m["area"][one].sum()


def test_parallel_rectangles_converge_to_howell():
    a, b, c = 2.0, 1.0, 1.0
    ref = howell_parallel(a, b, c)
    parts = [((0, 0, 0), (a, 0, 0), (0, b, 0)), ((0, 0, c), (0, b, 0), (a, 0, 0))]
    err = [abs(_mesh_factor(parts, w) / ref - 1) for w in (0.5, 0.25, 0.125)]
    assert err[0] > err[1] > err[2]
    assert err[2] < 5e-3


def test_perpendicular_rectangles_match_howell():
    l, w, h = 2.0, 1.0, 1.5
    ref = howell_perpendicular(l, w, h)
    parts = [((0, 0, 0), (l, 0, 0), (0, w, 0)), ((0, 0, 0), (0, 0, h), (l, 0, 0))]
    errs = [abs(_mesh_factor(parts, width) / ref - 1) for width in (0.5, 0.25, 0.125)]
    assert max(errs) < 2.5e-3
    assert errs[2] < 1e-3
    # without the near field the shared edge is badly wrong
    m = formfactor_concat([formfactor_rect_mesh(o, U, V, 0.25) for o, U, V in parts])
    G = np.asarray(dense_G(m, c=0.0)[0].matrix)
    one, two = m["face"] == 0, m["face"] == 1
    bare = (m["area"][one] @ G[np.ix_(one, two)].sum(1)) / m["area"][one].sum()
    assert abs(bare / ref - 1) > 0.02


# ---------------------------------------------------------------------------
# closed rooms


def test_empty_box_room_row_sums():
    m = formfactor_box_room((0, 0, 0), (4, 3, 2.5), 0.25)
    op, _ = dense_G(m)
    rs = np.asarray(op.row_sums())
    assert rs.min() > 0.998 and rs.max() < 1.005
    capped, _ = dense_G(m, cap=True)
    rc = np.asarray(capped.row_sums())
    assert rc.max() <= 1 + 1e-12 and rc.min() > 0.998
    st = capped.stats
    assert st["rows_scaled"] == int((rs > 1).sum()) and st["row_excess_max"] == pytest.approx(rs.max() - 1)
    # at the nodes instead of the form-factor positions, corners lose 3/4
    nodes = dict(m, positions=m["points"])
    assert np.asarray(dense_G(nodes)[0].row_sums()).min() < 0.3


def test_furnished_room_row_sums():
    m, v = formfactor_furnished_room((0, 0, 0), (4, 3, 2.5), (1, 1, 0), (2.5, 2, 0.75), 0.25)
    vis = FormfactorVisibility.from_dense(v)
    op, _ = dense_G(m, vis, pieces=True)
    rs = np.asarray(op.row_sums())
    # binary visibility counts an occluder's silhouette band twice: a few percent
    assert rs.min() > 0.99 and rs.max() < 1.03
    capped, _ = dense_G(m, vis, pieces=True, cap=True)
    assert np.asarray(capped.row_sums()).max() <= 1 + 1e-12
    # one cell polygon per point (no pieces) undercounts the cells half under the desk
    assert np.asarray(dense_G(m, vis)[0].row_sums()).min() < 0.9


# ---------------------------------------------------------------------------
# operators


@pytest.mark.parametrize("shadows", [False, True])
def test_dense_and_tiled_agree(shadows, rng):
    m, v = formfactor_furnished_room((0, 0, 0), (3, 2.5, 2), (1, 1, 0), (2, 1.75, 0.75), 0.31)
    n = len(m["area"])
    assert n % 8 and n % 40  # padding of rows, columns and bytes is exercised
    vis = FormfactorVisibility.from_dense(v) if shadows else FormfactorVisibility.ones(n)
    dense, _ = dense_G(m, vis, pieces=True, cap=True)
    tiled, _ = dense_G(m, vis, pieces=True, cap=True, kind="tiled", tile=40)
    assert dense.kind == "dense" and tiled.kind == "tiled" and tiled.tile == 40
    x = rng.random(n)
    for a, b in [(dense.matvec(x), tiled.matvec(x)), (dense.rmatvec(x), tiled.rmatvec(x)),
                 (dense.row_sums(), tiled.row_sums())]:
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-12)
    assert dense.stats["rows_scaled"] == tiled.stats["rows_scaled"] > 0


def test_little_endian_bits_of_packed_visibility(rng):
    """The visibility module packs little-endian: the same operator as big-endian bits."""
    m, v = formfactor_furnished_room((0, 0, 0), (3, 2.5, 2), (1, 1, 0), (2, 1.75, 0.75), 0.5)
    big = FormfactorVisibility.from_dense(v)
    little = FormfactorVisibility(n=big.n, bits=np.packbits(v, axis=1, bitorder="little"), bitorder="little")
    for kind in ("dense", "tiled"):
        a = dense_G(m, big, kind=kind, pieces=True)[0].row_sums()
        b = dense_G(m, little, kind=kind, pieces=True)[0].row_sums()
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_operator_kind_follows_memory_budget():
    m = formfactor_box_room((0, 0, 0), (2, 2, 2), 0.5)
    n = len(m["area"])
    big, _ = dense_G(m, kind=None, memory_budget_bytes=3 * n * n * 8)
    small, _ = dense_G(m, kind=None, memory_budget_bytes=3 * n * n * 8 - 1)
    assert big.kind == "dense" and small.kind == "tiled"
    assert big.stats["memory_bytes"] == n * n * 8
    assert 8 <= small.tile <= n + 7


def test_float32_close_to_float64():
    m = formfactor_box_room((0, 0, 0), (4, 3, 2.5), 0.25)
    g64 = np.asarray(dense_G(m)[0].matrix)
    g32 = dense_G(m, dtype=jnp.float32)[0].matrix
    assert g32.dtype == jnp.float32
    assert np.abs(np.asarray(g32, np.float64) - g64).max() < 1e-6 * g64.max()


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
def test_millimetre_and_kilometre_rooms_give_the_same_G(dtype):
    def scaled(s, offset):
        m = formfactor_box_room((0, 0, 0), (4, 3, 2.5), 0.5)
        out = dict(m)
        for k in ("points", "positions", "cell_polygons"):
            out[k] = m[k] * s + offset
        out["area"] = m["area"] * s * s
        out["cell_size"] = m["cell_size"] * s
        return out

    ref = np.asarray(dense_G(scaled(1.0, 0.0), dtype=dtype)[0].matrix, np.float64)
    tol = 1e-10 if dtype == jnp.float64 else 2e-6  # inputs 5e5 m from the origin carry 1e-14 of rounding
    for s, off in [(1e-3, 0.0), (1e3, 0.0), (1e3, 5e5), (1e-3, 12.0)]:
        g = np.asarray(dense_G(scaled(s, off), dtype=dtype)[0].matrix, np.float64)
        assert np.abs(g - ref).max() <= tol * ref.max()


@settings(max_examples=10)
@given(st.integers(0, 2**31 - 1))
def test_G_invariant_under_rigid_motion(seed):
    rng = np.random.default_rng(seed)
    rot = Rotation.random(random_state=rng).as_matrix()
    t = rng.normal(size=3) * 20
    m = formfactor_box_room((0, 0, 0), (2, 1.5, 1.0), 0.35)
    moved = dict(m)
    for k in ("points", "positions", "cell_polygons"):
        moved[k] = m[k] @ rot.T + t
    moved["normals"] = m["normals"] @ rot.T
    a = np.asarray(dense_G(m)[0].matrix)
    b = np.asarray(dense_G(moved)[0].matrix)
    assert np.abs(a - b).max() < 1e-11 * a.max()


def test_make_operator_refuses_bad_input():
    m = formfactor_box_room((0, 0, 0), (2, 2, 2), 1.0)
    n = len(m["area"])
    vis = FormfactorVisibility.ones(n)
    args = (m["positions"], m["normals"], m["area"], m["cell_polygons"], m["cell_counts"], m["cell_size"])
    nf = near_field(*args, vis)
    with pytest.raises(ArgumentError, match="NaN"):
        bad = m["positions"].copy()
        bad[3, 1] = np.nan
        make_operator(bad, m["normals"], m["area"], vis, nf)
    with pytest.raises(ArgumentError, match="visibility is for"):
        make_operator(m["positions"], m["normals"], m["area"], FormfactorVisibility.ones(n + 1), nf)
    with pytest.raises(ArgumentError, match="bits"):
        make_operator(m["positions"], m["normals"], m["area"],
                      FormfactorVisibility(n=n, bits=np.zeros((n, 1), np.uint8)), nf)
    with pytest.raises(ArgumentError, match="kind"):
        make_operator(m["positions"], m["normals"], m["area"], vis, nf, kind="sparse")
    with pytest.raises(ArgumentError, match="cell_size"):
        near_field(*args[:5], -m["cell_size"], vis)
    with pytest.raises(ArgumentError, match="cell_owner"):
        near_field(*args, vis, cell_owner=np.full(n, n))
    assert issubclass(ArgumentError, ValueError)


def test_operator_from_a_scene_mesh():
    """mesh_operator(mesh, visibility) with the package's own mesh of a box room."""
    from nishita_jax.geometry import box_polyhedron
    from nishita_jax.mesh import build_mesh
    from nishita_jax.scene import Scene, Surface

    room = Surface("room", box_polyhedron([0, 0, 0], [4, 3, 2.5]), ("wall",) * 6, is_room=True)
    scene = Scene(materials={"wall": 0.5}, room=room)
    mesh = build_mesh(scene, 0.25)
    vis = FormfactorVisibility.ones(mesh.n)
    op = mesh_operator(mesh, vis, kind="dense", cap_row_sums=False)
    rs = np.asarray(op.row_sums())
    assert rs.min() > 0.998 and rs.max() < 1.005
    np.testing.assert_allclose(nfm.mesh_positions(mesh), cell_centroids(mesh.cell_polygons, mesh.cell_counts))


# ---------------------------------------------------------------------------
# gather rows


def test_gather_rows_equal_operator_rows_at_mesh_positions():
    m = formfactor_box_room((0, 0, 0), (3, 2, 2), 0.25)
    n = len(m["area"])
    G = np.asarray(dense_G(m)[0].matrix)
    pick = np.array([0, 7, 100, n - 1, n // 2])
    rows = gather_matrix(m["positions"][pick], m["normals"][pick], m["positions"], m["normals"], m["area"],
                         np.ones((len(pick), n), bool), m["cell_polygons"], m["cell_counts"], m["cell_size"])
    # a target sees its own cell edge-on: the operator's diagonal is 0 too
    np.testing.assert_allclose(rows, G[pick], rtol=1e-10, atol=1e-14)


def test_gather_in_the_room_and_blocked():
    m = formfactor_box_room((0, 0, 0), (3, 2, 2), 0.2)
    n = len(m["area"])
    targets = np.array([[1.5, 1.0, 0.8], [0.05, 1.0, 1.0], [2.9, 0.05, 1.95]])
    normals = np.array([[0, 0, 1.0], [1, 0, 0], [-1, 0, 0]])
    args = (m["positions"], m["normals"], m["area"])
    cells = (m["cell_polygons"], m["cell_counts"], m["cell_size"])
    rows = gather_matrix(targets, normals, *args, np.ones((3, n), bool), *cells)
    # a point inside a closed room sees a full hemisphere of walls
    np.testing.assert_allclose(rows.sum(1), 1.0, atol=6e-3)
    assert np.all(np.isfinite(rows)) and np.all(rows >= 0)
    half = np.ones((3, n), bool)
    half[:, ::2] = False
    blocked = gather_matrix(targets, normals, *args, half, *cells)
    assert np.all(blocked[:, ::2] == 0)
    np.testing.assert_allclose(blocked[:, 1::2], rows[:, 1::2])
    # near a wall, the exact near field matters
    bare = gather_matrix(targets, normals, *args, np.ones((3, n), bool), *cells, c=0.0)
    assert abs(bare[2].sum() - 1) > 0.02


# ---------------------------------------------------------------------------
# one operator type, arrays and meshes apart


def test_point_polygon_factor_is_direct_light_at_luminance_one_over_pi(rng):
    """The exact factor is `direct.polygon_illuminance_padded` at L = 1/pi, with the
    in-plane test of TOL.on_surface on top: direct's own front test is > 0, which
    gives an edge-on polygon half the hemisphere 1e-12 in front of its plane."""
    from nishita_jax.direct import polygon_illuminance_padded

    hexagon = np.array([[np.cos(t), np.sin(t), 0.0] for t in np.linspace(0, 2 * np.pi, 7)[:-1]])
    poly = np.repeat((hexagon @ Rotation.random(random_state=rng).as_matrix().T)[None], 50, 0)
    pn = np.cross(poly[0, 1] - poly[0, 0], poly[0, 2] - poly[0, 0])
    p = rng.normal(size=(50, 3)) + 0.5 * pn
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    f = point_polygon_factor(p, n, poly, np.full(50, 6))
    front = (p - poly[:, 0]) @ pn > 0
    assert front.sum() > 20 and np.all(f[~front] == 0)
    np.testing.assert_allclose(f[front], polygon_illuminance_padded(p, n, poly, np.full(50, 6), 1 / np.pi)[front],
                               rtol=1e-13, atol=1e-16)
    wall = np.array([[[0, -1, 0], [0, 1, 0], [0, 1, 1], [0, -1, 1]]], float)
    near = np.array([[1e-12, 0.5, 0.0]])
    up = np.array([[0, 0, 1.0]])
    assert polygon_illuminance_padded(near, up, wall, np.array([4]), 1 / np.pi)[0] == pytest.approx(0.5)
    assert point_polygon_factor(near, up, wall, np.array([4]))[0] == 0.0


def test_one_operator_type(rng):
    m, v = formfactor_furnished_room((0, 0, 0), (3, 2.5, 2), (1, 1, 0), (2, 1.75, 0.75), 0.5)
    vis = FormfactorVisibility.from_dense(v)
    dense, _ = dense_G(m, vis, pieces=True)
    tiled, _ = dense_G(m, vis, pieces=True, kind="tiled", tile=16)
    n = len(m["area"])
    for op, kind, cls in ((dense, "dense", DenseFormFactors), (tiled, "tiled", TiledFormFactors)):
        assert isinstance(op, AbstractFormFactors) and type(op) is cls
        assert op.n == n and op.kind == kind and op.stats["kind"] == kind and op.dtype == jnp.float64
        assert op.row_sums().shape == (n,)
    with pytest.raises(TypeError, match="abstract"):
        AbstractFormFactors()

    class Half(AbstractFormFactors):  # matvec only: still abstract
        def matvec(self, x):
            return x

    with pytest.raises(TypeError, match="abstract"):
        Half()


def test_make_operator_takes_arrays_and_mesh_operator_a_mesh():
    from nishita_jax.geometry import box_polyhedron
    from nishita_jax.linear import linear_operator_near
    from nishita_jax.mesh import build_mesh
    from nishita_jax.scene import Scene, Surface

    room = Surface("room", box_polyhedron([0, 0, 0], [3, 2, 2]), ("wall",) * 6, is_room=True)
    scene = Scene(materials={"wall": 0.5}, room=room, solids=(Surface("desk", box_polyhedron([1, 0.5, 0], [2, 1.2, 0.7]), ("wall",) * 6),))
    mesh = build_mesh(scene, 0.25)
    vis = PackedVisibility.all_ones(mesh.n)
    poly, count, owner = nfm.mesh_cells(mesh)
    pos = nfm.mesh_positions(mesh)
    nf = near_field(pos, mesh.normals, mesh.area, poly, count, mesh.cell_size, vis, cell_owner=owner)
    # a mesh's operator also has the linear radiosity of its near field (the arrays carry no grid)
    nf = linear_operator_near(mesh, nf, length_scale=nfm.length_scale_of(pos, poly))
    with unchecked(), pytest.raises(ArgumentError, match="mesh_operator"):
        make_operator(mesh, mesh.normals, mesh.area, vis, nf)
    by_arrays = make_operator(pos, mesh.normals, mesh.area, vis, nf, kind="dense")
    by_mesh = mesh_operator(mesh, vis, kind="dense")
    np.testing.assert_array_equal(np.asarray(by_mesh.matrix), np.asarray(by_arrays.matrix))
    # the gather likewise
    targets = np.array([[1.5, 1.0, 1.0], [0.1, 1.0, 0.3], [1.5, 0.85, 0.72]])
    normals = np.array([[0, 0, 1.0], [1, 0, 0], [0, 0, 1]])
    visible = np.ones((3, mesh.n), bool)
    rows = mesh_gather_matrix(targets, normals, mesh, visible)
    ref = gather_matrix(targets, normals, pos, mesh.normals, mesh.area, visible, poly, count, mesh.cell_size, cell_owner=owner)
    np.testing.assert_array_equal(rows, ref)
    assert np.all(rows.sum(1) > 0.5)


def test_visibility_must_be_a_packed_visibility():
    m = formfactor_box_room((0, 0, 0), (2, 2, 2), 1.0)
    n = len(m["area"])

    class LooksLikeIt:  # the old duck-typed stand-in
        bits, all_visible, bitorder = None, True, "little"

        def __init__(self, n):
            self.n = n

    args = (m["positions"], m["normals"], m["area"], m["cell_polygons"], m["cell_counts"], m["cell_size"])
    with unchecked(), pytest.raises(ArgumentError, match="PackedVisibility"):
        near_field(*args, LooksLikeIt(n))
    nf = near_field(*args, PackedVisibility.all_ones(n))
    with unchecked(), pytest.raises(ArgumentError, match="PackedVisibility"):
        make_operator(m["positions"], m["normals"], m["area"], LooksLikeIt(n), nf)
    with unchecked(), pytest.raises(ArgumentError, match="NearField"):
        make_operator(m["positions"], m["normals"], m["area"], PackedVisibility.all_ones(n), None)
