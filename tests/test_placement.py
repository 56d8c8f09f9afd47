"""Lights and points the scene cannot hold (issue 18): refused, or warned about by name, in check and every command."""

import numpy as np
import pytest

from nishita_jax.cli import main
from nishita_jax.errors import SceneError
from nishita_jax.examples import example_names, load_example
from nishita_jax.geometry import box_polyhedron
from nishita_jax.lights import AreaLight, LinearLight, PointLight, PolyhedronLight
from nishita_jax.placement import far_from_origin
from nishita_jax.report import scene_warnings
from nishita_jax.scene import Scene, Surface
from nishita_jax.scenefile import loads_scene

from test_hostile import scene


def _box_scene(lights, solids=((1, 0.6, 0), (2, 1.4, 0.7))):
    room = Surface("room", box_polyhedron(np.zeros(3), np.array([3.0, 2.0, 2.5])), ("wall",) * 6, is_room=True)
    desk = Surface("desk", box_polyhedron(np.array(solids[0], float), np.array(solids[1], float)), ("wall",) * 6)
    return Scene(materials={"wall": 0.5}, room=room, solids=(desk,), lights=tuple(lights))


@pytest.mark.parametrize("light, what", [
    (PointLight(np.array([1.5, 1.0, 4.0]), 100.0), "outside the room"),
    (PointLight(np.array([1.5, 1.0, 0.3]), 100.0), "inside solid 'desk'"),
    (LinearLight(np.array([2.5, 1.0, 2.3]), np.array([3.5, 1.0, 2.3]), 10.0), "outside the room"),
    # both ends outside the desk, the tube through it: found by the linear program, not by the ends
    (LinearLight(np.array([0.5, 1.0, 0.35]), np.array([2.5, 1.0, 0.35]), 10.0), "inside solid 'desk'"),
    (AreaLight(np.array([[1.0, 1.0, 2.6], [1.5, 1.0, 2.6], [1.5, 1.5, 2.6]]), 100.0), "outside the room"),
    (PolyhedronLight(box_polyhedron(np.array([1.2, 0.8, 0.5]), np.array([1.4, 1.0, 0.9])), 100.0), "inside solid 'desk'"),
])
def test_a_light_outside_the_room_or_inside_a_solid_is_refused_naming_it(light, what):
    """Regression: a lamp outside the closed room lit a desk through the wall (14 lux instead of 0)."""
    with pytest.raises(SceneError, match=rf"light\[1\]: lies {what}"):
        _box_scene([PointLight(np.array([1.5, 1.0, 2.3]), 100.0), light])


@pytest.mark.parametrize("light", [
    PointLight(np.array([1.5, 1.0, 2.5]), 100.0),                                             # on the ceiling's plane
    PointLight(np.array([1.5, 1.0, 0.7]), 100.0),                                             # on the desk's top
    AreaLight(np.array([[1.0, 1.0, 2.5], [1.0, 1.5, 2.5], [1.5, 1.5, 2.5]]), 100.0),           # flush with the ceiling
    AreaLight(np.array([[1.2, 0.8, 0.7], [1.5, 0.8, 0.7], [1.5, 1.1, 0.7]]), 100.0),           # a panel lying on the desk
    LinearLight(np.array([0.5, 1.0, 0.7]), np.array([2.5, 1.0, 0.7]), 10.0),                  # grazing the desk's top
])
def test_a_light_on_a_boundary_is_inside(light):
    _box_scene([light])


def test_the_shipped_scenes_hold_their_lights_and_points():
    for name in example_names():
        assert scene_warnings(load_example(name)) == [], name


def _warnings(capsys, tmp_path, text, command="check"):
    path = tmp_path / "s.toml"
    path.write_text(text)
    extra = ["-o", str(tmp_path / "o.png")] if command == "render" else []
    assert main([command, str(path), *extra]) == 0
    return [line for line in capsys.readouterr().err.splitlines() if line.startswith("nishita-jax: warning: ")]


@pytest.mark.parametrize("change, piece", [
    (dict(spos="[5, 1, 0.7]"), "sensor[0] 'desk top' at [5.0, 1.0, 0.7]: outside the room"),
    (dict(spos="[1.5, 1.0, 0.3]"), "sensor[0] 'desk top' at [1.5, 1.0, 0.3]: inside solid 'desk'"),
    (dict(spos="[1.0, 1.0, 0.3]", snormal="[0, 0, 1]"), "sensor[0] 'desk top' at [1.0, 1.0, 0.3]: on a face of solid 'desk' with its normal along the face"),
])
def test_a_point_that_cannot_be_measured_is_warned_about_by_name(tmp_path, capsys, change, piece):
    """Regression: a sensor 2 m outside the room read 67 lux in silence; one on a desk's side, normal up, twice a path tracer's."""
    for command in ("check", "solve"):
        found = _warnings(capsys, tmp_path, scene(**change), command)
        assert len(found) == 1 and piece in found[0], found


def test_a_grid_is_warned_about_once_with_its_count_and_first_point(tmp_path, capsys):
    """A workplane grid whose edge row falls on the desk's front (y = 0.6), normal up."""
    grid = '[[grid]]\nname = "wp"\norigin = [0.5, 0.6, 0.35]\nu = [2, 0, 0]\nv = [0, 1, 0]\nnu = 9\nnv = 3\n'
    found = _warnings(capsys, tmp_path, scene(extra=grid))
    # x = 0.5 + 0.25 i, y = 0.6 + 0.5 j: row j = 0 for i = 2..6 lies on the desk's front (y = 0.6), and
    # i = 2 and 6 of row j = 1 on its sides (x = 1, 2): 7 along a face; i = 3..5 of row j = 1 inside
    along = [w for w in found if "normal along the face" in w]
    inside = [w for w in found if "inside solid" in w]
    assert len(along) == 1 and "grid[1] 'wp': 7 points on a face of solid 'desk'" in along[0] and "wp[2,0]" in along[0]
    assert len(inside) == 1 and "grid[1] 'wp': 3 points inside solid 'desk'" in inside[0] and "wp[3,1]" in inside[0]


def test_a_scene_far_from_the_origin_is_warned_about(tmp_path, capsys):
    """The whole scene translated by 1e9 m: one point on a face line was 22 % off; say so before computing."""
    assert far_from_origin(np.array([[1e5, 0, 0]]), 5.0) is None
    text = far_from_origin(np.array([[1e9, 0, 0], [1e9 + 5, 2, 2]]), 5.0)
    assert text is not None and "1e+09 m from the origin" in text and "about 8 significant digits" in text
    base = loads_scene(scene(extra=""))
    shifted = scene(rmax="[1000000003, 2, 2.5]", lpos="[1000000001.5, 1.0, 2.3]", spos="[1000000001.5, 1.0, 0.7]", nu="1").replace(
        "min = [0, 0, 0]", "min = [1000000000, 0, 0]").replace("min = [1, 0.6, 0]\nmax = [2, 1.4, 0.7]", "min = [1000000001, 0.6, 0]\nmax = [1000000002, 1.4, 0.7]").replace(
        "[0.25, 0.25, 0]", "[1000000000.25, 0.25, 0]").replace("[2.8, 0.2, 1.5]", "[1000000002.8, 0.2, 1.5]").replace("[1, 1.5, 0.5]", "[1000000001, 1.5, 0.5]")
    assert base is not None
    found = _warnings(capsys, tmp_path, shifted)
    assert len(found) == 1 and "move the scene near the origin" in found[0]
