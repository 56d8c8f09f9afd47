"""nishita_jax.fit: reflectances and light scales from meter readings.

Readings are synthesised by the project at known reflectances on a coarse
mesh (the same prepared geometry the fit uses), so a noise-free fit must give
the truth back to the solver's tolerance; with noise, the reported standard
errors must cover the truth as often as they claim.  Derivatives are checked
against central finite differences of `pipeline.evaluate`, which shares no
autodiff with them.
"""

import dataclasses
import inspect
import json

import equinox as eqx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import FIT_ROOM_TRUTH, fit_room_sensors, fit_room_toml, unchecked
from nishita_jax.errors import ArgumentError
from nishita_jax import fit as F
from nishita_jax import pipeline
from nishita_jax.cli import main
from nishita_jax.examples import builders, example_path
from nishita_jax.report import fit_summary, write_fit_json
from nishita_jax.scene import SceneError
from nishita_jax.scenefile import loads_scene
from nishita_jax.solve import LinearSolve, Series

FREE = tuple(FIT_ROOM_TRUTH)


@pytest.fixture(scope="module")
def prepared():
    # as `fit` prepares a scene: with the warm start's basis
    return pipeline.prepare(loads_scene(fit_room_toml()), warm_start=True)


@pytest.fixture(scope="module")
def clean(prepared):
    """Noise-free readings at the true reflectances, lux (one per sensor), from the fit's own
    model (the warm-started series): these tests are of the solver, which must give the truth
    back exactly; against the converged sum: `test_the_warm_started_fit_lands_closer_...`."""
    return pipeline.evaluate(prepared, FIT_ROOM_TRUTH).sensor_total


# ----------------------------------------------------------------------------- recovery


def test_the_warm_started_fit_lands_closer_to_the_converged_sums_truth_than_the_cold_one(prepared):
    # readings from the linear solve (the converged sum of the bounces): a fit on the series
    # (rtol 1e-3) can only come within its truncation; the warm start's guess plus the bounces
    # of its residual come closer than the cold series (measured: 2.0e-5 against 4.9e-5; 1.4e-3
    # for the cold one while "auto" held the bounces to the brightest point's total, not each
    # point's own)
    converged = pipeline.evaluate(prepared, FIT_ROOM_TRUTH, method=LinearSolve()).sensor_total
    cold = pipeline.prepare(prepared.scene)
    assert prepared.basis is not None and cold.basis is None
    warm_err = max(abs(F.fit(prepared, free=FREE, measured=converged).reflectance[m] - FIT_ROOM_TRUTH[m]) for m in FREE)
    cold_err = max(abs(F.fit(cold, free=FREE, measured=converged).reflectance[m] - FIT_ROOM_TRUTH[m]) for m in FREE)
    assert warm_err < 1e-4 and cold_err < 3e-4, (warm_err, cold_err)
    assert warm_err < 0.7 * cold_err, (warm_err, cold_err)


@pytest.mark.parametrize("solver", F.SOLVERS)
def test_noise_free_readings_give_the_truth_back(prepared, clean, solver):
    res = F.fit(prepared, free=FREE, measured=clean, solver=solver)
    assert res.converged, res.message
    for m in FREE:
        assert abs(res.reflectance[m] - FIT_ROOM_TRUTH[m]) < 1e-4, (m, res.reflectance)
        assert res.start[m] == prepared.scene.materials[m]
    assert res.rms_residual < 1e-6 * np.mean(clean)
    assert res.warnings == []
    assert set(res.residuals) == {s.name for s in prepared.scene.sensors}


def test_recovery_with_a_fixed_number_of_bounces(prepared):
    method = Series(bounces=3)
    clean = pipeline.evaluate(prepared, FIT_ROOM_TRUTH, method=method).sensor_total
    res = F.fit(prepared, free=FREE, measured=clean, method=method)
    for m in FREE:
        assert abs(res.reflectance[m] - FIT_ROOM_TRUTH[m]) < 1e-4


def test_standard_errors_cover_the_truth_under_two_percent_noise(prepared, clean):
    rng = np.random.default_rng(20240601)
    hits = total = 0
    for _ in range(20):
        noisy = clean * (1.0 + 0.02 * rng.standard_normal(clean.shape))
        res = F.fit(prepared, free=FREE, measured=noisy)
        assert res.converged
        for m in FREE:
            assert 0 < res.std_error[m] < 0.2
            hits += abs(res.reflectance[m] - FIT_ROOM_TRUTH[m]) <= 2.0 * res.std_error[m]
            total += 1
    assert hits / total >= 0.8, hits / total


