"""The [sky] table, glazing and obstructions in the scene file (issue 17), the sun's position, daylight factors."""

import dataclasses
import datetime as dt
import json

import numpy as np
import pytest

import nishita_jax as nj
from nishita_jax.daylight import SkyLight, SunLight, Window
from nishita_jax.errors import SceneError
from nishita_jax.report import daylight_summary, write_solve_csv
from nishita_jax.scenefile import loads_scene, scene_from_dict, scene_to_dict
from nishita_jax.sky import SkyModel
from nishita_jax.sun import solar_position

ROOM = """
name = "daylit"
[materials]
wall = 0.5
glass = 0.08
[room]
min = [0, 0, 0]
max = [5, 4, 3]
material = "wall"
[[solid]]
name = "desk"
min = [1.0, 1.0, 0.0]
max = [2.0, 2.2, 0.75]
material = "wall"
[[patch]]
vertices = [[0, 0.5, 0.9], [0, 3.5, 0.9], [0, 3.5, 2.4], [0, 0.5, 2.4]]
material = "glass"
transmittance = 0.7
[[obstruction]]
min = [-12, -20, 0]
max = [-10, 20, 6]
[[sensor]]
name = "centre"
position = [2.5, 2, 0.8]
normal = [0, 0, 1]
[mesh]
width = 1.5
"""

SKY = """
[sky]
model = "cie-overcast"
zenith_luminance = 3000
ground_reflectance = 0.2
"""


def _scene(sky=SKY, room=ROOM):
    return loads_scene(room + sky)


def test_sky_table_makes_the_sky_light_through_the_glazing():
    scene = _scene()
    (light,) = scene.lights
    assert isinstance(light, SkyLight) and len(scene.daylight_lights()) == 1
    (window,) = light.windows
    assert window.transmittance == 0.7 and window.normal @ [1.0, 0, 0] == pytest.approx(1.0)  # into the room
    sky = SkyModel("cie-overcast", 3000.0)
    assert light.ground_luminance == pytest.approx(0.2 * 7 * np.pi * 3000 / 9 / np.pi, rel=1e-15)
    assert scene.sky.outdoor_horizontal() == pytest.approx(sky.horizontal_illuminance(), rel=1e-15)
    # written and read back: the same sky, glazing and obstruction, and no [[light]] for the sky
    back = scene_from_dict(scene_to_dict(scene))
    assert "light" not in scene_to_dict(scene)
    p, n = np.array([[2.5, 2.0, 0.8]]), np.array([[0, 0, 1.0]])
    assert back.lights[0].illuminance(p, n) == pytest.approx(light.illuminance(p, n), rel=1e-15)
    assert len(back.obstructions) == 1 and back.patches[0].transmittance == 0.7
    # rebuilt by replace: made again, not doubled; a sky light given in Python without [sky] stays
    again = dataclasses.replace(scene, name="again")
    assert len(again.lights) == 1 and again.sky_lights == 1
    mine = dataclasses.replace(scene, sky=None, lights=(light,), sky_lights=0)
    assert mine.lights == (light,) and mine.daylight_lights() == ()


def test_horizontal_illuminance_sets_the_zenith_luminance():
    scene = _scene(SKY.replace("zenith_luminance = 3000", "horizontal_illuminance = 10000"))
    assert scene.sky.sky_model().zenith_luminance == pytest.approx(10000 * 9 / (7 * np.pi), rel=1e-15)
    assert scene.sky.outdoor_horizontal() == pytest.approx(10000.0, rel=1e-14)


