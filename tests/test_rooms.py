"""The furnished benchmark rooms (examples/rooms.py): shipped as built, valid, and measurable by the peers."""

from __future__ import annotations

import numpy as np
import pytest

from nishita_jax.errors import UsageError
from nishita_jax.examples import example_names, example_path, load_example
from nishita_jax.examples.builders import inside_solids
from nishita_jax.examples.rooms import ROOM_NAMES, room_dict, room_text
from nishita_jax.export import export_mitsuba
from nishita_jax.scene import AreaLight, LinearLight, PointLight
from nishita_jax.sensors import scene_targets


@pytest.mark.parametrize("name", ROOM_NAMES)
def test_the_shipped_room_is_what_the_builder_writes(name):
    assert name in example_names()
    with open(example_path(name)) as fh:
        assert fh.read() == room_text(name)


@pytest.mark.parametrize("name", ROOM_NAMES)
def test_every_target_is_in_open_space_and_named_once(name):
    scene = load_example(name)
    targets = scene_targets(scene)
    assert len(set(targets.names)) == len(targets.names)
    assert 30 <= len(scene.sensors) <= 60
    assert not np.any(inside_solids(scene, targets.points, targets.normals))


@pytest.mark.parametrize("name", ROOM_NAMES)
def test_the_room_has_what_it_promises(name, tmp_path):
    scene = load_example(name)
    kinds = {type(light) for light in scene.lights}
    # every source is one that Mitsuba models as the contract does: the reference needs it
    assert kinds <= {AreaLight, LinearLight, PointLight}
    assert export_mitsuba(scene, tmp_path / "scene.xml")
    names = " ".join(s.name for s in scene.solids)
    sensors = " ".join(s.name for s in scene.sensors)
    assert "column" in names and "cabinet" in names and "underside" in sensors and "knee-space" in sensors
    lo, hi = scene.room.polyhedron.bounds
    column = next(s for s in scene.solids if s.name == "column").polyhedron.bounds
    assert column[0][2] == lo[2] and column[1][2] == hi[2]  # floor to ceiling
    if name == "open-plan":
        assert hi[0] - lo[0] > 10.0 and len(scene.lights) == 12 and len(kinds) == 3
        assert "partition" in names
    elif name == "office-uplit":
        # lit mostly by the ceiling: panels emitting up, one of them 5 cm off a wall, a tube 15 cm under it
        up = [light for light in scene.lights if isinstance(light, AreaLight) and light.normal[2] > 0.99]
        assert len(up) == 3 and any(min(np.asarray(light.vertices)[:, 0]) <= 0.05 + 1e-12 for light in up)
        assert any(isinstance(light, LinearLight) for light in scene.lights)
    else:
        assert 4 <= len(scene.lights) - (name == "office-day") <= 6 and "shelf board" in names


def test_day_is_night_plus_a_window():
    night, day = room_dict("office-night"), room_dict("office-day")
    assert day["sensor"] == night["sensor"] and day["solid"] == night["solid"] and day["grid"] == night["grid"]
    assert day["light"][:-1] == night["light"] and len(day["patch"]) == len(night["patch"]) + 1
    window = load_example("office-day").lights[-1]
    assert isinstance(window, AreaLight) and np.allclose(window.normal, [0, 1, 0])


def test_an_unknown_room_is_refused():
    with pytest.raises(UsageError, match="no benchmark room 'attic'"):
        room_dict("attic")


def test_the_floor_is_2000_m2_with_150_desks_and_a_valid_scene():
    from nishita_jax.examples.rooms import floor_dict
    from nishita_jax.scenefile import scene_from_dict

    d = floor_dict()
    lo, hi = d["room"]["min"], d["room"]["max"]
    assert (hi[0] - lo[0]) * (hi[1] - lo[1]) == 2000.0
    assert sum(s["name"].endswith(" top") for s in d["solid"]) >= 150
    assert any(s["name"].startswith("core") for s in d["solid"]) and any(s["name"].startswith("column") for s in d["solid"])
    scene = scene_from_dict(d)  # every check of the scene: no light inside a solid, no overlaps it refuses
    assert len(scene.solids) == len(d["solid"]) and len(scene.lights) == len(d["light"])
