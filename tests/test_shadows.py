"""Shadows for direct light against independent references.

The references share no code with the package beyond the data types:

* area sources: the visible part of the source is built with shapely in the
  source's plane (the source, clipped to the receiver's horizon, minus the
  union of the occluders' projections; each projection is the 2-D hull of the
  central projection from the receiver of the vertices of the occluder cut to
  the slab between the receiver's depth and the source, found by brute-force
  vertex enumeration), triangulated, and cos cos / r^2 is integrated over it
  by collapsed Gauss-Legendre on each triangle, subdivided near the receiver;
* a coarse Monte Carlo with exact ray-versus-convex tests, at its own error;
* linear sources: the visibility of the tube is bisected to its jumps and the
  integrand I sin(psi) cos(theta) / r^2 is summed by Gauss-Legendre;
* point sources: the same ray-versus-convex test.
"""

from __future__ import annotations

import itertools
import os

import numpy as np
import pytest
from helpers import unchecked
import shapely
from hypothesis import given, settings, strategies as st
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation
from shapely.geometry import MultiPoint, Polygon
from shapely.ops import unary_union

from nishita_jax.errors import ArgumentError
from nishita_jax._tolerance import TOL
from nishita_jax.geometry import box_polyhedron, hull_polyhedron
from nishita_jax.scene import AreaLight, IESPointLight, LinearLight, PointLight, PolyhedronLight
from nishita_jax.lights import DirectResult, direct_illuminance
from nishita_jax.volumes import classify_points, shadow_volumes

REL = 1e-6
SCALE = 10.0
UP = np.array([0.0, 0.0, 1.0])

# ---------------------------------------------------------------- references


def _planes_of(vertices):
    """Outward unit planes (F, 4) of the hull of `vertices`, by qhull."""
    hull = ConvexHull(vertices)
    return hull.equations.copy()


def _box_vertices(lo, hi):
    return np.array(list(itertools.product(*zip(lo, hi))), dtype=float)


def _ref_frame(src):
    v = np.asarray(src, float)
    n = np.zeros(3)
    for i in range(len(v)):
        n += np.cross(v[i], v[(i + 1) % len(v)])
    n /= np.linalg.norm(n)
    e1 = v[1] - v[0]
    e1 /= np.linalg.norm(e1)
    return v[0], e1, np.cross(n, e1), n


def _ref_vertices(planes, tol=1e-11):
    """Vertices of {x : planes . x <= 0} by trying every triple of planes."""
    pts = []
    for i, j, k in itertools.combinations(range(len(planes)), 3):
        a = planes[[i, j, k], :3]
        if abs(np.linalg.det(a)) < 1e-12:
            continue
        x = np.linalg.solve(a, -planes[[i, j, k], 3])
        if np.all(planes[:, :3] @ x + planes[:, 3] <= tol * (1.0 + np.abs(x).max())):
            pts.append(x)
    return np.array(pts).reshape(-1, 3)


def _ref_visible(p, n_p, src, solids):
    o, e1, e2, ns = _ref_frame(src)
    to2 = lambda q: np.stack([(q - o) @ e1, (q - o) @ e2], axis=-1)
    region = Polygon(to2(np.asarray(src, float)))
    depth = (p - o) @ ns
    a, b, c = n_p @ e1, n_p @ e2, n_p @ (o - p)  # horizon: a u + b v + c >= 0
    big = 1e3
    g = np.hypot(a, b)
    if abs(c) > 0.1 * big * g:  # the horizon's line passes far from the source
        if c < 0:
            return Polygon(), (o, e1, e2, ns)
    else:
        nrm, c = np.array([a, b]) / g, c / g
        t = np.array([-nrm[1], nrm[0]])
        foot = -c * nrm
        region = region.intersection(Polygon([foot + big * t, foot + big * (t + nrm), foot - big * (t - nrm), foot - big * t]))
    blocks = []
    # cut the occluder a hair short of the receiver's depth: what lies beyond
    # projects farther than 1e5 times the receiver's distance, off the source
    slab = np.array([np.r_[-ns, ns @ o], np.r_[ns, -(ns @ o) - depth * (1.0 - 1e-5)]])
    for planes in solids:
        v = _ref_vertices(np.concatenate([planes, slab]))
        if len(v) < 3:
            continue
        q = p + (v - p) * (depth / (depth - (v - o) @ ns))[:, None]
        hull = MultiPoint([tuple(x) for x in to2(q)]).convex_hull
        if hull.area > 0:
            blocks.append(hull)
    if blocks:
        region = region.difference(unary_union(blocks))
    return region, (o, e1, e2, ns)


def _duffy_rule(order):
    x, w = np.polynomial.legendre.leggauss(order)
    x, w = 0.5 * (x + 1), 0.5 * w
    u, v = np.meshgrid(x, x, indexing="ij")
    wu, wv = np.meshgrid(w, w, indexing="ij")
    return u.ravel(), ((1 - u) * v).ravel(), (wu * wv * (1 - u)).ravel()


_RULE = _duffy_rule(16)


def _ref_integrate(region, frame, p, n_p, luminance):
    o, e1, e2, ns = frame
    if region.is_empty or region.area == 0.0:
        return 0.0
    s, t, w = _RULE
    total = 0.0
    stack = [np.array(tri.exterior.coords)[:3] for tri in shapely.constrained_delaunay_triangles(region).geoms]
    while stack:
        t2 = stack.pop()
        t3 = o + t2[:, :1] * e1 + t2[:, 1:] * e2
        diam = max(np.linalg.norm(t3[i] - t3[j]) for i, j in ((0, 1), (1, 2), (0, 2)))
        if diam > 0.3 * np.linalg.norm(t3.mean(axis=0) - p):
            m01, m12, m02 = (t2[0] + t2[1]) / 2, (t2[1] + t2[2]) / 2, (t2[0] + t2[2]) / 2
            stack += [np.array(x) for x in ([t2[0], m01, m02], [m01, t2[1], m12], [m02, m12, t2[2]], [m01, m12, m02])]
            continue
        a, b = t3[1] - t3[0], t3[2] - t3[0]
        q = t3[0] + s[:, None] * a + t[:, None] * b
        d = q - p
        r2 = np.einsum("ij,ij->i", d, d)
        f = np.maximum(d @ n_p, 0.0) * np.maximum(-d @ ns, 0.0) / r2**2
        total += np.linalg.norm(np.cross(a, b)) * (w @ f)
    return luminance * total


def ref_area(p, n_p, src, solids, luminance):
    """Illuminance at p from the part of polygon `src` that no solid (planes) hides."""
    p = np.asarray(p, float)
    n_p = np.asarray(n_p, float) / np.linalg.norm(n_p)
    region, frame = _ref_visible(p, n_p, src, solids)
    return _ref_integrate(region, frame, p, n_p, luminance)


