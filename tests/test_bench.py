"""The benchmark: its helpers, and a smoke test of ``nishita-jax bench --quick``."""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest

from nishita_jax.errors import ArgumentError
from nishita_jax import bench
from nishita_jax.examples import builders, load_example
from nishita_jax.sensors import scene_targets
from nishita_jax.pipeline import evaluate, prepare
from nishita_jax.scene import AreaLight
from nishita_jax.scenefile import scene_from_dict, scene_to_dict


def test_time_at_error_interpolates_in_log_log():
    ladder = [(0.04, 1.0), (0.02, 4.0), (0.01, 16.0)]  # error ~ t^-1/2
    t, how = bench.time_at_error(ladder, 0.02 * 2**-0.5)
    assert how == "interpolated"
    assert t == pytest.approx(8.0, rel=1e-12)


def test_time_at_error_extrapolates_monte_carlo_only():
    ladder = [(0.04, 1.0), (0.02, 4.0)]
    t, how = bench.time_at_error(ladder, 0.01)
    assert t == pytest.approx(16.0) and "extrapolated" in how
    t, how = bench.time_at_error(ladder, 0.1)
    assert t == pytest.approx(0.16) and "below" in how
    assert bench.time_at_error(ladder, 0.01, monte_carlo=False) == (None, "not reached")
    assert bench.time_at_error(ladder, 0.1, monte_carlo=False)[0] == 1.0


def test_time_at_error_uses_the_lower_envelope():
    # a noisy ladder: the third point is worse than the second and must not be used
    ladder = [(0.04, 1.0), (0.01, 2.0), (0.03, 4.0), (0.005, 8.0)]
    t, _ = bench.time_at_error(ladder, 0.01)
    assert t == pytest.approx(2.0)


def test_setting_for_error_follows_the_monte_carlo_law():
    ladder = [(128, 0.04), (512, 0.02), (2048, 0.01)]
    assert bench.setting_for_error(ladder, 0.02 * 2**-0.5) == (1024, "interpolated as error ~ setting^-1/2")
    assert bench.setting_for_error(ladder, 0.05)[0] == 128
    assert bench.setting_for_error(ladder, 0.005) == (8192, "extrapolated past the finest setting")
    with pytest.raises(ArgumentError):
        bench.setting_for_error([], 0.01)


def test_relative_errors_floor_dark_points():
    rel = bench.relative_errors(np.array([1.0, 0.0, 2.0]), np.array([1000.0, 0.0, 1.0]))
    np.testing.assert_allclose(rel, [-0.999, 0.0, 1.0])
    assert np.all(np.isfinite(bench.relative_errors(np.zeros(3), np.zeros(3))))


def test_median_reference_spread():
    ref, spread = bench.median_reference({"a": np.array([1.0, 2.0]), "b": np.array([1.1, 2.0]), "c": np.array([1.0, 2.2])})
    np.testing.assert_allclose(ref, [1.0, 2.0])
    assert spread["max - min (RMS over points)"] == pytest.approx(math.sqrt((0.1**2 + 0.1**2) / 2))
    assert spread["a vs b (RMS)"] == pytest.approx(math.sqrt((0.1**2 / 1.1**2) / 2))
    assert spread["b vs c (RMS)"] == pytest.approx(math.sqrt((0.1**2 / 1.0 + 0.2**2 / 2.2**2) / 2))


def test_scene_toml_round_trips():
    for name in ("computer-room", "closed-room", "integrating-sphere"):
        scene = load_example(name)
        again = scene_from_dict(tomllib.loads(builders.scene_toml(scene)))
        assert scene_to_dict(again) == scene_to_dict(scene)


def test_peer_compatible_moves_sources_off_faces():
    shipped = load_example("computer-room-day")
    scene, dropped = builders.peer_compatible(shipped)
    assert dropped == ("window centre",)
    light = scene.lights[0]
    assert isinstance(light, AreaLight)
    # moved 1e-4 of the scene into the room (the window is the x = 8 wall), the glass behind it black
    np.testing.assert_allclose(light.vertices[:, 0], 8.0 - 1e-4 * shipped.length_scale, rtol=1e-6)
    assert scene.materials[builders.BLACK] == 0.0
    assert [p.material for p in scene.patches].count(builders.BLACK) == 1
    night, dropped = builders.peer_compatible(load_example("computer-room"))
    assert dropped == () and [p.material for p in night.patches].count(builders.BLACK) == 2
    closed = load_example("closed-room")
    untouched, none = builders.peer_compatible(closed)
    assert none == () and untouched is closed  # a point source touches no face: nothing to change


def test_peer_compatible_keeps_the_direct_light():
    """Moving the luminaires 1 mm down changes the desk-top direct light by well under 0.1 %."""
    shipped = load_example("computer-room")
    scene, _ = builders.peer_compatible(shipped)

    p = np.array([s.position for s in shipped.sensors[:12]])
    n = np.array([s.normal for s in shipped.sensors[:12]])
    a = sum(l.illuminance(p, n) for l in shipped.lights)
    b = sum(l.illuminance(p, n) for l in scene.lights)
    np.testing.assert_allclose(b, a, rtol=1e-3)


