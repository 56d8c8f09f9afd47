"""The light protocol: every source kind answers every question, the same way.

One instance of each class is crossed with each question of `Light`; the
scene reader and a light built in Python are held to the same rules; the
exporters know every kind and refuse one they do not know.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest
from helpers import unchecked

import nishita_jax
import nishita_jax.scene
from nishita_jax import export
from nishita_jax._tolerance import TOL
from nishita_jax.direct import point_illuminance, polygon_illuminance, polyhedron_illuminance, segment_illuminance
from nishita_jax.errors import ArgumentError, ExportError, SceneError
from nishita_jax.geometry import box_polyhedron
from nishita_jax.ies import Photometry, ies_candela_toward, load_ies
from nishita_jax.lights import (
    AreaLight,
    DirectResult,
    IESPointLight,
    Light,
    LinearLight,
    PointLight,
    PolyhedronLight,
    Seen,
    direct_illuminance,
    light_types,
)
from nishita_jax.scene import Scene
from nishita_jax.scenefile import scene_from_dict, scene_to_dict
from nishita_jax.shadows import Shadowed
from nishita_jax.volumes import VolumeStore

EXAMPLES = os.path.join(os.path.dirname(nishita_jax.__file__), "examples")
PHOTOMETRY = load_ies(os.path.join(EXAMPLES, "downlight.ies"))
SCALE = 10.0
PANEL = np.array([[1.0, 1.0, 2.5], [1.0, 2.0, 2.5], [2.0, 2.0, 2.5], [2.0, 1.0, 2.5]])  # emits down


def _lights() -> dict[str, Light]:
    return {
        "point": PointLight(np.array([2.0, 1.5, 2.4]), 500.0),
        "ies": IESPointLight(
            np.array([1.5, 1.0, 2.3]), PHOTOMETRY, np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]),
            PHOTOMETRY.factor * 0.9, path="downlight.ies",
        ),
        "linear": LinearLight(np.array([3.0, 0.5, 2.4]), np.array([3.0, 2.5, 2.4]), 100.0),
        "area": AreaLight(PANEL, 1000.0),
        "polyhedron": PolyhedronLight(box_polyhedron([3.0, 1.0, 2.2], [3.3, 1.2, 2.4]), 500.0),
    }


LIGHTS = _lights()


def _closed_form(light: Light, p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Each kind's closed form, called by hand."""
    if isinstance(light, IESPointLight):
        cd = ies_candela_toward(light.photometry, light.aim, light.c0, light.scale, light.position, p)
        return point_illuminance(p, n, light.position, cd)
    if isinstance(light, PointLight):
        return point_illuminance(p, n, light.position, light.intensity)
    if isinstance(light, LinearLight):
        return segment_illuminance(p, n, light.start, light.end, light.intensity)
    if isinstance(light, AreaLight):
        return polygon_illuminance(p, n, light.vertices, light.luminance)
    return polyhedron_illuminance(p, n, light.polyhedron, light.luminance)


def _receivers(rng, n=200):
    """Points on the floor and on random planes in a 4 x 3 x 2.5 m room, the corners of the room too."""
    p = rng.uniform([0.0, 0.0, 0.0], [4.0, 3.0, 2.1], size=(n, 3))
    normals = rng.normal(size=(n, 3)) + [0.0, 0.0, 1.0]
    return p, normals / np.linalg.norm(normals, axis=1, keepdims=True)


def _source_points(light: Light) -> np.ndarray:
    if isinstance(light, (PointLight, IESPointLight)):
        return light.position[None]
    if isinstance(light, LinearLight):
        return np.stack([light.start, light.end])
    if isinstance(light, AreaLight):
        return light.vertices
    return light.polyhedron.vertices


# ---------------------------------------------------------------- the whole protocol, for every kind


def test_every_kind_is_tested():
    assert {type(light) for light in LIGHTS.values()} == {c for c in Light.__subclasses__() if c.__module__ == "nishita_jax.lights"}


@pytest.mark.parametrize("kind", LIGHTS)
def test_flux_and_bounds(kind):
    light = LIGHTS[kind]
    assert light.flux() > 0.0
    box = light.bounds()
    assert box.shape == (2, 3) and np.all(box[0] <= box[1])
    inside = _source_points(light)
    assert np.all(inside >= box[0]) and np.all(inside <= box[1])


@pytest.mark.parametrize("kind", LIGHTS)
def test_illuminance_is_the_closed_form(kind, rng):
    light = LIGHTS[kind]
    p, n = _receivers(rng)
    e = light.illuminance(p, n)
    np.testing.assert_array_equal(e, _closed_form(light, p, n))
    assert e.shape == (len(p),) and np.all(e >= 0.0) and np.any(e > 0.0)