def ref_blocked(p, q, planes, eps=1e-12):
    """(M,) bool: the open segments p -> q[i] pass through the interior of the convex solid."""
    q = np.atleast_2d(q)
    n, d = planes[:, :3], planes[:, 3] + eps
    num = -(p @ n.T + d)  # > 0 where p is inside the plane
    den = (q - p) @ n.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num[None, :] / den
    t_in = np.where(den < 0, t, -np.inf).max(axis=1)
    t_out = np.where(den > 0, t, np.inf).min(axis=1)
    never = ((den == 0) & (num[None, :] <= 0)).any(axis=1)
    return (np.maximum(t_in, 0.0) < np.minimum(t_out, 1.0)) & ~never


def ref_mc_area(p, n_p, src, solids, luminance, n=40000, seed=1):
    rng = np.random.default_rng(seed)
    src = np.asarray(src, float)
    tris = np.array([(src[0], src[i], src[i + 1]) for i in range(1, len(src) - 1)])
    areas = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    which = rng.choice(len(tris), size=n, p=areas / areas.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    tw = tris[which]
    q = tw[:, 0] + u[:, None] * (tw[:, 1] - tw[:, 0]) + v[:, None] * (tw[:, 2] - tw[:, 0])
    ns = _ref_frame(src)[3]
    n_p = np.asarray(n_p, float) / np.linalg.norm(n_p)
    d = q - p
    r2 = np.einsum("ij,ij->i", d, d)
    f = np.maximum(d @ n_p, 0) * np.maximum(-d @ ns, 0) / r2**2
    seen = ~np.any([ref_blocked(p, q, s) for s in solids], axis=0)
    g = luminance * areas.sum() * f * seen
    return g.mean(), g.std() / np.sqrt(n)


def ref_linear(p, n_p, start, end, intensity, solids, grid=2001):
    p = np.asarray(p, float)
    n_p = np.asarray(n_p, float) / np.linalg.norm(n_p)
    length = np.linalg.norm(end - start)
    axis = (end - start) / length

    def seen(t):
        q = start + np.atleast_1d(t)[:, None] * (end - start)
        return ~np.any([np.zeros(len(q), dtype=bool)] + [ref_blocked(p, q, s) for s in solids], axis=0)

    ts = np.linspace(0.0, 1.0, grid)
    v = seen(ts)
    cuts = [0.0]
    for i in np.flatnonzero(v[1:] != v[:-1]):
        a, b = ts[i], ts[i + 1]
        for _ in range(60):
            m = 0.5 * (a + b)
            a, b = (m, b) if seen(m)[0] == v[i] else (a, m)
        cuts.append(0.5 * (a + b))
    # the horizon is a kink of the integrand: a cut too
    across = n_p @ (end - start)
    if across != 0.0 and 0.0 < -(n_p @ (start - p)) / across < 1.0:
        cuts.append(-(n_p @ (start - p)) / across)
    cuts = sorted(cuts + [1.0])
    x, w = np.polynomial.legendre.leggauss(30)
    total = 0.0
    for a, b in zip(cuts[:-1], cuts[1:]):
        if b <= a or not seen(0.5 * (a + b))[0]:
            continue
        edges = np.linspace(a, b, 33)
        t = (edges[:-1, None] + (edges[1:] - edges[:-1])[:, None] * 0.5 * (x + 1)).ravel()
        ww = ((edges[1:] - edges[:-1])[:, None] * 0.5 * w).ravel()
        d = start + t[:, None] * (end - start) - p
        r = np.linalg.norm(d, axis=1)
        sin_psi = np.linalg.norm(np.cross(axis, d), axis=1) / r
        total += ww @ (intensity * sin_psi * np.maximum(d @ n_p, 0.0) / r**3) * length
    return total


# ---------------------------------------------------------------- scenes


def ceiling_lamp(x0, x1, y0, y1, z=2.9):
    """A rectangle on the ceiling, emitting downwards."""
    return np.array([[x0, y0, z], [x0, y1, z], [x1, y1, z], [x1, y0, z]], dtype=float)


def run_area(src, boxes, points, normals, luminance=1000.0, owner=None, scale=SCALE):
    points = np.asarray(points, float)
    normals = np.broadcast_to(np.asarray(normals, float), points.shape).copy()
    lamp = AreaLight(np.asarray(src, float), luminance)
    solids = [box_polyhedron(lo, hi) for lo, hi in boxes]
    res = direct_illuminance(points, normals, [lamp], solids, owner=owner, length_scale=scale)
    free = lamp.illuminance(points, normals)
    planes = [_planes_of(_box_vertices(lo, hi)) for lo, hi in boxes]
    ref = np.array(
        [
            ref_area(points[i], normals[i], src, [pl for k, pl in enumerate(planes) if owner is None or owner[i] != k], luminance)
            for i in range(len(points))
        ]
    )
    return res, free, ref


def assert_close(e, ref, free, rel=REL):
    err = np.abs(e - ref)
    bad = err > rel * ref + 1e-9 * free
    assert not bad.any(), (np.flatnonzero(bad), e[bad], ref[bad])


def assert_classes_exact(res, free):
    """Umbra points are 0, lit points are bitwise the unoccluded value."""
    e = res.per_light[0]
    assert np.all(np.isfinite(e))
    assert np.all(e >= 0.0) and np.all(e <= free * (1 + 1e-12) + 1e-300)
    assert res.lit[0] + res.umbra[0] + res.penumbra[0] + res.skipped[0] == len(e)


DESK = ([1.0, 1.0, 0.0], [2.6, 1.8, 0.72])
LAMP = ceiling_lamp(1.5, 2.5, 1.2, 1.8)


def test_desk_under_ceiling_lamp_penumbra_band(rng):
    x = np.linspace(0.2, 3.4, 17)
    y = np.linspace(0.3, 2.5, 12)
    pts = np.array([[a, b, 0.0] for a in x for b in y])
    res, free, ref = run_area(LAMP, [DESK], pts, UP)
    assert_close(res.total, ref, free)
    assert_classes_exact(res, free)
    assert res.lit[0] > 0 and res.umbra[0] > 0 and res.penumbra[0] > 0
    vol = shadow_volumes(LAMP, [box_polyhedron(*DESK)], reach=10.0, length_scale=SCALE)
    umbra, near = classify_points(pts, vol, np.full(len(pts), -1), TOL.ray_offset * SCALE)
    lit = ~near.any(axis=1)
    assert np.all(res.total[umbra] == 0.0)
    assert np.array_equal(res.total[lit], free[lit])
    # the points that took the exact path really are in the penumbra
    go = ~umbra & ~lit
    assert np.all((ref[go] > 0) | (free[go] > 0))


def test_monte_carlo_sanity():
    boxes = [DESK, ([1.6, 1.3, 0.72], [2.1, 1.5, 1.2])]
    planes = [_planes_of(_box_vertices(*b)) for b in boxes]
    pts = np.array([[2.918, 1.87, 0.0], [0.54, 1.321, 0.0], [2.742, 1.095, 0.0]])
    res, free, ref = run_area(LAMP, boxes, pts, UP)
    for i, p in enumerate(pts):
        mc, sigma = ref_mc_area(p, UP, LAMP, planes, 1000.0)
        assert 0 < res.total[i] < free[i]
        assert abs(res.total[i] - mc) < 5 * sigma, (i, res.total[i], mc, sigma)


def test_overlapping_occluders(rng):
    boxes = [DESK, ([1.6, 1.3, 0.72], [2.1, 1.5, 1.2]), ([2.0, 0.5, 1.4], [2.4, 2.2, 1.6])]
    pts = np.c_[rng.uniform(0.5, 3.5, 40), rng.uniform(0.3, 2.7, 40), np.zeros(40)]
    res, free, ref = run_area(LAMP, boxes, pts, UP)
    assert_close(res.total, ref, free)
    assert_classes_exact(res, free)
    # on the desk top, the monitor and the shelf shade it; the desk itself never does
    top = np.c_[rng.uniform(1.0, 2.6, 25), rng.uniform(1.0, 1.8, 25), np.full(25, 0.72)]
    res, free, ref = run_area(LAMP, boxes, top, UP, owner=np.zeros(25, dtype=np.int64))
    assert_close(res.total, ref, free)
    assert res.penumbra[0] > 0


def test_occluder_straddling_the_horizon(rng):
    n = np.array([1.0, 0.3, 0.8]) / np.linalg.norm([1.0, 0.3, 0.8])
    box = ([1.8, 1.0, 0.3], [2.6, 1.8, 1.5])
    pts = np.c_[rng.uniform(0.5, 3.5, 30), rng.uniform(0.3, 2.7, 30), rng.uniform(0.0, 1.0, 30)]
    corners = _box_vertices(*box)
    straddle = np.array([np.ptp(np.sign((corners - p) @ n)) == 2 for p in pts])
    res, free, ref = run_area(LAMP, [box], pts, n)
    assert_close(res.total, ref, free)
    assert_classes_exact(res, free)
    exact = (res.total > 0) & (res.total < free)
    assert np.any(straddle & exact)


def test_source_partly_below_the_horizon(rng):
    # receivers facing +x at x = 2.2 see only the part x > 2.2 of the lamp
    pts = np.c_[np.full(30, 2.2), rng.uniform(0.5, 2.5, 30), rng.uniform(0.2, 2.6, 30)]
    boxes = [([2.3, 1.3, 1.9], [2.7, 1.6, 2.3]), ([2.25, 0.5, 0.0], [2.5, 2.5, 0.8])]
    res, free, ref = run_area(LAMP, boxes, pts, [1.0, 0.0, 0.0])
    assert_close(res.total, ref, free)
    assert_classes_exact(res, free)
    assert res.penumbra[0] > 10


def test_tall_bookcase_beside_the_point(rng):
    # the bookcase reaches to (floor) and past (desk top) the receiver's depth
    bookcase = ([3.2, 0.2, 0.0], [3.6, 2.8, 2.2])
    pts = np.c_[rng.uniform(2.0, 3.19, 30), rng.uniform(0.3, 2.7, 30), np.where(rng.random(30) < 0.5, 0.0, 0.72)]
    res, free, ref = run_area(ceiling_lamp(3.3, 4.3, 1.0, 2.0), [bookcase], pts, UP)
    assert_close(res.total, ref, free)
    assert_classes_exact(res, free)
    assert res.penumbra[0] > 10 and res.lit[0] == 0


_YS = np.linspace(0.2, 2.8, 14)
_GRID = np.array([[x, y, 0.0] for x in np.linspace(0.5, 3.0, 11) for y in np.linspace(0.6, 2.4, 10)])
_ON_X2 = np.c_[np.full(len(_YS), 2.0), _YS, np.zeros(len(_YS))]
_FOOTPRINT = np.array(
    [[2.6, y, 0.0] for y in np.linspace(0.8, 2.0, 13)]
    + [[x, 1.8, 0.0] for x in np.linspace(0.8, 2.8, 11)]
    + [[1.7, 1.4, 0.0], [2.6, 1.8, 0.0], [1.0, 1.0, 0.0]]
)
_WALL = np.array([[0.0, y, z] for y in np.linspace(0.4, 2.4, 6) for z in (0.0, 0.3, 0.72, 1.0, 2.0)])

COINCIDENT = {
    # a lamp edge in line with a desk edge, seen from points on that line
    "lamp-edge-on-desk-edge": (ceiling_lamp(1.0, 2.0, 1.2, 1.8), [([1.0, 1.0, 0.0], [2.0, 1.8, 0.72])], np.r_[_ON_X2, _GRID], UP),
    "lamp-beside-desk-edge": (ceiling_lamp(2.0, 3.0, 1.2, 1.8), [([1.0, 1.0, 0.0], [2.0, 1.8, 0.72])], _ON_X2, UP),
    # two desks sharing a face: their blocked regions share an edge, from opposite sides
    "abutting-desks": (LAMP, [([1.0, 1.0, 0.0], [2.0, 1.8, 0.72]), ([2.0, 1.0, 0.0], [3.0, 1.8, 0.72])], np.r_[_ON_X2, _GRID], UP),
    # two desks with the same x extent: their blocked regions share a line, on one side
    "aligned-desks": (ceiling_lamp(1.5, 2.5, 0.8, 2.2), [([1.0, 0.5, 0.0], [2.0, 1.2, 0.72]), ([1.0, 1.6, 0.0], [2.0, 2.3, 0.72])], np.r_[_ON_X2, _GRID], UP),
    # a box standing on the desk with the same footprint
    "stacked": (LAMP, [([1.0, 1.0, 0.0], [2.0, 1.8, 0.72]), ([1.0, 1.0, 0.72], [2.0, 1.8, 1.0])], np.r_[_ON_X2, _GRID], UP),
    # floor points on the desk's bottom edges and corners: the desk touches them
    "floor-under-desk-edge": (ceiling_lamp(1.5, 3.0, 1.2, 2.0), [DESK], _FOOTPRINT, UP),
    # wall points at desk height, desk against the wall, lamp against the wall
    "wall-at-desk-height": (ceiling_lamp(0.0, 1.0, 1.0, 2.0), [([0.0, 1.0, 0.0], [1.0, 1.8, 0.72])], _WALL, [1.0, 0.0, 0.0]),
    # a bookcase against the wall beside the lamp: the horizon's line is a silhouette line
    "wall-bookcase": (ceiling_lamp(0.0, 0.6, 1.0, 2.0), [([0.0, 2.0, 0.0], [0.4, 2.8, 2.9])], _WALL, [1.0, 0.0, 0.0]),
}


@pytest.mark.parametrize("name", sorted(COINCIDENT))
def test_coincident_boundaries(name):
    src, boxes, pts, normal = COINCIDENT[name]
    res, free, ref = run_area(src, boxes, pts, normal)
    assert_close(res.total, ref, free)
    assert_classes_exact(res, free)
    assert res.penumbra[0] > 0


def test_coincident_values_pinned():
    # exact values at points on the aligned line x = 2: from the reference, and
    # by symmetry the abutting desks hide exactly the lamp's half x < 2 plus its
    # half x > 2 seen under the far desk
    src = ceiling_lamp(1.0, 2.0, 1.2, 1.8)
    pts = np.array([[2.0, 1.4, 0.0], [2.0, 2.4, 0.0], [2.0, 0.2, 0.0]])
    res = direct_illuminance(pts, np.tile(UP, (3, 1)), [AreaLight(src, 1000.0)], [box_polyhedron([1.0, 1.0, 0.0], [2.0, 1.8, 0.72])], length_scale=SCALE)
    # under the desk's edge line, every ray to the lamp (x <= 2) enters the desk
    assert res.total[0] == 0.0
    planes = [_planes_of(_box_vertices([1.0, 1.0, 0.0], [2.0, 1.8, 0.72]))]
    for i in (1, 2):
        assert abs(res.total[i] - ref_area(pts[i], UP, src, planes, 1000.0)) < 1e-9 * res.total[i]


def test_results_do_not_depend_on_the_length_scale(rng):
    # regression: a closure tolerance in the cuts once lengthened every piece by
    # tol / sin(angle), an error proportional to the length scale
    pts = np.c_[rng.uniform(0.5, 3.5, 30), rng.uniform(0.3, 2.7, 30), np.zeros(30)]
    lamp = AreaLight(LAMP, 1000.0)
    desk = [box_polyhedron(*DESK), box_polyhedron([1.6, 1.3, 0.72], [2.1, 1.5, 1.2])]
    e = [direct_illuminance(pts, np.tile(UP, (30, 1)), [lamp], desk, length_scale=s).total for s in (1.0, 10.0, 1000.0)]
    assert np.allclose(e[0], e[1], rtol=1e-10, atol=0) and np.allclose(e[0], e[2], rtol=1e-9, atol=0)


def test_window_and_rotated_occluders(rng):
    # a vertical window (emitting -x) and a desk turned about z and tilted
    window = np.array([[8.0, 1.5, 1.0], [8.0, 1.5, 2.2], [8.0, 4.5, 2.2], [8.0, 4.5, 1.0]])
    rot = Rotation.from_euler("zx", [25.0, 8.0], degrees=True)
    corners = rot.apply(_box_vertices([-0.8, -0.4, -0.36], [0.8, 0.4, 0.36])) + [6.0, 3.0, 0.9]
    solid = hull_polyhedron(corners)
    pts = np.c_[rng.uniform(3.0, 7.9, 30), rng.uniform(0.5, 5.5, 30), np.zeros(30)]
    normals = np.tile(UP, (30, 1))
    lamp = AreaLight(window, 500.0)
    res = direct_illuminance(pts, normals, [lamp], [solid], length_scale=SCALE)
    free = lamp.illuminance(pts, normals)
    ref = np.array([ref_area(p, UP, window, [_planes_of(corners)], 500.0) for p in pts])
    assert_close(res.total, ref, free)
    assert res.penumbra[0] > 3 and res.skipped[0] == 0


def test_polyhedron_source(rng):
    lo, hi = np.array([1.8, 1.2, 2.4]), np.array([2.3, 1.7, 2.7])
    light = PolyhedronLight(box_polyhedron(lo, hi), 800.0)
    boxes = [DESK, ([3.0, 0.5, 0.0], [3.3, 2.5, 2.0])]
    pts = np.r_[
        np.c_[rng.uniform(0.3, 3.7, 20), rng.uniform(0.3, 2.7, 20), np.zeros(20)],
        np.c_[np.full(10, 2.9), rng.uniform(0.3, 2.7, 10), rng.uniform(0.1, 2.5, 10)],
    ]
    normals = np.r_[np.tile(UP, (20, 1)), np.tile([1.0, 0.0, 0.0], (10, 1))]
    normals[20:] *= -1  # the wall points face -x, towards the lamp
    solids = [box_polyhedron(*b) for b in boxes]
    res = direct_illuminance(pts, normals, [light], solids, length_scale=SCALE)
    free = light.illuminance(pts, normals)
    planes = [_planes_of(_box_vertices(*b)) for b in boxes]
    # the box's faces, counter-clockwise seen from outside, written out here
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    faces = [
        [[x0, y0, z0], [x0, y0, z1], [x0, y1, z1], [x0, y1, z0]],
        [[x1, y0, z0], [x1, y1, z0], [x1, y1, z1], [x1, y0, z1]],
        [[x0, y0, z0], [x1, y0, z0], [x1, y0, z1], [x0, y0, z1]],
        [[x0, y1, z0], [x0, y1, z1], [x1, y1, z1], [x1, y1, z0]],
        [[x0, y0, z0], [x0, y1, z0], [x1, y1, z0], [x1, y0, z0]],
        [[x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]],
    ]
    ref = np.zeros(len(pts))
    for f in faces:
        f = np.array(f, dtype=float)
        n = _ref_frame(f)[3]
        for i, p in enumerate(pts):
            if (p - f.mean(axis=0)) @ n > 0:
                ref[i] += ref_area(p, normals[i], f, planes, 800.0)
    assert_close(res.total, ref, free)
    assert res.penumbra[0] > 2 and res.lit[0] > 5 and res.umbra[0] > 0
    assert np.array_equal(res.total == free, (res.total == free) & (free > 0) | (free == 0))


def test_linear_source(rng):
    boxes = [DESK, ([1.6, 1.3, 0.72], [2.1, 1.5, 1.2]), ([3.2, 0.2, 0.0], [3.6, 2.8, 2.2])]
    tube = LinearLight(np.array([1.2, 0.6, 2.9]), np.array([2.8, 2.4, 2.9]), 250.0)
    pts = np.c_[rng.uniform(0.5, 3.19, 40), rng.uniform(0.3, 2.7, 40), np.zeros(40)]
    normals = np.tile(UP, (40, 1))
    res = direct_illuminance(pts, normals, [tube], [box_polyhedron(*b) for b in boxes], length_scale=SCALE)
    free = tube.illuminance(pts, normals)
    planes = [_planes_of(_box_vertices(*b)) for b in boxes]
    ref = np.array([ref_linear(p, UP, tube.start, tube.end, 250.0, planes) for p in pts])
    assert_close(res.total, ref, free)
    assert_classes_exact(res, free)
    assert res.lit[0] > 0 and res.umbra[0] > 0 and res.penumbra[0] > 0
    vol = shadow_volumes(np.stack([tube.start, tube.end]), [box_polyhedron(*b) for b in boxes], reach=10.0, length_scale=SCALE, planar=False)
    umbra, near = classify_points(pts, vol, np.full(40, -1), TOL.ray_offset * SCALE)
    assert np.all(res.total[umbra] == 0.0)
    lit = ~near.any(axis=1)
    assert np.array_equal(res.total[lit], free[lit])


def test_linear_source_on_faces_and_tilted(rng):
    # desk-top points (owner) under a tube whose shadow the monitor casts, and
    # tilted wall points beside a bookcase
    boxes = [DESK, ([1.6, 1.3, 0.72], [2.1, 1.5, 1.2]), ([3.2, 0.2, 0.0], [3.6, 2.8, 2.2])]
    tube = LinearLight(np.array([1.0, 1.4, 2.9]), np.array([3.0, 1.4, 2.9]), 100.0)
    top = np.c_[rng.uniform(1.0, 2.6, 20), rng.uniform(1.0, 1.8, 20), np.full(20, 0.72)]
    n = np.array([-1.0, 0.2, 0.5]) / np.linalg.norm([-1.0, 0.2, 0.5])
    side = np.c_[np.full(10, 3.2), rng.uniform(0.2, 2.8, 10), rng.uniform(0.0, 2.2, 10)]
    pts = np.r_[top, side]
    normals = np.r_[np.tile(UP, (20, 1)), np.tile(n, (10, 1))]
    owner = np.r_[np.zeros(20, dtype=np.int64), np.full(10, 2)]
    res = direct_illuminance(pts, normals, [tube], [box_polyhedron(*b) for b in boxes], owner=owner, length_scale=SCALE)
    free = tube.illuminance(pts, normals)
    planes = [_planes_of(_box_vertices(*b)) for b in boxes]
    ref = np.array([ref_linear(p, normals[i], tube.start, tube.end, 100.0, [pl for k, pl in enumerate(planes) if k != owner[i]]) for i, p in enumerate(pts)])
    assert_close(res.total, ref, free)
    assert res.penumbra[0] > 0


def test_point_sources_binary(rng):
    boxes = [DESK, ([1.6, 1.3, 0.72], [2.1, 1.5, 1.2]), ([3.2, 0.2, 0.0], [3.6, 2.8, 2.2])]
    solids = [box_polyhedron(*b) for b in boxes]
    planes = [_planes_of(_box_vertices(*b)) for b in boxes]
    pts = np.r_[np.c_[rng.uniform(0.5, 4.0, 200), rng.uniform(0.3, 2.7, 200), np.zeros(200)], _FOOTPRINT]
    normals = np.tile(UP, (len(pts), 1))
    light = PointLight(np.array([2.0, 1.5, 2.9]), 800.0)
    res = direct_illuminance(pts, normals, [light], solids, length_scale=SCALE)
    free = light.illuminance(pts, normals)
    blocked = np.any([ref_blocked(light.position, pts, pl, eps=1e-9) for pl in planes], axis=0)
    assert np.array_equal(res.total, np.where(blocked, 0.0, free))
    assert res.umbra[0] == blocked.sum() > 0 and res.penumbra[0] == 0
    # points on the desk's faces, shadowed by the monitor only
    top = np.c_[rng.uniform(1.0, 2.6, 50), rng.uniform(1.0, 1.8, 50), np.full(50, 0.72)]
    res = direct_illuminance(top, np.tile(UP, (50, 1)), [light], solids, owner=np.zeros(50, dtype=np.int64), length_scale=SCALE)
    blocked = ref_blocked(light.position, top, planes[1], eps=1e-9)
    assert np.array_equal(res.total == 0.0, blocked) and blocked.any()


def test_ies_point_source_shadows(rng):
    from nishita_jax.ies import load_ies

    path = os.path.join(os.path.dirname(__file__), "..", "nishita_jax", "examples", "downlight.ies")
    phot = load_ies(path)
    light = IESPointLight(np.array([2.0, 1.5, 2.9]), phot, np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]), phot.factor)
    pts = np.c_[rng.uniform(0.5, 3.5, 100), rng.uniform(0.3, 2.7, 100), np.zeros(100)]
    normals = np.tile(UP, (100, 1))
    res = direct_illuminance(pts, normals, [light], [box_polyhedron(*DESK)], length_scale=SCALE)
    free = light.illuminance(pts, normals)
    blocked = ref_blocked(light.position, pts, _planes_of(_box_vertices(*DESK)), eps=1e-9)
    assert np.array_equal(res.total, np.where(blocked, 0.0, free)) and blocked.any() and (free[~blocked] > 0).any()


