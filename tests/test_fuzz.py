"""Fuzz (issue 18): random valid scenes from millimetres to kilometres, and random corruption of valid files.

Random scenes: a closed box room 10^k x (2-5) units across (k from -3 to 3),
up to two box solids on the floor, a patch on a wall, one or two lights of
every kind (point, IES, linear, area, polyhedron) under the ceiling, and
sensors in the air and on the floor.  On each (hypothesis, seeded and
derandomized: the same scenes every run) the invariants are checked:

* finite and non-negative illuminance everywhere;
* bit-identical reruns;
* results that do not depend on the order of the sensors;
* linearity in the sources (all lights x 3; each light alone sums to both);
* zero indirect light at zero reflectance;
* the 1/s^2 law: the scene scaled by s, with intensities scaled to keep the
  same emitted luminance (point and IES cd x s^2, linear cd/m x s, area and
  polyhedron cd/m^2 unchanged), gives the same illuminance;
* the flux balance of the closed room: what the surfaces absorb is what the
  lights emit (within the coarse mesh's error).

Random corruption (truncation, bit flips, huge numbers, deleted or doubled
lines) of a valid scene, IES and OBJ file must be read or refused with an
`InputError`: never another exception.

Bounded: about a minute on two cores, most of it JAX compiling each scene's shapes.
"""

import copy
import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from nishita_jax.bench.known import absorbed_flux
from nishita_jax.errors import InputError
from nishita_jax.examples import example_path
from nishita_jax.ies import parse_ies
from nishita_jax.pipeline import solve_scene
from nishita_jax.scenefile import loads_scene, scene_from_dict

from pathlib import Path

# no shrinking: one solve is a second, and the failing scene is printed whole as it is
SCENES = settings(max_examples=8, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck),
                  phases=(Phase.explicit, Phase.reuse, Phase.generate))
