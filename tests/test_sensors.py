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
    return scene_from_dict({
        "materials": {"wall": 0.6, "floor": 0.3, "desk": 0.5},
        "mesh": {"width": 0.2},
        "room": {"min": [0, 0, 0], "max": [3, 2.5, 2.4], "material": "wall", "faces": {"z-": "floor"}},
        "solid": [{"name": "desk", "min": [0.5, 0.5, 0], "max": [1.3, 1.2, 0.7], "material": "desk"}],
        "light": [{"type": "point", "position": [1.9, 1.4, 2.2], "intensity": 400}],
        "sensor": sensors,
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