def test_sun_by_site_and_time_and_by_direction():
    sun = 'sun = { date = 2026-06-21, time = 15:00:00, latitude = 48.2, longitude = 16.37, timezone = "Europe/Vienna" }'
    scene = _scene(SKY + sun + "\nnorth = [-1, 0, 0]\n")
    sky, sun_light = scene.lights
    assert isinstance(sun_light, SunLight)
    position = solar_position(dt.datetime(2026, 6, 21, 13, 0, tzinfo=dt.timezone.utc), 48.2, 16.37)
    # north is -x: the afternoon sun (azimuth ~250 degrees, west of south) stands toward -x (north) ... and +y (west)
    az = np.radians(position.azimuth)
    expect = np.cos(np.radians(position.altitude)) * np.array([-np.cos(az), np.sin(az), 0.0])
    expect[2] = np.sin(np.radians(position.altitude))
    np.testing.assert_allclose(sun_light.direction, expect, atol=1e-12)
    assert sun_light.illuminance_normal == pytest.approx(127500 * np.exp(-0.21 / expect[2]), rel=1e-12)
    # ground: the sky's and the sun's horizontal illuminance
    e_h = scene.sky.outdoor_horizontal() + sun_light.illuminance_normal * expect[2]
    assert sky.ground_luminance == pytest.approx(0.2 * e_h / np.pi, rel=1e-12)
    direct = _scene(SKY + "sun = { direction = [-1, 0, 1], illuminance = 50000 }\n")
    assert direct.lights[1].direction == pytest.approx(np.array([-1, 0, 1]) / np.sqrt(2))
    below = _scene(SKY + "sun = { direction = [-1, 0, -1], illuminance = 50000 }\n")
    assert len(below.lights) == 1  # a sun below the horizon brings nothing


def test_solar_position_against_known_values():
    utc = dt.timezone.utc
    # the March equinox 2026 (14:46 UTC): declination 0; the June solstice: 23.44 degrees
    assert abs(solar_position(dt.datetime(2026, 3, 20, 14, 46, tzinfo=utc), 0, 0).declination) < 0.01
    june = solar_position(dt.datetime(2026, 6, 21, 8, 24, tzinfo=utc), 51.4769, 0)
    assert june.declination == pytest.approx(23.436, abs=0.01)
    # the equation of time's extremes: about -14.2 min on 11 February, +16.4 min on 3 November
    assert solar_position(dt.datetime(2026, 2, 11, 12, tzinfo=utc), 0, 0).equation_of_time == pytest.approx(-14.2, abs=0.1)
    assert solar_position(dt.datetime(2026, 11, 3, 12, tzinfo=utc), 0, 0).equation_of_time == pytest.approx(16.4, abs=0.15)
    # Greenwich at solar noon on the solstice: due south, 90 - latitude + declination high
    noon = solar_position(dt.datetime(2026, 6, 21, 12, 1, 49, tzinfo=utc), 51.4769, 0)
    assert noon.azimuth == pytest.approx(180.0, abs=0.05)
    assert noon.altitude == pytest.approx(90 - 51.4769 + noon.declination, abs=0.01)


@pytest.mark.parametrize("sky, message", [
    ('[sky]\nmodel = "cloudy"\nzenith_luminance = 1', "sky.model: unknown sky 'cloudy'"),
    ('[sky]\nmodel = "cie-general"\nzenith_luminance = 1\nsun = { direction = [0, 1, 1] }', "sky.type: missing"),
    ('[sky]\nmodel = "cie-general"\ntype = 16\nzenith_luminance = 1\nsun = { direction = [0, 1, 1] }', "sky.type:"),
    ('[sky]\nmodel = "cie-overcast"\ntype = 3\nzenith_luminance = 1', "sky.type: only a cie-general sky"),
    ('[sky]\nmodel = "cie-overcast"', "sky.zenith_luminance: give one of"),
    ('[sky]\nmodel = "cie-overcast"\nzenith_luminance = 1\nhorizontal_illuminance = 2', "not both"),
    ('[sky]\nmodel = "cie-overcast"\nzenith_luminance = -1', "sky.zenith_luminance:"),
    ('[sky]\nmodel = "cie-clear"\nzenith_luminance = 1', "sky.sun: missing"),
    ('[sky]\nmodel = "uniform"\nzenith_luminance = 1\nluminance = 2', "sky.luminance: unknown key"),
    ('[sky]\nmodel = "uniform"\nzenith_luminance = 1\nground_reflectance = 1.2', "sky.ground_reflectance:"),
    ('[sky]\nmodel = "uniform"\nzenith_luminance = 1\nnorth = [0, 1, 1]', "sky.north: must be a horizontal"),
    ('[sky]\nmodel = "uniform"\nzenith_luminance = 1\nsun = { date = 2026-06-21, time = 12:00:00, latitude = 48 }',
     "sky.sun.longitude: missing"),
    ('[sky]\nmodel = "uniform"\nzenith_luminance = 1\nsun = { direction = [0, 1, 1], latitude = 48 }',
     "sky.sun.latitude: give either direction"),
    ('[sky]\nmodel = "uniform"\nzenith_luminance = 1\nsun = { date = 2026-06-21, time = 12:00:00, latitude = 48, '
     'longitude = 16, timezone = "Mars/Olympus" }', "sky.sun.timezone: unknown time zone"),
    ('[sky]\nmodel = "uniform"\nzenith_luminance = 1\nsun = { date = "June", time = 12:00:00, latitude = 48, '
     'longitude = 16, timezone = 1 }', "sky.sun.date: must be a date"),
    ('[sky]\nmodel = "uniform"\nzenith_luminance = 1\nsun = { direction = [0, 1, 1], illuminance = -5 }', "sky.sun.illuminance:"),
    ('[sky]\nmodel = "uniform"\nzenith_luminance = 1\nsun = { direction = [0, 1, 1], colour = 5 }', "sky.sun.colour: a colour must be [r, g, b]"),
    ('[sky]\nmodel = "cie-clear"\nzenith_luminance = 1\nsun = { date = 2026-06-21, time = 23:00:00, latitude = 48.2, '
     'longitude = 16.37, timezone = 2 }', "sky.sun: the sun is at or below the horizon"),
])
def test_bad_sky_tables_are_refused_by_key(sky, message):
    with pytest.raises(SceneError, match=message.replace("(", r"\(").replace("[", r"\[")):
        _scene(sky)


