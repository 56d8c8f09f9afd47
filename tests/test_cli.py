"""The command line: the contract's commands, columns and keys; bad input exits 2 and writes nothing."""

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from nishita_jax.cli import main

SMALL = """
name = "small"
[materials]
wall = 0.5
floor = 0.3
desk = 0.4
[mesh]
width = 0.5
[room]
min = [0, 0, 0]
max = [3, 2, 2.5]
material = "wall"
faces = { "z-" = "floor" }
[[solid]]
name = "desk"
min = [1, 0.6, 0]
max = [2, 1.4, 0.7]
material = "desk"
[[light]]
type = "area"
vertices = [[1.2, 0.8, 2.5], [1.2, 1.2, 2.5], [1.8, 1.2, 2.5], [1.8, 0.8, 2.5]]
luminance = 2000
[[sensor]]
name = "desk top"
position = [1.5, 1.0, 0.7]
normal = [0, 0, 1]
[[sensor]]
name = "in the air"
position = [0.5, 0.5, 1.0]
normal = [0, 0, 1]
[[grid]]
name = "floor"
origin = [0.25, 0.25, 0]
u = [2.5, 0, 0]
v = [0, 1.5, 0]
nu = 3
nv = 2
"""


@pytest.fixture
def small(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    return path


def test_check_prints_the_mesh(small, capsys):
    assert main(["check", str(small)]) == 0
    out = capsys.readouterr().out
    assert "points" in out and "desk" in out and "memory" in out


def test_solve_writes_the_contract_columns_and_keys(small, tmp_path, capsys):
    out_csv, out_json = tmp_path / "r.csv", tmp_path / "r.json"
    assert main(["solve", str(small), "--csv", str(out_csv), "--json", str(out_json)]) == 0
    with out_csv.open() as fh:
        rows = list(csv.reader(fh))
    # the contract's columns, in order, then the extension total_error (SCENE_FORMAT.md, "Extensions")
    assert rows[0] == ["name", "x", "y", "z", "nx", "ny", "nz", "direct", "indirect", "total", "total_error"]
    names = [r[0] for r in rows[1:]]
    assert names == ["desk top", "in the air", "floor[0,0]", "floor[1,0]", "floor[2,0]", "floor[0,1]", "floor[1,1]", "floor[2,1]"]
    for r in rows[1:]:
        d, i, t, e = map(float, r[7:])
        assert all(math.isfinite(x) for x in (d, i, t, e))
        assert d >= 0 and i >= 0 and e >= 0 and t == pytest.approx(d + i, rel=1e-12)
        # shortest round trip: the text reads back to the same float and is repr's own form
        assert r[9] == repr(float(r[9]))
    summary = json.loads(out_json.read_text())
    for key in ("mesh_points", "bounces", "seconds", "grids"):
        assert key in summary
    assert "total" in summary["seconds"]
    g = summary["grids"][0]
    assert set(g) >= {"name", "min", "mean", "max", "uniformity"}
    assert g["uniformity"] == pytest.approx(g["min"] / g["mean"])


def test_bad_scene_exits_2_and_writes_nothing(small, tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(SMALL.replace("wall = 0.5", "wall = 1.5"))
    out_csv = tmp_path / "r.csv"
    assert main(["solve", str(bad), "--csv", str(out_csv)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("nishita-jax: error: materials.wall:") and err.count("\n") == 1
    assert not out_csv.exists()
    # an existing file is not truncated either
    out_csv.write_text("keep me")
    assert main(["solve", str(bad), "--csv", str(out_csv)]) == 2
    assert out_csv.read_text() == "keep me"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".tmp-")]


def test_usage_errors_exit_2(small, tmp_path, capsys):
    assert main(["solve", "--example", "no-such-room"]) == 2
    assert "available:" in capsys.readouterr().err
    assert main(["solve", str(small), "--csv", str(tmp_path / "missing" / "r.csv")]) == 2
    assert main(["solve"]) == 2
    assert main(["render", str(small), "-o", str(tmp_path / "x.bmpx")]) == 2
    assert not (tmp_path / "x.bmpx").exists()


def test_console_script_exit_status(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[[light]]\ntype = 'point'\nposition = [0, 0]\nintensity = 1\n")
    proc = subprocess.run([sys.executable, "-m", "nishita_jax.cli", "check", str(bad)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "nishita-jax: error: light[0].position: must have 3 coordinates"
    assert "Traceback" not in proc.stderr


def test_render_writes_png_and_exr(small, tmp_path):
    with_camera = tmp_path / "cam.toml"
    with_camera.write_text(SMALL + '\n[camera]\neye = [2.8, 0.2, 1.5]\ntarget = [1, 1.5, 0.5]\nwidth = 32\nheight = 24\nsamples = 1\n')
    png, exr = tmp_path / "v.png", tmp_path / "v.exr"
    assert main(["render", str(with_camera), "-o", str(png), "--exr", str(exr), "--view", "illuminance", "--isolux"]) == 0
    import OpenImageIO as oiio

    image = oiio.ImageInput.open(str(exr))
    spec = image.spec()
    image.close()
    assert (spec.width, spec.height) == (32, 24)
    assert {"illuminance", "direct", "indirect", "luminance", "depth", "face_id"} <= set(spec.channelnames)
    assert png.stat().st_size > 0
    # a scene without a camera is refused before any work
    assert main(["render", str(small), "-o", str(tmp_path / "none.png")]) == 2
    assert not (tmp_path / "none.png").exists()


def test_bench_gets_its_options(monkeypatch):
    """Regression: `nishita-jax bench --quick --out DIR` was refused by the top-level parser."""
    from nishita_jax import bench

    seen = []
    monkeypatch.setattr(bench, "main", lambda argv: seen.append(list(argv)) or 0)
    assert main(["bench", "peers", "--quick", "--out", "somewhere"]) == 0
    assert seen == [["peers", "--quick", "--out", "somewhere"]]


def test_input_errors_exit_2_internal_errors_exit_1_with_a_traceback(small, capsys, monkeypatch):
    # an input error: one line naming the key, exit 2, no traceback
    bad = small.parent / "bad.toml"
    bad.write_text(SMALL.replace("luminance = 2000", "luminance = -1"))
    assert main(["solve", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "light[0].luminance" in err and "Traceback" not in err

    # an internal error (here: an argument error inside a stage, which valid
    # input never causes) is a bug: traceback, a request for a report, exit 1
    import nishita_jax.pipeline as pipeline
    from nishita_jax.errors import ArgumentError

    def broken(*args, **kwargs):
        raise ArgumentError("points must have shape (N, 3), got (4,)")

    monkeypatch.setattr(pipeline, "prepare", broken)
    assert main(["solve", str(small)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "ArgumentError" in err and "please report it" in err


def test_a_job_that_runs_out_of_memory_is_refused_in_one_line_and_writes_nothing(small, capsys, monkeypatch):
    # found by tools/hostile.py: 200 000 mid-air sensors under an 8 GiB address-space cap
    import nishita_jax.pipeline as pipeline

    def hungry(*args, **kwargs):
        raise MemoryError("Unable to allocate 1.83 GiB for an array with shape (20518961, 4, 3)")

    monkeypatch.setattr(pipeline, "prepare", hungry)
    out = small.parent / "out.csv"
    assert main(["solve", str(small), "--csv", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "out of memory" in err and "Traceback" not in err
    assert not out.exists()


def test_every_error_of_the_package_belongs_to_one_family():
    import inspect

    import nishita_jax as nj
    from nishita_jax import errors

    classes = [c for _, c in inspect.getmembers(errors, inspect.isclass) if issubclass(c, Exception)]
    for c in classes:
        assert issubclass(c, errors.NishitaError)
        if c not in (errors.NishitaError,):
            assert issubclass(c, errors.InputError) != issubclass(c, errors.InternalError), c
    # no module of the package defines an exception class of its own
    import pkgutil, importlib

    for info in pkgutil.walk_packages(nj.__path__, "nishita_jax."):
        if info.name.endswith("__main__"):
            continue
        mod = importlib.import_module(info.name)
        own = [c for _, c in inspect.getmembers(mod, inspect.isclass) if issubclass(c, BaseException) and c.__module__ == mod.__name__]
        assert own == [] or mod is errors, (info.name, own)


# ----------------------------------------------------------------------------- outputs never touch inputs

BOX_OBJ = "\n".join(
    [f"v {x} {y} {z}" for x in (2.2, 2.6) for y in (0.2, 0.5) for z in (0.0, 0.4)]
    + ["f 1 3 4 2", "f 5 6 8 7", "f 1 2 6 5", "f 3 7 8 4", "f 1 5 7 3", "f 2 4 8 6"]
) + "\n"


@pytest.fixture
def inputs(tmp_path):
    """A scene with an IES light and a mesh solid, in its own folder: (scene, ies, mesh) paths."""
    from nishita_jax.examples import example_path

    folder = tmp_path / "scene"
    folder.mkdir()
    ies = folder / "lamp.ies"
    ies.write_bytes((Path(example_path("computer-room")).parent / "downlight.ies").read_bytes())
    mesh = folder / "box.obj"
    mesh.write_text(BOX_OBJ)
    scene = folder / "room.toml"
    scene.write_text(SMALL + '\n[[light]]\ntype = "point"\nposition = [0.5, 1.5, 2.4]\nies = "lamp.ies"\n'
                     '\n[[solid]]\nname = "box"\nmesh = "box.obj"\nhull = true\nmaterial = "desk"\n'
                     '\n[camera]\neye = [2.8, 0.2, 1.5]\ntarget = [1, 1.5, 0.5]\nwidth = 16\nheight = 12\nsamples = 1\n'
                     '\n[fit]\nfree = ["wall"]\n')
    return scene, ies, mesh


def _snapshot(*paths):
    return {p: p.read_bytes() for p in paths}


def _no_temporaries(*folders):
    return not [p for f in folders for p in Path(f).rglob("*") if ".nishita-jax-tmp-" in p.name]


def test_the_scene_knows_its_input_files(inputs):
    from nishita_jax.scenefile import load_scene

    scene, ies, mesh = inputs
    assert load_scene(scene).inputs == tuple(str(p.resolve()) for p in (scene, ies, mesh))


@pytest.mark.parametrize("route", ["csv=scene", "json=scene", "csv=ies", "json=mesh", "csv=link", "render=link", "fit=scene",
                                   "mitsuba=link", "radiance=folder", "radiance=parent", "same-output"])
def test_an_output_that_would_replace_an_input_is_refused_before_any_work(route, inputs, tmp_path, capsys, monkeypatch):
    import nishita_jax.pipeline as pipeline

    scene, ies, mesh = inputs
    before = _snapshot(scene, ies, mesh)
    link = {"csv=link": "link.csv", "render=link": "link.png", "mitsuba=link": "link.xml"}.get(route)
    if link:
        (tmp_path / link).symlink_to(scene)
    monkeypatch.setattr(pipeline, "prepare", lambda *a, **k: pytest.fail("computed before refusing"))
    argv = {
        "csv=scene": ["solve", str(scene), "--csv", str(scene)],
        "json=scene": ["solve", str(scene), "--json", str(scene)],
        "csv=ies": ["solve", str(scene), "--csv", str(ies)],
        "json=mesh": ["solve", str(scene), "--json", str(mesh)],
        "csv=link": ["solve", str(scene), "--csv", str(tmp_path / "link.csv")],
        "render=link": ["render", str(scene), "-o", str(tmp_path / "link.png")],
        "fit=scene": ["fit", str(scene), "--json", str(scene)],
        "mitsuba=link": ["export", str(scene), "--mitsuba", str(tmp_path / "link.xml")],
        "radiance=folder": ["export", str(scene), "--radiance", str(scene.parent)],
        "radiance=parent": ["export", str(scene), "--radiance", str(tmp_path)],
        "same-output": ["solve", str(scene), "--csv", str(tmp_path / "r.out"), "--json", str(tmp_path / "r.out")],
    }[route]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("nishita-jax: error: ") and err.count("\n") == 1, err
    assert _snapshot(scene, ies, mesh) == before
    assert not (tmp_path / "r.out").exists()
    assert _no_temporaries(tmp_path)


def test_an_unwritable_output_is_refused_before_the_computation_and_nothing_is_written(small, tmp_path, capsys, monkeypatch):
    import nishita_jax.pipeline as pipeline

    monkeypatch.setattr(pipeline, "prepare", lambda *a, **k: pytest.fail("computed before refusing"))
    out_csv = tmp_path / "out.csv"
    assert main(["solve", str(small), "--csv", str(out_csv), "--json", "/proc/x.json"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("nishita-jax: error: --json /proc/x.json: ") and err.count("\n") == 1 and ".tmp" not in err
    assert not out_csv.exists() and _no_temporaries(tmp_path)
    # a folder, a device and a missing folder are refused the same way
    for target in (str(tmp_path), "/dev/null", str(tmp_path / "missing" / "r.json")):
        assert main(["solve", str(small), "--json", target]) == 2
        assert capsys.readouterr().err.count("\n") == 1


@pytest.mark.parametrize("failure", [RuntimeError("a bug"), KeyboardInterrupt()])
def test_a_failed_or_interrupted_run_leaves_the_old_files(small, tmp_path, capsys, monkeypatch, failure):
    import nishita_jax.pipeline as pipeline

    out_csv, out_json = tmp_path / "r.csv", tmp_path / "r.json"
    out_csv.write_text("old csv")
    out_json.write_text("old json")

    def broken(*args, **kwargs):
        raise failure

    monkeypatch.setattr(pipeline, "prepare", broken)
    assert main(["solve", str(small), "--csv", str(out_csv), "--json", str(out_json)]) == (130 if isinstance(failure, KeyboardInterrupt) else 1)
    assert out_csv.read_text() == "old csv" and out_json.read_text() == "old json"
    assert _no_temporaries(tmp_path)


def test_a_failing_writer_leaves_no_partial_set(small, tmp_path, monkeypatch):
    """Outputs are written together: when the JSON cannot be made, the CSV is not replaced either."""
    import nishita_jax.cli as cli

    out_csv, out_json = tmp_path / "r.csv", tmp_path / "r.json"
    out_csv.write_text("old csv")

    def broken(result, fh):
        fh.write("{half")
        raise RuntimeError("disk full")

    monkeypatch.setattr(cli, "write_solve_json", broken)
    assert main(["solve", str(small), "--csv", str(out_csv), "--json", str(out_json)]) == 1
    assert out_csv.read_text() == "old csv" and not out_json.exists()
    assert _no_temporaries(tmp_path)


def test_render_writes_image_and_exr_together(inputs, tmp_path, monkeypatch):
    import nishita_jax.cli as cli

    scene, _, _ = inputs
    png, exr = tmp_path / "v.png", tmp_path / "v.exr"
    assert main(["render", str(scene), "-o", str(png), "--exr", str(exr)]) == 0
    assert png.stat().st_size > 0 and exr.stat().st_size > 0
    old = _snapshot(png, exr)
    real = cli.write_image

    def exr_fails(path, picture, view, atomic=True):
        if str(path).endswith(".exr"):
            raise OSError("cannot write the EXR")
        real(path, picture, view, atomic=atomic)

    monkeypatch.setattr(cli, "write_image", exr_fails)
    assert main(["render", str(scene), "-o", str(png), "--exr", str(exr), "--view", "illuminance"]) == 1
    assert _snapshot(png, exr) == old and _no_temporaries(tmp_path)


def test_export_writes_both(tmp_path, capsys):
    assert main(["export", "--example", "empty-room", "--radiance", str(tmp_path / "rad"), "--mitsuba", str(tmp_path / "room.xml")]) == 0
    assert (tmp_path / "rad" / "scene.rad").is_file() and (tmp_path / "rad" / "run.sh").is_file()
    assert (tmp_path / "room.xml").is_file() and list((tmp_path / "room_meshes").glob("*.obj"))
    assert "wrote" in capsys.readouterr().out
    assert _no_temporaries(tmp_path)
    assert main(["export", "--example", "empty-room"]) == 2
    assert "radiance DIR" in capsys.readouterr().err
    assert main(["export", "--example", "empty-room", "--mitsuba", str(tmp_path / "a.txt")]) == 2
    assert "must end in .xml" in capsys.readouterr().err


def test_export_into_an_existing_folder_keeps_other_files(tmp_path):
    rad = tmp_path / "rad"
    rad.mkdir()
    (rad / "notes.txt").write_text("mine")
    (rad / "scene.rad").write_text("old")
    assert main(["export", "--example", "computer-room", "--radiance", str(rad), "--mitsuba", str(rad / "m.xml")]) == 0
    assert (rad / "notes.txt").read_text() == "mine"
    assert (rad / "scene.rad").read_text() != "old" and (rad / "m.xml").is_file() and (rad / "m_meshes").is_dir()
    assert _no_temporaries(tmp_path)


def test_an_export_that_fails_leaves_nothing(inputs, tmp_path, capsys):
    """Regression: an IES file with a NaN ballast factor failed the export after the IES file was copied."""
    scene, ies, _ = inputs
    text = ies.read_text().splitlines()
    k = next(i for i, line in enumerate(text) if line.startswith("TILT=")) + 2  # the ballast line
    text[k] = "nan" + text[k][text[k].index(" "):]
    ies.write_text("\n".join(text) + "\n")
    out = tmp_path / "rad"
    # refused when read (issue 18: a NaN ballast factor names the light and the file), before anything is written
    assert main(["export", str(scene), "--radiance", str(out), "--mitsuba", str(tmp_path / "m.xml")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("nishita-jax: error: light[1].ies: lamp.ies: ") and "ballast factor" in err and err.count("\n") == 1
    assert not out.exists() and not (tmp_path / "m.xml").exists() and not (tmp_path / "m_meshes").exists()
    assert _no_temporaries(tmp_path)


def test_the_mesh_built_for_the_estimate_is_the_one_solved(small, monkeypatch):
    """The command line builds the mesh once: `solve_scene` reuses it and gives the numbers of its own
    build, and a mesh of another width is refused rather than silently solved."""
    from nishita_jax import pipeline
    from nishita_jax.errors import ArgumentError
    from nishita_jax.mesh import build_mesh
    from nishita_jax.scenefile import load_scene

    scene = load_scene(small)
    mesh = build_mesh(scene)
    built = []
    monkeypatch.setattr(pipeline, "build_mesh", lambda *a, **k: built.append(1) or build_mesh(*a, **k))
    given = pipeline.solve_scene(scene, mesh=mesh)
    assert built == []
    fresh = pipeline.solve_scene(scene)
    assert built == [1]
    assert given.target_total.tolist() == fresh.target_total.tolist()
    with pytest.raises(ArgumentError, match="width"):
        pipeline.solve_scene(scene, mesh=build_mesh(scene, 0.4))