def test_own_solid_never_shadows_its_points(rng):
    # points on every face of a desk: with or without `owner` the desk hides
    # nothing from them (it lies behind their horizon); with owner, exactly free
    desk = box_polyhedron(*DESK)
    pts, normals = [], []
    for k in range(6):
        f = desk.face_polygon(k)
        w = rng.dirichlet(np.ones(len(f)), size=8)
        pts.append(w @ f)
        normals.append(np.tile(desk.planes[k, :3], (8, 1)))
    pts, normals = np.concatenate(pts), np.concatenate(normals)
    lights = [AreaLight(ceiling_lamp(0.5, 3.0, 0.5, 2.5), 1000.0), AreaLight(np.array([[3.5, 0.5, 0.2], [3.5, 0.5, 2.0], [3.5, 2.5, 2.0], [3.5, 2.5, 0.2]]), 300.0),
              PointLight(np.array([3.0, 0.4, 0.3]), 500.0), LinearLight(np.array([0.5, 0.5, 0.4]), np.array([3.5, 2.5, 0.4]), 100.0)]
    for light in lights:
        free = light.illuminance(pts, normals)
        own = direct_illuminance(pts, normals, [light], [desk], owner=np.zeros(len(pts), dtype=np.int64), length_scale=SCALE)
        anon = direct_illuminance(pts, normals, [light], [desk], length_scale=SCALE)
        assert np.array_equal(own.total, free) and (free > 0).sum() >= 8
        assert np.allclose(anon.total, free, rtol=1e-9, atol=1e-12 * free.max()), type(light).__name__