@pytest.mark.parametrize("kind", LIGHTS)
def test_shadow_test_without_occluders_is_the_unshadowed_value(kind, rng):
    light = LIGHTS[kind]
    p, n = _receivers(rng)
    free = light.illuminance(p, n)
    got = light.shadowed(p, n, free, occluders=(), owner=np.full(len(p), -1), length_scale=SCALE)
    assert isinstance(got, Shadowed)
    np.testing.assert_array_equal(got.illuminance, free)
    np.testing.assert_array_equal(got.lit, free > 0.0)
    assert not got.umbra.any() and not got.exact.any()
    # direct_illuminance normalises the normals once more, as it always has
    res = direct_illuminance(p, n, [light], [], length_scale=SCALE)
    np.testing.assert_array_equal(res.total, light.illuminance(p, n / np.linalg.norm(n, axis=1, keepdims=True)))


@pytest.mark.parametrize("kind", LIGHTS)
def test_shadow_test_settles_each_reached_point_once(kind, rng):
    light = LIGHTS[kind]
    p, n = _receivers(rng, 400)
    desk = box_polyhedron([1.2, 1.1, 0.0], [2.6, 1.8, 0.72])
    outside = ~np.all((p > [1.2, 1.1, 0.0]) & (p < [2.6, 1.8, 0.72]), axis=1)
    p, n = p[outside], n[outside]
    free = light.illuminance(p, n)
    got = light.shadowed(p, n, free, occluders=(desk,), owner=np.full(len(p), -1), length_scale=SCALE)
    masks = np.stack([got.lit, got.umbra, got.exact]).astype(int)
    np.testing.assert_array_equal(masks.sum(axis=0), (free > 0.0).astype(int))
    np.testing.assert_array_equal(got.illuminance[got.lit], free[got.lit])
    assert np.all(got.illuminance[got.umbra] == 0.0) and got.umbra.any()
    assert np.all(got.illuminance <= free * (1 + 1e-12) + 1e-12)


