"""Tests of nishita_jax.render: camera rays, ray casting, pixel illuminance and luminance.

References are independent: a per-ray slab test for boxes, a direct
ray-plane intersection for the wall, the closed form I cos(theta) / r^2 with
a per-point slab shadow test, and a regular-grid bilinear mesh written here.
The real `lights.direct_illuminance` and `mesh` module are used too, where
they exist.
"""

from __future__ import annotations

import dataclasses
import importlib.util
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from nishita_jax.errors import ArgumentError
from nishita_jax import rays as Y
from nishita_jax import render as R
from nishita_jax import supersample
from nishita_jax.geometry import box_polyhedron
from nishita_jax.scene import Camera, Patch, PointLight, Scene, Surface, face_offsets

HAVE_SHADOWS = importlib.util.find_spec("nishita_jax.shadows") is not None
HAVE_MESH = importlib.util.find_spec("nishita_jax.mesh") is not None

BOX_FACES = ("x-", "x+", "y-", "y+", "z-", "z+")


# ---------------------------------------------------------------------------
# independent references


def slab(o, d, lo, hi):
    """Per-ray slab test for an axis-aligned box: (t_enter, enter_face, t_exit, exit_face)."""
    t0, f0, t1, f1 = -np.inf, -1, np.inf, -1
    for a in range(3):
        if d[a] == 0.0:
            if o[a] < lo[a] or o[a] > hi[a]:
                return np.inf, -1, -np.inf, -1
            continue
        ta, tb = (lo[a] - o[a]) / d[a], (hi[a] - o[a]) / d[a]
        if d[a] > 0:
            enter, fe, leave, fl = ta, 2 * a, tb, 2 * a + 1
        else:
            enter, fe, leave, fl = tb, 2 * a + 1, ta, 2 * a
        if enter > t0:
            t0, f0 = enter, fe
        if leave < t1:
            t1, f1 = leave, fl
    return t0, f0, t1, f1


def reference_hits(room_box, boxes, origins, directions):
    """Nearest hit per ray by slab tests: room exit, box entry; (t, surface, face)."""
    out_t, out_s, out_f = [], [], []
    for o, d in zip(origins, directions):
        best = (np.inf, -1, -1)
        if room_box is not None:
            t0, _, t1, f1 = slab(o, d, *room_box)
            if t0 < t1 and t1 > 0:
                best = (t1, 0, f1)
        first = 1 if room_box is not None else 0
        for k, (lo, hi) in enumerate(boxes):
            t0, f0, t1, _ = slab(o, d, lo, hi)
            if t0 < t1 and t0 > 0 and t0 < best[0]:
                best = (t0, first + k, f0)
        out_t.append(best[0])
        out_s.append(best[1])
        out_f.append(best[2])
    return np.array(out_t), np.array(out_s), np.array(out_f)


def point_shadowed(points, light, boxes):
    """(N,) bool: the open segment point -> light passes through a box's interior (slab test)."""
    out = np.zeros(len(points), dtype=bool)
    for i, p in enumerate(points):
        d = light - p
        for lo, hi in boxes:
            t0, _, t1, _ = slab(p, d, lo, hi)
            if max(t0, 1e-9) < min(t1, 1.0 - 1e-9):
                out[i] = True
    return out


def make_fake_direct(boxes=(), calls=None):
    """Closed-form point-source illuminance I cos(theta) / r^2 with a slab shadow test."""

    def direct(points, normals, lights, occluders, *, owner=None, length_scale, shadows=True):
        if calls is not None:
            calls.append(dict(points=points.copy(), owner=None if owner is None else owner.copy(), shadows=shadows))
        per = []
        for light in lights:
            d = light.position - points
            r = np.linalg.norm(d, axis=1)
            e = light.intensity * np.maximum(np.sum(d * normals, axis=1) / r, 0.0) / r**2
            if shadows and boxes:
                e = np.where(point_shadowed(points, light.position, boxes), 0.0, e)
            per.append(e)
        per = np.array(per).reshape(len(lights), len(points))
        return SimpleNamespace(total=per.sum(axis=0), per_light=per)

    return direct


@dataclasses.dataclass
class GridMesh:
    """A regular bilinear mesh on one axis-aligned rectangle face (an independent eqs. 11-13)."""

    global_face: int
    origin: np.ndarray
    eu: np.ndarray
    ev: np.ndarray
    wu: float
    wv: float
    nu: int
    nv: int

    @property
    def node_index(self):
        return np.arange((self.nu + 1) * (self.nv + 1)).reshape(self.nu + 1, self.nv + 1)

    @property
    def points(self):
        i, j = np.meshgrid(np.arange(self.nu + 1), np.arange(self.nv + 1), indexing="ij")
        return self.origin + (i.reshape(-1, 1) * self.wu) * self.eu + (j.reshape(-1, 1) * self.wv) * self.ev

    @property
    def n(self):
        return (self.nu + 1) * (self.nv + 1)