def test_points_touching_other_solids(rng):
    # a monitor stands on the desk: desk-top points around and on the edges of
    # its footprint, and points on the monitor's faces touching the desk top
    boxes = [DESK, ([1.6, 1.3, 0.72], [2.1, 1.5, 1.2])]
    edge = np.array([[x, 1.3, 0.72] for x in np.linspace(1.4, 2.3, 10)] + [[2.1, y, 0.72] for y in np.linspace(1.1, 1.7, 7)] + [[1.6, 1.3, 0.72], [2.1, 1.5, 0.72]])
    res, free, ref = run_area(LAMP, boxes, edge, UP, owner=np.zeros(len(edge), dtype=np.int64))
    assert_close(res.total, ref, free)
    side = np.c_[np.full(8, 2.1), np.linspace(1.3, 1.5, 8), np.linspace(0.72, 1.2, 8)]
    res, free, ref = run_area(LAMP, boxes, side, [1.0, 0.0, 0.0], owner=np.ones(8, dtype=np.int64))
    assert_close(res.total, ref, free)


def test_degenerate_points_are_finite():
    desk = box_polyhedron(*DESK)
    tube = LinearLight(np.array([1.2, 1.4, 2.9]), np.array([2.8, 1.4, 2.9]), 100.0)
    lights = [AreaLight(LAMP, 1000.0), tube, PointLight(np.array([2.0, 1.5, 2.9]), 100.0), PolyhedronLight(box_polyhedron([1.8, 1.2, 2.4], [2.3, 1.7, 2.7]), 500.0)]
    pts = np.array(
        [
            [2.0, 1.5, 2.9],  # on the lamp
            [1.5, 1.2, 2.9],  # at its corner
            [2.0, 1.4, 2.9],  # on the tube
            [2.0, 1.5, 0.3],  # inside the desk
            [1.0, 1.0, 0.0],  # the desk's corner
            [2.0, 1.5, 2.4],  # on the polyhedron source
            [2.0, 1.5, 2.5],  # inside it
            [1.8, 1.8, 0.72],  # on the desk's top edge
        ]
    )
    for normal in (UP, -UP, np.array([1.0, 0.0, 0.0])):
        res = direct_illuminance(pts, np.tile(normal, (len(pts), 1)), lights, [desk], length_scale=SCALE)
        assert np.all(np.isfinite(res.per_light)) and np.all(res.per_light >= 0.0)
    # inside the desk nothing arrives
    res = direct_illuminance(pts[3:4], UP[None], lights[:3], [desk], length_scale=SCALE)
    assert np.all(res.per_light == 0.0)