def test_relative_weights_also_cover_the_truth(prepared, clean):
    rng = np.random.default_rng(7)
    hits = total = 0
    for _ in range(10):
        noisy = clean * (1.0 + 0.02 * rng.standard_normal(clean.shape))
        res = F.fit(prepared, free=FREE, measured=noisy, weights="relative")
        for m in FREE:
            hits += abs(res.reflectance[m] - FIT_ROOM_TRUTH[m]) <= 2.0 * res.std_error[m]
            total += 1
    assert hits / total >= 0.8


def test_standard_error_is_the_textbook_formula(prepared, clean):
    """cov = s^2 (J^T J)^-1 with J by finite differences of `evaluate`, s^2 = RSS/(m-p)."""
    noisy = clean * (1.0 + 0.02 * np.random.default_rng(3).standard_normal(clean.shape))
    res = F.fit(prepared, free=FREE, measured=noisy)
    h = 1e-6
    cols = []
    for m in FREE:
        up = pipeline.evaluate(prepared, {**res.reflectance, m: res.reflectance[m] + h}).sensor_total
        dn = pipeline.evaluate(prepared, {**res.reflectance, m: res.reflectance[m] - h}).sensor_total
        cols.append((up - dn) / (2 * h))
    J = np.stack(cols, axis=1)
    r = pipeline.evaluate(prepared, res.reflectance).sensor_total - noisy
    s2 = r @ r / (len(r) - len(FREE))
    std = np.sqrt(np.diag(s2 * np.linalg.inv(J.T @ J)))
    np.testing.assert_allclose([res.std_error[m] for m in FREE], std, rtol=1e-5)
    np.testing.assert_allclose(list(res.residuals.values()), r, rtol=1e-8, atol=1e-8)
    assert res.rms_residual == pytest.approx(np.sqrt(np.mean(r**2)), rel=1e-8)


@settings(max_examples=4, deadline=None)
@given(scale=st.tuples(st.floats(0.5, 2.0), st.floats(0.5, 2.0)))
def test_light_scales_are_recovered(prepared, scale):
    """Unknown lamp outputs (ageing, dirt) and reflectances together, from noise-free readings."""
    clean = pipeline.evaluate(prepared, FIT_ROOM_TRUTH, light_scale=scale).sensor_total
    res = F.fit(prepared, free=FREE, measured=clean, light_scale=True)
    assert res.converged
    assert list(res.light_scale) == list(prepared.light_names)
    np.testing.assert_allclose(list(res.light_scale.values()), scale, rtol=1e-4)
    for m in FREE:
        assert abs(res.reflectance[m] - FIT_ROOM_TRUTH[m]) < 1e-4
    assert {f"scale {n}" for n in prepared.light_names} <= set(res.std_error)


def test_a_start_at_the_truth_stays_there(prepared, clean):
    res = F.fit(prepared, free=FREE, measured=clean, start=FIT_ROOM_TRUTH)
    assert res.steps <= 2
    for m in FREE:
        assert res.reflectance[m] == pytest.approx(FIT_ROOM_TRUTH[m], abs=1e-10)


# ----------------------------------------------------------------------------- warnings


def test_a_material_no_sensor_sees_is_named(prepared, clean):
    """'spare' is in [materials] but on no surface: its Jacobian column is exactly 0."""
    res = F.fit(prepared, free=("wall", "spare"), measured=clean)
    assert any(w.startswith("spare:") and "no sensor sees" in w for w in res.warnings), res.warnings
    assert any(w.startswith("spare:") and "no mesh point carries it" in w for w in res.warnings)
    assert not any(w.startswith("wall:") for w in res.warnings)
    assert res.reflectance["spare"] == pytest.approx(res.start["spare"], abs=1e-12)
    assert res.std_error["spare"] == pytest.approx(F.PRIOR_STD)
    assert 0 < res.std_error["wall"] < F.PRIOR_STD


