"""Stress tests: the edges of the input space never give NaN or Inf, and the error stays bounded.

The scenes are small variations of one closed box room of uniform
reflectance with a point source (`nishita_jax.examples.builders.closed_room_scene`): its
flux balance, absorbed = sum (1 - rho) E dA = emitted, is exact for the true
interreflection, so its error measures the discretisation whatever the
geometry.  Direct light is checked against an independent quadrature over
the receiver's hemisphere written here.  Slower variants print their errors
in ``nishita-jax bench stress``.

Cases that fail today are pinned with ``xfail(strict=True)`` and say why:
they pass the day the pipeline is fixed, and then the marker must go.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nishita_jax import bench
from nishita_jax.examples import builders
from nishita_jax.pipeline import evaluate, prepare
from nishita_jax.scene import AreaLight
from nishita_jax.scenefile import scene_from_dict, scene_to_dict
from nishita_jax.solve import LinearSolve, Series

W = 0.5  # mesh width of every case: about 150-400 points, a fraction of a second each


def _finite(result) -> None:
    for name in ("mesh_total", "mesh_direct", "target_direct", "target_indirect"):
        assert np.all(np.isfinite(getattr(result, name))), name


def _balance(scene, method=None, width=W):
    r, bal = bench.stress_flux_balance(scene, method=method, width=width)
    _finite(r)
    return r, bal


def hemisphere_quadrature(vertices, luminance, point, normal, n=600):
    """E = L/2 int int [ray (u, phi) meets the source's front] du dphi, u = sin^2 theta (midpoint rule)."""
    v = np.asarray(vertices, dtype=np.float64)
    ns = np.cross(v[1] - v[0], v[2] - v[0])
    ns /= np.linalg.norm(ns)
    normal = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
    a = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(normal, a)
    u = (np.arange(n) + 0.5) / n
    phi = np.pi * (np.arange(2 * n) + 0.5) / n
    s, c = np.sqrt(u)[:, None], np.sqrt(1.0 - u)[:, None]
    d = (s * np.cos(phi))[..., None] * a + (s * np.sin(phi))[..., None] * b + np.broadcast_to(c, (n, 2 * n))[..., None] * normal
    d = d.reshape(-1, 3)
    den = d @ ns
    front = den < 0.0
    t = np.where(front, ((v[0] - point) @ ns) / np.where(front, den, -1.0), -1.0)
    hit = point + np.maximum(t, 0.0)[:, None] * d
    edges = np.roll(v, -1, axis=0) - v
    inward = np.cross(ns, edges)
    inside = np.all(np.einsum("ek,nek->ne", inward, hit[:, None, :] - v[None]) >= 0.0, axis=1)
    return luminance * np.pi * np.mean(front & (t > 0.0) & inside)


# ----------------------------------------------------------------------------- reflectance up to 0.999


@pytest.mark.parametrize("rho", [0.9, 0.99, 0.999])
def test_linear_solve_converges_up_to_0999(rho):
    r, bal = _balance(builders.closed_room_scene(rho=rho), method=LinearSolve())
    assert r.result_code == "successful"
    # the discretisation error of the balance (1.6 % at this width) is not amplified by 1/(1 - rho)
    assert abs(bal) < 0.03, bal


@pytest.mark.xfail(strict=True, reason="formfactor: in the closed box every row of G should sum to 1, but at W = 0.25 rows "
                                       "fall short by up to 1e-3 (area-weighted 1.4e-4) and reciprocity is off by up to 10 %; "
                                       "1/(1 - rho) = 1000 turns that into a flux balance of -12 % (+1.6 % at W = 0.5)")
def test_linear_solve_balances_at_0999_on_a_finer_mesh():
    r, bal = _balance(builders.closed_room_scene(rho=0.999), method=LinearSolve(), width=0.25)
    assert r.result_code == "successful"
    assert abs(bal) < 0.03, bal


def test_auto_converges_at_09():
    r, bal = _balance(builders.closed_room_scene(rho=0.9), method=Series(rtol=1e-3))
    assert r.result_code == "successful"
    assert abs(bal) < 0.03, bal


@pytest.mark.parametrize("rho", [0.99, 0.999])
def test_auto_converges_up_to_0999(rho):
    # regression: 'auto' used to stop at max_bounces = 200 with the flux 12 % (0.99)
    # and 81 % (0.999) short; it now finishes with the linear solve
    r, bal = _balance(builders.closed_room_scene(rho=rho), method=Series(rtol=1e-3))
    assert r.result_code == "successful"
    assert "LinearSolve" in r.method
    assert abs(bal) < 0.03, bal


def test_high_reflectance_series_never_nan():
    r, _ = _balance(builders.closed_room_scene(rho=0.999), method=Series(rtol=1e-3))
    assert r.result_code in ("successful", "max_bounces_reached")
    assert np.all(r.target_total > 0)


# ----------------------------------------------------------------------------- 1 mm to 1 km


@pytest.fixture(scope="module")
def unit_room():
    return evaluate(prepare(builders.closed_room_scene(width=W)))


@settings(max_examples=6, deadline=None)
@given(log_across=st.floats(min_value=-3.0, max_value=3.0))
def test_scale_1mm_to_1km(unit_room, log_across):
    """Fixed intensities: E ~ 1/s^2, exactly (every tolerance is relative to the scene size)."""
    s = 10.0**log_across / float(np.linalg.norm([4.0, 3.0, 2.5]))
    r = evaluate(prepare(builders.closed_room_scene(width=W, scale=s)))
    _finite(r)
    assert r.mesh_points == unit_room.mesh_points
    np.testing.assert_allclose(r.target_total * s * s, unit_room.target_total, rtol=1e-9)


@pytest.mark.parametrize("across", [1e-3, 1e3])
def test_scale_extremes_pinned(unit_room, across):
    s = across / float(np.linalg.norm([4.0, 3.0, 2.5]))
    r = evaluate(prepare(builders.closed_room_scene(width=W, scale=s)))
    np.testing.assert_allclose(r.target_total * s * s, unit_room.target_total, rtol=1e-9)


@pytest.mark.parametrize("offset", [1e3, 1e5])
def test_far_from_the_origin(unit_room, offset):
    """The same room 1 km and 100 km from the origin: the relative tolerances still hold."""
    d = scene_to_dict(builders.closed_room_scene(width=W))
    shift = np.array([offset, -offset, 0.5 * offset])
    d["room"]["min"] = (np.asarray(d["room"]["min"]) + shift).tolist()
    d["room"]["max"] = (np.asarray(d["room"]["max"]) + shift).tolist()
    d["light"][0]["position"] = (np.asarray(d["light"][0]["position"]) + shift).tolist()
    for s in d["sensor"]:
        s["position"] = (np.asarray(s["position"]) + shift).tolist()
    r = evaluate(prepare(scene_from_dict(d)))
    _finite(r)
    np.testing.assert_allclose(r.target_total, unit_room.target_total, rtol=1e-6)


def test_linear_in_intensity(unit_room):
    d = scene_to_dict(builders.closed_room_scene(width=W))
    d["light"][0]["intensity"] *= 7.5
    r = evaluate(prepare(scene_from_dict(d)))
    np.testing.assert_allclose(r.target_total, 7.5 * unit_room.target_total, rtol=1e-12)


# ----------------------------------------------------------------------------- float32


def test_float32_matches_float64(tmp_path):
    path = tmp_path / "room.toml"
    desk = [{"name": "desk", "min": [0.5, 1.8, 0.0], "max": [1.7, 2.6, 0.72], "material": "uniform"}]
    path.write_text(builders.scene_toml(builders.closed_room_scene(width=W, solid=desk)))
    # float32 unless float64 is switched on (nishita_jax.enable_float64)
    code = ("import json, sys, nishita_jax, jax; from nishita_jax import load_scene, solve_scene; "
            "sys.argv[2] == '1' and nishita_jax.enable_float64(); "
            "r = solve_scene(load_scene(sys.argv[1])); "
            "print(json.dumps([jax.config.jax_enable_x64, r.target_total.tolist()]))")
    out = {}
    for flag in ("0", "1"):
        env = {**os.environ, "JAX_PLATFORMS": "cpu"}
        env.pop("JAX_ENABLE_X64", None)
        proc = subprocess.run([sys.executable, "-c", code, str(path), flag], env=env, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr[-2000:]
        x64, lux = json.loads(proc.stdout.strip().splitlines()[-1])
        assert x64 == (flag == "1")
        out[flag] = np.asarray(lux)
    assert np.all(np.isfinite(out["0"]))
    np.testing.assert_allclose(out["0"], out["1"], rtol=1e-4)


# ----------------------------------------------------------------------------- edges and corners


def test_sensors_on_edges_and_corners():
    names, (on, inside) = bench.edge_scene_pair(W)
    assert np.all(np.isfinite(on)) and np.all(on > 0), dict(zip(names, on))
    # all but the desk side's edge (the strict xfail below) read as 1 um inside, to 1e-4
    keep = np.array([n != "desk side edge" for n in names])
    np.testing.assert_allclose(on[keep], inside[keep], rtol=1e-4, err_msg=str(names))


@pytest.mark.xfail(strict=True, reason="the visible part of shadow-edge cells (gather.visible_fraction) reads the desk "
                                       "side's edge sensor 0.6 % above the same sensor 1 um inside its face; with one "
                                       "ray per cell they agreed to 1e-4")
def test_sensors_on_edges_and_corners_read_as_inside_to_1e4():
    names, (on, inside) = bench.edge_scene_pair(W)
    np.testing.assert_allclose(on, inside, rtol=1e-4, err_msg=str(names))


@pytest.mark.parametrize("width", [0.5, 0.5 * (1 + 1e-12), 0.5 * (1 - 1e-12), 0.25])
def test_mesh_nodes_on_edges(width):
    """Widths that divide the room's sides exactly put mesh nodes on every edge and corner."""
    r, bal = _balance(builders.closed_room_scene(), width=width)
    assert abs(bal) < 0.03, bal


def test_width_a_hair_either_side_of_a_divisor():
    a = evaluate(prepare(builders.closed_room_scene(), width=0.5 * (1 + 1e-12)))
    b = evaluate(prepare(builders.closed_room_scene(), width=0.5 * (1 - 1e-12)))
    # a node count that jumps by one changes the answer by the discretisation error only
    np.testing.assert_allclose(a.target_total, b.target_total, rtol=0.03)


# ----------------------------------------------------------------------------- nearly coincident faces


def test_two_solids_a_nanometre_apart():
    touching = _balance(builders.coincident_boxes(0.0))[0]
    for gap in (1e-9, 1e-6):
        r, bal = _balance(builders.coincident_boxes(gap))
        assert abs(bal) < 0.03
        np.testing.assert_allclose(r.sensor_total, touching.sensor_total, rtol=1e-4)


def test_desk_a_micron_above_the_floor_is_finite():
    for gap in (1e-9, 1e-6):
        r, bal = _balance(builders.coincident_desk(gap))
        assert abs(bal) < 0.03, bal


def test_desk_a_micron_above_the_floor_reads_as_on_it():
    """Regression: the floor under a desk 1 um up was meshed, and a floor sensor 0.1 m from the desk's
    foot interpolated the dark nodes under it: 138 -> 83 lux (-40 %) at W = 0.5 (mesh.py, TOL.contact)."""
    on = _balance(builders.coincident_desk(0.0))[0]
    lifted = _balance(builders.coincident_desk(1e-6))[0]
    np.testing.assert_allclose(lifted.sensor_total, on.sensor_total, rtol=0.01)


# ----------------------------------------------------------------------------- slivers


def test_sliver_fin():
    """A 5 m x 1 mm fin reads like a 1 cm one and keeps the flux balance."""
    out = {}
    for thick in (1e-3, 1e-2):
        fin = [{"name": "fin", "min": [0.5, 1.5, 0.0], "max": [5.5, 1.5 + thick, 0.72], "material": "uniform"}]
        extra = [{"name": "by the fin", "position": [3.0, 1.4, 0.0], "normal": [0, 0, 1]}]
        scene = builders.closed_room_scene(size=(6.0, 4.0, 2.5), light=(3.0, 1.0, 2.0), solid=fin, sensor=extra)
        r, bal = _balance(scene)
        assert abs(bal) < 0.04, (thick, bal)
        out[thick] = r.sensor_total
    np.testing.assert_allclose(out[1e-3], out[1e-2], rtol=0.01)


# ----------------------------------------------------------------------------- grazing and plane-cutting sources


@pytest.mark.parametrize("case", range(3))
def test_grazing_sources_against_hemisphere_quadrature(case):
    name, v, pts, nrm = bench.grazing_cases()[case]
    exact = np.asarray(AreaLight(v, 1000.0).illuminance(pts, nrm))
    assert np.all(np.isfinite(exact)) and np.all(exact >= 0.0)
    quad = np.array([hemisphere_quadrature(v, 1000.0, p, n) for p, n in zip(pts, nrm)])
    # the quadrature's error is that of the hit indicator's edge: ~1/n of the largest value
    np.testing.assert_allclose(exact, quad, atol=4e-3 * max(quad.max(), 1.0), err_msg=name)


def test_panel_foot_tends_to_half_pi_l():
    """A point at the foot of a wide vertical panel sees half its hemisphere filled: E -> pi L / 2."""
    panel = np.array([[1.0, -50.0, 0.0], [1.0, 50.0, 0.0], [1.0, 50.0, 100.0], [1.0, -50.0, 100.0]])
    e = AreaLight(panel, 1000.0).illuminance(np.array([[1.0 + 1e-9, 0.0, 0.0]]), np.array([[0.0, 0.0, 1.0]]))
    np.testing.assert_allclose(e, np.pi * 1000.0 / 2.0, rtol=1e-3)


def test_receivers_in_the_source_plane_get_nothing():
    name, v, pts, nrm = bench.grazing_cases()[2]
    e = np.asarray(AreaLight(v, 1000.0).illuminance(pts[:1], nrm[:1]))
    assert e[0] == 0.0


def _room_with(light: dict):
    d = scene_to_dict(builders.closed_room_scene())
    d["light"] = [light]
    return scene_from_dict(d)


def test_tube_lying_in_the_ceiling_plane():
    scene = _room_with({"type": "linear", "start": [1.0, 1.5, 2.5], "end": [3.0, 1.5, 2.5], "intensity": 100.0})
    r, _ = _balance(scene)
    # half of a tube's flux lies on each side of a plane through it: the room gets half
    bal = bench.absorbed_flux(r) / (0.5 * scene.lights[0].flux()) - 1.0
    assert abs(bal) < 0.03, bal
    ceiling = r.prepared.mesh.normals[:, 2] < -0.5
    assert np.all(r.mesh_direct[ceiling] == 0.0)


def test_panel_cutting_a_desk_top_plane_in_the_room():
    """The pipeline's shadowed direct light equals the unshadowed exact value where nothing is in between."""
    name, v, pts, nrm = bench.grazing_cases()[1]
    desk = [{"name": "desk", "min": [1.0, 1.0, 0.0], "max": [2.0, 1.8, 0.72], "material": "uniform"}]
    sensors = [{"name": f"s{k}", "position": p.tolist(), "normal": n.tolist()} for k, (p, n) in enumerate(zip(pts, nrm))]
    d = scene_to_dict(builders.closed_room_scene(solid=desk, sensor=sensors))
    d["light"] = [{"type": "area", "vertices": v.tolist(), "luminance": 1000.0}]
    r = evaluate(prepare(scene_from_dict(d), width=W))
    _finite(r)
    np.testing.assert_allclose(r.sensor_direct[3:], AreaLight(v, 1000.0).illuminance(pts, nrm), rtol=1e-9)


def test_panel_standing_on_the_floor_is_bounded():
    scene = _room_with({"type": "area", "vertices": [[1.0, 1.0, 0.0], [1.0, 2.0, 0.0], [1.0, 2.0, 1.0], [1.0, 1.0, 1.0]],
                        "luminance": 1000.0})
    r, bal = _balance(scene)
    assert abs(bal) < 0.25, bal


# was a strict xfail while the direct light at the mesh was a point sample: the floor under a
# panel standing on it gets E0 up to pi L / 2 in a strip narrower than W, and the mesh missed
# 12 % of the flux at W = 0.5; now E0 is the mean over each cell where it varies (celldirect)
def test_panel_standing_on_the_floor_balances():
    scene = _room_with({"type": "area", "vertices": [[1.0, 1.0, 0.0], [1.0, 2.0, 0.0], [1.0, 2.0, 1.0], [1.0, 1.0, 1.0]],
                        "luminance": 1000.0})
    assert abs(_balance(scene)[1]) < 0.03


# ----------------------------------------------------------------------------- a hair's breadth from a face

L_ROOM = float(np.linalg.norm([4.0, 3.0, 2.5]))


@pytest.mark.parametrize("rel", [1e-7, 1e-3])
def test_point_source_a_hair_from_the_ceiling_direct_is_exact(rel):
    d = rel * L_ROOM
    scene = builders.closed_room_scene(light=(2.0, 1.5, 2.5 - d),
                                    sensor=[{"name": "under", "position": [2.0, 1.5, 2.5], "normal": [0, 0, -1]}])
    r, _ = _balance(scene)
    np.testing.assert_allclose(r.sensor_direct[-1], 500.0 / d**2, rtol=1e-6)


@pytest.mark.xfail(strict=True, reason="direct light at the mesh is a point sample: a point source 1e-3 of the room "
                                       "under a ceiling node puts I/d^2 times the node's cell into the interreflection: "
                                       "absorbed / emitted = 621 (1e-3) and 6e10 (1e-7) instead of 1")
@pytest.mark.parametrize("rel", [1e-7, 1e-3])
def test_point_source_a_hair_from_the_ceiling_balances(rel):
    d = rel * L_ROOM
    r, bal = _balance(builders.closed_room_scene(light=(2.0, 1.5, 2.5 - d)))
    assert abs(bal) < 0.05, bal


@pytest.mark.parametrize("rel", [1e-7, 1e-3])
def test_panel_a_hair_under_the_ceiling(rel):
    """A 1 m panel facing the ceiling from 1e-7 of the room: E = pi L at its centre, and the flux balances."""
    d = rel * L_ROOM
    panel = [[1.5, 1.0, 2.5 - d], [2.5, 1.0, 2.5 - d], [2.5, 2.0, 2.5 - d], [1.5, 2.0, 2.5 - d]]
    scene = _room_with({"type": "area", "vertices": panel, "luminance": 1000.0})
    d_scene = scene_to_dict(scene)
    d_scene["sensor"].append({"name": "ceiling over the panel", "position": [2.0, 1.5, 2.5], "normal": [0, 0, -1]})
    r, bal = _balance(scene_from_dict(d_scene))
    np.testing.assert_allclose(r.sensor_direct[-1], np.pi * 1000.0, rtol=2e-4)
    assert abs(bal) < 0.03, bal


# ----------------------------------------------------------------------------- the bench suite itself


def test_stress_suite_cases_are_all_named():
    names = [n for n, _ in bench.stress_cases(quick=True)]
    assert len(names) == len(set(names)) == 8