def test_shadows_off_and_bookkeeping(rng):
    pts = np.c_[rng.uniform(0.0, 4.0, 60), rng.uniform(0.0, 3.0, 60), np.zeros(60)]
    normals = np.tile(UP, (60, 1))
    normals[:10] = -UP  # facing away from every light: skipped
    lights = [AreaLight(LAMP, 1000.0), PointLight(np.array([2.0, 1.5, 2.9]), 100.0), LinearLight(np.array([1.0, 1.0, 2.9]), np.array([3.0, 2.0, 2.9]), 50.0)]
    solids = [box_polyhedron(*DESK)]
    off = direct_illuminance(pts, normals, lights, solids, length_scale=SCALE, shadows=False)
    for k, light in enumerate(lights):
        assert np.array_equal(off.per_light[k], light.illuminance(pts, normals))
    on = direct_illuminance(pts, normals, lights, solids, length_scale=SCALE)
    assert isinstance(on, DirectResult)
    assert np.array_equal(on.total, on.per_light.sum(axis=0))
    assert np.all(on.lit + on.umbra + on.penumbra + on.skipped == 60) and np.all(on.skipped >= 10)
    assert np.all(on.per_light[:, :10] == 0.0)
    assert (on.per_light <= off.per_light * (1 + 1e-12)).all() and (on.total < off.total).any()
    s = on.stats
    assert s["lit"] == on.lit.sum() and len(s["lights"]) == 3 and 0.0 < s["settled_share"] <= 1.0
    none = direct_illuminance(pts, normals, lights, [], length_scale=SCALE)
    assert np.array_equal(none.per_light, off.per_light)


