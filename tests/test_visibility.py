"""Shadow functions v_ij and segment occlusion (nishita_jax.visibility).

The referee here is written independently of the package: plane equations
recomputed from the faces' vertices, and for each segment the minimum over
t in [0, 1] of g(t) = max_f F_f(a + t d), a convex piecewise-linear function,
found by evaluating g at every breakpoint (t where two planes' F are equal)
and at both ends.  The segment is blocked where that minimum is below -eta.
"""

import importlib.util
import sys

import numpy as np
import pytest
from helpers import unchecked
from hypothesis import given
from hypothesis import strategies as st

from nishita_jax.errors import ArgumentError
from nishita_jax import _embree as embree_mod
from nishita_jax import visibility as vis
from nishita_jax._tolerance import TOL
from nishita_jax.geometry import box_polyhedron, hull_polyhedron
from nishita_jax.visibility import (
    Occluders,
    PackedVisibility,
    segments_visible,
    visibility_matrix,
    visibility_to_points,
)

BACKENDS = [pytest.param(True, id="embree"), pytest.param(False, id="numpy")]
if not vis.HAVE_EMBREE:
    BACKENDS = [pytest.param(False, id="numpy")]


# ---------------------------------------------------------------------------
# independent referee and scene helpers


def face_planes(poly):
    """(F, 4) outward unit planes from the vertices of each face, oriented by the centroid."""
    c = poly.vertices.mean(axis=0)
    rows = []
    for f in poly.faces:
        v = poly.vertices[f]
        n = np.cross(v[1] - v[0], v[2] - v[0])
        n /= np.linalg.norm(n)
        d = -n @ v[0]
        if n @ c + d > 0:
            n, d = -n, -d
        rows.append(np.r_[n, d])
    return np.array(rows)


def ref_blocked(polys, a, b, length_scale):
    a = np.atleast_2d(np.asarray(a, float))
    b = np.atleast_2d(np.asarray(b, float))
    eps, eta = TOL.ray_offset * length_scale, TOL.on_surface * length_scale
    d = b - a
    length = np.linalg.norm(d, axis=1)
    live = length > 2 * eps
    u = d / np.where(live, length, 1)[:, None]
    a1, b1 = a + eps * u, b - eps * u
    d1 = b1 - a1
    out = np.zeros(len(a), bool)
    for poly in polys:
        pl = face_planes(poly)
        f0 = a1 @ pl[:, :3].T + pl[:, 3]
        df = d1 @ pl[:, :3].T
        ts = [np.zeros(len(a)), np.ones(len(a))]
        for f in range(len(pl)):
            for g in range(f + 1, len(pl)):
                den = df[:, f] - df[:, g]
                ok = den != 0
                ts.append(np.clip(np.where(ok, (f0[:, g] - f0[:, f]) / np.where(ok, den, 1), 0), 0, 1))
        best = np.min([np.max(f0 + t[:, None] * df, axis=1) for t in ts], axis=0)
        out |= live & (best < -eta)
    return out


