"""The scene file: every shipped example loads, every kind of bad input is refused
with one message naming the table, index and key."""

import copy
import os

import numpy as np
import pytest

from nishita_jax.examples import example_names, example_path
from nishita_jax.scene import SceneError
from nishita_jax.scenefile import load_scene, loads_scene, scene_from_dict, scene_to_dict

BASE = {
    "name": "test",
    "materials": {"wall": 0.5, "floor": 0.2, "desk": 0.4, "glass": 0.1},
    "room": {"min": [0, 0, 0], "max": [4, 3, 2.5], "material": "wall", "faces": {"z-": "floor"}},
    "solid": [{"name": "desk", "min": [1, 1, 0], "max": [2, 1.8, 0.7], "material": "desk"}],
    "patch": [{"vertices": [[4, 1, 1], [4, 2, 1], [4, 2, 2], [4, 1, 2]], "material": "glass"}],
    "light": [
        {"type": "point", "position": [2, 1.5, 2.4], "intensity": 500},
        {"type": "area", "vertices": [[1, 1, 2.5], [1, 2, 2.5], [2, 2, 2.5], [2, 1, 2.5]], "luminance": 1000},
        {"type": "linear", "start": [3, 0.5, 2.4], "end": [3, 2.5, 2.4], "intensity": 100},
        {"type": "polyhedron", "min": [3, 1, 2.2], "max": [3.3, 1.2, 2.4], "luminance": 500},
    ],
    "sensor": [{"name": "s", "position": [1.5, 1.4, 0.7], "normal": [0, 0, 1], "measured": 300.0}],
    "grid": [{"name": "g", "origin": [0.5, 0.5, 0.8], "u": [3, 0, 0], "v": [0, 2, 0], "nu": 4, "nv": 3}],
    "camera": {"eye": [3.5, 0.3, 1.5], "target": [1, 2, 1]},
    "solve": {"bounces": "auto", "tol": 1e-3, "method": "series"},
    "mesh": {"width": 0.25},
    "fit": {"free": ["wall"]},
}


def with_change(path, value):
    d = copy.deepcopy(BASE)
    node = d
    for key in path[:-1]:
        node = node[key]
    if value is DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


DELETE = object()


def test_base_scene_loads():
    scene = scene_from_dict(BASE)
    assert len(scene.solids) == 1 and len(scene.lights) == 4
    assert scene.room.face_materials == ("wall", "wall", "wall", "wall", "floor", "wall")
    assert np.allclose(scene.grids[0].normal, [0, 0, 1])


@pytest.mark.parametrize("name", example_names())
def test_examples_load(name):
    scene = load_scene(example_path(name))
    assert scene.lights


def test_round_trip_through_dict():
    scene = scene_from_dict(BASE)
    again = scene_from_dict(scene_to_dict(scene))
    assert scene_to_dict(again) == scene_to_dict(scene)
    assert again.materials == scene.materials
    assert np.allclose(again.solids[0].polyhedron.vertices, scene.solids[0].polyhedron.vertices)