def test_bad_arguments():
    pts = np.zeros((3, 3))
    nrm = np.tile(UP, (3, 1))
    lamp = [AreaLight(LAMP, 1.0)]
    desk = [box_polyhedron(*DESK)]
    with unchecked(), pytest.raises(ArgumentError, match="owner"):
        direct_illuminance(pts, nrm, lamp, desk, owner=np.array([0, 1, -1]), length_scale=1.0)
    with unchecked(), pytest.raises(ArgumentError, match="owner"):
        direct_illuminance(pts, nrm, lamp, desk, owner=np.zeros(2, dtype=int), length_scale=1.0)
    with unchecked(), pytest.raises(ArgumentError, match="owner"):
        direct_illuminance(pts, nrm, lamp, desk, owner=np.zeros(3), length_scale=1.0)
    with unchecked(), pytest.raises(ArgumentError, match="length_scale"):
        direct_illuminance(pts, nrm, lamp, desk, length_scale=0.0)
    with unchecked(), pytest.raises(ArgumentError, match="length_scale"):
        direct_illuminance(pts, nrm, lamp, desk, length_scale=float("nan"))
    with unchecked(), pytest.raises(ArgumentError, match="normals"):
        direct_illuminance(pts, nrm[:2], lamp, desk, length_scale=1.0)
    with unchecked(), pytest.raises(ArgumentError, match="zero length"):
        direct_illuminance(pts, np.zeros((3, 3)), lamp, desk, length_scale=1.0)
    with unchecked(), pytest.raises(ArgumentError, match="finite"):
        direct_illuminance(np.full((3, 3), np.nan), nrm, lamp, desk, length_scale=1.0)
    with unchecked(), pytest.raises(ArgumentError, match="light 0"):
        direct_illuminance(pts, nrm, ["lamp"], desk, length_scale=1.0)
    with unchecked(), pytest.raises(ArgumentError, match="occluder 0"):
        direct_illuminance(pts, nrm, lamp, [DESK], length_scale=1.0)
    assert issubclass(ArgumentError, ValueError)


def _sampled_seen(pts, planes, rng):
    w = rng.dirichlet(np.ones(4), size=300)
    q = np.r_[w @ LAMP, LAMP]
    return np.array([~np.any([ref_blocked(p, q, pl) for pl in planes], axis=0) for p in pts])


def test_shadow_volumes_classify_correctly(rng):
    # every point in an umbra volume has all its sampled segments to the
    # source blocked; every point outside all penumbra volumes none of them
    boxes = [DESK, ([1.6, 1.3, 0.72], [2.1, 1.5, 1.2]), ([2.6, 0.5, 2.0], [2.9, 2.2, 2.2])]
    solids = [box_polyhedron(*b) for b in boxes]
    planes = [_planes_of(_box_vertices(*b)) for b in boxes]
    pts = np.c_[rng.uniform(0.0, 4.0, 400), rng.uniform(0.0, 3.0, 400), rng.uniform(0.0, 2.8, 400)]
    vol = shadow_volumes(LAMP, solids, reach=10.0, length_scale=SCALE)
    umbra, near = classify_points(pts, vol, np.full(len(pts), -1), TOL.ray_offset * SCALE)
    lit = ~near.any(axis=1)
    assert umbra.sum() > 10 and lit.sum() > 10 and (~umbra & ~lit).sum() > 10
    assert not _sampled_seen(pts[umbra], planes, rng).any()
    assert _sampled_seen(pts[lit], planes, rng).all()
    # a point whose own solid it is never classifies against that solid
    umbra_own, near_own = classify_points(pts, vol, np.zeros(len(pts), dtype=np.int64), TOL.ray_offset * SCALE)
    assert not near_own[:, 0].any()


def _qhull_planes(points):
    """Facet planes of the points' hull by qhull, its coplanar triangles merged."""
    eq = ConvexHull(points).equations
    return eq[np.unique(np.round(eq, 7), axis=0, return_index=True)[1]]


def _same_planes(a, b, tol=1e-8):
    d = np.abs(a[:, None, :] - b[None, :, :]).max(axis=2)
    return d.min(axis=1).max() < tol and d.min(axis=0).max() < tol