def test_bad_glazing_and_obstructions_are_refused_by_key():
    with pytest.raises(SceneError, match=r"patch\[0\].transmittance:"):
        _scene(room=ROOM.replace("transmittance = 0.7", "transmittance = 1.5"))
    on_desk = ROOM + '[[patch]]\nvertices = [[1.2, 1.2, 0.75], [1.8, 1.2, 0.75], [1.8, 2.0, 0.75]]\nmaterial = "glass"\ntransmittance = 0.5\n'
    with pytest.raises(SceneError, match=r"patch\[1\].transmittance: glazing must lie on a face of the room"):
        _scene(room=on_desk)
    with pytest.raises(SceneError, match="sky: the scene has no glazing"):
        _scene(room=ROOM.replace("transmittance = 0.7\n", ""))
    with pytest.raises(SceneError, match=r"obstruction\[0\]: reaches inside the room"):
        _scene(room=ROOM.replace("max = [-10, 20, 6]", "max = [1, 20, 6]"))
    with pytest.raises(SceneError, match=r"obstruction\[0\].material: unknown key"):
        _scene(room=ROOM.replace("max = [-10, 20, 6]", 'max = [-10, 20, 6]\nmaterial = "wall"'))


def test_daylight_factor_at_sensors_and_grids_with_interreflection(tmp_path):
    nj.enable_float64()
    scene = _scene(SKY, ROOM + "[[grid]]\nname = \"g\"\norigin = [0.5, 0.5, 0.8]\nu = [4, 0, 0]\nv = [0, 3, 0]\nnu = 3\nnv = 2\n")
    result = nj.solve_scene(scene)
    df = scene.daylight_factor_of(result.target_total)
    e_h = 7 * np.pi * 3000 / 9
    np.testing.assert_allclose(df, 100 * result.target_total / e_h, rtol=1e-15)
    assert np.all(result.target_indirect > 0.0)  # the sky's light on the mesh comes back by interreflection
    # the direct part at the sensor is the sky light's, with the desk and the obstruction
    light = scene.lights[0]
    p, n = np.array([[2.5, 2.0, 0.8]]), np.array([[0, 0, 1.0]])
    direct = light.shadowed(p, n, light.illuminance(p, n), occluders=[s.polyhedron for s in scene.solids],
                            owner=np.array([-1]), length_scale=scene.length_scale).illuminance
    assert result.sensor_direct[0] == pytest.approx(direct[0], rel=1e-9)
    with open(tmp_path / "out.csv", "w") as fh:
        write_solve_csv(result, fh)
    header, first = (tmp_path / "out.csv").read_text().splitlines()[:2]
    assert header.split(",")[-1] == "daylight_factor"
    assert float(first.split(",")[-1]) == pytest.approx(df[0], rel=1e-15)
    summary = json.loads(json.dumps(daylight_summary(result)))
    (grid,) = summary["grids"]
    g = df[1:]
    assert grid["mean"] == pytest.approx(g.mean()) and grid["median"] == pytest.approx(np.median(g))
    assert grid["share_above"] == pytest.approx(np.mean(g >= 2.0))
    # with a sun (or a lamp) there is no daylight factor, and the JSON says why
    sunny = dataclasses.replace(result, scene=_scene(SKY + "sun = { direction = [-1, 0, 1], illuminance = 50000 }\n"))
    assert daylight_summary(sunny)["daylight_factor"] is None and "sun" in daylight_summary(sunny)["why"]


