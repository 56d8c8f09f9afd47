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