@pytest.mark.parametrize("planar", [True, False])
def test_penumbra_volumes_are_the_hulls_qhull_finds(rng, planar):
    """The penumbra volume's planes from candidate normals (`polytopes.facet_planes` of
    `volumes._penumbra_directions`) are the facets qhull finds for the occluder and its copies
    stretched from each source vertex: boxes (coplanar tips in fours and eights under a square
    lamp), random hulls, solids across the lamp's plane (clipped), a tilted lamp, stretches 2-1000."""
    from nishita_jax.geometry import polygon_normal
    from nishita_jax.polytopes import facet_planes
    from nishita_jax.volumes import _penumbra_directions, _Stack

    solids = [box_polyhedron(*DESK), box_polyhedron([1.4, 1.0, 2.5], [1.9, 1.5, 3.2])]
    solids += [hull_polyhedron(rng.normal(size=(int(rng.integers(5, 12)), 3)) * rng.uniform(0.1, 0.6, 3) + [2.0, 1.5, 1.0])
               for _ in range(12)]
    tilt = Rotation.from_rotvec([0.3, -0.2, 0.1]).as_matrix()
    checked = 0
    for lamp in (LAMP, (LAMP - LAMP.mean(axis=0)) @ tilt.T + LAMP.mean(axis=0)):
        q = lamp if planar else lamp[[0, 2]]
        ns = polygon_normal(lamp)
        parts = [s.clipped(np.r_[-ns, ns @ lamp.mean(axis=0)]) if planar else s for s in solids]
        for st in _Stack.of(parts):
            stretch = np.geomspace(2.0, 1e3, len(st.index))[:, None, None, None]
            tips = q[None, :, None, :] + stretch * (st.vertices[:, None] - q[None, :, None, :])
            hulls = np.concatenate([st.vertices, tips.reshape(len(st.index), -1, 3)], axis=1)
            for hull, planes in zip(hulls, facet_planes(hulls, _penumbra_directions(q, st, planar))):
                centre, size = hull.mean(axis=0), np.abs(hull - hull.mean(axis=0)).max()
                mine = np.c_[planes[:, :3], (planes[:, 3] + planes[:, :3] @ centre) / size]
                assert _same_planes(mine, _qhull_planes((hull - centre) / size))
                checked += 1
    assert checked >= 26


def test_many_volumes_classify_as_each_alone(rng):
    """classify_points over 60 solids in products over all volumes: each point near (inside the
    penumbra planes, within the margin) and in umbra exactly where a test of each volume's own
    planes, one at a time, puts it; a point never near its own solid."""
    lo = np.c_[rng.uniform(0.0, 3.6, 60), rng.uniform(0.0, 2.6, 60), rng.uniform(0.0, 2.2, 60)]
    solids = [box_polyhedron(a, a + rng.uniform(0.05, 0.4, 3)) for a in lo]
    pts = np.c_[rng.uniform(0.0, 4.0, 3000), rng.uniform(0.0, 3.0, 3000), rng.uniform(0.0, 2.8, 3000)]
    owner = rng.integers(-1, 60, 3000)
    margin = TOL.ray_offset * SCALE
    vol = shadow_volumes(LAMP, solids, reach=10.0, length_scale=SCALE)
    umbra, near = classify_points(pts, vol, owner, margin)
    want_near = np.zeros_like(near)
    want_umbra = np.zeros_like(umbra)
    for k, part in enumerate(vol.occluders):
        if part is None:
            continue
        inside = np.all(pts @ vol.penumbra[k][:, :3].T + vol.penumbra[k][:, 3] <= margin, axis=1) & (owner != k)
        want_near[:, k] = inside
        want_umbra |= inside & np.all(pts @ vol.umbra[k][:, :3].T + vol.umbra[k][:, 3] < -margin, axis=1)
    assert near.sum() > 100 and umbra.sum() > 20
    np.testing.assert_array_equal(near, want_near)
    np.testing.assert_array_equal(umbra, want_umbra)


def test_occluder_touching_the_source(rng):
    # a baffle almost touching the lamp: no penumbra volume, every point near
    # it takes the exact path, which stays exact
    boxes = [([2.0, 1.0, 2.7], [2.2, 2.0, 2.8999999])]
    vol = shadow_volumes(LAMP, [box_polyhedron(*b) for b in boxes], reach=10.0, length_scale=SCALE)
    assert len(vol.penumbra[0]) == 0
    pts = np.c_[rng.uniform(0.0, 4.0, 30), rng.uniform(0.0, 3.0, 30), np.zeros(30)]
    res, free, ref = run_area(LAMP, boxes, pts, UP)
    assert_close(res.total, ref, free)
    assert res.penumbra[0] == 30


# ---------------------------------------------------------------- properties

_random_box = st.tuples(
    st.floats(0.3, 3.3), st.floats(0.3, 2.3), st.floats(0.0, 2.0), st.floats(0.2, 1.2), st.floats(0.2, 1.0), st.floats(0.1, 0.8)
)


def _scene_from(boxes_raw, seed):
    rng = np.random.default_rng(seed)
    boxes = [([x, y, z], [x + a, y + b, min(z + c, 2.7)]) for x, y, z, a, b, c in boxes_raw]
    pts = np.c_[rng.uniform(0.0, 4.5, 4), rng.uniform(0.0, 3.5, 4), rng.uniform(0.0, 0.5, 4)]
    tilt = rng.normal(size=(4, 3)) * 0.4 + UP
    return boxes, pts, tilt / np.linalg.norm(tilt, axis=1, keepdims=True)


@settings(max_examples=12)
@given(st.lists(_random_box, min_size=1, max_size=3), st.integers(0, 2**31))
def test_random_rooms_match_reference(boxes_raw, seed):
    boxes, pts, normals = _scene_from(boxes_raw, seed)
    inside = np.zeros(len(pts), dtype=bool)
    for lo, hi in boxes:
        inside |= np.all((pts > np.array(lo) - 1e-3) & (pts < np.array(hi) + 1e-3), axis=1)
    pts, normals = pts[~inside], normals[~inside]
    if not len(pts):
        return
    res, free, ref = run_area(ceiling_lamp(1.0, 2.6, 0.8, 2.0), boxes, pts, normals)
    assert_close(res.total, ref, free)


def _rigid(x, rot, shift, s=1.0):
    return s * rot.apply(x) + shift


@given(st.integers(0, 2**31), st.floats(0.05, 20.0))
def test_rigid_motion_and_scaling(seed, s):
    rng = np.random.default_rng(seed)
    rot = Rotation.random(random_state=seed)
    shift = rng.uniform(-5, 5, 3)
    boxes = [DESK, ([1.6, 1.3, 0.72], [2.1, 1.5, 1.2]), ([3.2, 0.2, 0.0], [3.6, 2.8, 2.2])]
    corners = [_box_vertices(*b) for b in boxes]
    pts = np.c_[rng.uniform(0.5, 3.1, 40), rng.uniform(0.3, 2.7, 40), np.zeros(40)]
    normals = np.tile(UP, (40, 1))
    poly = box_polyhedron([1.8, 1.2, 2.4], [2.3, 1.7, 2.7])
    lights = [
        AreaLight(LAMP, 1000.0),
        PointLight(np.array([2.0, 1.5, 2.9]), 100.0),
        LinearLight(np.array([1.2, 0.6, 2.9]), np.array([2.8, 2.4, 2.9]), 50.0),
        PolyhedronLight(poly, 300.0),
    ]
    moved = [
        AreaLight(_rigid(LAMP, rot, shift, s), 1000.0),
        PointLight(_rigid(lights[1].position, rot, shift, s), 100.0),
        LinearLight(_rigid(lights[2].start, rot, shift, s), _rigid(lights[2].end, rot, shift, s), 50.0),
        PolyhedronLight(hull_polyhedron(_rigid(poly.vertices, rot, shift, s)), 300.0),
    ]
    a = direct_illuminance(pts, normals, lights, [hull_polyhedron(c) for c in corners], length_scale=SCALE)
    b = direct_illuminance(_rigid(pts, rot, shift, s), rot.apply(normals), moved, [hull_polyhedron(_rigid(c, rot, shift, s)) for c in corners], length_scale=SCALE * s)
    # area sources see solid angles: unchanged; a point source 1/s^2; a tube of cd/m 1/s
    expect = a.per_light * np.array([1.0, s**-2, 1.0 / s, 1.0])[:, None]
    free = np.array([l.illuminance(pts, normals) for l in lights]) * np.array([1.0, s**-2, 1.0 / s, 1.0])[:, None]
    assert np.all(np.abs(b.per_light - expect) <= 1e-9 * expect + 1e-12 * free)
    assert np.all(a.umbra + a.penumbra > 0)


