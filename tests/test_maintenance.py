"""Maintenance factors (CIE 97): the scene's and each light's multiply; solve reports maintained
values, with the initial ones in the JSON; `check` prints each light's factor."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from nishita_jax.cli import main
from nishita_jax.errors import SceneError
from nishita_jax.pipeline import solve_scene
from nishita_jax.scenefile import scene_from_dict, scene_to_dict


def room(top=None, own=(None, None), lights=(0, 1)):
    """A 5 x 4 x 3 m room (interreflecting) with a point source and a tube, mesh 0.5 m."""
    kinds = [{"type": "point", "position": [1.5, 2.0, 2.7], "intensity": 800.0},
             {"type": "linear", "start": [3.0, 1.0, 2.8], "end": [4.0, 3.0, 2.8], "intensity": 300.0}]
    light = []
    for k in lights:
        d = dict(kinds[k])
        if own[k] is not None:
            d["maintenance_factor"] = own[k]
        light.append(d)
    data = {
        "materials": {"wall": 0.5, "floor": 0.2, "ceiling": 0.7},
        "room": {"min": [0, 0, 0], "max": [5, 4, 3], "material": "wall", "faces": {"z-": "floor", "z+": "ceiling"}},
        "mesh": {"width": 0.5},
        "solve": {"method": "solve"},  # all bounces: exactly linear in the light scales
        "light": light,
        "sensor": [{"name": "floor", "position": [2.5, 2.0, 0], "normal": [0, 0, 1]},
                   {"name": "ceiling", "position": [2.5, 2.0, 3], "normal": [0, 0, -1]}],
        "grid": [{"name": "desk", "origin": [0.5, 0.5, 0.8], "u": [4, 0, 0], "v": [0, 3, 0], "nu": 5, "nv": 4}],
    }
    if top is not None:
        data["maintenance_factor"] = top
    return data


def test_factors_multiply_and_round_trip():
    scene = scene_from_dict(room(0.8, (0.9, None)))
    np.testing.assert_array_equal(scene.maintenance_factors(), [0.8 * 0.9, 0.8])
    again = scene_from_dict(scene_to_dict(scene))
    np.testing.assert_array_equal(again.maintenance_factors(), scene.maintenance_factors())
    np.testing.assert_array_equal(scene_from_dict(room()).maintenance_factors(), [1.0, 1.0])


@pytest.mark.parametrize(
    "top, own, match",
    [(0.0, (None, None), r"^maintenance_factor: must be above 0"),
     (1.2, (None, None), r"^maintenance_factor: must be at most 1 \(got 1.2\)"),
     (None, (None, "x"), r"^light\[1\]\.maintenance_factor: must be a number, not a string"),
     (None, (-0.5, None), r"^light\[0\]\.maintenance_factor: must be above 0")],
)
def test_bad_factors_are_named(top, own, match):
    with pytest.raises(SceneError, match=match):
        scene_from_dict(room(top, own))


def test_maintained_is_each_light_times_its_factor():
    """Against each light solved alone: maintained = sum of MF_l x E_l, initial = sum of E_l."""
    result = solve_scene(scene_from_dict(room(0.8, (0.5, None))))
    alone = [solve_scene(scene_from_dict(room(lights=(k,)))) for k in (0, 1)]
    for attr in ("target_direct", "target_indirect"):
        maintained = 0.8 * 0.5 * getattr(alone[0], attr) + 0.8 * getattr(alone[1], attr)
        initial = getattr(alone[0], attr) + getattr(alone[1], attr)
        np.testing.assert_allclose(getattr(result, attr), maintained, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(getattr(result.initial, attr), initial, rtol=1e-9, atol=1e-9)
    summary = result.summary()
    assert summary["light_maintenance_factors"] == [0.4, 0.8] and summary["maintenance_factor"] == 0.8
    assert summary["grids"][0]["mean"] == pytest.approx(float(result.target_total[2:].mean()), rel=1e-12)
    assert summary["initial"]["grids"][0]["mean"] == pytest.approx(float(result.initial.target_total[2:].mean()), rel=1e-12)
    assert "initial" not in solve_scene(scene_from_dict(room(lights=(0,)))).summary()


def test_command_line(tmp_path, capsys):
    path = tmp_path / "room.toml"
    data = room(0.8, (0.9, None))
    lines = [f"maintenance_factor = {data['maintenance_factor']}", 'materials = { wall = 0.5, floor = 0.2, ceiling = 0.7 }',
             '[room]\nmin = [0, 0, 0]\nmax = [5, 4, 3]\nmaterial = "wall"\nfaces = { "z-" = "floor", "z+" = "ceiling" }',
             "[mesh]\nwidth = 0.5",
             '[[light]]\ntype = "point"\nposition = [1.5, 2.0, 2.7]\nintensity = 800.0\nmaintenance_factor = 0.9',
             '[[light]]\ntype = "linear"\nstart = [3.0, 1.0, 2.8]\nend = [4.0, 3.0, 2.8]\nintensity = 300.0',
             '[[sensor]]\nname = "floor"\nposition = [2.5, 2.0, 0]\nnormal = [0, 0, 1]']
    path.write_text("\n".join(lines) + "\n")
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "light[0] PointLight: flux" in out and "maintenance factor 0.72" in out and "maintenance factor 0.8" in out
    assert main(["solve", str(path), "--csv", str(tmp_path / "e.csv"), "--json", str(tmp_path / "e.json")]) == 0
    assert "maintained values (CIE 97), maintenance factors: light[0] 0.72, light[1] 0.8" in capsys.readouterr().out
    with open(tmp_path / "e.csv") as fh:
        row = next(csv.DictReader(fh))
    js = json.loads((tmp_path / "e.json").read_text())
    initial = js["initial"]["sensors"][0]
    maintained = js["sensors"][0]
    assert float(row["total"]) == maintained["total"] and float(row["direct"]) == maintained["direct"]
    assert 0.72 * initial["total"] < maintained["total"] < 0.8 * initial["total"]