@pytest.mark.parametrize("kind", LIGHTS)
def test_a_volume_store_builds_each_source_once_and_changes_no_value(kind, rng, monkeypatch):
    """Three passes over different points (as a prepare's targets, mesh points and cells) with one
    `VolumeStore`: each source's shadow volumes are built once, and every value, and how each
    point was settled, is the one a pass without the store gives."""
    import nishita_jax.shadows as shadows
    import nishita_jax.volumes as volumes

    built = []
    real = volumes.shadow_volumes
    for module in (shadows, volumes):  # a pass without a store builds in shadows, a store in volumes
        monkeypatch.setattr(module, "shadow_volumes", lambda *a, **k: built.append(k["reach"]) or real(*a, **k))
    light = LIGHTS[kind]
    solids = (box_polyhedron([1.2, 1.1, 0.0], [2.6, 1.8, 0.72]), box_polyhedron([0.2, 2.0, 0.0], [0.8, 2.9, 1.9]))
    store = VolumeStore.spanning(solids, SCALE)
    passes = [_receivers(rng, k) for k in (30, 300, 80)]
    with_store = [light.shadowed(p, n, light.illuminance(p, n), occluders=solids, owner=np.full(len(p), -1), length_scale=SCALE,
                                 store=store) for p, n in passes]
    once = len(built)
    alone = [light.shadowed(p, n, light.illuminance(p, n), occluders=solids, owner=np.full(len(p), -1), length_scale=SCALE)
             for p, n in passes]
    if isinstance(light, (PointLight, IESPointLight)):
        assert once == 0  # a point source has no volumes
    else:
        faces = len(light.polyhedron.faces) if isinstance(light, PolyhedronLight) else 1
        assert 1 <= once <= faces and all(r == SCALE for r in built[:once])
        assert len(built) - once >= 3  # without the store, every pass builds its own
    for a, b in zip(with_store, alone):
        for field in ("illuminance", "lit", "umbra", "exact"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    # a longer reach than the store's, or other solids: built for that pass, not taken from the store
    far = np.array([[30.0, 1.0, 1.0]]), np.array([[-1.0, 0.0, 0.0]])
    before = len(built)
    light.shadowed(*far, light.illuminance(*far), occluders=solids, owner=np.array([-1]), length_scale=SCALE, store=store)
    light.shadowed(*passes[0], light.illuminance(*passes[0]), occluders=solids[:1], owner=np.full(30, -1), length_scale=SCALE,
                   store=store)
    assert isinstance(light, (PointLight, IESPointLight)) or len(built) > before


def test_sources_in_one_plane_clip_the_solids_across_it_once(rng, monkeypatch):
    """Two ceiling panels in one plane and a column through it: the store clips the column to the
    panels' lit side once for both (the 2,000 m^2 floor's 112 panels clipped its cores and columns
    112 times), and each panel's light is the one it gives alone."""
    from nishita_jax.geometry import ConvexPolyhedron

    clips = []
    real = ConvexPolyhedron.clipped
    monkeypatch.setattr(ConvexPolyhedron, "clipped", lambda self, cut: clips.append(1) or real(self, cut))
    column = box_polyhedron([2.0, 2.0, 0.0], [2.3, 2.3, 3.0])  # floor to ceiling: across the panels' plane
    desk = box_polyhedron([0.6, 0.6, 0.0], [1.6, 1.2, 0.72])
    panels = [AreaLight(vertices=np.array([[x, 1.0, 2.8], [x, 1.6, 2.8], [x + 0.6, 1.6, 2.8], [x + 0.6, 1.0, 2.8]]), luminance=2000.0)
              for x in (0.8, 2.6)]
    p, n = _receivers(rng, 200)
    store = VolumeStore.spanning((column, desk), SCALE)
    shared = [light.shadowed(p, n, light.illuminance(p, n), occluders=(column, desk), owner=np.full(len(p), -1),
                             length_scale=SCALE, store=store) for light in panels]
    assert len(clips) == 1 and all(got.illuminance.max() > 0.0 and got.exact.any() for got in shared)
    for light, got in zip(panels, shared):
        alone = light.shadowed(p, n, light.illuminance(p, n), occluders=(column, desk), owner=np.full(len(p), -1),
                               length_scale=SCALE)
        np.testing.assert_array_equal(got.illuminance, alone.illuminance)
    assert len(clips) == 3  # without a store, each source clips its own


@pytest.mark.parametrize("kind", LIGHTS)
def test_scene_file_round_trip_gives_an_equal_light(kind):
    light = LIGHTS[kind]
    table = light.to_dict()
    scene = scene_from_dict({"light": [table]}, base_dir=EXAMPLES)
    again = scene.lights[0]
    assert type(again) is type(light)
    assert again.to_dict() == table
    for field in dataclasses.fields(light):
        a, b = getattr(light, field.name), getattr(again, field.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
        elif isinstance(a, Photometry):
            np.testing.assert_array_equal(a.table, b.table)
            assert a.factor == b.factor
        elif hasattr(a, "vertices"):  # the same solid; a box comes back as its hull, faces in another order
            np.testing.assert_array_equal(a.vertices, b.vertices)
            rows = lambda planes: planes[np.lexsort(planes.T[::-1])]  # noqa: E731
            np.testing.assert_allclose(rows(a.planes), rows(b.planes), rtol=0, atol=1e-15)
        elif isinstance(a, float):
            assert b == pytest.approx(a, rel=1e-15), field.name
        else:
            assert a == b, field.name


@pytest.mark.parametrize("kind", LIGHTS)
def test_what_the_camera_sees(kind):
    light = LIGHTS[kind]
    # rays straight up from below the room's middle, and straight down from above it
    xy = np.array([[1.5, 1.5], [3.15, 1.1], [0.2, 0.2]])
    up = light.seen(np.c_[xy, np.zeros(3)], np.tile([0.0, 0.0, 1.0], (3, 1)), np.full(3, 10.0), length_scale=SCALE)
    down = light.seen(np.c_[xy, np.full(3, 5.0)], np.tile([0.0, 0.0, -1.0], (3, 1)), np.full(3, 10.0), length_scale=SCALE)
    assert isinstance(up, Seen) and isinstance(down, Seen)
    if kind == "area":  # seen from below only (it emits down), at its plane
        assert up.rows.tolist() == [0] and down.rows.size == 0
        assert up.t[0] == pytest.approx(2.5) and up.luminance == 1000.0
    elif kind == "polyhedron":  # from outside, on the face each ray enters
        assert up.rows.tolist() == [1] and down.rows.tolist() == [1]
        assert up.t[0] == pytest.approx(2.2) and down.t[0] == pytest.approx(2.6) and down.luminance == 500.0
    else:  # no area: never seen
        assert up.rows.size == 0 and down.rows.size == 0
    # nothing is seen behind a nearer surface
    assert light.seen(np.c_[xy, np.zeros(3)], np.tile([0.0, 0.0, 1.0], (3, 1)), np.full(3, 1.0), length_scale=SCALE).rows.size == 0


# ---------------------------------------------------------------- validation, from Python and from the file

BAD = [
    (lambda: PointLight(np.array([1.0, np.nan, 2.0]), 5.0), "PointLight.position", "not finite"),
    (lambda: PointLight(np.array([1.0, 2.0]), 5.0), "PointLight.position", "[x, y, z]"),
    (lambda: PointLight(np.zeros(3), -5.0), "PointLight.intensity", "at least 0"),
    (lambda: PointLight(np.zeros(3), float("inf")), "PointLight.intensity", "finite"),
    (lambda: PointLight(np.zeros(3), "bright"), "PointLight.intensity", "number"),
    (lambda: LinearLight(np.ones(3), np.ones(3), 5.0), "LinearLight.end", "no length"),
    (lambda: LinearLight(np.zeros(3), np.ones(3), -1.0), "LinearLight.intensity", "at least 0"),
    (lambda: AreaLight(PANEL + np.array([[0, 0, 0], [0, 0, 0], [0, 0, -0.1], [0, 0, 0]]), 1.0), "AreaLight.vertices", "not planar"),
    (lambda: AreaLight(np.insert(PANEL, 2, [1.5, 1.5, 2.5], axis=0), 1.0), "AreaLight.vertices", "not convex"),
    (lambda: AreaLight(np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2.0]]), 1.0), "AreaLight.vertices", "no area"),
    (lambda: AreaLight(PANEL[:2], 1.0), "AreaLight.vertices", "at least 3 vertices"),
    (lambda: AreaLight(PANEL, -1.0), "AreaLight.luminance", "at least 0"),
    (lambda: PolyhedronLight(PANEL, 1.0), "PolyhedronLight.polyhedron", "ConvexPolyhedron"),
    (lambda: PolyhedronLight(box_polyhedron(np.zeros(3), np.ones(3)), float("nan")), "PolyhedronLight.luminance", "finite"),
    (lambda: IESPointLight(np.zeros(3), "lamp.ies", np.array([0, 0, -1.0]), np.array([1.0, 0, 0]), 1.0), "IESPointLight.photometry", "Photometry"),
    (lambda: IESPointLight(np.zeros(3), PHOTOMETRY, np.zeros(3), np.array([1.0, 0, 0]), 1.0), "IESPointLight.aim", "zero vector"),
    (lambda: IESPointLight(np.zeros(3), PHOTOMETRY, np.array([0, 0, -1.0]), np.array([0, 0, 3.0]), 1.0), "IESPointLight.c0", "parallel"),
    (lambda: IESPointLight(np.zeros(3), PHOTOMETRY, np.array([0, 0, -1.0]), np.array([1.0, 0, 0]), -1.0), "IESPointLight.scale", "at least 0"),
]


