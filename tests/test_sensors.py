"""Sensors and grid points read the mesh in one of two ways (bilinear on a meshed face,
a gather with visibility elsewhere); the two must agree where both apply."""

import numpy as np
import pytest

from nishita_jax.pipeline import evaluate, prepare
from nishita_jax.scenefile import scene_from_dict
from nishita_jax.sensors import scene_targets, targets_on_faces


def room(extra_sensors=()):
    sensors = [
        {"name": "floor", "position": [1.7, 1.3, 0.0], "normal": [0, 0, 1]},
        {"name": "floor, 1 mm up", "position": [1.7, 1.3, 1e-3], "normal": [0, 0, 1]},
        {"name": "wall", "position": [3.0, 1.1, 1.4], "normal": [-1, 0, 0]},
        {"name": "wall, 1 mm off", "position": [3.0 - 1e-3, 1.1, 1.4], "normal": [-1, 0, 0]},
        {"name": "desk top", "position": [0.9, 0.9, 0.7], "normal": [0, 0, 1]},
        {"name": "desk top, facing down", "position": [0.9, 0.9, 0.7], "normal": [0, 0, -1]},
        {"name": "floor under the desk", "position": [0.9, 0.9, 0.0], "normal": [0, 0, 1]},
        *extra_sensors,
    ]
    return desk_room(sensors)


def desk_room(sensors, **extra):
    return scene_from_dict({
        "materials": {"wall": 0.6, "floor": 0.3, "desk": 0.5},
        "mesh": {"width": 0.2},
        "room": {"min": [0, 0, 0], "max": [3, 2.5, 2.4], "material": "wall", "faces": {"z-": "floor"}},
        "solid": [{"name": "desk", "min": [0.5, 0.5, 0], "max": [1.3, 1.2, 0.7], "material": "desk"}],
        "light": [{"type": "point", "position": [1.9, 1.4, 2.2], "intensity": 400}],
        "sensor": sensors,
        **extra,
    })


def test_targets_are_matched_to_their_faces():
    scene = room()
    prepared = prepare(scene)
    face, owner, covered = targets_on_faces(scene, prepared.mesh, scene_targets(scene))
    on = face >= 0
    assert list(on) == [True, False, True, False, True, False, False]
    assert list(owner) == [-1, -1, -1, -1, 0, -1, -1]
    assert list(covered) == [False] * 5 + [True, True]


def test_bilinear_and_gather_agree_next_to_a_surface():
    r = evaluate(prepare(room()))
    ind = dict(zip(r.sensor_names, r.sensor_indirect))
    assert ind["floor"] > 0 and ind["wall"] > 0
    assert ind["floor, 1 mm up"] == pytest.approx(ind["floor"], rel=0.03)
    assert ind["wall, 1 mm off"] == pytest.approx(ind["wall"], rel=0.03)


@pytest.mark.parametrize("name", ["desk top, facing down", "floor under the desk"])
def test_a_sensor_covered_by_a_solid_reads_no_light(name):
    # regression: a floor sensor under a desk used to interpolate the nearest
    # uncovered floor points and read light that cannot reach it
    r = evaluate(prepare(room()))
    k = r.sensor_names.index(name)
    assert r.sensor_direct[k] == 0.0
    assert abs(r.sensor_indirect[k]) < 1e-9 * r.sensor_total.max()
    assert np.all(np.isfinite(r.sensor_total))


def _own_monte_carlo(scene, prepared, result, k, rays=20000, seed=0):
    """E_indirect at sensor k by cosine-weighted rays that read nishita-jax's own surfaces:
    rho (exact direct + interpolated indirect) / pi at each hit; no mesh, no form factor."""
    from nishita_jax.pipeline import _owner_of_points
    from nishita_jax.rays import cast_rays
    from nishita_jax.render import _hit_reflectance, face_reflectance, interpolate_indirect
    from nishita_jax.lights import direct_illuminance

    s = scene.sensors[k]
    o, n = np.asarray(s.position, float), np.asarray(s.normal, float) / np.linalg.norm(s.normal)
    rng = np.random.default_rng(seed)
    u1, u2 = rng.random(rays), rng.random(rays)
    a = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    d = (np.sqrt(u1) * np.cos(2 * np.pi * u2))[:, None] * a + (np.sqrt(u1) * np.sin(2 * np.pi * u2))[:, None] * b \
        + np.sqrt(1 - u1)[:, None] * n
    hit = cast_rays(scene.surfaces, np.repeat((o + 1e-6 * n)[None], rays, 0), d)
    assert hit.hit.all()
    direct = direct_illuminance(hit.point, hit.normal, scene.lights, [x.polyhedron for x in scene.solids],
                                owner=_owner_of_points(scene, hit.surface), length_scale=scene.length_scale)
    e = np.asarray(direct.total) + interpolate_indirect(prepared.mesh, result.mesh_indirect, hit.global_face, hit.point)
    rho = _hit_reflectance(scene, hit, face_reflectance(scene))
    value = rho * e
    return value.mean(), value.std() / np.sqrt(rays)