def test_materials_the_sensors_cannot_tell_apart_are_named():
    """West and east walls of a room lit and measured symmetrically: J has two equal columns."""
    sensors = [(f"s{k}", (2.0, y, z), n, None) for k, (y, z, n) in enumerate(
        [(0.5, 0, (0, 0, 1)), (2.8, 0, (0, 0, 1)), (2.5, 0, (0, 0, 1)), (1.0, 2.5, (0, 0, -1)),
         (2.0, 2.5, (0, 0, -1)), (0, 1.0, (0, 1, 0)), (3, 1.5, (0, -1, 0)), (1.5, 1.2, (0, 0, -1))])]
    text = fit_room_toml(materials={"wall": 0.5, "west": 0.5, "east": 0.5, "floor": 0.3, "ceiling": 0.7, "desk": 0.3, "spare": 0.5},
                         sensors=sensors)
    text = text.replace('faces = { "z-" = "floor", "z+" = "ceiling" }',
                        'faces = { "z-" = "floor", "z+" = "ceiling", "x-" = "west", "x+" = "east" }')
    # symmetric about x = 2: no desk, one point light on the mid-plane
    text = text.replace('min = [0.8, 0.9, 0]\nmax = [2.2, 1.7, 0.75]', 'min = [1.5, 1.1, 0]\nmax = [2.5, 1.9, 0.75]')
    text = text.replace("position = [2.9, 1.6, 2.3]", "position = [2.0, 1.6, 2.3]")
    text = text.replace("vertices = [[1.0, 1.0, 2.5], [1.0, 1.6, 2.5], [1.6, 1.6, 2.5], [1.6, 1.0, 2.5]]",
                        "vertices = [[1.7, 1.0, 2.5], [1.7, 1.6, 2.5], [2.3, 1.6, 2.5], [2.3, 1.0, 2.5]]")
    prep = pipeline.prepare(loads_scene(text))
    clean = pipeline.evaluate(prep, {"west": 0.6, "east": 0.6}).sensor_total
    res = F.fit(prep, free=("west", "east", "floor"), measured=clean)
    bad = [w for w in res.warnings if "J^T J" in w]
    assert bad and "west" in bad[0] and "east" in bad[0], res.warnings


def test_as_many_readings_as_unknowns_warns_about_the_noise(prepared, clean):
    readings = [None] * len(clean)
    readings[3], readings[9] = clean[3], clean[9]
    res = F.fit(prepared, free=("wall", "desk"), measured=readings)
    assert any("as many readings as unknowns" in w for w in res.warnings)
    assert res.std_error["wall"] == pytest.approx(F.PRIOR_STD)


# ----------------------------------------------------------------------------- refusals


def test_no_free_material_is_refused_naming_fit_free(prepared, clean):
    with pytest.raises(SceneError, match=r"fit\.free"):
        F.fit(prepared, measured=clean)
    with pytest.raises(SceneError, match=r"fit\.free.*'paint'"):
        F.fit(prepared, free=("paint",), measured=clean)


def test_too_few_readings_are_refused_naming_measured(prepared):
    with pytest.raises(SceneError, match=r"sensor\[\*\]\.measured.*0 sensor readings for 4"):
        F.fit(prepared, free=FREE)
    readings = [None] * len(prepared.scene.sensors)
    readings[0] = 300.0
    with pytest.raises(SceneError, match=r"sensor\[\*\]\.measured: 1 sensor readings for 2"):
        F.fit(prepared, free=("wall", "floor"), measured=readings)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"solver": "bfgs"}, "solver must be one of"),
        ({"weights": "squared"}, "weights must be"),
        ({"light_scale": "some"}, "light_scale must be"),
        ({"max_steps": 0}, "max_steps"),
        ({"start": {"wall": 1.0}}, r"start: reflectance of 'wall'"),
    ],
)
def test_bad_options_are_refused(prepared, clean, kwargs, match):
    with unchecked(), pytest.raises(ArgumentError, match=match):
        F.fit(prepared, free=FREE, measured=clean, **kwargs)


def test_bad_readings_are_refused(prepared, clean):
    with pytest.raises(SceneError, match="no sensor named"):
        F.fit(prepared, free=FREE, measured={"nowhere": 1.0})
    with pytest.raises(SceneError, match="readings given for"):
        F.fit(prepared, free=FREE, measured=list(clean[:3]))
    with pytest.raises(SceneError, match="finite"):
        F.fit(prepared, free=FREE, measured=[float("nan")] + list(clean[1:]))
    zero = np.array(clean)
    zero[0] = 0.0
    with pytest.raises(SceneError, match="relative weights"):
        F.fit(prepared, free=FREE, measured=zero, weights="relative")