def grid_lookup():
    def mesh_face_of(mesh, global_face, points=None):
        return np.where(np.asarray(global_face) == mesh.global_face, 0, -1)

    def interpolation_weights(mesh, face, points):
        assert np.all(np.asarray(face) == 0)
        tu = (points - mesh.origin) @ mesh.eu / mesh.wu
        tv = (points - mesh.origin) @ mesh.ev / mesh.wv
        i = np.clip(np.floor(tu).astype(int), 0, mesh.nu - 1)
        j = np.clip(np.floor(tv).astype(int), 0, mesh.nv - 1)
        a, b = tu - i, tv - j
        ni = mesh.node_index
        idx = np.stack([ni[i, j], ni[i + 1, j], ni[i, j + 1], ni[i + 1, j + 1]], axis=1)
        w = np.stack([(1 - a) * (1 - b), a * (1 - b), (1 - a) * b, a * b], axis=1)
        return idx, w

    return SimpleNamespace(mesh_face_of=mesh_face_of, interpolation_weights=interpolation_weights)


# ---------------------------------------------------------------------------
# scenes

ROOM_LO, ROOM_HI = np.array([0.0, 0.0, 0.0]), np.array([4.0, 4.0, 3.0])
WALL_FACE = 1  # x+ of the room, global face 1 (the room comes first)


def wall_scene(solids=(), patches=(), light=(2.0, 2.0, 1.5), intensity=800.0, width=24, height=18, samples=1, supersample="all"):
    """The tests below check every pixel against the mean of its sub-grid: supersample "all"."""
    room = Surface("room", box_polyhedron(ROOM_LO, ROOM_HI), ("wall",) * 6, is_room=True)
    camera = Camera(
        eye=np.array([1.0, 2.0, 1.5]), target=np.array([4.0, 2.0, 1.5]), up=np.array([0.0, 0.0, 1.0]),
        fov=60.0, width=width, height=height, samples=samples, supersample=supersample,
    )
    solids = tuple(Surface(f"box{k}", box_polyhedron(lo, hi), ("box",) * 6) for k, (lo, hi) in enumerate(solids))
    return Scene(
        materials={"wall": 0.6, "box": 0.3, "glass": 0.1},
        room=room, solids=solids, patches=tuple(patches),
        lights=(PointLight(np.array(light, dtype=float), intensity),), camera=camera, name="wall",
    )


def wall_hits(scene, samples):
    """Hit points of the camera's rays on the plane x = 4, computed directly."""
    o, d = Y.camera_rays(scene.camera, samples)
    t = (ROOM_HI[0] - o[:, 0]) / d[:, 0]
    return o + t[:, None] * d, t


def point_source_e(points, normal, light):
    d = light.position - points
    r = np.linalg.norm(d, axis=1)
    return light.intensity * np.maximum(d @ normal / r, 0.0) / r**2


def direct_fns():
    fns = [pytest.param("fake", id="fake-direct")]
    fns.append(pytest.param("real", id="shadows-direct", marks=pytest.mark.skipif(not HAVE_SHADOWS, reason="nishita_jax.shadows not written yet")))
    return fns


def get_direct(kind, boxes=()):
    if kind == "fake":
        return make_fake_direct(boxes)
    from nishita_jax.lights import direct_illuminance

    return direct_illuminance


# ---------------------------------------------------------------------------
# camera rays


def test_camera_rays_pinhole_geometry():
    cam = Camera(eye=np.array([1.0, 2.0, 3.0]), target=np.array([1.0, 7.0, 3.0]), up=np.array([0.0, 0.0, 2.0]), fov=90.0, width=5, height=3)
    o, d = Y.camera_rays(cam, 1)
    assert o.shape == d.shape == (15, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(o, np.broadcast_to(cam.eye, (15, 3)))
    d = d.reshape(3, 5, 3)
    # centre pixel looks at the target; columns run along +x (right of +y with z up), rows downwards
    np.testing.assert_allclose(d[1, 2], [0, 1, 0], atol=1e-15)
    assert d[1, 4, 0] > 0 and d[1, 0, 0] < 0 and d[0, 2, 2] > 0 and d[2, 2, 2] < 0
    # horizontal fov: pixel centre c at tan(angle) = (2 (c + 1/2) / W - 1) tan(fov/2)
    np.testing.assert_allclose(d[1, :, 0] / d[1, :, 1], (2 * (np.arange(5) + 0.5) / 5 - 1) * np.tan(np.radians(45)), rtol=1e-14, atol=1e-15)
    # square pixels: the vertical step equals the horizontal one
    np.testing.assert_allclose(d[0, 2, 2] / d[0, 2, 1], 2 / 5, rtol=1e-14)


@pytest.mark.parametrize("samples", [1, 2, 4, 6, 9])
def test_camera_samples_are_a_subgrid_centred_on_the_pixel(samples):
    cam = Camera(eye=np.zeros(3), target=np.array([1.0, 0, 0]), up=np.array([0, 0, 1.0]), fov=50.0, width=4, height=3)
    _, d1 = Y.camera_rays(cam, 1)
    _, ds = Y.camera_rays(cam, samples)
    # image-plane coordinates (distance 1 along the view axis)
    p1 = d1[:, 1:] / d1[:, :1]
    ps = (ds[:, 1:] / ds[:, :1]).reshape(12, samples, 2)
    np.testing.assert_allclose(ps.mean(axis=1), p1, atol=1e-14)
    # distinct sample positions inside the pixel
    assert len(np.unique(np.round(ps[0], 12), axis=0)) == samples
    step = 2 * np.tan(np.radians(25)) / 4
    assert np.all(np.abs(ps - p1[:, None, :]) < step / 2)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(fov=0.0), "fov"),
        (dict(fov=180.0), "fov"),
        (dict(up=np.array([2.0, 0, 0])), "up"),
        (dict(target=np.zeros(3)), "distinct"),
        (dict(width=0), "width"),
    ],
)
def test_bad_cameras_are_refused(kwargs, match):
    base = dict(eye=np.zeros(3), target=np.array([1.0, 0, 0]), up=np.array([0, 0, 1.0]), fov=60.0, width=4, height=3)
    with pytest.raises(ArgumentError, match=match):
        Y.camera_rays(Camera(**{**base, **kwargs}), 1)
    with pytest.raises(ValueError, match="samples"):
        Y.camera_rays(Camera(**base), 0)