@pytest.mark.parametrize("build,where,fragment", BAD, ids=[f"{w}:{f}" for _, w, f in BAD])
def test_bad_light_built_in_python_is_refused_naming_the_field(build, where, fragment):
    with pytest.raises(SceneError) as info:
        build()
    assert str(info.value).startswith(where + ":"), str(info.value)
    assert fragment in str(info.value)


def test_python_and_file_share_one_rule():
    """The same broken polygon gives the same words from the reader and from Python."""
    skew = PANEL + np.array([[0, 0, 0], [0, 0, 0], [0, 0, -0.1], [0, 0, 0]])
    with pytest.raises(SceneError) as from_python:
        AreaLight(skew, 1.0)
    with pytest.raises(SceneError) as from_file:
        scene_from_dict({"light": [{"type": "area", "vertices": skew.tolist(), "luminance": 1.0}]})
    assert str(from_python.value).split(": ", 1) == ["AreaLight.vertices", str(from_file.value).split(": ", 1)[1]]
    assert str(from_file.value).startswith("light[0].vertices: polygon is not planar (")


def test_a_light_built_in_python_keeps_float64_arrays():
    light = PointLight([1, 2, 3], 7)
    assert light.position.dtype == np.float64 and light.position.tolist() == [1.0, 2.0, 3.0]
    assert isinstance(light.intensity, float)
    same = np.array([1.0, 2.0, 3.0])
    assert PointLight(same, 7.0).position is same  # no copy of an array that is already right


def test_reader_dispatches_on_the_type_key():
    assert light_types() == ("point", "linear", "area", "polyhedron")
    assert isinstance(scene_from_dict({"light": [LIGHTS["ies"].to_dict()]}, base_dir=EXAMPLES).lights[0], IESPointLight)
    with pytest.raises(SceneError, match=r"^light\[0\]\.type: unknown light type 'laser' \(expected point, linear, area or polyhedron\)$"):
        scene_from_dict({"light": [{"type": "laser"}]})


