"""Hostile input (issue 18): every input a user can write is refused with one line naming it, or answered right.

Each case here is one found by the hostile-input run (`tools/hostile.py`,
the list in the closing note of issue 18) that gave a traceback, ran out of
memory, or answered wrongly in silence; the command line is run in process.
"""

import math
import os
from pathlib import Path

import numpy as np
import pytest
from helpers import unchecked

from nishita_jax.cli import main
from nishita_jax.errors import IESError, SceneError
from nishita_jax.ies import parse_ies
from nishita_jax.scenefile import MAX_NESTING, loads_scene

SCENE = """name = "small"
[materials]
wall = 0.5
floor = 0.3
desk = 0.4
[mesh]
width = {width}
[room]
min = [0, 0, 0]
max = {rmax}
material = "wall"
faces = {{ "z-" = "floor" }}
[[solid]]
name = "desk"
min = [1, 0.6, 0]
max = [2, 1.4, 0.7]
material = "desk"
[[light]]
type = "point"
position = {lpos}
intensity = {intensity}
[[sensor]]
name = "desk top"
position = {spos}
normal = {snormal}
measured = {measured}
[[grid]]
name = "floor"
origin = [0.25, 0.25, 0]
u = [2.5, 0, 0]
v = [0, 1.5, 0]
nu = {nu}
nv = 2
[camera]
eye = [2.8, 0.2, 1.5]
target = [1, 1.5, 0.5]
width = {cwidth}
height = 12
samples = 1
[fit]
free = ["wall"]
{extra}"""

DEFAULTS = dict(width="0.5", rmax="[3, 2, 2.5]", lpos="[1.5, 1.0, 2.3]", intensity="500", spos="[1.5, 1.0, 0.7]",
                snormal="[0, 0, 1]", measured="100.0", nu="3", cwidth="16", extra="")

IES = """IESNA:LM-63-2002
[TEST] hostile
TILT=NONE
{header}
{ballast}
0 45 90
0
{candela}
"""


def scene(**kw: str) -> str:
    return SCENE.format(**{**DEFAULTS, **kw})


def ies(header="1 1000 1.0 3 1 1 2 0.1 0.1 0.0", ballast="1.0 1.0 10", candela="300 200 0") -> str:
    return IES.format(header=header, ballast=ballast, candela=candela)


IES_LIGHT = '[[light]]\ntype = "point"\nposition = [0.6, 1.5, 2.3]\nies = "lamp.ies"\n'
BOX_OBJ = "\n".join([f"v {x} {y} {z}" for x in (2.2, 2.6) for y in (0.2, 0.5) for z in (0.0, 0.4)]
                    + ["f 1 3 4 2", "f 5 6 8 7", "f 1 2 6 5", "f 3 7 8 4", "f 1 5 7 3", "f 2 4 8 6"]) + "\n"
MESH_SOLID = '[[solid]]\nname = "box"\nmesh = "{name}"\nhull = true\nmaterial = "desk"\n'


