"""Convex polyhedra and polygons."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from helpers import unchecked

from nishita_jax.geometry import (
    ConvexPolyhedron,
    GeometryError,
    box_polyhedron,
    clip_polygon,
    hull_polyhedron,
    points_inside,
    polygon_area,
    polygon_is_convex,
    polygon_normal,
    segments_blocked,
)


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def check_polyhedron(p: ConvexPolyhedron):
    c = p.centroid
    # outward normals: the centroid is inside every face plane
    assert np.all(p.planes[:, :3] @ c + p.planes[:, 3] < 0)
    # every vertex of a face lies on its plane, and faces run CCW seen from outside
    for k, f in enumerate(p.faces):
        v = p.vertices[f]
        assert np.allclose(v @ p.planes[k, :3] + p.planes[k, 3], 0, atol=1e-9 * np.ptp(p.vertices).max())
        assert polygon_normal(v) @ p.planes[k, :3] > 0.999999
    # Euler: V - E + F = 2
    assert len(p.vertices) - len(p.edges) + len(p.faces) == 2


def test_box():
    b = box_polyhedron([0, 0, 0], [1, 2, 3])
    check_polyhedron(b)
    assert b.volume() == pytest.approx(6.0)
    assert b.face_areas().sum() == pytest.approx(22.0)
    assert np.allclose(b.normals, [[-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1]])


def test_degenerate_box_refused():
    with pytest.raises(GeometryError):
        box_polyhedron([0, 0, 0], [1, 0, 1])


def test_hull_merges_coplanar_triangles(rng):
    b = box_polyhedron([0, 0, 0], [1, 2, 3])
    extra = np.array([[0.5, 1.0, 0.0], [0.5, 0.0, 1.5], [1.0, 1.0, 1.0]])  # points on faces
    h = hull_polyhedron(np.concatenate([b.vertices, extra, b.vertices.mean(axis=0, keepdims=True)]))
    check_polyhedron(h)
    assert len(h.faces) == 6 and len(h.vertices) == 8
    assert h.volume() == pytest.approx(6.0)


@given(st.integers(min_value=0, max_value=10_000))
def test_random_hulls_are_consistent(seed):
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(rng.integers(4, 40), 3)) * rng.uniform(1e-3, 1e3)
    h = hull_polyhedron(pts)
    check_polyhedron(h)
    from scipy.spatial import ConvexHull

    assert h.volume() == pytest.approx(ConvexHull(pts).volume, rel=1e-9)
    # rigid motion and scaling move the hull with the points
    R, t, s = random_rotation(rng), rng.normal(size=3), 7.5
    moved = hull_polyhedron(s * pts @ R.T + t)
    assert moved.volume() == pytest.approx(s**3 * h.volume(), rel=1e-9)


def test_flat_points_refused():
    with pytest.raises(GeometryError):
        hull_polyhedron(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float))
    with pytest.raises(GeometryError):
        hull_polyhedron(np.zeros((5, 3)))


def test_polygon_utilities():
    sq = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]], float)
    assert polygon_area(sq) == pytest.approx(2.0)
    assert np.allclose(polygon_normal(sq), [0, 0, 1])
    assert np.allclose(polygon_normal(sq[::-1]), [0, 0, -1])
    assert polygon_is_convex(sq)
    dart = np.array([[0, 0, 0], [2, 0, 0], [1, 0.2, 0], [1, 1, 0]], float)
    assert not polygon_is_convex(dart)
    half = clip_polygon(sq, np.array([1.0, 0, 0, -1.0]))  # keep x <= 1
    assert polygon_area(half) == pytest.approx(1.0)
    assert clip_polygon(sq, np.array([1.0, 0, 0, 5.0])) is None


def test_inside_and_segments():
    b = box_polyhedron([0, 0, 0], [1, 1, 1])
    assert list(points_inside(np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5], [1.0, 0.5, 0.5]]), b.planes)) == [True, False, False]
    starts = np.array([[-1, 0.5, 0.5], [-1, 0.5, 0.5], [0, 0.5, 1.0], [1, 0.5, 0.5], [-1, 2, 0.5]], float)
    ends = np.array([[2, 0.5, 0.5], [-0.1, 0.5, 0.5], [1, 0.5, 1.0], [3, 0.5, 0.5], [2, 2, 0.5]], float)
    # through, short of it, grazing the top face, starting on a face going away, missing
    assert list(segments_blocked(starts, ends, b.planes, margin=1e-9)) == [True, False, False, False, False]


def test_clipped_polyhedron():
    b = box_polyhedron([0, 0, 0], [2, 2, 2])
    half = b.clipped(np.array([0, 0, 1.0, -1.0]))  # keep z <= 1
    assert half.volume() == pytest.approx(4.0)
    assert b.clipped(np.array([0, 0, 1.0, 5.0])) is None
    assert b.clipped(np.array([0, 0, 1.0, -5.0])) is b


def test_hull_of_points_given_twice():
    # regression: the faces of a small rotated box clipped by a plane, as
    # `ConvexPolyhedron.clipped` passes them (every corner two or three
    # times); qhull made a zero-area facet through two copies of one corner
    # and the hull raised IndexError (found by test_shadows' rigid-motion test,
    # seed 598, s = 0.125)
    # the corners differ in the last digit where rounding made them so: two
    # copies of one corner are an ulp apart
    corners = np.array([
        [4.706830572853612, 5.064474600217645, -2.1605155568689725],
        [4.722944692270637, 5.030615059587521, -2.1608571175969655],
        [4.725279009214784, 5.072266086915604, -2.0625413361225773],
        [4.74139312863181, 5.038406546285479, -2.0628828968505704],
        [4.7413931286318105, 5.038406546285479, -2.0628828968505704],
        [4.786383393066376, 5.102516269519675, -2.1785205615318626],
        [4.802497512483401, 5.06865672888955, -2.1788621222598556],
        [4.804831829427548, 5.110307756217633, -2.0805463407854674],
        [4.820945948844574, 5.076448215587509, -2.0808879015134605],
    ])
    pts = corners[[0, 5, 6, 1, 5, 7, 8, 6, 0, 2, 7, 5, 7, 2, 4, 8, 2, 0, 1, 3]]
    p = hull_polyhedron(pts)
    check_polyhedron(p)
    assert len(p.vertices) == 8 and len(p.faces) == 6
    assert all(len(f) == 4 for f in p.faces)
    from scipy.spatial import ConvexHull

    assert p.volume() == pytest.approx(ConvexHull(pts).volume, rel=1e-9)


@given(st.integers(0, 2**31))
def test_hull_ignores_repeated_points(seed):
    rng = np.random.default_rng(seed)
    box = box_polyhedron([0, 0, 0], rng.uniform(0.01, 10, 3)).transformed(random_rotation(rng), rng.uniform(-5, 5, 3))
    once = hull_polyhedron(box.vertices)
    twice = hull_polyhedron(np.concatenate([box.vertices, box.vertices[::-1], box.vertices[:3]]))
    check_polyhedron(twice)
    assert len(twice.vertices) == 8 and len(twice.faces) == 6
    assert twice.volume() == pytest.approx(once.volume(), rel=1e-12)


# --------------------------------------------------------------------------
# the one Sutherland-Hodgman (`_polyclip.clip_by_values`) and its entries
# --------------------------------------------------------------------------


def _reference_clip(poly, plane_values):
    """Sutherland-Hodgman written out, one polygon, for comparison."""
    out = []
    m = len(poly)
    for i in range(m):
        j = (i + 1) % m
        si, sj = plane_values[i], plane_values[j]
        if si <= 0.0:
            out.append(poly[i])
        if (si < 0.0 < sj) or (sj < 0.0 < si):
            out.append(poly[i] + si / (si - sj) * (poly[j] - poly[i]))
    return np.array(out) if len(out) >= 3 else None


@given(st.integers(0, 2**31 - 1))
def test_one_clipper_in_2d_and_3d(seed):
    """clip_halfplane (2-D), clip_halfspace (3-D) and geometry.clip_polygon give the same
    polygon, vertex for vertex, as a polygon lying in z = 0 is clipped by a vertical plane:
    the core sees only the plane's values at the vertices (bit for bit given the same
    values; each entry computes them its own way, so across entries to rounding)."""
    from nishita_jax._polyclip import clip_by_values, clip_halfplane, clip_halfspace, pad_polygons

    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * np.pi, rng.integers(3, 9)))
    poly2 = np.stack([np.cos(ang), np.sin(ang)], axis=1) * rng.uniform(0.1, 5) + rng.uniform(-3, 3, 2)
    poly3 = np.c_[poly2, np.zeros(len(poly2))]
    n = rng.normal(size=2)
    line = np.array([n[0], n[1], rng.uniform(-2, 2)])
    plane = np.array([n[0], n[1], 0.0, line[2]])
    want = _reference_clip(poly2, poly2 @ line[:2] + line[2])

    p2, c2 = clip_halfplane(*pad_polygons([poly2]), line)
    p3, c3 = clip_halfspace(*pad_polygons([poly3]), plane)
    single = clip_polygon(poly3, plane)
    assert c2[0] == c3[0] == (0 if want is None else len(want))
    if want is None:
        assert single is None and not np.any(p2) and not np.any(p3)
        return
    np.testing.assert_allclose(p2[0, : c2[0]], p3[0, : c3[0], :2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(single, p3[0, : c3[0]], rtol=0, atol=1e-12)
    np.testing.assert_allclose(p2[0, : c2[0]], want, rtol=0, atol=1e-12)
    # slots past the count repeat vertex 0 (the padding convention)
    np.testing.assert_array_equal(p2[0, c2[0]:], np.broadcast_to(p2[0, 0], p2[0, c2[0]:].shape))
    # the core itself, on the values
    values = poly2[:, 0] * line[0] + poly2[:, 1] * line[1] + line[2]  # as clip_halfplane computes them
    v, c = clip_by_values(*pad_polygons([poly2]), values[None])
    np.testing.assert_array_equal(v[0, : c[0]], p2[0, : c2[0]])


def test_clip_by_values_refuses_shapes_that_do_not_fit():
    from nishita_jax._polyclip import clip_by_values
    from nishita_jax.errors import ArgumentError

    with unchecked(), pytest.raises(ArgumentError, match="do not fit"):
        clip_by_values(np.zeros((2, 4, 2)), np.array([4, 4]), np.zeros((2, 3)))


def test_inside_polygon_is_closed_and_measured_in_metres():
    from nishita_jax.geometry import inside_polygon

    sq = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]], float)
    pts = np.array([[1, 0.5, 0], [2, 1, 0], [2 + 1e-7, 0.5, 0], [2 + 1e-5, 0.5, 0], [-1, 0.5, 0]], float)
    assert list(inside_polygon(pts, sq, np.array([0, 0, 1.0]), 1e-6)) == [True, True, True, False, False]