def test_surface_grid_scene_covers_every_face():
    scene = builders.surface_grid_scene(load_example("closed-room"), spacing=0.5, workplane=1.0, height=0.8)
    targets = scene_targets(scene)
    pts, nrm = targets.points, targets.normals
    # 4 x 3 x 2.5 m at 0.5 m: 2 (8 x 6) + 2 (8 x 5) + 2 (6 x 5) cell centres, plus a 4 x 3 workplane
    assert len(pts) == 2 * 48 + 2 * 40 + 2 * 30 + 12
    assert not builders.inside_solids(scene, pts, nrm).any()
    r = evaluate(prepare(scene, width=0.8))
    from nishita_jax.sensors import NEAR_SURFACE_CELLS

    # the workplane is off the faces, and face points beside another wall gather too
    gathered = np.zeros(len(pts), dtype=bool)
    gathered[np.asarray(r.prepared.arrays.gather_targets)] = True
    assert gathered[-12:].all()
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([4.0, 3.0, 2.5])
    gap = np.minimum(pts - lo, hi - pts)[:-12]
    gap[np.abs(gap) < 1e-9] = np.inf  # the point's own wall
    to_other_wall = gap.min(axis=1)
    sizes = [max(g.wu, g.wv) for g in r.prepared.mesh.faces]
    assert gathered[:-12][to_other_wall < NEAR_SURFACE_CELLS * min(sizes)].all()
    assert not gathered[:-12][to_other_wall >= NEAR_SURFACE_CELLS * max(sizes)].any()
    assert np.all(np.isfinite(r.target_total)) and np.all(r.target_total > 0)


def test_sphere_reference_matches_the_solution():
    scene = builders.with_centroid_sensors(load_example("integrating-sphere"), every=40)
    ref, how = bench.sphere_reference(scene)
    assert "closed form" in how
    r = evaluate(prepare(scene))
    np.testing.assert_allclose(r.target_total, ref, rtol=0.02)


def test_bench_errors_are_value_errors():
    with pytest.raises(ArgumentError):
        bench.sphere_reference(load_example("computer-room"))
    with pytest.raises(ValueError):
        builders.toml_value(float("nan"))


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    assert bench.main(["--quick", "--out", str(out)]) == 0
    return out


def test_quick_writes_table_json_and_plot(quick):
    text = (quick / "bench.md").read_text()
    assert "Time against error" in text and "Targets of the issue" in text
    data = json.loads((quick / "bench.json").read_text())
    assert data["quick"] is True
    systems = {p["system"] for p in data["points"]}
    assert {"nishita-jax", "nishita-jax f32"} <= systems
    for p in data["points"]:
        assert p["cold"] is None or p["cold"] > 0
        assert p["rms"] is None or p["rms"] >= 0
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        assert not (quick / "bench.png").exists()
    else:
        assert (quick / "bench.png").stat().st_size > 1000


def test_quick_checks_the_targets(quick):
    data = json.loads((quick / "bench.json").read_text())
    workloads = {t["workload"] for t in data["targets"]}
    if bench.peers_available()["radiance"]:
        assert {"W1", "W4"} <= workloads
        w1 = data["workloads"]["W1"]
        assert w1["cold_empty_cache_s"] > 0 and 0 < w1["rms"] < 0.2
    w4 = data["workloads"]["W4"]
    # reusing the geometry gives the answer a fresh solve gives, exactly with the same cold series,
    # and within the series' tolerance (rtol 1e-3 of the largest E) from the warm start in float32
    assert w4["float64"]["check_rel"] < 1e-9
    assert w4["check_rel"] < 1e-2
    assert w4["after_first_max_s"] < w4["prepare_s"]
    assert w4["after_first_median_s"] < w4["float64"]["after_first_median_s"]


def test_quick_float32_agrees(quick):
    data = json.loads((quick / "bench.json").read_text())
    by = {(p["problem"], p["settings"].replace(" f32", "").replace(" f64", "")): p for p in data["points"] if p["system"].startswith("nishita-jax")}
    pairs = [(k, p) for k, p in by.items() if p["system"] == "nishita-jax f32"]
    assert pairs
    for p32 in [p for p in data["points"] if p["system"] == "nishita-jax f32"]:
        p64 = [p for p in data["points"] if p["system"] == "nishita-jax" and p["problem"] == p32["problem"]
               and p["settings"].replace(" f64", "") == p32["settings"].replace(" f32", "")]
        assert p64 and abs(p64[0]["rms"] - p32["rms"]) < 1e-4


def test_quick_skips_table(quick):
    text = (quick / "bench.md").read_text()
    assert "What each stage skipped" in text
    assert "shadow pair tests culled" in text


def test_the_micro_benchmarks_print_their_figures(tmp_path, capsys):
    """Each stage's micro-benchmark runs (small sizes) and its tables reach bench.md; no machine paths."""
    assert bench.main(["direct", "shadows", "visibility", "solve", "fit", "render", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "failed" not in out
    text = (tmp_path / "bench.md").read_text()
    for title in ("direct light without shadows", "shadows: the exact penumbra path", "visibility_matrix", "form-factor kernel",
                  "seconds per bounce", "row sums of G", "float32 against float64", "batch solves", "render 'computer-room'"):
        assert title in text, title
    data = json.loads((tmp_path / "bench.json").read_text())
    direct = next(t for t in data["tables"] if t["title"].startswith("direct light"))
    assert all(r["finite"] and r["points/s"] > 0 for r in direct["rows"])