def test_the_light_names_stay_where_they_were():
    for name in ("PointLight", "IESPointLight", "LinearLight", "AreaLight", "PolyhedronLight", "Light"):
        assert getattr(nishita_jax.scene, name) is getattr(nishita_jax.lights, name) is getattr(nishita_jax, name)
    assert nishita_jax.direct_illuminance is direct_illuminance and nishita_jax.DirectResult is DirectResult


# ---------------------------------------------------------------- every light at once


def test_direct_illuminance_refuses_what_is_not_a_light(rng):
    p, n = _receivers(rng, 3)
    with unchecked(), pytest.raises(ArgumentError, match="light 1 is a dict, not a scene light"):
        direct_illuminance(p, n, [LIGHTS["point"], LIGHTS["point"].to_dict()], [], length_scale=SCALE)


@dataclasses.dataclass(frozen=True, eq=False)
class _Laser(Light):
    """A kind no exporter knows (not registered with the reader either)."""

    position: np.ndarray

    def flux(self):
        return 1.0

    def bounds(self):
        return np.stack([self.position, self.position])

    def illuminance(self, points, normals):
        return np.zeros(len(points))

    def shadowed(self, points, normals, free, *, occluders, owner, length_scale, store=None):
        return Shadowed.unoccluded(free)

    def to_dict(self):
        return {"type": "laser"}

    @classmethod
    def read(cls, table):
        raise table.err("type", "no lasers")


def test_a_new_kind_is_a_class_and_one_registration_per_exporter(tmp_path, rng):
    for kind in {type(light) for light in LIGHTS.values()}:
        assert kind in export.radiance_light.registry and kind in export.mitsuba_light.registry
    laser = _Laser(np.array([1.0, 1.0, 1.0]))
    p, n = _receivers(rng, 4)
    assert direct_illuminance(p, n, [laser], [box_polyhedron(np.zeros(3), np.ones(3) * 0.1)], length_scale=SCALE).total.sum() == 0.0
    scene = Scene(materials={}, lights=(laser,))
    with pytest.raises(ExportError, match=r"light\[0\]: .*_Laser"):
        export.export_radiance(scene, tmp_path)
    with pytest.raises(ExportError, match=r"light\[0\]: .*_Laser"):
        export.export_mitsuba(scene, tmp_path / "s.xml")
    assert not (tmp_path / "s_meshes").exists()  # refused before anything is written


def test_mitsuba_refuses_an_ies_light_before_writing(tmp_path):
    scene = scene_from_dict({"light": [LIGHTS["ies"].to_dict()]}, base_dir=EXAMPLES)
    with pytest.raises(ExportError, match=r"light\[0\]: Mitsuba 3 has no goniometric"):
        export.export_mitsuba(scene, tmp_path / "s.xml")
    assert list(tmp_path.iterdir()) == []


def test_scene_dict_of_every_kind():
    scene = scene_from_dict({"light": [l.to_dict() for l in LIGHTS.values()]}, base_dir=EXAMPLES)
    assert scene_to_dict(scene)["light"] == [l.to_dict() for l in LIGHTS.values()]


def test_every_tolerance_is_defined_once():
    # regression: two branches each added a field `on_face` (1e-6: a point on
    # a face; 1e-8: a cone's apex on a solid's face) and a dataclass keeps the
    # last default silently, so the patches were placed with the shadows' value
    import ast
    import inspect

    from nishita_jax import _tolerance

    body = ast.parse(inspect.getsource(_tolerance.Tolerance)).body[0].body
    names = [node.target.id for node in body if isinstance(node, ast.AnnAssign)]
    assert len(names) == len(set(names)), sorted({n for n in names if names.count(n) > 1})
    assert TOL.on_face == 1e-6 and TOL.parallel_plane == 1e-9


def test_tolerances_kept_their_values():
    """The shadows' private tolerances became TOL fields with the same values."""
    assert TOL.line_snap == 10.0 * TOL.on_surface
    assert TOL.on_line == 1e-4 * TOL.on_surface
    assert TOL.apex_on_face == 10.0 * TOL.on_surface
    assert TOL.graze == 1e-3 * TOL.on_surface
    assert (TOL.parallel_lines, TOL.parallel_source_plane, TOL.touch) == (1e-14, 1e-12, 1e-6)
    assert (TOL.parallel_axes, TOL.on_tube, TOL.at_apex, TOL.flush, TOL.c0_parallel, TOL.parallelogram) == (
        1e-9, 1e-12, 1e-12, 1e-9, 1e-9, 1e-9,
    )