FILES = settings(max_examples=150, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
IES_DIR = str(Path(example_path("computer-room")).parent)
KINDS = ("point", "ies", "linear", "area", "polyhedron")


@st.composite
def scenes(draw):
    """(scene dict, unit) of a random valid closed room."""
    unit = 10.0 ** draw(st.integers(-3, 3))
    u = lambda x: float(x) * unit  # noqa: E731
    f = lambda lo, hi: draw(st.floats(lo, hi, allow_nan=False))  # noqa: E731
    X, Y, Z = f(2, 5), f(2, 5), f(2, 3.5)
    d = {"materials": {"wall": f(0.1, 0.8), "floor": f(0.1, 0.8), "box": f(0.0, 0.8), "board": f(0.0, 0.9)},
         "mesh": {"width": u(min(X, Y, Z) / 3)},
         "room": {"min": [0.0, 0.0, 0.0], "max": [u(X), u(Y), u(Z)], "material": "wall", "faces": {"z-": "floor"}},
         "solve": {"method": draw(st.sampled_from(["series", "solve"]))},
         "solid": [], "light": [], "sensor": []}
    for k in range(draw(st.integers(0, 2))):  # solid k in its own half of the room, at most 0.4 Z high
        x0 = f(0.1, 0.3) * X + k * X / 2
        y0 = f(0.1, 0.5) * Y
        d["solid"].append({"name": f"box{k}", "min": [u(x0), u(y0), 0.0], "max": [u(x0 + f(0.1, 0.15) * X), u(y0 + f(0.1, 0.4) * Y), u(f(0.1, 0.4) * Z)],
                           "material": "box"})
    if draw(st.booleans()):
        y0, z0 = f(0.1, 0.4) * Y, f(0.2, 0.5) * Z
        d["patch"] = [{"vertices": [[0.0, u(y0), u(z0)], [0.0, u(y0 + 0.4 * Y), u(z0)], [0.0, u(y0 + 0.4 * Y), u(z0 + 0.3 * Z)],
                                    [0.0, u(y0), u(z0 + 0.3 * Z)]], "material": "board"}]
    for k in range(draw(st.integers(1, 2))):
        kind = draw(st.sampled_from(KINDS))
        x, y, z = f(0.2, 0.8) * X, f(0.2, 0.8) * Y, f(0.6, 0.9) * Z
        if kind == "point":
            light = {"type": "point", "position": [u(x), u(y), u(z)], "intensity": f(10, 1000) * unit**2}
        elif kind == "ies":
            light = {"type": "point", "position": [u(x), u(y), u(z)], "ies": "downlight.ies", "multiplier": f(0.1, 2) * unit**2}
        elif kind == "linear":
            light = {"type": "linear", "start": [u(x - 0.15 * X), u(y), u(z)], "end": [u(x + 0.15 * X), u(y), u(z)], "intensity": f(10, 200) * unit}
        elif kind == "area":  # on the ceiling, counter-clockwise seen from below: emits down
            a, b = 0.1 * X, 0.1 * Y
            light = {"type": "area", "vertices": [[u(x - a), u(y - b), u(Z)], [u(x - a), u(y + b), u(Z)], [u(x + a), u(y + b), u(Z)],
                                                  [u(x + a), u(y - b), u(Z)]], "luminance": f(100, 3000)}
        else:
            light = {"type": "polyhedron", "min": [u(x - 0.05 * X), u(y - 0.05 * Y), u(z - 0.03 * Z)],
                     "max": [u(x + 0.05 * X), u(y + 0.05 * Y), u(z + 0.03 * Z)], "luminance": f(100, 3000)}
        d["light"].append(light)
    for k in range(draw(st.integers(2, 4))):  # in the air between the solids' tops and the lights
        n = np.array([f(-1, 1), f(-1, 1), f(-1, 1)])
        n = n if np.linalg.norm(n) > 0.1 else np.array([0.0, 0.0, 1.0])
        d["sensor"].append({"name": f"air{k}", "position": [u(f(0.05, 0.95) * X), u(f(0.05, 0.95) * Y), u(f(0.45, 0.55) * Z)],
                            "normal": n.tolist()})
    d["sensor"].append({"name": "floor", "position": [u(f(0.05, 0.95) * X), u(f(0.05, 0.95) * Y), 0.0], "normal": [0.0, 0.0, 1.0]})
    return d, unit


def _solve(d):
    return solve_scene(scene_from_dict(d, base_dir=IES_DIR))


def _scaled(d, s):
    """The scene scaled by s, with the emitted luminance kept (point cd x s^2, linear cd/m x s)."""
    out = copy.deepcopy(d)

    def walk(x):
        if isinstance(x, list):
            return [walk(v) for v in x]
        return x * s if isinstance(x, float) else x

    out["room"]["min"], out["room"]["max"] = walk(out["room"]["min"]), walk(out["room"]["max"])
    out["mesh"]["width"] *= s
    for solid in out["solid"]:
        solid["min"], solid["max"] = walk(solid["min"]), walk(solid["max"])
    for patch in out.get("patch", []):
        patch["vertices"] = walk(patch["vertices"])
    for sensor in out["sensor"]:
        sensor["position"] = walk(sensor["position"])
    for light in out["light"]:
        for key in ("position", "start", "end", "vertices", "min", "max"):
            if key in light:
                light[key] = walk(light[key])
        if light["type"] == "point":
            light["intensity" if "intensity" in light else "multiplier"] *= s * s
        elif light["type"] == "linear":
            light["intensity"] *= s
    return out


def _times(d, factor, only=None):
    out = copy.deepcopy(d)
    out["light"] = [light for k, light in enumerate(out["light"]) if only is None or k == only]
    for light in out["light"]:
        key = next(k for k in ("intensity", "multiplier", "luminance") if k in light)
        light[key] *= factor
    return out


@SCENES
@given(scenes())
def test_random_scenes_keep_every_invariant(case):  # long: one scene, every invariant, to compile its shapes once
    d, unit = case
    r = _solve(d)
    direct, indirect, mesh = r.target_direct, r.target_indirect, r.mesh_total
    scale = max(float(np.max(r.target_total, initial=0.0)), float(np.max(mesh, initial=0.0)), 1e-300)
    # finite and non-negative
    assert np.all(np.isfinite(direct)) and np.all(np.isfinite(indirect)) and np.all(np.isfinite(mesh))
    assert np.all(direct >= 0.0) and np.all(indirect >= -1e-12 * scale) and np.all(mesh >= -1e-12 * scale)
    # bit-identical rerun
    again = _solve(d)
    assert np.array_equal(again.target_direct, direct) and np.array_equal(again.target_indirect, indirect)
    # the order of the sensors
    rev = copy.deepcopy(d)
    rev["sensor"] = rev["sensor"][::-1]
    back = _solve(rev)
    np.testing.assert_allclose(back.target_direct[::-1], direct, rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(back.target_indirect[::-1], indirect, rtol=1e-9, atol=1e-12 * scale)
    # linear in the sources
    tripled = _solve(_times(d, 3.0))
    np.testing.assert_allclose(tripled.target_total, 3.0 * r.target_total, rtol=1e-9, atol=1e-12 * scale)
    if len(d["light"]) == 2:
        parts = [_solve(_times(d, 1.0, only=k)) for k in range(2)]
        np.testing.assert_allclose(parts[0].target_direct + parts[1].target_direct, direct, rtol=1e-12, atol=1e-12 * scale)
        # the series stops at its tolerance (1e-3 of the bounce), which depends on the light: linear to that
        exact = d["solve"]["method"] == "solve"
        np.testing.assert_allclose(parts[0].target_indirect + parts[1].target_indirect, indirect, rtol=1e-9 if exact else 0.0,
                                   atol=(1e-9 if exact else 5e-3) * max(float(np.max(indirect)), 1e-300))
    # zero reflectance: no indirect light at all
    black = copy.deepcopy(d)
    black["materials"] = {k: 0.0 for k in black["materials"]}
    dark = _solve(black)
    assert np.all(dark.target_indirect == 0.0) and np.array_equal(dark.target_direct, direct)
    # 1/s^2: scaled by s with the same emitted luminance, the same illuminance
    s = 7.3 if unit < 100 else 1 / 7.3
    big = _solve(_scaled(d, s))
    np.testing.assert_allclose(big.target_direct, direct, rtol=1e-7, atol=1e-10 * scale)
    np.testing.assert_allclose(big.target_indirect, indirect, rtol=1e-5, atol=1e-8 * scale)
    # the closed room absorbs what its lights emit (coarse mesh: a few %)
    emitted = sum(light.flux() for light in r.scene.lights)
    assert abs(absorbed_flux(r) - emitted) <= 0.1 * emitted


# ----------------------------------------------------------------------------- corrupted files

VALID_SCENE = Path(example_path("computer-room")).read_text()
VALID_IES = (Path(IES_DIR) / "downlight.ies").read_text()


@st.composite
def corrupted(draw, text):
    data = bytearray(text.encode())
    for _ in range(draw(st.integers(1, 4))):
        how = draw(st.sampled_from(["truncate", "flip", "huge", "delete-line", "double-line", "nan"]))
        if how == "truncate":
            del data[draw(st.integers(0, max(len(data) - 1, 0))):]
        elif how == "flip" and data:
            k = draw(st.integers(0, len(data) - 1))
            data[k] ^= 1 << draw(st.integers(0, 7))
        elif how in ("huge", "nan"):
            digits = [k for k, c in enumerate(data) if chr(c).isdigit()]
            if digits:
                k = draw(st.sampled_from(digits))
                data[k:k + 1] = draw(st.sampled_from([b"1e308", b"9" * 400, b"-1e300", b"1e-320"])) if how == "huge" else draw(st.sampled_from([b"nan", b"inf", b"-inf"]))
        else:
            lines = bytes(data).split(b"\n")
            k = draw(st.integers(0, len(lines) - 1))
            lines[k:k + 1] = [] if how == "delete-line" else [lines[k], lines[k]]
            data = bytearray(b"\n".join(lines))
    return bytes(data)


@FILES
@given(corrupted(VALID_SCENE))
def test_a_corrupted_scene_is_read_or_refused_cleanly(data):
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        return  # load_scene refuses it by name (test_hostile)
    try:
        loads_scene(text, base_dir=IES_DIR)
    except InputError:
        pass


@FILES
@given(corrupted(VALID_IES))
def test_a_corrupted_ies_file_is_read_or_refused_cleanly(data):
    try:
        photometry = parse_ies(data.decode("latin-1"), "lamp.ies")
    except InputError:
        return
    assert np.isfinite(photometry.flux()) and photometry.flux() >= 0.0 and np.isfinite(photometry.factor)


BOX_OBJ = "\n".join([f"v {x} {y} {z}" for x in (2.2, 2.6) for y in (0.2, 0.5) for z in (0.0, 0.4)]
                    + ["f 1 3 4 2", "f 5 6 8 7", "f 1 2 6 5", "f 3 7 8 4", "f 1 5 7 3", "f 2 4 8 6"]) + "\n"


@FILES
@given(corrupted(BOX_OBJ))
def test_a_corrupted_mesh_file_is_read_or_refused_cleanly(data):
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        (Path(folder) / "box.obj").write_bytes(data)
        d = {"materials": {"m": 0.5}, "room": {"min": [0, 0, 0], "max": [3, 2, 2.5], "material": "m"},
             "solid": [{"name": "box", "mesh": "box.obj", "hull": True, "material": "m"}]}
        try:
            scene = scene_from_dict(d, base_dir=folder)
        except InputError:
            return
        assert np.all(np.isfinite(scene.solids[0].polyhedron.vertices))