BAD = [
    # (what changes, value, expected start of message, a fragment of the message)
    (("materials", "wall"), 1.0, "materials.wall", "below 1"),
    (("materials", "wall"), -0.1, "materials.wall", "at least 0"),
    (("materials", "wall"), float("nan"), "materials.wall", "finite"),
    (("materials", "wall"), "white", "materials.wall", "number"),
    (("room", "material"), "plaster", "room.material", "unknown material 'plaster'"),
    (("room", "faces"), {"z-": "marble"}, "room.faces.z-", "unknown material"),
    (("room", "faces"), {"top": "floor"}, "room.faces.top", "unknown key"),
    (("room", "max"), [4, 0, 2.5], "room.max", "degenerate"),
    (("room", "min"), DELETE, "room.min", "missing"),
    (("solid", 0, "min"), DELETE, "solid[0].min", "missing"),
    (("solid", 0, "max"), [2, 1.8], "solid[0].max", "3 coordinates"),
    (("solid", 0), {"name": "flat", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], "material": "desk"}, "solid[0].vertices", "degenerate"),
    (("solid", 0), {"vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], "material": "desk", "faces": {"z+": "desk"}}, "solid[0].faces", "boxes"),
    (("solid", 0, "material"), DELETE, "solid[0].material", "missing"),
    (("patch", 0, "vertices"), [[4, 1, 1], [4, 2, 1], [4, 2, 2], [4.2, 1, 2]], "patch[0].vertices", "not planar"),
    (("patch", 0, "vertices"), [[4, 1, 1], [4, 2, 1], [4, 1.5, 1.2], [4, 2, 2], [4, 1, 2]], "patch[0].vertices", "not convex"),
    (("patch", 0, "vertices"), [[3, 1, 1], [3, 2, 1], [3, 2, 2], [3, 1, 2]], "patch[0].vertices", "on no face"),
    (("patch", 0, "vertices"), [[4, 2.5, 1], [4, 3.5, 1], [4, 3.5, 2], [4, 2.5, 2]], "patch[0].vertices", "on no face"),
    (("patch", 0, "material"), "steel", "patch[0].material", "unknown material"),
    (("light", 0, "type"), "laser", "light[0].type", "unknown light type"),
    (("light", 0, "intensity"), DELETE, "light[0].intensity", "missing"),
    (("light", 0, "intensity"), -5, "light[0].intensity", "at least 0"),
    (("light", 0, "position"), [1, float("nan"), 2], "light[0].position", "not finite"),
    (("light", 0, "ies"), "nowhere.ies", "light[0].intensity", "either"),
    (("light", 1, "vertices"), [[1, 1, 2.5], [1, 2, 2.5], [2, 2, 2.4], [2, 1, 2.5]], "light[1].vertices", "not planar"),
    (("light", 1, "vertices"), [[1, 1, 2.5], [2, 2, 2.5], [3, 3, 2.5]], "light[1].vertices", "no area"),
    (("light", 1, "luminence"), 1000, "light[1].luminence", "unknown key"),
    (("light", 2, "end"), [3, 0.5, 2.4], "light[2].end", "no length"),
    (("light", 3, "max"), [3, 1.2, 2.4], "light[3].max", "degenerate"),
    (("sensor", 0, "normal"), [0, 0, 0], "sensor[0].normal", "zero vector"),
    (("sensor", 0, "position"), DELETE, "sensor[0].position", "missing"),
    (("sensor", 0, "measured"), "lots", "sensor[0].measured", "number"),
    (("grid", 0, "nu"), 0, "grid[0].nu", "at least 1"),
    (("grid", 0, "nv"), 2.5, "grid[0].nv", "integer"),
    (("grid", 0, "v"), [3, 0, 0], "grid[0].normal", "parallel"),
    (("camera", "target"), [3.5, 0.3, 1.5], "camera.target", "differ from eye"),
    (("camera", "fov"), 190, "camera.fov", "below 180"),
    (("camera", "up"), [-2.5, 1.7, -0.5], "camera.up", "parallel"),
    (("solve", "bounces"), -1, "solve.bounces", "at least 0"),
    (("solve", "bounces"), "many", "solve.bounces", "auto"),
    (("solve", "method"), "gauss", "solve.method", "series"),
    (("solve", "tol"), 0, "solve.tol", "above 0"),
    (("mesh", "width"), 0, "mesh.width", "above 0"),
    (("fit", "free"), ["wall", "paint"], "fit.free", "unknown material 'paint'"),
    (("lights",), [], "lights", "unknown table"),
    (("solid",), {"min": [0, 0, 0]}, "solid", "array of tables"),
]


@pytest.mark.parametrize("path,value,where,fragment", BAD, ids=[f"{w}:{f}" for _, _, w, f in BAD])
def test_bad_input_is_refused_with_the_key_named(path, value, where, fragment):
    with pytest.raises(SceneError) as info:
        scene_from_dict(with_change(path, value))
    message = str(info.value)
    assert message.startswith(where + ":"), message
    assert fragment in message, message
    assert "\n" not in message


def test_broken_toml_names_the_line(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('name = "x"\n[materials]\nwall = 0.5\nfloor = = 0.2\n')
    with pytest.raises(SceneError, match=r"line 4"):
        load_scene(path)


def test_missing_file_and_missing_ies(tmp_path):
    with pytest.raises(SceneError, match="no such scene file"):
        load_scene(tmp_path / "none.toml")
    d = with_change(("light", 0), {"type": "point", "position": [2, 1.5, 2.4], "ies": "absent.ies"})
    with pytest.raises(SceneError, match=r"light\[0\]\.ies: no such file"):
        scene_from_dict(d, base_dir=str(tmp_path))


IES_BAD = [
    ({"aim": [0, 0, 0]}, "light[0].aim: must not be the zero vector"),
    ({"c0": [0, 0, 0]}, "light[0].c0: must not be the zero vector"),
    ({"c0": [0, 0, 2]}, "light[0].c0: must not be parallel to aim"),
    ({"multiplier": -1}, "light[0].multiplier: must be at least 0 (got -1)"),
    ({"intensity": 5}, "light[0].intensity: give either intensity or ies, not both"),
    ({"ies": 3}, "light[0].ies: must be a string, not an integer"),
]


@pytest.mark.parametrize("change,message", IES_BAD, ids=[m.split(":")[0] + ":" + m.split(": ")[1][:12] for _, m in IES_BAD])
def test_bad_ies_light_keys(change, message):
    d = with_change(("light", 0), {"type": "point", "position": [2, 1.5, 2.4], "ies": "downlight.ies", **change})
    with pytest.raises(SceneError) as info:
        scene_from_dict(d, base_dir=os.path.dirname(example_path("empty-room")))
    assert str(info.value) == message


@pytest.mark.parametrize("key", ["aim", "c0", "multiplier"])
def test_ies_keys_need_an_ies_file(key):
    d = with_change(("light", 0, key), [0, 0, 1] if key != "multiplier" else 2.0)
    with pytest.raises(SceneError, match=rf"^light\[0\]\.{key}: only for a photometric light \(give ies = \"file.ies\" or ldt = \"file.ldt\"\)$"):
        scene_from_dict(d)


def test_light_tables_round_trip_exactly():
    d = copy.deepcopy(BASE)
    d["light"].append({"type": "point", "position": [1, 1, 2], "ies": "downlight.ies", "aim": [0.2, 0, -1], "multiplier": 0.5})
    base_dir = os.path.dirname(example_path("empty-room"))
    scene = scene_from_dict(d, base_dir=base_dir)
    tables = scene_to_dict(scene)["light"]
    assert [t["type"] for t in tables] == ["point", "area", "linear", "polyhedron", "point"]
    again = scene_to_dict(scene_from_dict(scene_to_dict(scene), base_dir=base_dir))["light"]
    assert again[:4] == tables[:4]
    # the reader normalises aim and c0 again: an ulp may move
    assert again[4].keys() == tables[4].keys() and again[4]["ies"] == "downlight.ies"
    for key in ("aim", "c0"):
        np.testing.assert_allclose(again[4][key], tables[4][key], rtol=0, atol=1e-15)


def test_materials_may_be_left_out_without_surfaces():
    scene = scene_from_dict({"light": [{"type": "point", "position": [0, 0, 1], "intensity": 10}],
                             "sensor": [{"position": [0, 0, 0], "normal": [0, 0, 1]}]})
    assert scene.materials == {} and scene.room is None


def test_relative_paths_are_relative_to_the_scene_file(tmp_path):
    sub = tmp_path / "scenes"
    sub.mkdir()
    from nishita_jax.scenefile import load_scene as load

    shipped = os.path.join(os.path.dirname(example_path("empty-room")), "downlight.ies")
    with open(shipped) as fh:
        (sub / "lamp.ies").write_text(fh.read())
    (sub / "s.toml").write_text('[[light]]\ntype = "point"\nposition = [0, 0, 2]\nies = "lamp.ies"\n')
    scene = load(sub / "s.toml")
    assert scene.lights[0].path == "lamp.ies"


def test_hull_mesh_file(tmp_path):
    import trimesh

    trimesh.creation.icosphere(subdivisions=1).export(tmp_path / "ball.stl")
    trimesh.creation.annulus(r_min=0.5, r_max=1.0, height=0.3).export(tmp_path / "ring.obj")
    base = {"materials": {"m": 0.5}, "solid": [{"mesh": "ball.stl", "material": "m"}]}
    scene = scene_from_dict(base, base_dir=str(tmp_path))
    assert len(scene.solids[0].polyhedron.faces) == 80
    ring = {"materials": {"m": 0.5}, "solid": [{"mesh": "ring.obj", "material": "m"}]}
    with pytest.raises(SceneError, match=r"solid\[0\]\.mesh: ring.obj is not convex"):
        scene_from_dict(ring, base_dir=str(tmp_path))
    ring["solid"][0]["hull"] = True
    assert scene_from_dict(ring, base_dir=str(tmp_path)).solids[0].polyhedron.volume() > 0


def test_vertices_room_and_patch_on_solid():
    d = copy.deepcopy(BASE)
    d["room"] = {"vertices": [[0, 0, 0], [4, 0, 0], [4, 3, 0], [0, 3, 0], [0, 0, 2.5], [4, 0, 2.5], [4, 3, 2.5], [0, 3, 2.5], [2, 1.5, 2.5]],
                 "material": "wall"}
    d["patch"] = [{"vertices": [[1.2, 1.2, 0.7], [1.8, 1.2, 0.7], [1.8, 1.6, 0.7]], "material": "glass"}]
    scene = scene_from_dict(d)
    assert len(scene.room.polyhedron.faces) == 6


# ----------------------------------------------------------------------------- a Scene built in Python


def _python(**change):
    """The base scene rebuilt in Python with `change` (dataclasses.replace runs Scene.__post_init__)."""
    import dataclasses

    return dataclasses.replace(scene_from_dict(BASE), **change)


def _python_cases():
    import dataclasses

    from nishita_jax.geometry import box_polyhedron
    from nishita_jax.scene import Grid, MeshSettings, Patch, Sensor, SolveSettings, Surface

    base = scene_from_dict(BASE)
    sensor, grid, patch = base.sensors[0], base.grids[0], base.patches[0]
    box = box_polyhedron([1, 1, 0], [2, 1.8, 0.7])
    return [
        (lambda: _python(materials={**base.materials, "wall": 1.0}), "materials.wall", "below 1"),
        (lambda: _python(materials={**base.materials, "wall": "white"}), "materials.wall", "number"),
        (lambda: _python(room=dataclasses.replace(base.room, face_materials=("marble",) * 6)), "room.face_materials[0]", "unknown material 'marble'"),
        (lambda: _python(solids=(Surface("desk", box, ("desk",) * 5),)), "solid[0].face_materials", "5 materials for 6 faces"),
        (lambda: _python(patches=(Patch(patch.vertices, "steel"),)), "patch[0].material", "unknown material 'steel'"),
        (lambda: _python(patches=(Patch(patch.vertices + [[0, 0, 0], [0, 0, 0], [0, 0, 0], [0.2, 0, 0]], "glass"),)), "patch[0].vertices", "not planar"),
        (lambda: _python(patches=(Patch(patch.vertices - [1, 0, 0], "glass"),)), "patch[0].vertices", "on no face"),
        (lambda: _python(patches=(patch, Patch(patch.vertices + [[0, 0, 0], [0, 0, 0], [0, 0, np.nan], [0, 0, 0]], "glass"))), "patch[1].vertices", "not finite"),
        (lambda: _python(sensors=(Sensor("s", sensor.position, [0, 0, 0]),)), "sensor[0].normal", "zero vector"),
        (lambda: _python(sensors=(sensor, Sensor("s", [1, np.nan, 0], [0, 0, 1]))), "sensor[1].position", "coordinate 1 is not finite"),
        (lambda: _python(sensors=(Sensor("s", sensor.position, sensor.normal, -1.0),)), "sensor[0].measured", "at least 0"),
        (lambda: _python(grids=(dataclasses.replace(grid, nu=0),)), "grid[0].nu", "at least 1"),
        (lambda: _python(grids=(dataclasses.replace(grid, nv=2.5),)), "grid[0].nv", "integer"),
        (lambda: _python(grids=(dataclasses.replace(grid, u=np.zeros(3)),)), "grid[0].u", "zero vector when nu > 1"),
        (lambda: _python(grids=(Grid("g", grid.origin, grid.u, grid.v, 4, 3, np.zeros(3)),)), "grid[0].normal", "zero vector"),
        (lambda: _python(mesh=MeshSettings(width=0.0)), "mesh.width", "above 0"),
        (lambda: _python(mesh=MeshSettings(width=float("inf"))), "mesh.width", "finite"),
        (lambda: _python(solve=SolveSettings(bounces=-1)), "solve.bounces", "at least 0"),
        (lambda: _python(solve=SolveSettings(bounces="many")), "solve.bounces", "auto"),
        (lambda: _python(solve=SolveSettings(tol=0.0)), "solve.tol", "above 0"),
        (lambda: _python(solve=SolveSettings(method="gauss")), "solve.method", "series"),
        (lambda: _python(solve=SolveSettings(shadows="yes")), "solve.shadows", "true or false"),
    ]


@pytest.mark.parametrize("k", range(len(_python_cases())), ids=[f"{w}:{f}" for _, w, f in _python_cases()])
def test_a_scene_built_in_python_is_checked_too(k):
    build, where, fragment = _python_cases()[k]
    with pytest.raises(SceneError) as info:
        build()
    message = str(info.value)
    assert message.startswith(where + ":"), message
    assert fragment in message, message


@pytest.mark.parametrize("path,value,change", [
    (("sensor", 0, "normal"), [0, 0, 0], lambda s: {"sensors": (type(s.sensors[0])("s", s.sensors[0].position, [0, 0, 0]),)}),
    (("grid", 0, "nu"), 0, lambda s: {"grids": (__import__("dataclasses").replace(s.grids[0], nu=0),)}),
    (("materials", "wall"), 1.0, lambda s: {"materials": {**s.materials, "wall": 1.0}}),
    (("patch", 0, "vertices"), [[3, 1, 1], [3, 2, 1], [3, 2, 2], [3, 1, 2]],
     lambda s: {"patches": (type(s.patches[0])(s.patches[0].vertices - [1, 0, 0], "glass"),)}),
    (("mesh", "width"), 0, lambda s: {"mesh": type(s.mesh)(width=0)}),
    (("solve", "tol"), 0, lambda s: {"solve": type(s.solve)(tol=0)}),
])
def test_the_reader_and_a_python_scene_give_the_same_message(path, value, change):
    """One rule, one message: the reader's checks are the parts' own."""
    import dataclasses

    with pytest.raises(SceneError) as from_file:
        scene_from_dict(with_change(path, value))
    scene = scene_from_dict(BASE)
    with pytest.raises(SceneError) as from_python:
        dataclasses.replace(scene, **change(scene))
    assert str(from_file.value) == str(from_python.value)


def test_patches_are_placed_once_on_every_face_they_lie_on():
    """A patch keeps the global ids of its faces: the one that holds it, then the other coplanar
    faces it overlaps (a rug under a desk also lies on the desk's underside)."""
    import dataclasses

    from nishita_jax.errors import ArgumentError
    from nishita_jax.scene import Patch

    d = copy.deepcopy(BASE)
    d["materials"]["rug"] = 0.3
    d["patch"].append({"vertices": [[0.5, 0.5, 0], [1.5, 0.5, 0], [1.5, 1.5, 0], [0.5, 1.5, 0]], "material": "rug"})
    d["patch"].append({"vertices": [[1.2, 1.2, 0.7], [1.8, 1.2, 0.7], [1.8, 1.6, 0.7]], "material": "glass"})
    scene = scene_from_dict(d)
    off = scene.face_offsets()
    window, rug, top = scene.patches
    assert window.faces == (off[0] + 1,) and window.face == off[0] + 1  # the room's x+
    assert rug.faces == (off[0] + 4, off[1] + 4)  # the floor, then the desk's underside
    assert top.faces == (off[1] + 5,)
    assert scene.surface_face(rug.faces[1]) == (1, 4)
    # the scene decides: faces given by hand are replaced, and a new scene places again
    again = dataclasses.replace(scene, patches=(Patch(rug.vertices, "rug", faces=(0,)),))
    assert again.patches[0].faces == rug.faces
    moved = dataclasses.replace(scene, solids=(), patches=scene.patches[:2])
    assert moved.patches[1].faces == (off[0] + 4,)
    with pytest.raises(ArgumentError, match="not placed"):
        Patch(rug.vertices, "rug").face


def test_normals_are_unit_and_parts_become_arrays():
    from nishita_jax.scene import Grid, Sensor

    s = Sensor("s", [1, 2, 3], [0, 0, 2], 300)
    assert isinstance(s.position, np.ndarray) and s.position.dtype == np.float64
    np.testing.assert_array_equal(s.normal, [0, 0, 1])
    assert s.measured == 300.0 and isinstance(s.measured, float)
    g = Grid("g", [0, 0, 0], [1, 0, 0], [0, 1, 0], 2, 2, [0, 0, 5])
    np.testing.assert_array_equal(g.normal, [0, 0, 1])
    # the reader leaves the normalising to the parts: once, as before
    scene = scene_from_dict(with_change(("sensor", 0, "normal"), [0, 3, 4]))
    np.testing.assert_array_equal(scene.sensors[0].normal, np.array([0, 3, 4]) / 5.0)


def test_the_length_scale_is_the_geometrys():
    """Regression: a sensor 1,000 km away made the length scale (the unit of every tolerance)
    1,000 km; the scene reader measured its own scale without sensors. One scale now, from the
    surfaces and the light sources only."""
    from nishita_jax.scene import length_scale_of

    scene = scene_from_dict(BASE)
    far = scene_from_dict(with_change(("sensor",), BASE["sensor"] + [{"position": [1e6, 0, 0], "normal": [0, 0, 1]}]))
    assert far.length_scale == scene.length_scale == length_scale_of(scene.surfaces, scene.lights)
    assert scene.length_scale == pytest.approx(np.linalg.norm([4, 3, 2.5]))
    assert [p.faces for p in far.patches] == [p.faces for p in scene.patches]
    # a scene without extent measures in metres
    lone = scene_from_dict({"light": [{"type": "point", "position": [0, 0, 1], "intensity": 10}]})
    assert lone.length_scale == 1.0