def sample_on_faces(poly, n, rng, inward=False):
    """Random points on the boundary (area-weighted) with their outward (or inward) normals."""
    tris, normals = [], []
    pl = face_planes(poly)
    for k, f in enumerate(poly.faces):
        for i in range(1, len(f) - 1):
            tris.append(poly.vertices[[f[0], f[i], f[i + 1]]])
            normals.append(pl[k, :3])
    tris, normals = np.array(tris), np.array(normals)
    area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    k = rng.choice(len(tris), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)
    pts = np.einsum("nk,nkj->nj", w, tris[k])
    return pts, (-1 if inward else 1) * normals[k]


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def furnished(rng, n, tilted=True):
    """A 6 x 5 x 3 room (not an occluder) with boxes, a monitor on a desk and tilted hulls,
    and n points on all their surfaces."""
    room = box_polyhedron([0, 0, 0], [6, 5, 3])
    solids = [
        box_polyhedron([1, 1, 0], [2.6, 1.8, 0.72]),
        box_polyhedron([1.5, 1.2, 0.72], [2.0, 1.4, 1.1]),  # a monitor resting on the desk
        box_polyhedron([4, 3, 0], [5, 4, 1.5]),
    ]
    if tilted:
        solids.append(box_polyhedron([-0.3, -0.2, -0.4], [0.3, 0.2, 0.4]).transformed(random_rotation(rng), [3.2, 2.0, 1.4]))
        solids.append(hull_polyhedron(rng.normal(size=(14, 3)) * 0.35 + [2.0, 3.6, 1.8]))
    parts = [sample_on_faces(room, n // 2, rng, inward=True)]
    per = (n - n // 2) // len(solids)
    for i, s in enumerate(solids):
        parts.append(sample_on_faces(s, per if i < len(solids) - 1 else n - n // 2 - per * (len(solids) - 1), rng))
    pts = np.concatenate([p for p, _ in parts])
    nrm = np.concatenate([q for _, q in parts])
    return solids, pts, nrm, float(np.linalg.norm([6, 5, 3]))


def facing(p, nrm, eta):
    d = p[None, :, :] - p[:, None, :]
    fi = np.einsum("ik,ijk->ij", nrm, d)
    return (fi > eta) & (fi.T > eta)


def ref_matrix(solids, p, nrm, scale):
    n = len(p)
    i, j = np.triu_indices(n, 1)
    f = facing(p, nrm, TOL.on_surface * scale)[i, j]
    v = np.ones((n, n), bool)
    blk = np.zeros(len(i), bool)
    blk[f] = ref_blocked(solids, p[i[f]], p[j[f]], scale)
    v[i, j] = ~blk
    v[j, i] = ~blk
    return v


# ---------------------------------------------------------------------------
# segment queries against the referee


@pytest.mark.parametrize("use_embree", BACKENDS)
def test_random_segments_match_referee(use_embree, rng):
    solids, pts, nrm, L = furnished(rng, 600)
    occ = Occluders(solids, use_embree=use_embree)
    # free segments through the room, and segments between surface points (on the faces that block)
    a = np.concatenate([rng.random((3000, 3)) * [6, 5, 3], pts[rng.integers(0, 600, 3000)]])
    b = np.concatenate([rng.random((3000, 3)) * [6, 5, 3], pts[rng.integers(0, 600, 3000)]])
    got = segments_visible(occ, a, b, length_scale=L)
    want = ~ref_blocked(solids, a, b, L)
    assert np.array_equal(got, want)
    assert 0.1 < np.mean(~want) < 0.9


@pytest.mark.parametrize("loop", [0, 10**9])
def test_the_exact_test_by_solid_and_by_pairs_through_groups_is_the_referee(loop, rng, monkeypatch):
    """Many solids of several face counts (boxes, tilted hulls) in groups: the exact test gives the
    referee's verdicts whether it loops over the solids (loop = 0) or pairs segments with the
    solids of the groups they meet, in one call of many segments and in many calls of few."""
    from nishita_jax import _exact

    monkeypatch.setattr(_exact, "_LOOP_SEGMENTS", loop)
    solids, _, _, L = furnished(rng, 60)
    solids += [box_polyhedron(c, c + rng.uniform(0.05, 0.6, 3)) for c in rng.uniform(0, 4, (30, 3)) * [1.5, 1.2, 0.7]]
    occ = Occluders(solids, use_embree=False)
    assert len(occ.groups.start) < len(solids) and len({len(s.planes) for s in solids}) > 1
    a, b = rng.random((4000, 3)) * [6, 5, 3], rng.random((4000, 3)) * [6, 5, 3]
    want = ~ref_blocked(solids, a, b, L)
    assert np.array_equal(segments_visible(occ, a, b, length_scale=L), want)
    few = np.concatenate([segments_visible(occ, a[k:k + 7], b[k:k + 7], length_scale=L) for k in range(0, 700, 7)])
    assert np.array_equal(few, want[:700])
    assert 0.2 < np.mean(~want) < 0.95


@pytest.mark.parametrize("use_embree", BACKENDS)
def test_matrix_matches_referee_and_is_symmetric(use_embree, rng):
    solids, p, nrm, L = furnished(rng, 300)
    v = visibility_matrix(Occluders(solids, use_embree=use_embree), p, nrm, length_scale=L, tile=40, block=64)
    d = v.dense()
    assert np.array_equal(d, d.T) and np.all(np.diag(d))
    want = ref_matrix(solids, p, nrm, L)
    assert np.array_equal(d, want)
    i, j = np.triu_indices(len(p), 1)
    assert v.pairs_blocked == np.count_nonzero(~want[i, j]) > 0
    assert v.pairs_total == len(i)
    assert v.pairs_facing == np.count_nonzero(facing(p, nrm, TOL.on_surface * L)[i, j])
    assert v.pairs_blocked <= v.pairs_tested < v.pairs_facing  # culling removed some
    assert v.backend == ("embree" if use_embree else "numpy")


@pytest.mark.skipif(not vis.HAVE_EMBREE, reason="embreex not installed")
def test_embree_leaves_little_to_the_exact_test(rng):
    solids, p, nrm, L = furnished(rng, 400)
    v = visibility_matrix(Occluders(solids), p, nrm, length_scale=L)
    assert v.pairs_exact < 0.05 * v.pairs_tested


@pytest.mark.parametrize("use_embree", BACKENDS)
def test_to_points_matches_referee(use_embree, rng):
    solids, p, nrm, L = furnished(rng, 200)
    # sensors in the air, on a desk top and on the monitor's side
    src = np.concatenate([rng.random((20, 3)) * [6, 5, 3], [[2.2, 1.5, 0.72], [2.0, 1.3, 0.9]]])
    got = visibility_to_points(Occluders(solids, use_embree=use_embree), src, p, nrm, length_scale=L)
    faces = np.einsum("jk,sjk->sj", nrm, src[:, None, :] - p[None, :, :]) > TOL.on_surface * L
    s, j = np.nonzero(faces)
    want = np.ones(got.shape, bool)
    want[s, j] = ~ref_blocked(solids, src[s], p[j], L)
    assert np.array_equal(got, want)
    assert not want.all()


# ---------------------------------------------------------------------------
# packing


@pytest.mark.parametrize("n,tile", [(37, 8), (37, 16), (64, 24), (29, 256)])
def test_packed_round_trip_and_tiles(n, tile, rng):
    solids, p, nrm, L = furnished(rng, n, tilted=False)
    v = visibility_matrix(Occluders(solids), p, nrm, length_scale=L, tile=tile, block=13)
    ref = visibility_matrix(Occluders(solids), p, nrm, length_scale=L, tile=1024)
    d = v.dense()
    assert np.array_equal(d, ref.dense())
    assert not v.all_visible
    assert v.bits.shape == (n, (n + 7) // 8) and v.bits.dtype == np.uint8
    assert PackedVisibility.bitorder == "little"
    assert np.array_equal(v.bits, np.packbits(d, axis=1, bitorder="little"))
    for i0, i1 in [(0, 1), (3, 11), (n - 2, n), (5, 5)]:
        assert np.array_equal(v.rows(i0, i1), d[i0:i1])
    # bit (j & 7) of byte j >> 3, as the form-factor module reads it
    i, j = np.nonzero(~d)
    assert np.all(((v.bits[i, j >> 3] >> (j & 7)) & 1) == 0)
    assert v.nbytes == n * ((n + 7) // 8)
    with pytest.raises(ArgumentError):
        v.rows(2, n + 1)


def test_packed_visibility_is_checked_and_reads_pairs(rng):
    solids, p, nrm, L = furnished(rng, 45, tilted=False)
    v = visibility_matrix(Occluders(solids), p, nrm, length_scale=L)
    assert not v.all_visible
    d = v.dense()
    i, j = np.nonzero(np.ones_like(d))
    assert np.array_equal(v.pair_visible(i, j), d[i, j])
    assert PackedVisibility.all_ones(7).pair_visible(np.arange(7), np.arange(7)[::-1]).all()
    big = PackedVisibility(45, np.packbits(d, axis=1), False, 0, None, 0, 0, 0.0, "none", bitorder="big")
    assert np.array_equal(big.dense(), d) and np.array_equal(big.pair_visible(i, j), d[i, j])
    fields = (0, None, 0, 0, 0.0, "none")
    with pytest.raises(ArgumentError, match="bitorder"):
        PackedVisibility(45, v.bits, False, *fields, bitorder="middle")
    with pytest.raises(ArgumentError, match="bits must be a uint8 array"):
        PackedVisibility(44, v.bits, False, *fields)
    with pytest.raises(ArgumentError, match="bits must be a uint8 array"):
        PackedVisibility(45, v.bits.astype(np.int64), False, *fields)
    with pytest.raises(ArgumentError, match="None exactly when all_visible"):
        PackedVisibility(45, None, False, *fields)
    with pytest.raises(ArgumentError, match="None exactly when all_visible"):
        PackedVisibility(45, v.bits, True, *fields)
    with pytest.raises(ArgumentError, match="n must be"):
        PackedVisibility(-1, None, True, *fields)


def test_tolerances_of_the_float32_frame():
    """The Embree frame's margins are TOL fields; on_occluder is half of on_surface, so that
    a point on a face is never also inside the shrunk solid."""
    assert TOL.on_occluder == 0.5 * TOL.on_surface
    assert (TOL.embree_margin, TOL.embree_host, TOL.embree_safe_radius, TOL.embree_reach) == (4e-5, 2.0, 4.0, 0.02)
    with pytest.raises(ArgumentError, match="no Embree frame"):
        Occluders([DESK], use_embree=False).frame(5.0)


@pytest.mark.parametrize("workers", [1, 3])
def test_threads_do_not_change_the_answer(workers, rng):
    solids, p, nrm, L = furnished(rng, 90, tilted=False)
    one = visibility_matrix(Occluders(solids), p, nrm, length_scale=L, tile=8, workers=1)
    many = visibility_matrix(Occluders(solids), p, nrm, length_scale=L, tile=8, workers=workers)
    assert np.array_equal(one.bits, many.bits)
    assert (one.pairs_tested, one.pairs_blocked, one.pairs_exact) == (many.pairs_tested, many.pairs_blocked, many.pairs_exact)


def test_empty_room_all_ones_without_a_test(monkeypatch, rng):
    _, p, nrm, L = furnished(rng, 50)

    def no_test(*args, **kwargs):
        raise AssertionError("a segment was tested")

    monkeypatch.setattr(vis, "_resolve", no_test)
    occ = Occluders([])
    assert occ.empty and occ.backend == "none"
    v = visibility_matrix(occ, p, nrm, length_scale=L)
    assert v.all_visible and v.bits is None and v.pairs_tested == 0 and v.backend == "none"
    assert v.dense().all() and v.rows(3, 9).shape == (6, 50)
    assert segments_visible(occ, p, p[::-1], length_scale=L).all()
    assert visibility_to_points(occ, p[:4], p, nrm, length_scale=L).all()
    assert PackedVisibility.all_ones(7).dense().all()


# ---------------------------------------------------------------------------
# points on shared edges and faces: a desk on the floor, a monitor on the desk


DESK = box_polyhedron([1, 1, 0], [2, 2, 0.75])
MONITOR = box_polyhedron([1.2, 1.4, 0.75], [1.6, 1.6, 1.1])
UP, DOWN, PX, MX = [0, 0, 1], [0, 0, -1], [1, 0, 0], [-1, 0, 0]
# (point i, normal i, point j, normal j, visible)
DESK_PAIRS = [
    ([2.5, 1.5, 0], UP, [2, 1.5, 0.3], PX, True),  # floor next to the desk sees its side
    ([2.5, 1.5, 0], UP, [0, 1.5, 0.3], PX, False),  # ... not the wall behind it
    ([3.5, 1.5, 0], UP, [0, 1.5, 2.5], PX, True),  # ... but, from further, the wall above the desk
    ([2.0, 1.5, 0], UP, [1.5, 1.5, 3], DOWN, False),  # floor on the desk's edge: through the desk
    ([2.0, 1.5, 0], UP, [3.5, 1.5, 3], DOWN, True),  # ... away from it
    ([2.0, 1.5, 0], UP, [4, 1.5, 1], MX, True),
    ([2.0, 2.0, 0], UP, [4, 4, 1], [-1, -1, 0], True),  # floor at the desk's corner
    ([1.5, 1.5, 0], UP, [1.5, 1.5, 3], DOWN, False),  # floor under the desk
    ([2, 1.5, 0.3], PX, [4, 1.5, 0.3], MX, True),  # desk side to the opposite wall
    ([2, 1.5, 0.3], PX, [3, 1.5, 0], UP, True),  # desk side to the floor
    ([2, 1.5, 0.75], UP, [2.5, 1.5, 3], DOWN, True),  # desk top edge to the ceiling
    ([1.8, 1.5, 0.75], UP, [1.6, 1.5, 0.9], PX, True),  # desk top next to the monitor sees its side
    ([1.8, 1.5, 0.75], UP, [0.2, 1.5, 3], DOWN, False),  # ... not the ceiling behind the monitor
    ([1.6, 1.5, 0.75], UP, [3, 1.5, 3], DOWN, True),  # desk top on the monitor's edge
    ([1.6, 1.5, 0.75], UP, [1.0, 1.5, 3], DOWN, False),
    ([1.6, 1.5, 1.1], UP, [1.6, 1.5, 3], DOWN, True),  # monitor top edge, straight up
    ([1.4, 1.5, 0.75], DOWN, [1.4, 1.5, 0.0], UP, False),  # through the desk top
    ([1.8, 1.5, 0.75], UP, [0, 1.5, 0.7501], PX, False),  # leaving the desk top at a grazing angle, into the monitor
]


@pytest.mark.parametrize("use_embree", BACKENDS)
def test_desk_on_the_floor(use_embree):
    occ = Occluders([DESK, MONITOR], use_embree=use_embree)
    L = float(np.linalg.norm([4, 4, 3]))
    a = np.array([r[0] for r in DESK_PAIRS], float)
    na = np.array([r[1] for r in DESK_PAIRS], float)
    b = np.array([r[2] for r in DESK_PAIRS], float)
    nb = np.array([r[3] for r in DESK_PAIRS], float)
    want = np.array([r[4] for r in DESK_PAIRS])
    assert np.array_equal(~ref_blocked([DESK, MONITOR], a, b, L), want)
    assert np.array_equal(segments_visible(occ, a, b, length_scale=L), want)
    assert np.array_equal(segments_visible(occ, b, a, length_scale=L), want)
    # the same pairs in one matrix: (2k, 2k+1) are pair k
    p = np.stack([a, b], axis=1).reshape(-1, 3)
    nrm = np.stack([na, nb], axis=1).reshape(-1, 3)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    d = visibility_matrix(occ, p, nrm, length_scale=L, tile=8).dense()
    k = np.arange(len(DESK_PAIRS))
    assert np.array_equal(d[2 * k, 2 * k + 1], want)
    assert np.array_equal(d, ref_matrix([DESK, MONITOR], p, nrm, L))
    # and as sources gathering from the other end
    t = visibility_to_points(occ, a, b, nb / np.linalg.norm(nb, axis=1, keepdims=True), length_scale=L)
    assert np.array_equal(np.diag(t), want)


@pytest.mark.parametrize("use_embree", BACKENDS)
def test_grazing_segments_are_not_blocked(use_embree, rng):
    tilted = box_polyhedron([0, 0, 0], [1, 0.6, 0.4]).transformed(random_rotation(rng), [3.5, 3.5, 1.5])
    occ = Occluders([DESK, tilted], use_embree=use_embree)
    L = 6.0
    segs = [
        ([1.0, 1.5, 0.75], [2.0, 1.5, 0.75]),  # across the desk top, edge to edge
        ([0.5, 1.5, 0.75], [2.5, 1.5, 0.75]),  # in the top's plane, from outside to outside
        ([0.5, 1.0, 0.75], [2.5, 1.0, 0.75]),  # along a top edge
        ([1.0, 0.5, 0.0], [1.0, 2.5, 0.0]),  # along a bottom edge, on the floor
        ([1.5, 2.5, 0.25], [2.5, 1.5, 1.25]),  # touching the corner (2, 2, 0.75) only
    ]
    a = np.array([s[0] for s in segs], float)
    b = np.array([s[1] for s in segs], float)
    owner = [DESK] * len(segs)
    # on the tilted box: across each face, along an edge, and between the midpoints of opposite edges
    for k in range(len(tilted.faces)):
        v = tilted.face_polygon(k)
        a = np.vstack([a, 0.7 * v[0] + 0.3 * v[2], v[0], 0.5 * (v[0] + v[1])])
        b = np.vstack([b, 0.2 * v[1] + 0.8 * v[3], v[1], 0.5 * (v[2] + v[3])])
        owner += [tilted] * 3
    want = ~ref_blocked([DESK, tilted], a, b, L)
    assert want.all()
    assert segments_visible(occ, a, b, length_scale=L).all()
    # moved 1e-4 L towards the solid they graze, the same segments are blocked
    mid = 0.5 * (a + b)
    towards = np.array([o.centroid for o in owner]) - mid
    towards *= 1e-4 * L / np.linalg.norm(towards, axis=1, keepdims=True)
    assert ref_blocked([DESK, tilted], a + towards, b + towards, L).all()
    assert not segments_visible(occ, a + towards, b + towards, length_scale=L).any()


# ---------------------------------------------------------------------------
# bad cases pinned


@pytest.mark.parametrize("use_embree", BACKENDS)
def test_segments_in_the_embree_margin(use_embree):
    # closer to a face than the Embree margin (~1e-4 here), inside or outside: the exact test decides
    occ = Occluders([DESK], use_embree=use_embree)
    for depth in [1e-5, 1e-6, -1e-6, -1e-5]:
        x = 2.0 - depth
        a = np.array([[x, 1.5, 0.0], [x, 1.5, -1.0], [x, 1.5, 0.2], [x - 0.5, 1.5, 0.7501]])
        b = np.array([[x, 1.5, 0.75], [x, 1.5, 2.0], [x, 1.7, 0.7], [x + 0.5, 1.5, 0.7501]])
        want = np.array([depth > 0] * 3 + [False])
        assert np.array_equal(ref_blocked([DESK], a, b, 5.0), want)
        assert np.array_equal(segments_visible(occ, a, b, length_scale=5.0), ~want)


@pytest.mark.parametrize("use_embree", BACKENDS)
@pytest.mark.parametrize("skip", [0.52, 0.3, 0.05])
def test_leaving_a_face_at_a_grazing_angle(use_embree, skip):
    # from near the desk top's edge, rising so slowly that the first `skip` of the segment
    # stays within 2 Embree margins of the top (and may be skipped), through the corner
    # of a box beyond the edge whose top is 5e-5 above the segment: too shallow for the
    # shrunk mesh, so the grown mesh and the exact test must find it
    L = float(np.linalg.norm([4, 4, 3]))
    margin = Occluders([DESK]).frame(L).margin if vis.HAVE_EMBREE else 1.6e-4
    rise = 2 * margin / skip
    top = 0.75 + rise * 0.05 / 0.09 + 5e-5
    box = box_polyhedron([2.03, 1.4, 0], [2.05, 1.6, top])
    occ = Occluders([DESK, box], use_embree=use_embree)
    a = np.array([[1.98, 1.5, 0.75], [1.98, 1.5, 0.75]])
    b = np.array([[2.07, 1.5, 0.75 + rise], [2.025, 1.5, 0.75 + rise * 0.045 / 0.09]])  # through the box, short of it
    want = np.array([True, False])
    assert np.array_equal(ref_blocked([DESK, box], a, b, L), want)
    assert np.array_equal(segments_visible(occ, a, b, length_scale=L), ~want)
    assert np.array_equal(segments_visible(occ, b, a, length_scale=L), ~want)


@pytest.mark.skipif(not vis.HAVE_EMBREE, reason="embreex not installed")
def test_a_grazing_way_out_of_the_host_beside_another_solid(monkeypatch):
    """From the desk top 1 cm beside the monitor, rising so slowly that the segment stays within
    the desk's grown mesh for 5 cm: the trim cannot skip that (the monitor is nearer), and the
    first grown triangle from the end, the desk's own, says where it leaves.  Clear segments are
    then decided without the exact test; one passing 5e-5 over a box (in its grown mesh), one
    through it and one into the monitor get the referee's verdicts."""
    L = float(np.linalg.norm([4, 4, 3]))
    box = box_polyhedron([5.0, 1.4, 0.0], [5.2, 1.6, 0.78])
    solids = [DESK, MONITOR, box]
    occ = Occluders(solids)
    a = np.array([[1.61, 1.5, 0.75]] * 5)
    over = 0.75 + (0.78 + 5e-5 - 0.75) / (5.0 - 1.61) * (9.0 - 1.61)  # 5e-5 over the box's near top edge
    b = np.array([[9.0, 1.5, 0.824], [9.0, 1.55, 0.83], [9.0, 1.5, over], [9.0, 1.5, 0.755], [1.3, 1.5, 0.9]])
    want = ~ref_blocked(solids, a, b, L)
    exact = []
    real = vis.exact_blocked
    monkeypatch.setattr(vis, "exact_blocked", lambda *args: exact.append(len(args[3])) or real(*args))
    assert np.array_equal(segments_visible(occ, a, b, length_scale=L), want)
    assert np.array_equal(segments_visible(occ, b, a, length_scale=L), want)
    assert want.tolist() == [True, True, True, False, False]
    clear = [0, 1]
    exact.clear()
    assert segments_visible(occ, a[clear], b[clear], length_scale=L).all()
    assert segments_visible(occ, b[clear], a[clear], length_scale=L).all()
    assert sum(exact) == 0
    monkeypatch.setattr(embree_mod, "_host_exit", lambda frame, ea, eb, a, *rest: np.zeros(len(a), bool))
    assert segments_visible(occ, a[clear], b[clear], length_scale=L).all()
    assert sum(exact) == 2  # without the host's exit both went to the exact test


@pytest.mark.parametrize("use_embree", BACKENDS)
def test_thin_plate_without_a_shrunk_mesh(use_embree, rng):
    # thinner than the Embree margin: only the exact test can say it blocks
    plate = box_polyhedron([1, 1, 1], [2, 2, 1 + 2e-5])
    occ = Occluders([plate], use_embree=use_embree)
    a = np.c_[rng.uniform(1.1, 1.9, (200, 2)), np.zeros(200)]
    b = np.c_[rng.uniform(1.1, 1.9, (200, 2)), np.full(200, 3.0)]
    assert not segments_visible(occ, a, b, length_scale=5.0).any()
    assert segments_visible(occ, a + [3, 0, 0], b + [3, 0, 0], length_scale=5.0).all()


@pytest.mark.parametrize("use_embree", BACKENDS)
def test_segments_far_outside_the_float32_frame(use_embree, rng):
    box = box_polyhedron([0, 0, 0], [1, 1, 1])
    occ = Occluders([box], use_embree=use_embree)
    a = rng.normal(size=(300, 3)) * 1e3
    b = -a + rng.normal(size=(300, 3))
    assert np.array_equal(segments_visible(occ, a, b, length_scale=2.0), ~ref_blocked([box], a, b, 2.0))


@pytest.mark.parametrize("use_embree", BACKENDS)
def test_short_and_degenerate_segments(use_embree):
    occ = Occluders([DESK], use_embree=use_embree)
    p = np.array([[1.5, 1.5, 0.3], [1.5, 1.5, 0.75], [3.0, 3.0, 3.0]])  # inside, on the top, outside
    assert segments_visible(occ, p, p, length_scale=5.0).all()  # zero length: nothing to block
    q = p + [1e-8, 0, 0]
    assert segments_visible(occ, p, q, length_scale=5.0).all()  # shorter than twice the pull-in
    # from inside to outside is blocked
    assert not segments_visible(occ, p[:1], p[2:], length_scale=5.0)[0]


def test_bad_input_is_refused(rng):
    occ = Occluders([DESK])
    p = rng.random((5, 3))
    with unchecked(), pytest.raises(ArgumentError, match="shape"):
        segments_visible(occ, p[:, :2], p, length_scale=1.0)
    with unchecked(), pytest.raises(ArgumentError, match="rows"):
        segments_visible(occ, p, p[:4], length_scale=1.0)
    with unchecked(), pytest.raises(ArgumentError, match="NaN"):
        segments_visible(occ, np.where(p > 0.5, np.nan, p), p, length_scale=1.0)
    with unchecked(), pytest.raises(ArgumentError, match="length_scale"):
        visibility_matrix(occ, p, p, length_scale=0.0)
    with unchecked(), pytest.raises(ArgumentError, match="zero-length"):
        visibility_matrix(occ, p, np.zeros((5, 3)), length_scale=1.0)
    with unchecked(), pytest.raises(ArgumentError, match="tile"):
        visibility_matrix(occ, p, p, length_scale=1.0, tile=0)
    with unchecked(), pytest.raises(ArgumentError, match="ConvexPolyhedron"):
        Occluders([np.zeros((4, 3))])
    assert issubclass(ArgumentError, ValueError)


def test_numpy_fallback_when_embreex_is_missing(monkeypatch, rng):
    monkeypatch.setitem(sys.modules, "embreex", None)
    monkeypatch.setitem(sys.modules, "embreex.rtcore_scene", None)
    monkeypatch.setitem(sys.modules, "embreex.mesh_construction", None)
    # a fresh copy of the Embree frame's module, then of visibility reading it
    for name, path in (("nishita_jax._embree", embree_mod.__file__), ("nishita_jax._visibility_without_embree", vis.__file__)):
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        mod.__package__ = "nishita_jax"
        monkeypatch.setitem(sys.modules, spec.name, mod)
        spec.loader.exec_module(mod)
    assert mod.HAVE_EMBREE is False
    solids, p, nrm, L = furnished(rng, 120, tilted=False)
    occ = mod.Occluders(solids)
    assert occ.backend == "numpy"
    v = mod.visibility_matrix(occ, p, nrm, length_scale=L)
    assert v.backend == "numpy" and v.pairs_exact == v.pairs_tested
    assert np.array_equal(v.dense(), ref_matrix(solids, p, nrm, L))
    with pytest.raises(ArgumentError, match="embreex"):
        mod.Occluders(solids, use_embree=True)


# ---------------------------------------------------------------------------
# invariants


@given(
    seed=st.integers(0, 10_000),
    log_scale=st.floats(-3.0, 3.0),
    use_embree=st.booleans() if vis.HAVE_EMBREE else st.just(False),
)
def test_rigid_motion_and_scale_leave_v_unchanged(seed, log_scale, use_embree):
    rng = np.random.default_rng(seed)
    solids, p, nrm, L = furnished(rng, 70)
    v0 = visibility_matrix(Occluders(solids, use_embree=use_embree), p, nrm, length_scale=L).dense()
    R, t, s = random_rotation(rng), rng.normal(size=3) * 10, 10.0**log_scale
    moved = [x.transformed(R, s * t, s) for x in solids]
    v1 = visibility_matrix(Occluders(moved, use_embree=use_embree), s * (p @ R.T + t), nrm @ R.T, length_scale=s * L).dense()
    assert np.array_equal(v0, v1)
    assert not v0.all()