# ----------------------------------------------------------------------------- compilation


def _fit_traces() -> tuple[int, int]:
    """(traces of the compiled fit, of the compiled sensor Jacobian), counted by equinox."""
    return eqx.debug.get_num_traces(F._fit_kernel), eqx.debug.get_num_traces(F._jacobian_kernel)


def test_a_fit_compiles_once_and_a_second_fit_not_at_all(prepared, clean):
    before = _fit_traces()
    noisy = clean * 1.01
    F.fit(prepared, free=FREE, measured=noisy, solver="gauss-newton")
    first = _fit_traces()
    assert first[0] - before[0] <= 1
    # other readings (some missing), another start, another weighting: the same compiled fit
    readings = list(clean)
    readings[4] = None
    F.fit(prepared, free=FREE, measured=readings, start={"wall": 0.3}, solver="gauss-newton", weights="relative")
    assert _fit_traces() == first


def test_the_sensor_jacobian_compiles_once(prepared):
    method = Series(bounces=3)
    F.sensor_jacobian(prepared, method=method)
    first = _fit_traces()
    F.sensor_jacobian(prepared, {"wall": 0.4}, [0.5, 2.0], method=method)
    assert _fit_traces() == first


def test_the_residual_closes_over_no_array():
    """jax#16278: the geometry travels through `args`; the functions the solver calls close over nothing."""
    for f in (F._unbounded_residual, F._weighted_residual, F._model):
        f = inspect.unwrap(f)  # the package's function, not the shape check the tests wrap it in
        assert f.__code__.co_freevars == (), f


def test_the_value_and_jacobian_trace_the_model_once():
    # the model is a whole bounce series: tracing it a second time for the value doubled the
    # cost of every Levenberg-Marquardt step (XLA does not merge two while loops)
    import jax.numpy as jnp

    calls = []

    def model(x, y):
        calls.append(1)
        return jnp.stack([x[0] * y[0], x[1] + y[0] ** 2, x[0] * x[1] * y[1]])

    value, (ja, jb) = F._value_and_jacobian(model, jnp.array([1.0, 2.0]), jnp.array([3.0, 4.0]))
    assert len(calls) == 1
    np.testing.assert_allclose(value, [3.0, 11.0, 8.0])
    np.testing.assert_allclose(ja, [[3.0, 0.0], [0.0, 1.0], [8.0, 4.0]])
    np.testing.assert_allclose(jb, [[1.0, 0.0], [6.0, 0.0], [0.0, 2.0]])


# ----------------------------------------------------------------------------- gradients


@pytest.mark.parametrize(
    "method, modes",
    [(Series(rtol=1e-13), ("fwd",)), (Series(bounces=3), ("fwd", "rev")), (LinearSolve(), ("fwd",))],
    ids=["series-auto", "series-K3", "linear-solve"],
)
def test_sensor_gradients_match_central_differences(prepared, method, modes):
    rho = {"wall": 0.55, "floor": 0.3, "ceiling": 0.72, "desk": 0.45}
    scale = np.array([0.9, 1.1])
    base = pipeline.evaluate(prepared, rho, light_scale=scale, method=method).sensor_total
    h = 1e-5
    fd_rho = {}
    for m in rho:
        up = pipeline.evaluate(prepared, {**rho, m: rho[m] + h}, light_scale=scale, method=method).sensor_total
        dn = pipeline.evaluate(prepared, {**rho, m: rho[m] - h}, light_scale=scale, method=method).sensor_total
        fd_rho[m] = (up - dn) / (2 * h)
    fd_scale = []
    for l in range(len(scale)):
        e = np.eye(len(scale))[l] * h
        up = pipeline.evaluate(prepared, rho, light_scale=scale + e, method=method).sensor_total
        dn = pipeline.evaluate(prepared, rho, light_scale=scale - e, method=method).sensor_total
        fd_scale.append((up - dn) / (2 * h))
    atol = 1e-6 * np.abs(base).max()
    for mode in modes:
        jac = F.sensor_jacobian(prepared, rho, scale, method=method, mode=mode)
        np.testing.assert_allclose(jac.values, base, rtol=1e-12)
        for m in rho:
            k = prepared.material_names.index(m)
            np.testing.assert_allclose(jac.reflectance[:, k], fd_rho[m], rtol=1e-6, atol=atol)
        for l in range(len(scale)):
            np.testing.assert_allclose(jac.light_scale[:, l], fd_scale[l], rtol=1e-6, atol=atol)
        # a material on no surface moves nothing
        assert np.all(jac.reflectance[:, prepared.material_names.index("spare")] == 0.0)


