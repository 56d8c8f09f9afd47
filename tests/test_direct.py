"""Exact unshadowed direct illuminance against independent quadrature.

The references here share no code with the package: their own clipping,
their own normals, Gauss-Legendre on a triangulation of the polygon clipped to
the horizon (graded towards the point of the source nearest the receiver,
where the integrand peaks), and scipy's adaptive quad for tubes.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import unchecked
from hypothesis import given, strategies as st
from scipy.integrate import quad
from scipy.spatial.transform import Rotation

from nishita_jax.errors import ArgumentError
from nishita_jax import _polyclip
from nishita_jax.direct import (
    lambert_edge_terms,
    point_illuminance,
    polygon_illuminance,
    polygon_illuminance_padded,
    polyhedron_illuminance,
    segment_illuminance,
)
from nishita_jax.geometry import box_polyhedron, clip_polygon, hull_polyhedron
from nishita_jax.scene import AreaLight, LinearLight, PointLight, PolyhedronLight

REL = 1e-9

# ---------------------------------------------------------------- references


def _ref_normal(v):
    n = np.zeros(3)
    for i in range(len(v)):
        n += np.cross(v[i], v[(i + 1) % len(v)])
    return n / np.linalg.norm(n)


def _ref_clip_above(v, n, p):
    """Part of polygon v with n.(x - p) >= 0, vertex by vertex."""
    out = []
    m = len(v)
    for i in range(m):
        x, y = v[i], v[(i + 1) % m]
        sx, sy = n @ (x - p), n @ (y - p)
        if sx >= 0:
            out.append(x)
        if (sx > 0 > sy) or (sy > 0 > sx):
            out.append(x + sx / (sx - sy) * (y - x))
    return np.array(out)


def _ref_closest(v, ns, p):
    foot = p - (ns @ (p - v[0])) * ns
    m = len(v)
    inside = all(np.cross(v[(i + 1) % m] - v[i], foot - v[i]) @ ns >= 0 for i in range(m))
    if inside:
        return foot, None
    best, edge = None, None
    for i in range(m):
        a, b = v[i], v[(i + 1) % m]
        t = np.clip((foot - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        c = a + t * (b - a)
        if best is None or np.linalg.norm(c - foot) < np.linalg.norm(best - foot):
            best, edge = c, i
    return best, edge


_GL = np.polynomial.legendre.leggauss(16)


def _graded_rule(lo, hi, peak):
    """Composite Gauss-Legendre on [lo, hi], panels halving towards `peak`."""
    steps = 0.5 ** np.arange(44, -1, -1)
    cuts = np.concatenate([[lo, hi, peak], peak - steps * (hi - lo), peak + steps * (hi - lo)])
    cuts = np.unique(np.clip(cuts, lo, hi))
    x, w = _GL
    lo_, hi_ = cuts[:-1, None], cuts[1:, None]
    return (0.5 * (lo_ + hi_) + 0.5 * (hi_ - lo_) * x).ravel(), (0.5 * (hi_ - lo_) * w).ravel()


def _ref_fan_integral(f, o, v, p):
    """Integral of f over the convex polygon v, as triangles (o, v_i, v_i+1).

    Duffy map x = o + s (a - o) + s t (b - a) puts the peak of f (at o, the
    point nearest p) at s = 0; s is graded towards 0 and t towards the point
    of the edge ab nearest p, where f peaks when p is near that edge.
    """
    s, ws = _graded_rule(0.0, 1.0, 0.0)
    total = 0.0
    m = len(v)
    for i in range(m):
        a, b = v[i], v[(i + 1) % m]
        jac = np.linalg.norm(np.cross(a - o, b - a))
        if jac == 0.0:
            continue
        tp = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        t, wt = _graded_rule(0.0, 1.0, tp)
        x = o + s[:, None, None] * ((a - o) + t[None, :, None] * (b - a))
        total += jac * np.einsum("i,j,ij->", ws * s, wt, f(x))
    return total


def ref_polygon(p, n, v, lum):
    v = np.asarray(v, float)
    ns = _ref_normal(v)
    if ns @ (p - v.mean(axis=0)) <= 0:
        return 0.0
    c = _ref_clip_above(v, n, p)
    if len(c) < 3:
        return 0.0
    o, _ = _ref_closest(c, ns, p)

    def f(x):
        r = x - p
        r2 = np.einsum("...c,...c->...", r, r)
        return lum * (r @ n) * (-(r @ ns)) / r2**2

    return _ref_fan_integral(f, o, c, p)


def ref_polyhedron(p, n, poly, lum):
    total = 0.0
    for k, face in enumerate(poly.faces):
        v = poly.vertices[face]
        if poly.planes[k, :3] @ p + poly.planes[k, 3] > 0:
            total += ref_polygon(p, n, v, lum)
    return total


def ref_tube(p, n, s, e, intensity, u0=0.0, u1=1.0):
    s, e = np.asarray(s, float), np.asarray(e, float)
    length = np.linalg.norm(e - s)
    d = (e - s) / length

    def f(u):
        x = s + u * (e - s)
        r = x - p
        rr = np.linalg.norm(r)
        sin_psi = np.linalg.norm(np.cross(d, r)) / rr
        return intensity * sin_psi * max(0.0, n @ r) / rr**3 * length

    foot = (p - s) @ d / length
    brk = [u for u in [foot] if u0 < u < u1]
    # where n.r changes sign
    den = n @ (e - s)
    if den != 0:
        uc = n @ (p - s) / den
        if u0 < uc < u1:
            brk.append(uc)
    val, err = quad(f, u0, u1, points=brk or None, epsabs=0.0, epsrel=1e-13, limit=500)
    return val


def random_rotation(rng):
    return Rotation.random(random_state=rng).as_matrix()


def convex_polygon(rng, m, radius=1.0):
    # keep corners apart so that the polygon is not nearly degenerate
    ang = np.linspace(0, 2 * np.pi, m, endpoint=False) + rng.uniform(-0.3, 0.3, m) * (np.pi / m)
    r = radius * np.stack([np.cos(ang), 0.6 * np.sin(ang), np.zeros(m)], axis=1)
    return r


def rel_err(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.abs(a - b) / np.maximum(np.abs(b), 1e-300)


# ---------------------------------------------------------------- _polyclip


def _loop_clip(v, plane):
    out = clip_polygon(v, plane)
    return np.zeros((0, 3)) if out is None else out


def test_clip_halfspace_matches_polygon_loop(rng):
    polys, planes = [], []
    for k in range(200):
        m = int(rng.integers(3, 8))
        v = convex_polygon(rng, m) @ random_rotation(rng).T + rng.normal(size=3)
        polys.append(v)
        nrm = rng.normal(size=3)
        planes.append(np.append(nrm, -nrm @ v[int(rng.integers(m))] + rng.normal(scale=0.3)))
    poly, count = _polyclip.pad_polygons(polys)
    planes = np.array(planes)
    out, oc = _polyclip.clip_halfspace(poly, count, planes)
    assert out.shape == (200, poly.shape[1] + 1, 3)
    assert np.all(np.isfinite(out))
    for k in range(200):
        ref = _loop_clip(polys[k], planes[k])
        if len(ref) < 3:
            assert oc[k] == 0
            assert np.all(out[k] == 0.0)
            continue
        assert oc[k] == len(ref)
        np.testing.assert_allclose(out[k, : oc[k]], ref, atol=1e-12)
        # padding repeats the first vertex
        assert np.all(out[k, oc[k]:] == out[k, 0])


def test_clip_halfspace_areas_add_up(rng):
    polys = [convex_polygon(rng, 6) @ random_rotation(rng).T for _ in range(50)]
    poly, count = _polyclip.pad_polygons(polys)
    nrm = rng.normal(size=(50, 3))
    plane = np.concatenate([nrm, rng.normal(scale=0.2, size=(50, 1))], axis=1)
    a_in = _polyclip.polygon_area_batch(*_polyclip.clip_halfspace(poly, count, plane))
    a_out = _polyclip.polygon_area_batch(*_polyclip.clip_halfspace(poly, count, -plane))
    np.testing.assert_allclose(a_in + a_out, _polyclip.polygon_area_batch(poly, count), rtol=1e-12)


def test_clip_halfspace_bad_cases():
    sq = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    poly, count = _polyclip.pad_polygons([sq, sq, sq, sq, sq[:0]], slots=4)
    planes = np.array(
        [
            [1, 0, 0, -1],  # touches the edge x = 1 from the kept side: all kept
            [-1, 0, 0, 0],  # keeps x >= 0: all kept (edge on the plane)
            [1, 0, 0, 0],  # keeps x <= 0: only an edge, empty
            [1, 1, 0, -1],  # through two corners: a triangle
            [1, 0, 0, 0],  # empty input
        ],
        float,
    )
    out, oc = _polyclip.clip_halfspace(poly, count, planes)
    assert list(oc) == [4, 4, 0, 3, 0]
    assert _polyclip.polygon_area_batch(out, oc) == pytest.approx([1, 1, 0, 0.5, 0])
    assert np.all(np.isfinite(out))


def test_clip_halfspaces_and_normals(rng):
    polys = [convex_polygon(rng, int(rng.integers(3, 7))) @ random_rotation(rng).T for _ in range(40)]
    poly, count = _polyclip.pad_polygons(polys)
    # the same three planes for every polygon, given once as (P, 4)
    planes = np.concatenate([rng.normal(size=(3, 3)), rng.normal(scale=0.2, size=(3, 1))], axis=1)
    out, oc = _polyclip.clip_halfspaces(poly, count, planes)
    assert out.shape == (40, poly.shape[1] + 3, 3)
    normals, areas = _polyclip.polygon_normal_batch(out, oc)
    for k in range(40):
        ref = polys[k]
        for pl in planes:
            ref = _loop_clip(ref, pl) if len(ref) >= 3 else ref
        if len(ref) < 3:
            assert oc[k] == 0 and areas[k] == 0.0 and np.all(normals[k] == 0.0)
            continue
        np.testing.assert_allclose(out[k, : oc[k]], ref, atol=1e-12)
        cross = np.cross(ref - ref[0], np.roll(ref, -1, axis=0) - ref[0]).sum(axis=0)
        assert areas[k] == pytest.approx(0.5 * np.linalg.norm(cross), rel=1e-12)
        np.testing.assert_allclose(normals[k], cross / np.linalg.norm(cross), atol=1e-12)


def test_clip_halfspace_refuses_bad_shapes():
    with unchecked(), pytest.raises(ValueError, match="count"):
        _polyclip.clip_halfspace(np.zeros((2, 3, 3)), np.array([3]), np.zeros((2, 4)))
    with unchecked(), pytest.raises(ValueError, match="shape"):
        _polyclip.clip_halfspace(np.zeros((2, 3)), np.array([3, 3]), np.zeros((2, 4)))


# ---------------------------------------------------------------- edge terms


def test_edge_terms_are_additive_along_an_edge(rng):
    n = 100
    p = rng.normal(size=(n, 3))
    nrm = rng.normal(size=(n, 3))
    a = rng.normal(size=(n, 1, 3)) * 2
    b = rng.normal(size=(n, 1, 3)) * 2
    c = a + rng.uniform(0, 1, size=(n, 1, 1)) * (b - a)
    whole = lambert_edge_terms(p, nrm, a, b)
    parts = lambert_edge_terms(p, nrm, a, c) + lambert_edge_terms(p, nrm, c, b)
    np.testing.assert_allclose(parts, whole, rtol=1e-11, atol=1e-14)
    np.testing.assert_allclose(lambert_edge_terms(p, nrm, b, a), -whole, rtol=1e-14, atol=0)


def test_edge_terms_sign_and_degenerate_edges():
    p = np.zeros((1, 3))
    n = np.array([[0.0, 0.0, 1.0]])
    # counter-clockwise seen from below (from p): x then y then -x ...
    v = np.array([[1, 0, 1], [0, -1, 1], [-1, 0, 1], [0, 1, 1]], float)
    terms = lambert_edge_terms(p, n, v[None], np.roll(v, -1, axis=0)[None])
    assert np.all(terms > 0)
    # zero-length edge, edge through p, edge ending at p
    a = np.array([[[1, 1, 1], [-1, 0, 0], [0, 0, 0]]], float)
    b = np.array([[[1, 1, 1], [2, 0, 0], [1, 2, 3]]], float)
    t = lambert_edge_terms(p, n, a, b)
    assert np.all(t == 0.0)


# ---------------------------------------------------------------- area sources


def _rect_corner_formula(a, b, c):
    """Textbook: parallel rectangle a x b at distance c above a corner, times pi."""
    x, y = a / c, b / c
    return 0.5 * (
        x / np.sqrt(1 + x * x) * np.arctan(y / np.sqrt(1 + x * x)) + y / np.sqrt(1 + y * y) * np.arctan(x / np.sqrt(1 + y * y))
    )


def test_rectangle_above_corner_textbook():
    a, b, c = 2.0, 3.0, 1.5
    v = np.array([[0, 0, c], [0, b, c], [a, b, c], [a, 0, c]], float)
    e = polygon_illuminance(np.zeros((1, 3)), np.array([[0, 0, 1.0]]), v, 1000.0)
    assert rel_err(e, 1000.0 * _rect_corner_formula(a, b, c)) < 1e-13


def _polygon_cases(rng):
    """(points, normals, vertices) on near, far, grazing, horizon-cutting and behind cases."""
    v = convex_polygon(rng, 5, radius=1.0)  # in z = 0, counter-clockwise from +z
    pts, nrms = [], []
    for p, n in [
        ([0.1, 0.05, 0.02], [0, 0, -1]),  # very near, under the middle, facing it
        ([0.99, 0.0, 0.01], [0, 0.3, -1]),  # near the rim
        ([1.5, 0.2, 0.05], [-1, 0, -0.2]),  # outside the rim, just above the plane
        ([0.3, 0.1, 0.4], [1, 0, 0]),  # horizon cuts the polygon
        ([0.3, -0.2, 0.8], [0.6, 0.2, -0.3]),  # horizon cuts, oblique
        ([0.0, 0.0, 1.0], [0, 0, 1]),  # facing away: 0
        ([0.2, 0.1, 0.3], [0, 1e-3, -1e-3]),  # grazing normal
        ([30.0, 20.0, 40.0], [-1, -1, -1]),  # far
        ([3.0, 0.0, 0.01], [-1, 0, 1e-4]),  # in-plane, grazing
        ([0.2, 0.1, -0.5], [0, 0, 1]),  # behind the emitting side: 0
    ]:
        pts.append(p)
        nrms.append(np.asarray(n, float) / np.linalg.norm(n))
    return np.array(pts, float), np.array(nrms), v


def test_polygon_against_quadrature(rng):
    p, n, v = _polygon_cases(rng)
    for k in range(3):
        rot = random_rotation(rng)
        off = rng.normal(size=3)
        pp, nn, vv = p @ rot.T + off, n @ rot.T, v @ rot.T + off
        e = polygon_illuminance(pp, nn, vv, 2500.0)
        ref = np.array([ref_polygon(pp[i], nn[i], vv, 2500.0) for i in range(len(pp))])
        assert np.all(e >= 0)
        assert e[5] == 0.0 and e[9] == 0.0
        assert ref[[0, 1, 2, 3, 4, 6, 7, 8]].min() > 0
        assert np.all(rel_err(e, ref) < REL), (rel_err(e, ref), e, ref)


def test_polygon_padded_equals_single(rng):
    p, n, v = _polygon_cases(rng)
    poly, count = _polyclip.pad_polygons([v] * len(p), slots=7)
    e1 = polygon_illuminance(p, n, v, 3.0)
    e2 = polygon_illuminance_padded(p, n, poly, count, 3.0)
    np.testing.assert_allclose(e2, e1, rtol=1e-14, atol=0)
    # a clockwise polygon emits the other way
    back, bc = _polyclip.pad_polygons([v[::-1]] * len(p), slots=7)
    e3 = polygon_illuminance_padded(p, n, back, bc, 3.0)
    assert e3[[0, 1, 2, 3, 4, 6, 7, 8]].max() == 0.0
    assert e3[9] > 0.0


def test_polygon_bad_cases():
    sq = np.array([[0, 0, 1], [0, 1, 1], [1, 1, 1], [1, 0, 1]], float)  # emits downwards
    pts = np.array(
        [
            [0.5, 0.5, 1.0],  # on the source
            [2.0, 0.5, 1.0],  # in its plane, outside
            [0.5, 0.5, 0.0],  # under the centre, facing it: four corner rectangles
            [0.0, 0.0, 0.0],  # below a corner, horizon plane x = 0 through an edge
            [1.0, 0.5, 1.0 - 1e-12],  # a hair below the edge
        ]
    )
    nrm = np.array([[0, 0, -1], [-1, 0, -1], [0, 0, 1], [1, 0, 0], [0, 0, 1]], float)
    e = polygon_illuminance(pts, nrm, sq, 1.0)
    assert np.all(np.isfinite(e)) and np.all(e >= 0)
    assert e[0] == 0.0 and e[1] == 0.0
    assert e[2] == pytest.approx(_rect_corner_formula(0.5, 0.5, 1.0) * 4, rel=1e-13)
    assert e[3] == pytest.approx(ref_polygon(pts[3], nrm[3], sq, 1.0), rel=REL)
    assert e[4] == pytest.approx(np.pi / 2, rel=1e-6)  # half a hemisphere of unit luminance
    # a vertex exactly on the horizon
    tri = np.array([[0, 0, 1], [-1, 1, 0], [1, 1, 0]], float)
    pt = np.array([[0.0, 0.0, 0.0]])
    nn = np.array([[0.0, 0.0, 1.0]])
    tri = tri if _ref_normal(tri) @ (pt[0] - tri.mean(0)) > 0 else tri[::-1]
    assert polygon_illuminance(pt, nn, tri, 1.0)[0] == pytest.approx(ref_polygon(pt[0], nn[0], tri, 1.0), rel=REL)


def test_polygon_refuses_bad_input():
    with pytest.raises(ArgumentError, match="no area"):
        polygon_illuminance(np.zeros((1, 3)), np.array([[0, 0, 1.0]]), np.zeros((3, 3)), 1.0)
    with pytest.raises(ArgumentError, match="zero length"):
        polygon_illuminance(np.zeros((1, 3)), np.zeros((1, 3)), np.eye(3), 1.0)
    with pytest.raises(ArgumentError, match="finite"):
        polygon_illuminance(np.full((1, 3), np.nan), np.ones((1, 3)), np.eye(3), 1.0)


def _split_convex(v, rng):
    """Two convex pieces of v, cut by a random line through its interior."""
    c = v.mean(axis=0) + rng.uniform(-0.2, 0.2, size=3) * [1, 1, 0]
    ang = rng.uniform(0, np.pi)
    nrm = np.array([np.cos(ang), np.sin(ang), 0.0])
    plane = np.append(nrm, -nrm @ c)
    return clip_polygon(v, plane), clip_polygon(v, -plane)


@given(seed=st.integers(0, 2**32 - 1))
def test_polygon_properties(seed):
    rng = np.random.default_rng(seed)
    v = convex_polygon(rng, int(rng.integers(3, 8)))
    p = rng.normal(size=(20, 3)) * [1.5, 1.5, 1.0]
    p[:, 2] = np.abs(p[:, 2]) + 1e-3  # in front: v runs counter-clockwise seen from +z
    n = rng.normal(size=(20, 3))
    e = polygon_illuminance(p, n, v, 1.0)
    assert np.all(np.isfinite(e)) and np.all(e >= 0)
    # linearity in luminance, per point
    lum = rng.uniform(0, 5, size=20)
    np.testing.assert_allclose(polygon_illuminance(p, n, v, lum), lum * e, rtol=1e-14)
    # rigid motion
    rot = random_rotation(rng)
    off = rng.normal(size=3) * 3
    np.testing.assert_allclose(polygon_illuminance(p @ rot.T + off, n @ rot.T, v @ rot.T + off, 1.0), e, rtol=1e-10, atol=1e-13)
    # scaling: E depends only on the projected solid angle, so is scale-free at fixed luminance
    # (E ~ 1/s^2 at fixed flux, which is luminance * area ~ s^2)
    s = float(rng.uniform(0.01, 100))
    np.testing.assert_allclose(polygon_illuminance(s * p, n, s * v, 1.0 / s**2), e / s**2, rtol=1e-10, atol=1e-13)
    # split in two
    v1, v2 = _split_convex(v, rng)
    parts = sum(polygon_illuminance(p, n, w, 1.0) for w in (v1, v2) if w is not None)
    np.testing.assert_allclose(parts, e, rtol=1e-10, atol=1e-13)


def test_polygon_very_far_keeps_digits(rng):
    v = convex_polygon(rng, 6) @ random_rotation(rng).T
    ns = _ref_normal(v)
    p = np.array([v.mean(0) + 1e3 * ns + [3.0, -2.0, 1.0]])
    n = -ns[None] + [[0.1, 0.2, 0.0]]
    e = polygon_illuminance(p, n, v, 1.0)
    assert rel_err(e, ref_polygon(p[0], n[0] / np.linalg.norm(n[0]), v, 1.0)) < 1e-10


# ---------------------------------------------------------------- polyhedra


def _polyhedron_cases():
    box = box_polyhedron([0, 0, 0], [1, 0.6, 0.4])
    pts = np.array(
        [
            [0.5, 0.3, -0.01],  # just under the bottom face
            [1.3, 0.9, -0.5],  # sees three faces
            [1.0 + 1e-3, -1e-3, 0.2],  # near an edge
            [0.5, 0.3, 1.5],  # above, facing up: 0
            [-0.2, 0.3, 0.2],  # beside, horizon cuts the box
            [0.5, 0.3, 0.2],  # inside: 0
            [40.0, 30.0, 20.0],  # far
        ]
    )
    nrm = np.array([[0, 0, 1], [-1, -1, 1], [-1, 1, 0.2], [0, 0, 1], [0, 0, 1], [0, 0, 1], [-1, -1, -1]], float)
    return box, pts, nrm / np.linalg.norm(nrm, axis=1, keepdims=True)


def test_polyhedron_against_quadrature(rng):
    box, pts, nrm = _polyhedron_cases()
    hull = hull_polyhedron(rng.normal(size=(12, 3)))
    for poly in (box, hull.translated([0.5, 0.3, 0.2])):
        e = polyhedron_illuminance(pts, nrm, poly, 800.0)
        ref = np.array([ref_polyhedron(pts[i], nrm[i], poly, 800.0) for i in range(len(pts))])
        assert np.all(rel_err(e, ref) < REL), (rel_err(e, ref), e, ref)
    e = polyhedron_illuminance(pts, nrm, box, 800.0)
    assert e[3] == 0.0 and e[5] == 0.0 and e[[0, 1, 2, 4, 6]].min() > 0


def test_polyhedron_is_sum_of_facing_faces():
    box, pts, nrm = _polyhedron_cases()
    total = np.zeros(len(pts))
    for k in range(len(box.faces)):
        total += polygon_illuminance(pts, nrm, box.face_polygon(k), 1.0)
    np.testing.assert_allclose(polyhedron_illuminance(pts, nrm, box, 1.0), total, rtol=1e-14, atol=0)


@given(seed=st.integers(0, 2**32 - 1))
def test_polyhedron_rigid_motion(seed):
    rng = np.random.default_rng(seed)
    poly = hull_polyhedron(rng.normal(size=(8, 3)))
    p = rng.normal(size=(15, 3)) * 3
    n = rng.normal(size=(15, 3))
    e = polyhedron_illuminance(p, n, poly, 1.0)
    assert np.all(np.isfinite(e)) and np.all(e >= 0)
    rot, off = random_rotation(rng), rng.normal(size=3)
    moved = poly.transformed(rot, off)
    np.testing.assert_allclose(polyhedron_illuminance(p @ rot.T + off, n @ rot.T, moved, 1.0), e, rtol=1e-9, atol=1e-12)


# ---------------------------------------------------------------- point sources


def test_point_source_hand_values():
    p = np.array([[0, 0, 0], [3, 0, 0], [0, 0, 4], [0, 0, 2], [1, 1, 1]], float)
    n = np.array([[0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 0, -1], [0, 0, 5]], float)
    e = point_illuminance(p, n, [0, 0, 2], 1000.0)
    assert e[0] == pytest.approx(1000 / 4)
    assert e[1] == pytest.approx(1000 * 2 / 13**1.5)
    assert e[2] == 0.0  # behind
    assert e[3] == 0.0  # at the source
    assert e[4] == pytest.approx(1000 * 1 / 3**1.5)
    s = 7.5
    np.testing.assert_allclose(point_illuminance(s * p, n, [0, 0, 2 * s], 1000.0), e / s**2, rtol=1e-14)
    np.testing.assert_allclose(point_illuminance(p, n, [0, 0, 2], np.arange(5.0)), e / 1000 * np.arange(5.0), rtol=1e-14)


# ---------------------------------------------------------------- linear sources


def _tube_cases():
    s, e = np.array([0.0, 0.0, 2.0]), np.array([3.0, 1.0, 2.5])
    d = (e - s) / np.linalg.norm(e - s)
    perp = np.cross(d, [0, 0, 1.0])
    perp /= np.linalg.norm(perp)
    up = np.cross(perp, d)
    cases = [
        (s + 0.4 * (e - s) - 1.5 * up, up),  # under the middle, facing it
        (s + 0.4 * (e - s) - 1e-3 * up, up + 0.3 * d),  # very near the tube
        (e + 0.5 * d + 1e-3 * perp, -d),  # on the line beyond the end, near it
        (s - 2.0 * d + 0.01 * up, d + 0.2 * perp),  # beyond the start, near the line
        (s + 0.5 * (e - s) - up, d),  # horizon through the middle
        (s + 0.2 * (e - s) - 0.7 * up + 0.3 * perp, d - 0.5 * up),  # horizon cuts, oblique
        (s + 0.5 * (e - s) + 0.8 * perp, perp),  # in the tube's plane: cos(theta) = 0 everywhere
        (s + 0.5 * (e - s) + 0.8 * perp, -perp + 1e-4 * up),  # grazing
        (s + 0.5 * (e - s) - 2.0 * up, -up),  # facing away: 0
        (s + 3e3 * up + 500 * d, -up),  # far
    ]
    p = np.array([c[0] for c in cases])
    n = np.array([c[1] / np.linalg.norm(c[1]) for c in cases])
    return s, e, p, n


def test_tube_against_quadrature():
    s, e, p, n = _tube_cases()
    got = segment_illuminance(p, n, s, e, 250.0)
    ref = np.array([ref_tube(p[i], n[i], s, e, 250.0) for i in range(len(p))])
    assert got[6] == 0.0 and got[8] == 0.0
    assert ref[[0, 1, 2, 3, 4, 5, 7, 9]].min() > 0
    assert np.all(rel_err(got, ref) < REL), (rel_err(got, ref), got, ref)


def _canonical_tube_ref(xp, yp, zp, n, length, intensity=1.0):
    """Tube on the x axis from 0 to length; exact coordinates, so no digits are lost near the line."""
    n = np.asarray(n, float) / np.linalg.norm(n)
    h = np.hypot(yp, zp)

    def f(x):
        r = np.array([x - xp, -yp, -zp])
        r2 = (x - xp) ** 2 + h * h
        return intensity * h * max(0.0, n @ r) / r2**2

    # the integrand peaks on a width h about the foot xp
    near = xp + h * np.concatenate([[0.0], 10.0 ** np.arange(9), -(10.0 ** np.arange(9))])
    brk = [b for b in [*near, (n[1] * yp + n[2] * zp) / n[0] + xp if n[0] else -1] if 0 < b < length]
    return quad(f, 0.0, length, points=sorted(brk) or None, epsabs=0.0, epsrel=1e-13, limit=500)[0]


@pytest.mark.parametrize(
    "xp, yp, zp, n",
    [
        (-1.0, 1e-9, 0.0, [1, 0, 0]),  # on the line (almost), beyond the start, looking along it
        (5.0, 0.0, -1e-6, [-1, 0, 1]),  # beyond the end
        (5.0, 0.0, -1e-6, [0, 0, 1]),  # beyond the end, normal across the axis: all from b
        (-30.0, 1e-3, 2e-4, [0, -1, -0.5]),  # the same, beyond the start
        (-0.5, 0.0, -1e-6, [0, 0.2, 1]),  # near the line, beta ~ psi: beta - sin(beta) matters
        (-1e3, 1e-3, 2e-3, [1, 0.2, 0.1]),  # far along the axis
        (0.5, 0.0, -1e-4, [0, 0.3, 1]),  # just under the tube
        (0.5, 3.0, 0.0, [0, -1, 1e-9]),  # in the plane, grazing
        (0.5, 0.2, -0.3, [1, 0, 0]),  # horizon at the foot
    ],
)
def test_tube_bad_cases(xp, yp, zp, n):
    p = np.array([[xp, yp, zp]])
    nn = np.asarray(n, float)[None]
    got = segment_illuminance(p, nn, [0, 0, 0], [1.0, 0, 0], 1.0)
    ref = _canonical_tube_ref(xp, yp, zp, n, 1.0)
    assert np.isfinite(got[0]) and got[0] >= 0
    assert rel_err(got, ref) < REL, (got, ref)


@pytest.mark.parametrize("h", [1e-9, 1e-7, 1e-3, 1.0, 1e3])
def test_tube_under_the_middle(h):
    # tube from -1/2 to 1/2, point at distance h under its middle, facing it:
    # E = I h^2 int dt / (t^2 + h^2)^2 = I (1/2 / (1/4 + h^2) + atan(1 / (2h)) / h)
    p = np.array([[0.0, 0.0, -h]])
    e = segment_illuminance(p, [[0, 0, 1.0]], [-0.5, 0, 0], [0.5, 0, 0], 1.0)
    assert e[0] == pytest.approx(0.5 / (0.25 + h * h) + np.arctan(0.5 / h) / h, rel=1e-13)


def test_tube_long_limit():
    # an infinite Lambertian line at distance h, facing it: E = pi I / (2 h)
    h = 0.7
    p = np.array([[0.0, 0.0, -h]])
    e = segment_illuminance(p, [[0, 0, 1.0]], [-1e7, 0, 0], [1e7, 0, 0], 100.0)
    assert e[0] == pytest.approx(np.pi * 100 / (2 * h), rel=1e-13)


def test_tube_pieces_add_up(rng):
    s, e, p, n = _tube_cases()
    whole = segment_illuminance(p, n, s, e, 3.0)
    cuts = np.sort(rng.uniform(0, 1, size=(len(p), 3)), axis=1)
    t0 = np.concatenate([np.zeros((len(p), 1)), cuts, [[0.6]] * len(p)], axis=1)
    t1 = np.concatenate([cuts, np.ones((len(p), 1)), [[0.2]] * len(p)], axis=1)  # the last is empty
    parts = segment_illuminance(p, n, s, e, 3.0, t0, t1)
    np.testing.assert_allclose(parts, whole, rtol=1e-12, atol=1e-15)
    # out-of-range parameters are clamped
    clamp = segment_illuminance(p, n, s, e, 3.0, np.full((len(p), 1), -2.0), np.full((len(p), 1), 5.0))
    np.testing.assert_allclose(clamp, whole, rtol=1e-15)
    with pytest.raises(ArgumentError, match="both"):
        segment_illuminance(p, n, s, e, 3.0, t0)


def test_tube_sub_interval_against_quadrature():
    s, e, p, n = _tube_cases()
    t0 = np.full((len(p), 1), 0.3)
    t1 = np.full((len(p), 1), 0.45)
    got = segment_illuminance(p, n, s, e, 1.0, t0, t1)
    ref = np.array([ref_tube(p[i], n[i], s, e, 1.0, 0.3, 0.45) for i in range(len(p))])
    assert np.all(rel_err(got, ref) < REL), (rel_err(got, ref), got, ref)


@given(seed=st.integers(0, 2**32 - 1))
def test_tube_properties(seed):
    rng = np.random.default_rng(seed)
    s, e = rng.normal(size=3), rng.normal(size=3)
    p = rng.normal(size=(20, 3)) * 2
    n = rng.normal(size=(20, 3))
    got = segment_illuminance(p, n, s, e, 1.0)
    assert np.all(np.isfinite(got)) and np.all(got >= 0)
    rot, off = random_rotation(rng), rng.normal(size=3)
    moved = segment_illuminance(p @ rot.T + off, n @ rot.T, s @ rot.T + off, e @ rot.T + off, 1.0)
    np.testing.assert_allclose(moved, got, rtol=1e-10, atol=1e-13)
    # fixed intensity per metre: E ~ 1/s (and ~ 1/s^2 at fixed flux, which grows as s)
    k = float(rng.uniform(0.01, 100))
    np.testing.assert_allclose(segment_illuminance(k * p, n, k * s, k * e, 1.0 / k), got / k**2, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(segment_illuminance(p, n, s, e, 4.5), 4.5 * got, rtol=1e-14)
    # swapping the ends changes nothing
    np.testing.assert_allclose(segment_illuminance(p, n, e, s, 1.0), got, rtol=1e-12, atol=1e-15)


# ---------------------------------------------------------------- the lights' closed forms


def test_each_light_calls_its_closed_form(rng):
    p = rng.normal(size=(5, 3))
    n = rng.normal(size=(5, 3))
    sq = np.array([[0, 0, 3], [0, 1, 3], [1, 1, 3], [1, 0, 3]], float)
    box = box_polyhedron([0, 0, 3], [1, 1, 3.5])
    pairs = [
        (PointLight(np.array([0, 0, 3.0]), 100.0), point_illuminance(p, n, [0, 0, 3.0], 100.0)),
        (LinearLight(np.zeros(3), np.ones(3), 5.0), segment_illuminance(p, n, np.zeros(3), np.ones(3), 5.0)),
        (AreaLight(sq, 7.0), polygon_illuminance(p, n, sq, 7.0)),
        (PolyhedronLight(box, 9.0), polyhedron_illuminance(p, n, box, 9.0)),
    ]
    for light, want in pairs:
        np.testing.assert_array_equal(light.illuminance(p, n), want)