def _rtrace_runs(folder, options, runs):
    """Lux at the exported points, `runs` uncorrelated ``rtrace -u+`` runs: mean and standard error."""
    import subprocess
    import time

    from nishita_jax.export.radiance import radiance_env

    env = radiance_env()
    subprocess.run("oconv scene.rad > scene.oct", shell=True, cwd=folder, env=env, check=True)
    points = (folder / "points.txt").read_text()
    values = []
    for _ in range(runs):
        time.sleep(1.0 - time.time() % 1.0)  # rtrace seeds from the clock's seconds
        out = subprocess.run(["rtrace", "-I", "-h", "-u+", *options, "scene.oct"], cwd=folder, env=env, input=points,
                             capture_output=True, text=True, check=True).stdout
        rgb = np.array([[float(x) for x in line.split()] for line in out.strip().splitlines()])
        values.append(179.0 * rgb @ [0.265, 0.670, 0.065])
    v = np.array(values)
    return v.mean(axis=0), (v.std(axis=0, ddof=1) / np.sqrt(runs) if runs > 1 else np.zeros(v.shape[1]))


def test_the_radiance_export_carries_sky_sun_glazing_and_obstruction(tmp_path):
    # the glazing cut out of its wall (a seam) as an angle-independent trans, the sky as a
    # brightfunc, the ground and the sun, the obstruction black: Radiance (seeded runs) against
    # nishita-jax; the sunlit desk top is the sun's direct light, exact in both
    from nishita_jax.export.radiance import export_radiance

    scene = _scene(SKY + "sun = { direction = [-0.6, 0.3, 0.5], illuminance = 70000 }\n",
                   ROOM.replace("width = 1.5", "width = 0.5") + '[[sensor]]\nname = "desk top"\nposition = [1.5, 1.6, 0.76]\n'
                   'normal = [0, 0, 1]\n[[sensor]]\nname = "back wall"\nposition = [4.99, 2.0, 1.5]\nnormal = [-1, 0, 0]\n')
    written = export_radiance(scene, tmp_path)
    assert written["sky0.cal"] == str(tmp_path / "sky0.cal") and "glazing0" in (tmp_path / "scene.rad").read_text()
    result = nj.solve_scene(scene)
    pytest.importorskip("pyradiance")
    # -ab 0: Radiance's direct light of its light sources, the sun's alone (the sky's glow is ambient)
    sun, _ = _rtrace_runs(tmp_path, ["-ab", "0"], 1)
    own = np.asarray(result.prepared.arrays.direct_targets, np.float64)[-1, : len(scene.sensors)]
    assert own[1] > 10000.0 and own[2] == 0.0  # the desk top in the sun, the back wall not
    np.testing.assert_allclose(own, sun, rtol=1e-3, atol=1e-6)
    # one run at -ad 1024 scatters by about 3.5 % on the back wall (lit by interreflection alone), so
    # that three runs' standard error was once 0.1 lux by chance and the test failed on noise;
    # 4096 rays and five runs hold Radiance's mean to about 0.6 % at the cost of a second
    total, se = _rtrace_runs(tmp_path, ["-ab", "10", "-aa", "0", "-ad", "4096", "-as", "0", "-lw", "1e-6", "-lr", "-12"], 5)
    assert np.all(np.abs(result.sensor_total - total) <= 0.03 * total + 4.0 * se), (result.sensor_total, total, se)