def test_a_sensor_at_the_foot_of_a_solid_gathers(monkeypatch):
    """Regression: bilinear interpolation read a desk-top sensor 5 cm from a terminal 8 % high (day room);
    the final gather agrees with a Monte Carlo gather of the same mesh values."""
    from helpers import fit_room_toml
    from nishita_jax import pipeline
    from nishita_jax.scenefile import loads_scene

    extra = ('[[solid]]\nname = "terminal"\nmin = [1.3, 1.1, 0.75]\nmax = [1.7, 1.5, 1.15]\nmaterial = "desk"\n')
    sensors = [("foot of the terminal", (1.25, 1.3, 0.75), (0, 0, 1), None), ("open desk", (2.0, 1.3, 0.75), (0, 0, 1), None)]
    scene = loads_scene(fit_room_toml(sensors=sensors, extra=extra))
    prepared = pipeline.prepare(scene, width=0.25)
    result = pipeline.evaluate(prepared)
    for k in range(2):
        mc, err = _own_monte_carlo(scene, prepared, result, k)
        # bilinear: 116.7 against 106.3 +- 0.4 at the foot (+10 %)
        assert abs(result.sensor_indirect[k] - mc) < 4 * err + 0.01 * mc, (k, result.sensor_indirect[k], mc, err)
    assert len(prepared.arrays.gather_targets) >= 2  # both sensors gather


def test_off_edges_moves_into_the_room_and_out_of_solids_only_on_their_faces():
    from nishita_jax.examples.builders import closed_room_scene
    from nishita_jax.sensors import off_edges

    desk = [{"name": "desk", "min": [1.0, 1.0, 0.0], "max": [2.0, 1.8, 0.72], "material": "uniform"}]
    scene = closed_room_scene(solid=desk)
    pts = np.array([[0.0, 0.0, 0.0], [1.5, 1.0, 0.0], [1.0, 1.4, 0.72], [2.0, 2.0, 1.0]])
    nrm = np.array([[1.0, 0, 0], [0, 0, 1.0], [-1.0, 0, 0], [0, 0, 1.0]])
    moved = off_edges(scene.surfaces, pts, nrm, length_scale=scene.length_scale)
    step = np.sign(moved - pts)
    # room corner on the wall x=0: up off the floor and along +y off the wall y=0 (not -z: the
    # desk's bottom plane z=0 passes through the corner, but the corner is not on the desk)
    np.testing.assert_array_equal(step[0], [0, 1, 1])
    np.testing.assert_array_equal(step[1], [0, -1, 0])  # floor at the desk's foot: away from the desk
    np.testing.assert_array_equal(step[2], [0, 0, 1])  # desk side edge: above the desk top
    np.testing.assert_array_equal(step[3], [0, 0, 0])  # mid-air: unmoved
    assert np.abs(moved - pts).max() < 1e-5 * scene.length_scale


def test_near_other_surface_finds_solids_and_room_faces_but_not_the_own_face():
    from nishita_jax.sensors import near_other_surface

    scene = room()
    pts = np.array([
        [1.4, 0.9, 0.0],   # floor, 0.1 from the desk's side x = 1.3
        [2.0, 1.3, 0.0],   # floor, 0.7 from the desk and 0.5 from the wall x = 3 (beyond reach)
        [2.9, 1.3, 0.0],   # floor, 0.1 from the wall x = 3
        [0.9, 0.9, 0.7],   # desk top: on the desk, 1.7 below the ceiling
        [1.5, 1.25, 2.4],  # ceiling, far from everything but its own plane
    ])
    near = near_other_surface(scene.surfaces, pts, np.full(len(pts), 0.3), length_scale=scene.length_scale)
    assert list(near) == [True, False, True, False, False]


