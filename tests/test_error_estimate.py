"""The discretisation error estimate (`Result.target_error`, the CSV's total_error)."""

import csv
import json

import numpy as np
import pytest

from nishita_jax.cli import main
from nishita_jax.pipeline import ERROR_FLOOR, evaluate, prepare
from nishita_jax.scenefile import loads_scene

ROOM = """
[materials]
wall = 0.7
desk = 0.5

[room]
min = [0, 0, 0]
max = [4, 3, 2.6]
material = "wall"

[[solid]]
name = "desk top"
min = [1.0, 1.0, 0.7]
max = [2.4, 1.8, 0.74]
material = "desk"

[[solid]]
name = "panel"
min = [1.0, 1.0, 0.0]
max = [1.03, 1.8, 0.7]
material = "desk"

[[solid]]
name = "panel 2"
min = [2.37, 1.0, 0.0]
max = [2.4, 1.8, 0.7]
material = "desk"

[[light]]
type = "area"
vertices = [[1.2, 0.6, 2.6], [1.2, 1.2, 2.6], [2.2, 1.2, 2.6], [2.2, 0.6, 2.6]]
luminance = 3000

[[light]]
type = "point"
position = [3.5, 2.5, 2.2]
intensity = 150

[[sensor]]
name = "knee space"
position = [1.7, 1.4, 0.0]
normal = [0, 0, 1]

[[sensor]]
name = "under the top"
position = [1.7, 1.4, 0.7]
normal = [0, 0, -1]

[[sensor]]
name = "ceiling corner"
position = [0.1, 0.1, 2.6]
normal = [0, 0, -1]

[[sensor]]
name = "panel inside"
position = [1.03, 1.4, 0.35]
normal = [1, 0, 0]

[[grid]]
name = "floor"
origin = [0.2, 0.2, 0.0]
u = [3.6, 0, 0]
v = [0, 2.6, 0]
nu = 6
nv = 4
"""


@pytest.fixture(scope="module")
def scene():
    return loads_scene(ROOM)


def test_the_estimate_covers_the_error_against_a_much_finer_mesh(scene):
    coarse = evaluate(prepare(scene, width=0.4, error_estimate=True))
    fine = evaluate(prepare(scene, width=0.1))
    err = np.abs(coarse.target_total - fine.target_total)
    est = coarse.target_error
    assert est is not None and np.all(np.isfinite(est)) and np.all(est >= 0.0)
    # the finer solution has an error of its own, about a quarter of the coarse one's
    assert np.mean(err <= est) >= 0.9
    # and the estimate is not a blanket: within ten times the error where the error is not tiny
    big = err > ERROR_FLOOR * coarse.target_indirect
    assert np.median(est[big] / err[big]) < 10.0


def test_no_estimate_unless_asked_and_linear_in_the_sources(scene):
    p = prepare(scene, width=0.4)
    assert p.coarse is None and evaluate(p).target_error is None
    q = prepare(scene, width=0.4, error_estimate=True)
    one, two = evaluate(q), evaluate(q, light_scale=[2.0, 2.0])
    assert np.allclose(two.target_error, 2.0 * one.target_error, rtol=1e-9)


def test_solve_writes_total_error_after_total(tmp_path, scene):
    path = tmp_path / "room.toml"
    path.write_text(ROOM.replace("[materials]", "[mesh]\nwidth = 0.4\n\n[materials]"))
    out_csv, out_json = tmp_path / "out.csv", tmp_path / "out.json"
    assert main(["solve", str(path), "--csv", str(out_csv), "--json", str(out_json)]) == 0
    with open(out_csv) as fh:
        rows = list(csv.reader(fh))
    assert rows[0][-2:] == ["total", "total_error"]
    errors = np.array([float(r[-1]) for r in rows[1:]])
    assert len(errors) == 4 + 6 * 4 and np.all(np.isfinite(errors)) and np.all(errors >= 0.0)
    sensors = json.loads(out_json.read_text())["sensors"]
    assert [s["total_error"] for s in sensors] == pytest.approx(errors[:4].tolist(), rel=0, abs=0)


@pytest.mark.parametrize("refine", [False, True])
def test_a_job_without_targets_solves_the_same_mesh(refine):
    # render prepares with targets=False: the mesh's answer is the same to the bit, and only a
    # refined mesh (which the targets steer) keeps them
    scene = loads_scene(ROOM.replace("[room]", f"[mesh]\nrefine = {str(refine).lower()}\nwidth = 0.4\n\n[room]"))
    full = prepare(scene, error_estimate=True)
    bare = prepare(scene, error_estimate=True, targets=False)
    np.testing.assert_array_equal(np.asarray(evaluate(bare).mesh_indirect), np.asarray(evaluate(full).mesh_indirect))
    assert len(bare.targets.points) == (len(full.targets.points) if refine else 0)
    # the targets' direct light is computed once for both passes: the coarse one reads the same
    assert full.coarse.targets is full.targets
    np.testing.assert_array_equal(np.asarray(full.coarse.arrays.direct_targets), np.asarray(full.arrays.direct_targets))