@pytest.mark.parametrize("sky", ['model = "cie-clear"', 'model = "cie-general"\ntype = 7', 'model = "cie-overcast"'])
def test_the_exported_sky_function_is_iso_15469s_luminance(tmp_path, sky):
    # Radiance's own calculator on the written brightfunc file against `SkyModel.relative_luminance`
    import subprocess

    from nishita_jax.export.radiance import export_radiance, radiance_env

    pytest.importorskip("pyradiance")
    scene = _scene(f"[sky]\n{sky}\nzenith_luminance = 1000\nsun = {{ direction = [-0.5, 0.4, 0.6] }}\n")
    export_radiance(scene, tmp_path)
    w = np.random.default_rng(7).normal(size=(60, 3))
    w[:, 2] = np.abs(w[:, 2]) + 1e-3
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    out = subprocess.run(["rcalc", "-f", "sky0.cal", "-e", "Dx=$1;Dy=$2;Dz=$3;$1=skyb"], cwd=tmp_path, env=radiance_env(),
                         input="".join(f"{x} {y} {z}\n" for x, y, z in w.tolist()), capture_output=True, text=True, check=True).stdout
    got = np.array([float(x) for x in out.split()])
    np.testing.assert_allclose(got, scene.sky.sky_model().relative_luminance(w), rtol=1e-5)


def test_the_mitsuba_export_refuses_daylight_by_name_and_gensky_is_written_out(tmp_path):
    from nishita_jax.errors import ExportError
    from nishita_jax.export.radiance import gensky_command
    from nishita_jax.export.mitsuba import export_mitsuba

    scene = _scene()
    with pytest.raises(ExportError, match=r"light\[0\]: the Mitsuba export does not carry daylight \(SkyLight"):
        export_mitsuba(scene, tmp_path / "scene.xml")
    assert gensky_command(scene) == f"gensky -c -b {3000 / 179:.6g}"
    # the sun due south at 30 degrees with north = +y: gensky's azimuth (west of south) is 0
    south = _scene(SKY + f"sun = {{ direction = [0, {-np.cos(np.pi / 6)}, 0.5] }}\n")
    assert gensky_command(south) == f"gensky -ang 30.0000 0.0000 -c -b {3000 / 179:.6g}"


def test_daylight_coefficients_reproduce_a_uniform_sky_and_ground():
    from nishita_jax.coefficients import daylight_coefficients, sky_patches, sky_vector

    # the patches tile the upper hemisphere: their solid angles sum to 2 pi
    tris = sky_patches(1)
    assert len(tris) == 16
    omega = sum(2 * np.arctan2(abs(a @ np.cross(b, c)), 1 + a @ b + b @ c + c @ a) for a, b, c in tris)
    assert omega == pytest.approx(2 * np.pi, rel=1e-12)
    nj.enable_float64()
    scene = _scene(SKY.replace('model = "cie-overcast"', 'model = "uniform"'))
    dc = daylight_coefficients(scene, level=0)
    sky = scene.lights[0]
    assert dc.matrix.shape == (1, 5)
    np.testing.assert_allclose(sky_vector(sky.sky, sky.ground_luminance, 0), [3000.0] * 4 + [sky.ground_luminance], rtol=1e-15)
    result = nj.solve_scene(scene)
    # the direct part to rounding; the interreflected part to the mesh's own sampling of each light's cells
    vector = sky_vector(sky.sky, sky.ground_luminance, 0)
    assert (dc.direct @ vector)[0] == pytest.approx(result.target_direct[0], rel=1e-12)
    assert dc.illuminance(sky.sky, sky.ground_luminance)[0] == pytest.approx(result.target_total[0], rel=1e-2)


COLOURED_SKY = """
[sky]
model = "uniform"
zenith_luminance = 3000
ground_reflectance = 0.2
colour = [0.7, 0.85, 1.3]
sun = { direction = [-0.6, 0.3, 0.5], illuminance = 70000, colour = [1.0, 0.85, 0.6] }
"""