def test_a_grid_point_beside_a_solid_gathers_and_reads_what_a_sensor_there_reads():
    """Regression (bench W2): a floor grid point a few cm from a desk's side interpolated mesh values
    across the steep indirect at the desk's foot; within NEAR_SURFACE_CELLS mesh widths of another
    surface a grid point now gathers, and so reads exactly what a sensor at that point reads."""
    at = [[1.45, 0.9, 0.0], [2.05, 1.3, 0.0]]  # 15 cm from the desk (its floor cell is whole); open floor
    sensors = [{"name": f"s{k}", "position": p, "normal": [0, 0, 1]} for k, p in enumerate(at)]
    grid = {"name": "g", "origin": at[0], "u": [0.6, 0.4, 0.0], "v": [0, 0, 0], "nu": 2, "nv": 1, "normal": [0, 0, 1]}
    scene = desk_room(sensors, grid=[grid])
    prepared = prepare(scene)
    r = evaluate(prepared)
    gathered = set(np.asarray(prepared.arrays.gather_targets).tolist())
    assert 2 in gathered and 3 not in gathered  # the grid point beside the desk gathers, the open one interpolates
    np.testing.assert_allclose(r.target_indirect[2], r.target_indirect[0], rtol=1e-12)
    assert r.target_indirect[3] == pytest.approx(r.target_indirect[1], rel=0.02)


FAR = {"name": "far away", "position": [1e6, 0.0, 0.0], "normal": [0, 0, 1]}
NEAR = [{"name": "desk top", "position": [0.9, 0.9, 0.7], "normal": [0, 0, 1]},
        {"name": "floor", "position": [1.7, 1.3, 0.0], "normal": [0, 0, 1]}]
FLOOR = {"name": "floor", "origin": [0.1, 0.1, 0.0], "u": [2.8, 0, 0], "v": [0, 2.3, 0], "nu": 8, "nv": 6}


def _far_pair():
    a, b = desk_room(NEAR, grid=[FLOOR]), desk_room(NEAR + [FAR], grid=[FLOOR])
    pa, pb = prepare(a), prepare(b)
    keep = np.array([n != FAR["name"] for n in pb.targets.names])
    return (a, pa), (b, pb), keep


def test_a_sensor_far_away_changes_no_tolerance_and_nothing_the_geometry_decides():
    """Regression: one extra sensor 1,000 km away made the length scale (the unit of every
    tolerance) 1,000 km: a floor grid point moved by up to 72 %, a desk's shadow disappeared.
    The length scale is the geometry's (surfaces and sources), so the mesh, the direct light,
    which target lies on which face and which gathers stay bit for bit as they were."""
    (a, pa), (b, pb), keep = _far_pair()
    assert a.length_scale == b.length_scale
    np.testing.assert_array_equal(pa.mesh.points, pb.mesh.points)
    np.testing.assert_array_equal(pa.mesh.area, pb.mesh.area)
    np.testing.assert_array_equal(np.asarray(pa.arrays.direct_mesh), np.asarray(pb.arrays.direct_mesh))
    np.testing.assert_array_equal(np.asarray(pa.arrays.direct_targets), np.asarray(pb.arrays.direct_targets)[:, keep])
    np.testing.assert_array_equal(np.asarray(pa.arrays.bilinear_weight), np.asarray(pb.arrays.bilinear_weight)[keep])
    np.testing.assert_array_equal(np.asarray(pa.arrays.bilinear_index), np.asarray(pb.arrays.bilinear_index)[keep])
    gathered_b = np.asarray(pb.arrays.gather_targets)
    new_index = np.cumsum(keep) - 1  # a target's index once the far one is dropped
    assert list(np.asarray(pa.arrays.gather_targets)) == list(new_index[gathered_b[keep[gathered_b]]])
    fa, oa, ca = targets_on_faces(a, pa.mesh, pa.targets)
    fb, ob, cb = targets_on_faces(b, pb.mesh, pb.targets)
    np.testing.assert_array_equal(fa, fb[keep])
    np.testing.assert_array_equal(ca, cb[keep])
    ra, rb = evaluate(pa), evaluate(pb)
    np.testing.assert_array_equal(ra.mesh_total, rb.mesh_total)
    np.testing.assert_array_equal(ra.target_direct, rb.target_direct[keep])


def test_a_sensor_far_away_changes_no_other_result():
    (a, pa), (b, pb), keep = _far_pair()
    ra, rb = evaluate(pa), evaluate(pb)
    # the gather's scales come from the mesh alone (they came from the targets
    # too: a 1 mm near-plane tolerance moved floor points by 22 %); what is left
    # is the rounding of the gather's matrix product, one more row changing
    # its blocking
    np.testing.assert_allclose(ra.target_indirect, rb.target_indirect[keep], rtol=1e-14, atol=0)