# ---------------------------------------------------------------------------
# ray casting


def random_boxes(rng, k, lo=ROOM_LO, hi=ROOM_HI):
    boxes = []
    for _ in range(k):
        a = rng.uniform(lo + 0.2, hi - 0.8)
        boxes.append((a, a + rng.uniform(0.2, 0.7, 3)))
    return boxes


def surfaces_of(room_box, boxes):
    surf = []
    if room_box is not None:
        surf.append(Surface("room", box_polyhedron(*room_box), ("w",) * 6, is_room=True))
    surf += [Surface(f"b{k}", box_polyhedron(lo, hi), ("w",) * 6) for k, (lo, hi) in enumerate(boxes)]
    return surf


@pytest.mark.parametrize("with_room", [True, False])
def test_cast_rays_matches_slab_reference(rng, with_room):
    room_box = (ROOM_LO, ROOM_HI) if with_room else None
    boxes = random_boxes(rng, 6)
    surf = surfaces_of(room_box, boxes)
    n = 400
    o = rng.uniform(ROOM_LO + 0.01, ROOM_HI - 0.01, (n, 3))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    hit = Y.cast_rays(surf, o, d, chunk=97)  # odd chunk: exercises the chunk seams
    t_ref, s_ref, f_ref = reference_hits(room_box, boxes, o, d)
    np.testing.assert_array_equal(hit.surface, s_ref)
    np.testing.assert_array_equal(hit.face, f_ref)
    np.testing.assert_allclose(hit.t, t_ref, rtol=1e-12)
    offsets = face_offsets(surf)
    np.testing.assert_array_equal(hit.global_face, np.where(s_ref >= 0, offsets[np.maximum(s_ref, 0)] + f_ref, -1))
    h = hit.hit
    if with_room:
        assert h.all()
    else:
        assert 0 < h.sum() < n
    # points on the face plane, normals outward for solids and inward for the room
    planes = np.concatenate([s.polyhedron.planes for s in surf])[hit.global_face[h]]
    np.testing.assert_allclose(np.sum(hit.point[h] * planes[:, :3], axis=1) + planes[:, 3], 0.0, atol=1e-14)
    np.testing.assert_allclose(hit.point[h], o[h] + hit.t[h, None] * d[h], atol=1e-12)
    sign = np.where(hit.surface[h] == 0, -1.0, 1.0) if with_room else 1.0
    np.testing.assert_allclose(hit.normal[h], sign * planes[:, :3] if np.ndim(sign) == 0 else sign[:, None] * planes[:, :3], atol=0)
    # the receiving side faces the eye
    assert np.all(np.sum(hit.normal[h] * d[h], axis=1) < 0)
    assert np.all(np.isfinite(hit.point)) and np.all(np.isfinite(hit.normal))
    assert np.all(np.isinf(hit.t[~h])) and np.all(hit.point[~h] == 0)


def test_misses_and_rays_from_inside_a_solid():
    box = [Surface("b", box_polyhedron([0, 0, 0], [1, 1, 1]), ("w",) * 6)]
    o = np.array(
        [
            [0.5, 0.5, 0.5],  # inside, any direction
            [0.5, 0.5, 0.5],
            [2.0, 0.5, 0.5],  # pointing away
            [2.0, 2.0, 0.5],  # pointing at nothing
            [2.0, 1.5, 0.5],  # parallel to the y+ face, outside it
            [1.0, 0.5, 0.5],  # on the x+ face, leaving
            [2.0, 0.5, 0.5],  # proper hits, for contrast
            [2.0, 1.0, 0.5],  # in the plane of the y+ face: the solid is closed, its edge is hit
            [2.0, 1.0, 1.0],  # along an edge: the corner is hit
        ]
    )
    d = np.array([[1, 0, 0], [0, 0, -1], [1, 0, 0], [-1, 0, 0], [-1, 0, 0], [1, 0, 0], [-1, 0, 0], [-1, 0, 0], [-1, 0, 0]], dtype=float)
    hit = Y.cast_rays(box, o, d)
    assert list(hit.surface) == [-1] * 6 + [0] * 3
    assert list(hit.face) == [-1] * 6 + [1] * 3 and np.all(hit.t[6:] == 1.0)
    assert np.all(np.isinf(hit.t[:6]))
    for a in (hit.point, hit.normal):
        assert np.all(np.isfinite(a))
    # from inside a solid, the room beyond is still seen (the solid is culled, not the ray)
    room = Surface("room", box_polyhedron([-3, -3, -3], [3, 3, 3]), ("w",) * 6, is_room=True)
    hit = Y.cast_rays([room] + box, o[:1], d[:1])
    assert hit.surface[0] == 0 and hit.face[0] == 1 and hit.t[0] == 2.5
    # no surfaces and no rays
    assert np.all(Y.cast_rays([], o, d).surface == -1)
    assert Y.cast_rays(box, np.zeros((0, 3)), np.zeros((0, 3))).t.shape == (0,)