def refused(capsys, argv, *pieces):
    """Run the command line: exit 2, one line on stderr naming every piece, no traceback."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert last.startswith("nishita-jax: error: ") and "Traceback" not in err, err
    for piece in pieces:
        assert piece in last, (piece, last)
    return last


BIG = str(10**400)


@pytest.mark.parametrize("command", ["check", "solve", "render", "fit", "export"])
@pytest.mark.parametrize("change, key", [
    (dict(rmax=f"[3, 2, {BIG}]"), "room.max: coordinate 2"),
    (dict(intensity=BIG), "light[0].intensity"),
    (dict(spos=f"[{BIG}, 1, 0.7]"), "sensor[0].position"),
    (dict(measured=BIG), "sensor[0].measured"),
    (dict(width=BIG), "mesh.width"),
    (dict(nu=BIG), "grid[0].nu"),
    (dict(cwidth=BIG), "camera.width"),
])
def test_integers_beyond_float_range_are_refused_by_every_command(tmp_path, capsys, command, change, key):
    path = tmp_path / "s.toml"
    path.write_text(scene(**change))
    extra = {"render": ["-o", str(tmp_path / "o.png")], "export": ["--radiance", str(tmp_path / "rad")]}.get(command, [])
    last = refused(capsys, [command, str(path), *extra], key)
    assert len(last) < 200  # the 401 digits are not printed
    assert sorted(os.listdir(tmp_path)) == ["s.toml"]


@pytest.mark.parametrize("text, match", [
    ("name = " + "[" * 100_000 + "]" * 100_000, "nested deeper than"),
    ("x = " + "{a = " * 100_000 + "1" + "}" * 100_000, "nested deeper than"),
    ("name = " + "[" * (MAX_NESTING + 2) + "]" * (MAX_NESTING + 2), "name" + "[0]" * MAX_NESTING),
])
def test_nesting_deeper_than_the_stated_limit_is_refused(text, match):
    with pytest.raises(SceneError, match=rf"nested deeper than {MAX_NESTING} levels") as info:
        loads_scene(text)
    assert match in str(info.value)


def test_files_that_are_not_regular_or_endless_are_refused(tmp_path, capsys):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    refused(capsys, ["check", "/dev/zero"], "/dev/zero", "not a regular file")
    refused(capsys, ["check", str(fifo)], "not a regular file")  # would block forever if opened
    refused(capsys, ["check", str(tmp_path)], "is a folder")
    # the same for the files a scene names
    path = tmp_path / "s.toml"
    for extra, key in ((IES_LIGHT.replace("lamp.ies", "/dev/zero"), "light[1].ies"), (IES_LIGHT.replace("lamp.ies", "fifo"), "light[1].ies"),
                       (MESH_SOLID.format(name="/dev/zero"), "solid[1].mesh"), (MESH_SOLID.format(name="fifo.obj"), "solid[1].mesh")):
        if "fifo.obj" in extra:
            os.mkfifo(tmp_path / "fifo.obj")
        path.write_text(scene(extra=extra))
        refused(capsys, ["check", str(path)], key)


def test_a_file_above_the_size_cap_is_refused_unread(tmp_path, capsys, monkeypatch):
    import nishita_jax.inputs as inputs

    monkeypatch.setattr(inputs, "MAX_INPUT_BYTES", 100)
    path = tmp_path / "s.toml"
    path.write_text(scene())
    refused(capsys, ["check", str(path)], "larger than an input file may be")


@pytest.mark.parametrize("data, pieces", [
    (scene().encode("utf-16"), ("UTF-16", "save it as UTF-8")),
    (scene().replace('"small"', '"salle é"').encode("latin-1"), ("line 1", "0xe9", "not UTF-8")),
    (bytes(range(256)) * 4, ("binary file",)),
])
def test_odd_encodings_are_named(tmp_path, capsys, data, pieces):
    path = tmp_path / "s.toml"
    path.write_bytes(data)
    refused(capsys, ["check", str(path)], *pieces)


def test_a_utf8_byte_order_mark_is_dropped(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text("\ufeff" + scene())
    assert main(["check", str(path)]) == 0


@pytest.mark.parametrize("text, match", [
    (ies(header="inf 1000 1.0 3 1 1 2 0.1 0.1 0.0"), "number of lamps"),
    (ies(header="nan 1000 1.0 3 1 1 2 0.1 0.1 0.0"), "number of lamps"),
    (ies(header="1 1000 1.0 3 1 1 nan 0.1 0.1 0.0"), "units type"),
    (ies(header="1 1000 1.0 inf 1 1 2 0.1 0.1 0.0"), "number of vertical angles"),
    (ies(header="1 1000 1.0 3 nan 1 2 0.1 0.1 0.0"), "number of horizontal angles"),
    (ies(header="1 1000 1.0 1000000000 1 1 2 0.1 0.1 0.0"), "number of vertical angles"),
    (ies(header="1 1000 1.0 3 1 nan 2 0.1 0.1 0.0"), "photometric type nan"),
    (ies(candela="1e308 1e308 0"), "more than any lamp"),
    (ies(header="1 1000 -1 3 1 1 2 0.1 0.1 0.0"), "candela multiplier must be a finite number >= 0"),
    (ies(header="1 1000 nan 3 1 1 2 0.1 0.1 0.0"), "candela multiplier"),
    (ies(ballast="nan 1.0 10"), "ballast factor must be"),
    (ies(ballast="-1 1.0 10"), "ballast factor must be"),
    (ies(ballast="1.0 inf 10"), "ballast-lamp factor"),
])
def test_broken_ies_numbers_are_refused_naming_the_line(text, match):
    with pytest.raises(IESError, match=match):
        parse_ies(text, "lamp.ies")


@pytest.mark.parametrize("multiplier, file_text, key, piece", [
    ("-1", ies(), "light[1].multiplier", "at least 0"),
    ("nan", ies(), "light[1].multiplier", "finite"),
    ("1e308", ies(), "light[1].multiplier", "more than any lamp"),
    ("1", ies(header="1 1000 1e308 3 1 1 2 0.1 0.1 0.0"), "light[1].ies", "more than any lamp"),
    ("1", ies(ballast="nan 1.0 10"), "light[1].ies: lamp.ies", "ballast factor"),
])
def test_negative_or_non_finite_light_is_refused_naming_the_light_and_file(tmp_path, capsys, multiplier, file_text, key, piece):
    (tmp_path / "lamp.ies").write_text(file_text)
    path = tmp_path / "s.toml"
    path.write_text(scene(extra=IES_LIGHT + f"multiplier = {multiplier}\n"))
    refused(capsys, ["check", str(path)], key, piece)


@pytest.mark.parametrize("name, text, piece", [
    ("box.obj", BOX_OBJ.replace("v 2.2 0.2 0.0", "v nan 0.2 0.0"), "box.obj: a vertex's coordinate 0 is not finite"),
    ("box.obj", BOX_OBJ.replace("v 2.2 0.2 0.0", "v inf 0.2 0.0"), "is not finite"),
    ("box.obj", BOX_OBJ.replace("v 2.2 0.2 0.0", "v 1e308 0.2 0.0"), "beyond what can be computed"),
    ("box.obj", BOX_OBJ.replace(" 0.4\n", " 0.0\n"), "enclose no volume"),
    ("box.obj", bytes(range(256)) * 4, "binary file"),
    ("box.xyz", BOX_OBJ, "unknown mesh format '.xyz'"),
])
def test_broken_mesh_files_are_refused_by_what_is_wrong(tmp_path, capsys, name, text, piece):
    (tmp_path / name).write_bytes(text if isinstance(text, bytes) else text.encode())
    path = tmp_path / "s.toml"
    path.write_text(scene(extra=MESH_SOLID.format(name=name)))
    refused(capsys, ["check", str(path)], "solid[1].mesh", piece)


@pytest.mark.parametrize("change, pieces", [
    (dict(measured="1e300"), ("sensor[0].measured", "at most 1e+15")),
    (dict(spos="[1e300, 1, 0.7]"), ("sensor[0].position", "beyond what can be computed")),
    (dict(rmax="[1e200, 2, 2.5]", width="0.5"), ("room.max", "beyond what can be computed")),
    (dict(extra='[[patch]]\nvertices = [[0.2, 0.2, 0], [0.4, 0.2, 0], [0.2, 1e308, 0]]\nmaterial = "desk"\n'), ("patch[0].vertices", "beyond")),
])
def test_extreme_numbers_are_refused_by_name_not_misread(tmp_path, capsys, change, pieces):
    path = tmp_path / "s.toml"
    path.write_text(scene(**change))
    refused(capsys, ["check" if "measured" not in change else "fit", str(path)], *pieces)


def test_render_samples_beyond_the_scene_limit_are_a_usage_error(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(scene())
    with pytest.raises(SystemExit) as info:
        main(["render", str(path), "-o", str(tmp_path / "o.png"), "--samples", "1000000000"])
    assert info.value.code == 2
    assert "--samples must be in 1-1024" in capsys.readouterr().err
    assert not (tmp_path / "o.png").exists()


@pytest.mark.parametrize("reflectances, light_scales", [
    ([{"wall": 10**400}], None), ([{"wall": "bright"}], None), ([{"wall": math.nan}], None), ([[10**400, 0.1, 0.1]], None),
    ([{"wall": 0.5}], [10**400]), ([{"wall": 0.5}], [-1.0]),
])
def test_batch_refuses_what_a_caller_can_pass_by_name(reflectances, light_scales):
    """Regression: solve_batch with a reflectance of 10^400 raised a bare OverflowError."""
    import nishita_jax as nj
    from nishita_jax.errors import ArgumentError
    from nishita_jax.examples import load_example

    prepared = nj.prepare(load_example("empty-room"), width=1.0)
    with unchecked(), pytest.raises(ArgumentError, match="reflectances|light_scales"):
        nj.solve_batch(prepared, reflectances, light_scales=light_scales)


@pytest.mark.parametrize("width, count", [("0.0012", "2.86e+07"), ("1e-300", "1e+300")])
def test_a_mesh_width_beyond_the_node_cap_says_how_many_nodes_in_a_few_digits(tmp_path, capsys, width, count):
    """Regression: a width of 1e-300 printed a 300-digit node count, then overflowed formatting it."""
    path = tmp_path / "s.toml"
    path.write_text(scene(width=width))
    refused(capsys, ["check", str(path)], "mesh.width", f"would give {count} mesh nodes")