@given(st.integers(0, 2**31), st.floats(0.1, 10.0), _random_box)
def test_linearity_and_more_occluders_less_light(seed, k, extra):
    rng = np.random.default_rng(seed)
    pts = np.c_[rng.uniform(0.0, 4.0, 30), rng.uniform(0.0, 3.0, 30), np.zeros(30)]
    normals = np.tile(UP, (30, 1))
    x, y, z, a, b, c = extra
    solids = [box_polyhedron(*DESK)]
    more = solids + [box_polyhedron([x, y, z], [x + a, y + b, min(z + c, 2.7)])]
    lights = [AreaLight(LAMP, 1000.0), LinearLight(np.array([1.2, 0.6, 2.9]), np.array([2.8, 2.4, 2.9]), 50.0), PointLight(np.array([2.0, 1.5, 2.9]), 100.0)]
    scaled = [AreaLight(LAMP, 1000.0 * k), LinearLight(lights[1].start, lights[1].end, 50.0 * k), PointLight(lights[2].position, 100.0 * k)]
    one = direct_illuminance(pts, normals, lights, solids, length_scale=SCALE)
    two = direct_illuminance(pts, normals, lights, more, length_scale=SCALE)
    big = direct_illuminance(pts, normals, scaled, solids, length_scale=SCALE)
    assert np.allclose(big.per_light, k * one.per_light, rtol=1e-12, atol=0)
    assert np.all(two.per_light <= one.per_light * (1 + 1e-10) + 1e-12)


SHELVES = [([1.2, 1.1, z], [2.8, 1.9, z + 0.05]) for z in (0.4, 0.8, 1.2, 1.6)] + [DESK]


@pytest.mark.parametrize("inclusion_max", [0, 5])
def test_both_exact_paths_match_the_reference(monkeypatch, rng, inclusion_max):
    # up to penumbra.INCLUSION_MAX near occluders a point takes inclusion-exclusion over convex
    # clips, beyond it the line arrangement (the rest of this file runs the default split): each
    # path alone against the reference, on coincident boundaries (abutting and stacked desks) and
    # under stacked boards (4 near occluders)
    import nishita_jax.penumbra as P

    monkeypatch.setattr(P, "INCLUSION_MAX", inclusion_max)
    for name in ("abutting-desks", "stacked"):
        src, boxes, pts, normal = COINCIDENT[name]
        res, free, ref = run_area(src, boxes, pts[::3], normal)
        assert_close(res.total, ref, free)
    pts = np.c_[rng.uniform(1.0, 3.0, 12), rng.uniform(0.8, 2.2, 12), np.zeros(12)]
    res, free, ref = run_area(ceiling_lamp(1.5, 2.5, 1.2, 1.8), SHELVES, pts, UP)
    assert_close(res.total, ref, free)
    assert res.penumbra[0] > 0


def test_inclusion_exclusion_with_points_whose_source_is_empty(rng):
    # regression: the pruned inclusion-exclusion indexed its first clips by the points whose
    # horizon-clipped source is not empty while handing them every point's polygon (a crash
    # on the annual furnished room, where the window's ground part is empty for some points)
    import nishita_jax.penumbra as P

    src = ceiling_lamp(1.5, 2.5, 1.2, 1.8)
    boxes = SHELVES[:3] + [DESK]
    solids = [box_polyhedron(lo, hi) for lo, hi in boxes]
    pts = np.c_[rng.uniform(0.6, 3.4, 16), rng.uniform(0.6, 2.4, 16), rng.uniform(0.1, 1.5, 16)]
    normals = np.tile(UP, (16, 1))
    normals[::3] = -UP  # these face away from the lamp: an empty source
    near = np.ones((16, len(solids)), dtype=bool)
    e = P.visible_polygon_illuminance(pts, normals, np.asarray(src, float), 1000.0, solids, near, length_scale=SCALE)
    planes = [_planes_of(_box_vertices(lo, hi)) for lo, hi in boxes]
    ref = np.array([ref_area(pts[i], normals[i], src, planes, 1000.0) for i in range(16)])
    np.testing.assert_array_equal(e[::3], 0.0)
    lit = np.flatnonzero(ref > 0.0)
    free = AreaLight(np.asarray(src, float), 1000.0).illuminance(pts, normals)
    assert len(lit) >= 5 and np.any(ref[lit] < 0.99 * free[lit])  # penumbrae among them
    np.testing.assert_allclose(e, ref, rtol=1e-9, atol=1e-12 * ref.max())
    assert P.INCLUSION_MAX >= len(solids)  # the path under test


def test_cones_of_many_solids_at_once_are_each_solids_own():
    """`cone_planes_each` (one product per shape of solid, each point with its own solid) gives, row
    by row, the planes and slots `cone_planes` gives for that point and solid alone, for boxes,
    hulls of another shape, points on a face (the tangent cone) and rows with no solid."""
    from nishita_jax.volumes import cone_planes, cone_planes_each

    rng = np.random.default_rng(11)
    solids = [box_polyhedron([0, 0, 0], [1, 1, 1]), box_polyhedron([2, 0, 0], [2.5, 3, 0.7]),
              hull_polyhedron(rng.normal(size=(12, 3)) + [0, 4, 0]), None, hull_polyhedron(rng.normal(size=(9, 3)) + [4, 4, 1])]
    apex = rng.normal(size=(60, 3)) * 3 + [1, 1, 1]
    apex[:4] = [[0.5, 0.5, 1.0], [0.2, 0.7, 0.0], [2.25, 1.0, 0.7], [1.0, 1.0, 1.0]]  # on faces and on an edge
    which = rng.integers(-1, len(solids), len(apex))
    which[which == 3] = -1
    which[:4] = [0, 0, 1, 0]
    eps = 1e-9
    normals, valid = cone_planes_each(apex, solids, which, eps)
    assert valid[which < 0].sum() == 0 and not normals[which < 0].any()
    for i, k in enumerate(which):
        if k < 0:
            continue
        own, _, ok = cone_planes(apex[i : i + 1], solids[k], eps)
        s = own.shape[1]
        np.testing.assert_array_equal(normals[i, :s], own[0])
        np.testing.assert_array_equal(valid[i, :s], ok[0])
        assert not valid[i, s:].any()
    assert valid[:4].any(axis=1).all()