def test_a_room_seen_from_outside_shows_its_far_faces():
    room = Surface("room", box_polyhedron([0, 0, 0], [1, 1, 1]), ("w",) * 6, is_room=True)
    hit = Y.cast_rays([room], np.array([[-1.0, 0.5, 0.5], [-1.0, 3.0, 0.5]]), np.array([[1.0, 0, 0], [1.0, 0, 0]]))
    assert list(hit.face) == [1, -1] and hit.t[0] == 2.0
    np.testing.assert_array_equal(hit.normal[0], [-1, 0, 0])


@st.composite
def rigid_motions(draw):
    q = np.array(draw(st.lists(st.floats(-1, 1), min_size=4, max_size=4)))
    if np.linalg.norm(q) < 0.1:
        q = np.array([1.0, 0, 0, 0])
    w, x, y, z = q / np.linalg.norm(q)
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    offset = np.array(draw(st.lists(st.floats(-50, 50), min_size=3, max_size=3)))
    scale = draw(st.floats(0.01, 100))
    return rot, offset, scale


@given(rigid_motions())
def test_cast_rays_is_invariant_under_similarity(motion):
    rot, offset, scale = motion
    rng = np.random.default_rng(7)
    boxes = random_boxes(rng, 4)
    surf = surfaces_of((ROOM_LO, ROOM_HI), boxes)
    o = rng.uniform(ROOM_LO + 0.01, ROOM_HI - 0.01, (60, 3))
    d = rng.normal(size=(60, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    ref = Y.cast_rays(surf, o, d)
    moved = [dataclasses.replace(s, polyhedron=s.polyhedron.transformed(rot, offset, scale)) for s in surf]
    hit = Y.cast_rays(moved, scale * o @ rot.T + offset, d @ rot.T)
    np.testing.assert_array_equal(hit.global_face, ref.global_face)
    np.testing.assert_allclose(hit.t, scale * ref.t, rtol=1e-9)
    np.testing.assert_allclose(hit.point, scale * ref.point @ rot.T + offset, atol=1e-9 * scale * 10 + 1e-9 * np.abs(offset).max())
    np.testing.assert_allclose(hit.normal, ref.normal @ rot.T, atol=1e-9)


# ---------------------------------------------------------------------------
# render


@pytest.mark.parametrize("direct_kind", direct_fns())
@pytest.mark.parametrize("samples", [1, 4])
def test_wall_head_on_matches_point_source_closed_form(direct_kind, samples):
    scene = wall_scene(samples=samples)
    pic = R.render(scene, None, None, direct_fn=get_direct(direct_kind), view="luminance")
    p, t = wall_hits(scene, samples)
    e = point_source_e(p, np.array([-1.0, 0, 0]), scene.lights[0]).reshape(18, 24, samples).mean(axis=-1)
    np.testing.assert_allclose(pic.direct, e, rtol=1e-12)
    np.testing.assert_allclose(pic.illuminance, e, rtol=1e-12)
    np.testing.assert_array_equal(pic.indirect, 0.0)
    np.testing.assert_allclose(pic.luminance, 0.6 * e / np.pi, rtol=1e-12)
    np.testing.assert_array_equal(pic.face_id, WALL_FACE)
    np.testing.assert_allclose(pic.depth, t.reshape(18, 24, samples).mean(axis=-1), rtol=1e-12)
    assert pic.rgb.shape == (18, 24, 3) and pic.rgb.min() >= 0 and pic.rgb.max() <= 1
    assert pic.metadata["scene"] == "wall" and pic.metadata["samples"] == samples
    assert pic.metadata["camera"]["fov"] == 60.0


def mesh_kinds():
    return [
        pytest.param("grid", id="grid-mesh"),
        pytest.param("real", id="real-mesh", marks=pytest.mark.skipif(not HAVE_MESH, reason="nishita_jax.mesh not written yet")),
    ]


def get_mesh(kind, scene):
    if kind == "grid":
        mesh = GridMesh(WALL_FACE, np.array([4.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), 0.5, 0.5, 8, 6)
        return mesh, grid_lookup()
    from nishita_jax import mesh as M

    return M.build_mesh(scene, width=0.5), None


@pytest.mark.parametrize("mesh_kind", mesh_kinds())
@pytest.mark.parametrize("direct_kind", direct_fns())
def test_pixel_in_an_umbra_gets_only_indirect_light(direct_kind, mesh_kind):
    box = (np.array([2.8, 1.3, 1.3]), np.array([3.2, 1.7, 1.7]))  # between the light and the wall
    light = np.array([2.0, 0.5, 1.5])
    scene = wall_scene(solids=[box], light=light, samples=4)
    mesh, lookup = get_mesh(mesh_kind, scene)
    values = 5.0 + mesh.points[:, 1] + 2.0 * mesh.points[:, 2]
    pic = R.render(scene, mesh, values, direct_fn=get_direct(direct_kind, [box]), lookup=lookup, view="illuminance")
    p, _ = wall_hits(scene, 4)
    shadowed = point_shadowed(p, light, [box]).reshape(18, 24, 4)
    on_wall = (pic.face_id == WALL_FACE)
    umbra = shadowed.all(axis=-1) & on_wall
    lit = ~shadowed.any(axis=-1) & on_wall
    # hits on the wall that no sample of the box's silhouette covers
    hit = Y.cast_rays(scene.surfaces, *Y.camera_rays(scene.camera, 4))
    clear = (hit.global_face == WALL_FACE).reshape(18, 24, 4).all(axis=-1)
    assert (umbra & clear).sum() >= 4 and (lit & clear).sum() > 100
    m = umbra & clear
    np.testing.assert_array_equal(pic.direct[m], 0.0)
    assert np.all(pic.indirect[m] > 5.0)
    np.testing.assert_allclose(pic.illuminance[m], pic.indirect[m], rtol=0, atol=0)
    e = point_source_e(p, np.array([-1.0, 0, 0]), scene.lights[0]).reshape(18, 24, 4).mean(axis=-1)
    np.testing.assert_allclose(pic.direct[lit & clear], e[lit & clear], rtol=1e-12)
    # the box is seen, and its visible face is the entered one (x- faces the eye)
    assert np.any(pic.face_id == 6 + 0)


def test_indirect_interpolates_the_mesh_exactly():
    scene = wall_scene(samples=4)
    mesh = GridMesh(WALL_FACE, np.array([4.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), 0.5, 0.5, 8, 6)

    def f(q):  # linear in position: bilinear interpolation reproduces it exactly
        return 10.0 + 3.0 * q[:, 1] + 2.0 * q[:, 2]

    values = f(mesh.points)
    lookup = grid_lookup()
    # at the mesh points themselves, the stored values come back
    got = R.interpolate_indirect(mesh, values, np.full(mesh.n, WALL_FACE), mesh.points, lookup=lookup)
    np.testing.assert_allclose(got, values, rtol=1e-14)
    # and not on other faces
    np.testing.assert_array_equal(R.interpolate_indirect(mesh, values, np.array([0, 5, -1]), mesh.points[:3], lookup=lookup), 0.0)
    pic = R.render(scene, mesh, values, direct_fn=make_fake_direct(), lookup=lookup)
    p, _ = wall_hits(scene, 4)
    np.testing.assert_allclose(pic.indirect, f(p).reshape(18, 24, 4).mean(axis=-1), rtol=1e-12)
    np.testing.assert_allclose(pic.illuminance, pic.direct + pic.indirect, rtol=1e-14)
    np.testing.assert_allclose(pic.luminance, 0.6 * pic.illuminance / np.pi, rtol=1e-14)


@pytest.mark.skipif(not HAVE_MESH, reason="nishita_jax.mesh not written yet")
def test_indirect_with_the_real_mesh_is_exact_at_mesh_points():
    from nishita_jax import mesh as M

    scene = wall_scene()
    mesh = M.build_mesh(scene, width=0.5)
    values = 1.0 + np.arange(mesh.n) % 7
    gf = scene.face_offsets()[mesh.surface] + np.array([mesh.faces[k].face for k in mesh.face])
    got = R.interpolate_indirect(mesh, values, gf, mesh.points)
    np.testing.assert_allclose(got, values, rtol=1e-12)
    # a linear function on the (fully meshed, rectangular) wall is reproduced at the pixels
    pic = R.render(scene, mesh, 10.0 + 3.0 * mesh.points[:, 1] + 2.0 * mesh.points[:, 2], direct_fn=make_fake_direct())
    p, _ = wall_hits(scene, 1)
    np.testing.assert_allclose(pic.indirect, (10.0 + 3.0 * p[:, 1] + 2.0 * p[:, 2]).reshape(18, 24), rtol=1e-12)


def test_patch_reflectance_and_owner_and_unshadowed():
    patch = Patch(np.array([[4.0, 1.5, 1.0], [4.0, 1.5, 2.0], [4.0, 2.5, 2.0], [4.0, 2.5, 1.0]]), "glass")
    box = (np.array([2.5, 2.6, 0.0]), np.array([3.0, 3.0, 1.0]))
    scene = wall_scene(solids=[box], patches=[patch], samples=1)
    calls = []
    mesh = GridMesh(WALL_FACE, np.array([4.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), 0.5, 0.5, 8, 6)
    pic = R.render(
        scene, mesh, np.full(mesh.n, 7.0), direct_fn=make_fake_direct([box], calls), lookup=grid_lookup(),
        view="panels", indirect_unshadowed=np.full(mesh.n, 9.0),
    )
    hit = Y.cast_rays(scene.surfaces, *Y.camera_rays(scene.camera, 1))
    on = hit.hit
    inside = (hit.global_face == WALL_FACE) & (np.abs(hit.point[:, 1] - 2.0) < 0.5) & (np.abs(hit.point[:, 2] - 1.5) < 0.5)
    rho = np.where(inside, 0.1, np.where(hit.surface == 1, 0.3, 0.6)).reshape(18, 24)
    assert inside.sum() > 20 and (hit.surface == 1).sum() > 5
    np.testing.assert_allclose(pic.luminance, rho * pic.illuminance / np.pi, rtol=1e-14)
    # owner: the solid index for points on the box, -1 on the room; direct light is
    # computed once, with shadows: the lower-left panel of Fig. 5(e) differs from the
    # upper left only in its interreflection (solved with v_ij = 1)
    assert [c["shadows"] for c in calls] == [True]
    np.testing.assert_array_equal(calls[0]["owner"], np.where(hit.surface[on] == 1, 0, -1))
    expected = pic.direct + np.where(hit.global_face == WALL_FACE, 9.0, 0.0).reshape(18, 24)
    np.testing.assert_allclose(pic.unshadowed, expected, rtol=1e-14)
    assert pic.rgb.shape[0] > 2 * 18 and pic.rgb.shape[1] > 2 * 24


def test_a_patch_on_the_second_of_two_coplanar_faces_is_drawn():
    """Regression: render placed each patch on the first face whose plane held it, so a board on
    the second of two desks of one height was drawn in the desk's material.  The scene places
    patches once (`Patch.faces`) and render reads them."""
    from nishita_jax.scenefile import scene_from_dict

    scene = scene_from_dict({
        "materials": {"wall": 0.5, "desk": 0.4, "board": 0.1},
        "room": {"min": [0, 0, 0], "max": [4, 3, 2.5], "material": "wall"},
        "solid": [{"name": "a", "min": [0.5, 1, 0], "max": [1.5, 2, 0.75], "material": "desk"},
                  {"name": "b", "min": [2.5, 1, 0], "max": [3.5, 2, 0.75], "material": "desk"}],
        "patch": [{"vertices": [[2.8, 1.2, 0.75], [3.2, 1.2, 0.75], [3.2, 1.8, 0.75], [2.8, 1.8, 0.75]], "material": "board"}],
    })
    assert scene.patches[0].faces == (scene.face_offsets()[2] + 5,)
    down = np.array([[0, 0, -1.0]] * 3)
    hit = Y.cast_rays(scene.surfaces, np.array([[3.0, 1.5, 2.0], [1.0, 1.5, 2.0], [2.6, 1.5, 2.0]]), down)
    np.testing.assert_array_equal(R._hit_reflectance(scene, hit, R.face_reflectance(scene)), [0.1, 0.4, 0.4])


def test_render_never_returns_nan_when_rays_miss():
    scene = wall_scene()
    outside = dataclasses.replace(scene.camera, eye=np.array([-3.0, 2.0, 1.5]), fov=120.0)
    scene = dataclasses.replace(scene, camera=outside)
    pic = R.render(scene, None, None, direct_fn=make_fake_direct(), view="illuminance")
    miss = pic.face_id == -1
    assert miss.any() and (~miss).any()
    for a in (pic.luminance, pic.illuminance, pic.direct, pic.indirect, pic.depth, pic.rgb):
        assert np.all(np.isfinite(a))
    assert np.all(pic.illuminance[miss] == 0) and np.all(pic.depth[miss] == 0)


def test_render_scales_as_inverse_square():
    small = wall_scene(samples=1)
    s = 3.0
    big_room = Surface("room", box_polyhedron(s * ROOM_LO, s * ROOM_HI), ("wall",) * 6, is_room=True)
    cam = dataclasses.replace(small.camera, eye=s * small.camera.eye, target=s * small.camera.target)
    big = dataclasses.replace(small, room=big_room, camera=cam, lights=(PointLight(s * small.lights[0].position, 800.0),))
    a = R.render(small, None, None, direct_fn=make_fake_direct())
    b = R.render(big, None, None, direct_fn=make_fake_direct())
    np.testing.assert_allclose(b.illuminance, a.illuminance / s**2, rtol=1e-12)
    np.testing.assert_allclose(b.depth, s * a.depth, rtol=1e-12)


def test_render_refuses_bad_input():
    scene = wall_scene()
    fake = make_fake_direct()
    with pytest.raises(ArgumentError, match="view"):
        R.render(scene, None, None, direct_fn=fake, view="xray")
    with pytest.raises(ArgumentError, match="indirect_unshadowed"):
        R.render(scene, None, None, direct_fn=fake, view="panels")
    with pytest.raises(ArgumentError, match="camera"):
        R.render(dataclasses.replace(scene, camera=None), None, None, direct_fn=fake)
    mesh = GridMesh(WALL_FACE, np.array([4.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), 0.5, 0.5, 8, 6)
    with pytest.raises(ArgumentError, match="one per mesh point"):
        R.render(scene, mesh, np.ones(3), direct_fn=fake, lookup=grid_lookup())
    with pytest.raises(ArgumentError, match="one per mesh point"):
        R.render(scene, mesh, np.full(mesh.n, np.nan), direct_fn=fake, lookup=grid_lookup())


def test_progress_bar_and_chunks_do_not_change_the_result(capsys):
    scene = wall_scene(samples=2)
    a = R.render(scene, None, None, direct_fn=make_fake_direct(), progress=False)
    b = R.render(scene, None, None, direct_fn=make_fake_direct(), progress=True, chunk=100)
    assert "render" in capsys.readouterr().err
    np.testing.assert_array_equal(a.illuminance, b.illuminance)
    np.testing.assert_array_equal(a.face_id, b.face_id)


def test_area_and_polyhedron_sources_are_seen_in_the_luminance_view():
    from nishita_jax.geometry import box_polyhedron as box
    from nishita_jax.scene import AreaLight, PolyhedronLight

    # a luminaire flush with the wall the camera faces, emitting towards the camera (-x) ...
    lamp = np.array([[4.0, 1.5, 1.2], [4.0, 1.5, 1.8], [4.0, 2.5, 1.8], [4.0, 2.5, 1.2]])
    lamp = lamp if np.allclose(AreaLight(lamp, 1.0).normal, [-1, 0, 0]) else lamp[::-1]
    # ... one emitting into the wall (never seen), and a glowing cube
    away = lamp[::-1] + np.array([0.0, -1.2, 0.0])
    cube = PolyhedronLight(box([3.0, 2.7, 1.0], [3.2, 2.9, 1.2]), 700.0)
    scene = wall_scene(samples=1)
    scene = dataclasses.replace(scene, lights=scene.lights + (AreaLight(lamp, 3000.0), AreaLight(away, 5000.0), cube))

    def point_only(points, normals, lights, occluders, **kw):
        return make_fake_direct()(points, normals, [l for l in lights if isinstance(l, PointLight)], occluders, **kw)

    pic = R.render(scene, None, None, direct_fn=point_only)
    p, t = wall_hits(scene, 1)
    o, d = Y.camera_rays(scene.camera, 1)
    in_lamp = (np.abs(p[:, 1] - 2.0) < 0.5) & (np.abs(p[:, 2] - 1.5) < 0.3)
    cube_t = np.array([slab(oo, dd, np.array([3.0, 2.7, 1.0]), np.array([3.2, 2.9, 1.2])) for oo, dd in zip(o, d)])
    in_cube = (cube_t[:, 0] < cube_t[:, 2]) & (cube_t[:, 0] > 0) & (cube_t[:, 0] < t)
    assert in_lamp.sum() > 10 and in_cube.sum() > 3 and not np.any(in_lamp & in_cube)
    e = point_source_e(p, np.array([-1.0, 0, 0]), scene.lights[0])
    expected = 0.6 * e / np.pi + np.where(in_lamp, 3000.0, 0.0) + np.where(in_cube, 700.0, 0.0)
    np.testing.assert_allclose(pic.luminance, expected.reshape(18, 24), rtol=1e-12)
    # the illuminance views show the surface behind the sources
    np.testing.assert_allclose(pic.illuminance, e.reshape(18, 24), rtol=1e-12)
    # a solid in front hides a source
    glow = R.emitted_luminance(scene.lights, o, d, np.full(len(o), 0.5), length_scale=5.0)
    np.testing.assert_array_equal(glow, 0.0)


# ---------------------------------------------------------------------------
# supersampling at edges only


def test_edge_pixels_marks_both_sides_of_a_step_and_nothing_on_a_smooth_ramp():
    ramp = np.linspace(100.0, 101.0, 12)[None, :].repeat(8, axis=0)  # 0.08 % per pixel
    face = np.zeros((8, 12), dtype=np.int64)
    assert not supersample.edge_pixels(face, ramp[..., None]).any()
    step = ramp.copy()
    step[:, 6:] *= 1.05  # a shadow edge between columns 5 and 6
    marked = supersample.edge_pixels(face, step[..., None])
    assert marked[:, 5:7].all() and not marked[:, :5].any() and not marked[:, 7:].any()
    # a change of face marks too, whatever the values; diagonal neighbours count
    other = face.copy()
    other[3, 4] = 7
    marked = supersample.edge_pixels(other, ramp[..., None])
    assert marked[2:5, 3:6].all() and marked.sum() == 9
    # differences under the floor (1e-3 of the brightest) do not count: the dark side of a shadow
    dark = np.where(np.arange(12)[None, :] < 6, 1000.0, 0.0) + np.zeros((8, 1))
    dark[:, 8] = 0.5  # 0 -> 0.5 is a step of 100 % but 5e-4 of the brightest
    marked = supersample.edge_pixels(face, dark[..., None])
    assert marked[:, 5:7].all() and not marked[:, 7:].any()


@pytest.fixture
def edges_at_any_size(monkeypatch):
    """These pictures are below `supersample.EDGES_FROM_RAYS`: let "edges" look for edges anyway."""
    monkeypatch.setattr(R, "EDGES_FROM_RAYS", 0)


@pytest.mark.parametrize("direct_kind", direct_fns())
def test_edges_supersampling_traces_edge_pixels_as_all_does_and_the_rest_at_their_centre(direct_kind, edges_at_any_size):
    box = (np.array([2.8, 1.3, 1.3]), np.array([3.2, 1.7, 1.7]))
    light = np.array([2.0, 0.5, 1.5])
    scene = wall_scene(solids=[box], light=light, samples=4, width=48, height=36)
    fn = get_direct(direct_kind, [box])
    full = R.render(scene, None, None, direct_fn=fn, view="illuminance")
    edges = R.render(scene, None, None, direct_fn=fn, view="illuminance", supersample="edges")
    centre = R.render(dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, samples=1)), None, None, direct_fn=fn,
                      view="illuminance")
    n = edges.metadata["supersampled_pixels"]
    assert edges.metadata["supersample"] == "edges" and 0 < n < 0.5 * 48 * 36
    assert edges.metadata["rays"] == 48 * 36 + 4 * n < full.metadata["rays"] == 4 * 48 * 36
    # a pixel is either its sub-grid's mean (as "all", to the bit) or its centre sample
    same = edges.illuminance == full.illuminance
    at_centre = edges.illuminance == centre.illuminance
    assert np.all(same | at_centre) and same.sum() >= n
    # the box's silhouette and the shadow's edge (a point source: a hard step) are supersampled
    mixed = (full.face_id != np.roll(full.face_id, 1, axis=1)) | (np.abs(np.diff(full.illuminance, axis=1, prepend=0.0)) > 0.1 * full.illuminance)
    interior = np.zeros_like(mixed)
    interior[1:-1, 1:-1] = True
    assert np.all(same[mixed & interior])
    # where only the centre was traced, light is smooth: the centre is within 1 % of the sub-grid's mean
    np.testing.assert_allclose(edges.illuminance, full.illuminance, rtol=1e-2)
    # supersample "all" (the default of these tests' camera) and samples 1 need no second pass
    assert full.metadata["supersampled_pixels"] == 48 * 36 and centre.metadata["supersampled_pixels"] == 0


def test_an_edge_between_two_centres_is_followed_from_the_pixels_beside_it(edges_at_any_size):
    # a small bright source seen at the wall: its rim passes between pixel centres, so the first
    # pass's centres miss part of it; the pixels beside every mixed sub-grid are traced in turn
    from nishita_jax.scene import AreaLight

    lamp = np.array([[4.0, 1.92, 1.43], [4.0, 1.92, 1.58], [4.0, 2.09, 1.58], [4.0, 2.09, 1.43]])
    lamp = lamp if np.allclose(AreaLight(lamp, 1.0).normal, [-1, 0, 0]) else lamp[::-1]
    scene = wall_scene(samples=16, width=24, height=18)
    scene = dataclasses.replace(scene, lights=scene.lights + (AreaLight(lamp, 3000.0),))
    fn = make_fake_direct()

    def point_only(points, normals, lights, occluders, **kw):
        return fn(points, normals, [l for l in lights if isinstance(l, PointLight)], occluders, **kw)

    full = R.render(scene, None, None, direct_fn=point_only)
    edges = R.render(scene, None, None, direct_fn=point_only, supersample="edges")
    # the wall shows 20-40 cd/m^2 here; a pixel a sixteenth covered by the lamp gets 3000 / 16 more
    glowing = full.luminance > 100.0
    rim = glowing & (full.luminance < 2900.0)
    assert glowing.sum() >= 4 and rim.sum() >= 4
    np.testing.assert_array_equal(edges.luminance[glowing], full.luminance[glowing])
    np.testing.assert_allclose(edges.luminance, full.luminance, rtol=1e-2)


def test_the_supersample_key_is_read_checked_and_written():
    from nishita_jax.errors import SceneError
    from nishita_jax.scenefile import scene_from_dict, scene_to_dict

    table = scene_to_dict(wall_scene(samples=4))
    assert table["camera"]["supersample"] == "all" and scene_from_dict(table).camera.supersample == "all"
    del table["camera"]["supersample"]
    scene = scene_from_dict(table)
    assert scene.camera.supersample == "edges"
    table["camera"]["supersample"] = "some"
    with pytest.raises(SceneError, match=r"camera.*supersample.*'edges', 'all'"):
        scene_from_dict(table)
    with pytest.raises(ArgumentError, match="supersample"):
        R.render(scene, None, None, direct_fn=make_fake_direct(), supersample="some")


def test_a_small_picture_gets_every_sub_grid():
    # a thumbnail: its centres have too few neighbours to show an edge (a 1 x 1 picture none)
    box = (np.array([2.8, 1.3, 1.3]), np.array([3.2, 1.7, 1.7]))
    for w, h in ((1, 1), (2, 2), (24, 18)):
        scene = wall_scene(solids=[box], samples=4, width=w, height=h, supersample="edges")
        edges = R.render(scene, None, None, direct_fn=make_fake_direct([box]))
        full = R.render(scene, None, None, direct_fn=make_fake_direct([box]), supersample="all")
        np.testing.assert_array_equal(edges.illuminance, full.illuminance)
        assert edges.metadata["supersampled_pixels"] == w * h and edges.metadata["rays"] == 4 * w * h