def test_a_coloured_sky_and_sun_tint_the_channels_and_keep_the_photometry():
    from nishita_jax import pipeline
    from nishita_jax.coefficients import daylight_coefficients
    from nishita_jax.colour import LUMINANCE

    grey = _scene(COLOURED_SKY.replace("colour = [0.7, 0.85, 1.3]\n", "").replace(", colour = [1.0, 0.85, 0.6]", ""))
    col = _scene(COLOURED_SKY)
    assert not grey.has_colour and col.has_colour
    sky, ground, sun = col.lights
    assert isinstance(sun, SunLight) and sky.ground_luminance == 0.0 and ground.sky.zenith_luminance == 0.0
    # the ground: rho_g (E_sky c_sky + E_sun c_sun) / pi per channel, of unit-luminance colours (written out here)
    c_sky, c_sun = np.array([0.7, 0.85, 1.3]), np.array([1.0, 0.85, 0.6])
    c_sky, c_sun = c_sky / (c_sky @ LUMINANCE), c_sun / (c_sun @ LUMINANCE)
    e_sky = np.pi * 3000.0  # a uniform sky's horizontal illuminance
    e_sun = 70000.0 * sun.direction[2]
    expected = 0.2 * (e_sky * c_sky + e_sun * c_sun) / np.pi
    got = ground.ground_luminance * np.asarray(col.light_colours[1]) / (np.asarray(col.light_colours[1]) @ LUMINANCE)
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert (grey.lights[0].ground_luminance == pytest.approx(ground.ground_luminance, rel=1e-14))
    # the photometry: direct light exact (float32), the total within the cell means' sampling of the split ground
    rg = pipeline.evaluate(pipeline.prepare(grey))
    rc = pipeline.evaluate(pipeline.prepare(col))
    np.testing.assert_allclose(rc.sensor_direct, rg.sensor_direct, rtol=1e-6)
    np.testing.assert_allclose(rc.sensor_total, rg.sensor_total, rtol=3e-3)
    # the channels: each light's photometric direct light times its unit-luminance colour
    per_light = np.asarray(pipeline.prepare(grey).arrays.direct_targets, np.float64)[:, 0]   # sky with ground, sun
    sky_only = SkyLight(sky.windows, sky.sky, 0.0, sky.obstructions)
    point = np.array([[2.5, 2.0, 0.8]])
    up = np.array([[0.0, 0.0, 1.0]])
    occluders = [s.polyhedron for s in col.solids]
    d_sky = sky_only.shadowed(point, up, sky_only.illuminance(point, up), occluders=occluders, owner=np.array([-1]),
                              length_scale=col.length_scale).illuminance[0]
    channel = d_sky * c_sky + (per_light[0] - d_sky) * np.asarray(col.light_colours[1]) + per_light[1] * c_sun
    np.testing.assert_allclose(rc.channels.target_direct[:, 0], channel, rtol=1e-5)
    assert rc.channels.target_direct[2, 0] > rc.channels.target_direct[0, 0]  # the blue sky outweighs the yellow sun here
    # written and read back; the daylight coefficients are photometric (the colours not taken)
    back = scene_from_dict(scene_to_dict(col))
    assert back.sky.colour == col.sky.colour and back.sky.sun.colour == col.sky.sun.colour
    np.testing.assert_allclose(back.light_colours, col.light_colours, rtol=1e-14)
    assert daylight_coefficients(col, level=0).matrix.shape == (len(col.sensors), 5)  # 4 patches and the ground


@pytest.mark.parametrize("text, key", [
    ("colour = [0, 0, 0]", "sky.colour"),
    ("colour = [1, 2]", "sky.colour"),
    ("colour = \"blue\"", "sky.colour"),
])
def test_a_bad_sky_colour_is_refused_by_its_key(text, key):
    with pytest.raises(SceneError, match=key.replace(".", r"\.")):
        _scene(SKY + text + "\n")
    with pytest.raises(SceneError, match=r"sky\.sun\.colour"):
        _scene(COLOURED_SKY.replace("colour = [1.0, 0.85, 0.6]", text.split(" = ")[1].join(("colour = ", ""))))