def test_light_scale_gradient_is_each_lights_share(prepared):
    """E is linear in the scales, so dE/dc_l is what light l alone gives."""
    method = Series(bounces=3)
    jac = F.sensor_jacobian(prepared, method=method)
    for l in range(len(prepared.light_names)):
        alone = pipeline.evaluate(prepared, light_scale=np.eye(len(prepared.light_names))[l], method=method).sensor_total
        np.testing.assert_allclose(jac.light_scale[:, l], alone, rtol=1e-9)
    np.testing.assert_allclose(jac.light_scale.sum(axis=1), jac.values, rtol=1e-9)


def test_sensor_jacobian_refuses_bad_input(prepared):
    with unchecked(), pytest.raises(ArgumentError, match="mode"):
        F.sensor_jacobian(prepared, mode="central")
    with unchecked(), pytest.raises(ArgumentError, match="one value per light"):
        F.sensor_jacobian(prepared, light_scale=[1.0])


# ----------------------------------------------------------------------------- report and command line


def test_summary_and_report_carry_the_contract_keys(prepared, clean, tmp_path):
    res = F.fit(prepared, free=FREE, measured=clean * 1.01, light_scale="common")
    assert res.light_scale[prepared.light_names[0]] == res.light_scale[prepared.light_names[1]]
    assert res.light_scale[prepared.light_names[0]] == pytest.approx(1.01, rel=1e-6)
    summary = res.summary()
    for key in ("reflectance", "rms_residual", "seconds", "std_error", "residuals", "light_scale", "warnings", "steps"):
        assert key in summary
    assert set(summary["seconds"]) >= {"prepare", "fit", "total"}
    assert summary["seconds"]["prepare"] == 0.0
    text = fit_summary(res)
    assert "scale light[1]" in text and "rms residual" in text
    path = tmp_path / "fit.json"
    with open(path, "w") as fh:
        write_fit_json(res, fh)
    back = json.loads(path.read_text())
    assert back["reflectance"] == res.reflectance
    assert dataclasses.is_dataclass(res)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.message = "x"


def test_a_fit_prepares_no_grid_and_lands_where_the_gridded_prepare_does(clean, monkeypatch):
    # the fit reads sensors only: a scene's grids are work nobody reads (a mid-air workplane
    # gathers at every point), and without refinement the mesh does not depend on them
    sensors = [(n, p, q, float(v)) for (n, p, q, _), v in zip(fit_room_sensors(), clean)]
    grid = '[[grid]]\nname = "workplane"\norigin = [0.3, 0.3, 0.8]\nu = [3.4, 0, 0]\nv = [0, 2.4, 0]\nnu = 6\nnv = 4\n'
    scene = loads_scene(fit_room_toml(sensors=sensors, extra=grid))
    seen = []
    real = F.prepare

    def recording(s, **kwargs):
        seen.append(len(s.grids))
        return real(s, **kwargs)

    monkeypatch.setattr(F, "prepare", recording)
    alone = F.fit(scene, free=FREE)
    assert seen == [0]
    gridded = F.fit(real(scene, warm_start=True), free=FREE)
    assert len(real(scene).targets.points) > len(scene.sensors)
    for m in FREE:
        assert alone.reflectance[m] == pytest.approx(gridded.reflectance[m], rel=1e-12, abs=1e-14)
        assert alone.std_error[m] == pytest.approx(gridded.std_error[m], rel=1e-9)
    # a refined mesh is steered by every target: its grids stay
    seen.clear()
    refined = dataclasses.replace(scene, mesh=dataclasses.replace(scene.mesh, refine=True))
    F._prepared(refined, FREE, None)
    assert seen == [1]


