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
    assert far_from_origin(np.array([[1e5, 0, 0]]), 5.0) is None and far_from_origin(np.array([[4.9e7, 0, 0]]), 5.0) is None
    text = far_from_origin(np.array([[1e9, 0, 0], [1e9 + 5, 2, 2]]), 5.0)
    assert text is not None and "1e+09 m from the origin" in text and "about 8 significant digits" in text
    base = loads_scene(scene(extra=""))
    shifted = scene(rmax="[1000000003, 2, 2.5]", lpos="[1000000001.5, 1.0, 2.3]", spos="[1000000001.5, 1.0, 0.7]", nu="1").replace(
        "min = [0, 0, 0]", "min = [1000000000, 0, 0]").replace("min = [1, 0.6, 0]\nmax = [2, 1.4, 0.7]", "min = [1000000001, 0.6, 0]\nmax = [1000000002, 1.4, 0.7]").replace(
        "[0.25, 0.25, 0]", "[1000000000.25, 0.25, 0]").replace("[2.8, 0.2, 1.5]", "[1000000002.8, 0.2, 1.5]").replace("[1, 1.5, 0.5]", "[1000000001, 1.5, 0.5]")
    assert base is not None
    found = _warnings(capsys, tmp_path, shifted)
    assert len(found) == 1 and "move the scene near the origin" in found[0]


def _tube_quadrature(p, n, a, b, intensity, planes, m=200_000):
    """Independent midpoint quadrature of a Lambertian tube (dI = I sin(psi) dl) at p, blocked by the convex solid of `planes`.

    A sample x is hidden when the open segment p -> x meets the solid's interior (slab clipping; p on a face counts as on it).
    """
    t = (np.arange(m) + 0.5) / m
    x = a + t[:, None] * (b - a)
    d = x - p
    r = np.linalg.norm(d, axis=1)
    axis = (b - a) / np.linalg.norm(b - a)
    sin_psi = np.linalg.norm(np.cross(d / r[:, None], axis), axis=1)
    cos = np.maximum(d @ n / r, 0.0)
    fp = planes[:, :3] @ p + planes[:, 3]
    fp = np.where(np.abs(fp) < 1e-9 * np.abs(planes[:, 3]).max(), 0.0, fp)
    slope = x @ planes[:, :3].T + planes[:, 3] - fp
    lo, hi = np.zeros(m), np.ones(m)
    for f in range(len(planes)):
        with np.errstate(divide="ignore", invalid="ignore"):
            s = -fp[f] / slope[:, f]
        hi = np.where(slope[:, f] > 0, np.minimum(hi, s), hi)
        lo = np.where(slope[:, f] < 0, np.maximum(lo, s), lo)
        hi = np.where((slope[:, f] == 0) & (fp[f] >= 0), -1.0, hi)
    seen = ~(hi > lo)
    return intensity * np.sum(seen * sin_psi * cos / r**2) * np.linalg.norm(b - a) / m


@pytest.mark.parametrize("unit", [1e-3, 1.0, 1e3])
def test_a_sensor_on_a_hull_face_with_a_tilted_normal_reads_the_tube_in_front(unit):
    """Issue 18: a sensor on a face of a hull solid, its normal tilted from the face's (dot 0.72), a tube in
    front (here crossing the face's plane, so that the solid hides part of it): the direct light against an
    independent quadrature, at every scale, through `direct_illuminance` and through the whole solve."""
    from nishita_jax.geometry import hull_polyhedron
    from nishita_jax.lights import direct_illuminance
    from nishita_jax.pipeline import solve_scene

    c, s = np.cos(0.4), np.sin(0.4)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    corners = np.array([[x, y, z] for x in (1.0, 2.0) for y in (1.0, 2.0) for z in (0.0, 1.0)]) - 1.5
    vertices = (corners @ rot.T + [2.0, 2.0, 1.0]) * unit
    solid = hull_polyhedron(vertices)
    k = int(np.argmax(solid.planes[:, :3] @ rot[:, 0]))  # the face whose normal is the rotated +x
    nf = solid.planes[k, :3]
    p = solid.face_polygon(k).mean(axis=0) + 0.1 * unit * np.array([0.0, 0.0, 1.0])
    side = np.cross(nf, [0.0, 0.0, 1.0])
    n = 0.72 * nf + np.sqrt(1 - 0.72**2) * np.array([0.0, 0.0, 1.0])
    a = p + (0.3 * nf - 0.2 * side + 0.3 * np.array([0, 0, 1.0])) * unit
    b = p + (-0.4 * nf + 0.1 * side + 0.9 * np.array([0, 0, 1.0])) * unit  # behind the face's plane, above the solid
    intensity = 1000.0 * unit
    ref = _tube_quadrature(p, n, a, b, intensity, solid.planes)
    free = _tube_quadrature(p, n, a, b, intensity, np.array([[0.0, 0.0, 1.0, 1e9]]))  # a solid far below: hides nothing
    assert 0.05 * free < ref < 0.95 * free  # the solid hides part of the tube: the case is not trivial
    got = direct_illuminance(p[None], n[None], [LinearLight(a, b, intensity)], [solid], length_scale=5.0 * unit).total[0]
    assert got == pytest.approx(ref, rel=2e-5)
    d = {"materials": {"wall": 0.0, "box": 0.0}, "room": {"min": [0.0, 0.0, 0.0], "max": [4 * unit, 4 * unit, 3 * unit], "material": "wall"},
         "solid": [{"name": "cabinet", "vertices": vertices.tolist(), "material": "box"}],
         "light": [{"type": "linear", "start": a.tolist(), "end": b.tolist(), "intensity": intensity}],
         "sensor": [{"name": "on the face", "position": p.tolist(), "normal": n.tolist()}], "mesh": {"width": unit}}
    from nishita_jax.scenefile import scene_from_dict

    assert solve_scene(scene_from_dict(d)).sensor_direct[0] == pytest.approx(ref, rel=2e-5)