def test_command_line_fit_writes_the_contract_json(tmp_path, clean, capsys):
    sensors = [(n, p, q, float(v)) for (n, p, q, _), v in zip(fit_room_sensors(), clean)]
    path = tmp_path / "room.toml"
    path.write_text(fit_room_toml(sensors=sensors, extra=f"[fit]\nfree = {list(FREE)!r}\n".replace("'", '"')))
    out = tmp_path / "fit.json"
    assert main(["fit", str(path), "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert {"reflectance", "rms_residual", "seconds"} <= set(data)
    # fit(scene) prepares, and says how long that took
    assert data["seconds"]["prepare"] > 0
    assert data["seconds"]["total"] == pytest.approx(data["seconds"]["prepare"] + data["seconds"]["fit"])
    assert list(data["reflectance"]) == list(FREE)
    for m in FREE:
        assert abs(data["reflectance"][m] - FIT_ROOM_TRUTH[m]) < 1e-4
    assert "fit: converged" in capsys.readouterr().out


def test_command_line_fit_without_free_materials_exits_2(tmp_path, capsys):
    path = tmp_path / "room.toml"
    path.write_text(fit_room_toml())
    out = tmp_path / "fit.json"
    assert main(["fit", str(path), "--json", str(out)]) == 2
    assert "fit.free" in capsys.readouterr().err
    assert not out.exists()


def test_the_shipped_survey_is_what_the_survey_builder_describes():
    """40 readings, five free materials started away from the truth stated in the file."""
    import re

    from nishita_jax.scenefile import load_scene

    path = example_path("computer-room-survey")
    scene = load_scene(path)
    assert sum(s.measured is not None for s in scene.sensors) == len(scene.sensors) == 40
    assert scene.fit.free == tuple(builders.SURVEY_TRUTH)
    with open(path) as fh:
        text = fh.read()
    stated = dict(re.findall(r"(\w+) = ([0-9.]+)[,.]", text.split("[materials]")[0].split("reflectances")[1]))
    assert {k: float(v) for k, v in stated.items()} == builders.SURVEY_TRUTH
    for m in builders.SURVEY_TRUTH:
        assert scene.materials[m] == builders.SURVEY_GUESS[m] and abs(builders.SURVEY_GUESS[m] - builders.SURVEY_TRUTH[m]) >= 0.08


def test_the_survey_builder_writes_the_shipped_file_but_its_readings():
    """The builder's text is the shipped file's line for line, but for the header's script name and the
    readings: those were made by the mesh of commit 4017f68 and are kept (see builders.py)."""
    from nishita_jax.scenefile import loads_scene

    with open(example_path("computer-room-survey")) as fh:
        shipped = fh.read().splitlines()
    made = builders.make_survey().splitlines()
    assert len(made) == len(shipped)
    differ = [(a, b) for a, b in zip(made, shipped) if a != b]
    assert all(a.startswith("measured = ") or "builders.py" in a for a, b in differ)
    new = loads_scene("\n".join(made))
    old = loads_scene("\n".join(shipped))
    got = np.array([s.measured for s in new.sensors])
    want = np.array([s.measured for s in old.sensors])
    assert np.max(np.abs(got / want - 1.0)) < 0.1


def test_a_tiled_operator_fits_like_the_dense_one(prepared, clean):
    """TiledFormFactors has only a reverse-mode rule; fit and sensor_jacobian go forward regardless."""
    from nishita_jax.formfactor import mesh_operator
    from nishita_jax.nearfield import mesh_positions
    from nishita_jax.visibility import Occluders, visibility_matrix

    scene = prepared.scene
    vis = visibility_matrix(Occluders([s.polyhedron for s in scene.solids]), mesh_positions(prepared.mesh),
                            prepared.mesh.normals, length_scale=scene.length_scale)
    tiled = dataclasses.replace(prepared, operator=mesh_operator(prepared.mesh, vis, kind="tiled", tile=128))
    assert tiled.operator.kind == "tiled"
    method = Series(bounces=3)
    dense_jac = F.sensor_jacobian(prepared, method=method)
    tiled_jac = F.sensor_jacobian(tiled, method=method)
    np.testing.assert_allclose(tiled_jac.reflectance, dense_jac.reflectance, rtol=1e-9, atol=1e-9)
    readings = pipeline.evaluate(tiled, FIT_ROOM_TRUTH, method=method).sensor_total
    res = F.fit(tiled, free=FREE, measured=readings, method=method)
    for m in FREE:
        assert abs(res.reflectance[m] - FIT_ROOM_TRUTH[m]) < 1e-4
