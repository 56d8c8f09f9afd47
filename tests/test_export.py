"""Exports to Radiance and Mitsuba 3, checked by running the peers on scenes whose answer is known.

References are written here: the point-to-rectangle form factor in closed
form, Gauss-Legendre quadrature over a source face, `scipy.integrate.quad`
along a line source, bilinear interpolation of a candela table, and the flux
balance of a closed uniform room.  Tests that need a peer skip where it is
missing.  Run with ``-s`` to see the measured agreement.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.spatial.transform import Rotation

from nishita_jax.errors import ArgumentError, ExportError, PeerMissingError, UsageError
from nishita_jax.export import (
    RADIANCE_EFFICACY,
    export_mitsuba,
    export_radiance,
    run_mitsuba,
    run_radiance,
)
from nishita_jax.export.radiance import _euler_matrix, _xform_angles
from nishita_jax.geometry import box_polyhedron, polygon_area, polygon_normal
from nishita_jax.ies import load_ies
from nishita_jax.scene import IESPointLight, Scene, Sensor, Surface
from nishita_jax.scenefile import load_scene, scene_from_dict
from nishita_jax.sensors import scene_targets


def _targets(scene):
    """(names, points, normals) of the export's targets: the scene's (`scene_targets`), the CSV rows."""
    t = scene_targets(scene)
    return list(t.names), t.points, t.normals


def _have_radiance() -> bool:
    if shutil.which("rtrace") and shutil.which("oconv"):
        return True
    try:
        import pyradiance  # noqa: F401
    except ImportError:
        return False
    return True


needs_radiance = pytest.mark.skipif(not _have_radiance(), reason="Radiance (pyradiance) is not installed")


def _mitsuba():
    return pytest.importorskip("mitsuba", reason="Mitsuba 3 is not installed")


# ----------------------------------------------------------------------------- references


def corner_factor(a: float, b: float, h: float) -> float:
    """Form factor from a differential area to a parallel a x b rectangle, one corner right above it at height h."""
    x, y = a / h, b / h
    return (x / np.sqrt(1 + x * x) * np.arctan(y / np.sqrt(1 + x * x)) + y / np.sqrt(1 + y * y) * np.arctan(x / np.sqrt(1 + y * y))) / (2 * np.pi)


def rect_factor(x0: float, x1: float, y0: float, y1: float, h: float) -> float:
    """Form factor from the origin (normal +z) to the rectangle [x0,x1]x[y0,y1] at height h, facing it."""

    def g(x, y):
        return np.sign(x) * np.sign(y) * corner_factor(abs(x), abs(y), h)

    return g(x1, y1) - g(x0, y1) - g(x1, y0) + g(x0, y0)


def face_illuminance(quad_vertices, luminance, point, normal, n=64) -> float:
    """E from a Lambertian parallelogram face (front counter-clockwise) by n x n Gauss-Legendre points."""
    v = np.asarray(quad_vertices, dtype=float)
    e1, e2 = v[1] - v[0], v[3] - v[0]
    nf = np.cross(e1, e2)
    area = np.linalg.norm(nf)
    nf /= area
    x, w = np.polynomial.legendre.leggauss(n)
    x, w = (x + 1) / 2, w / 2
    s = v[0] + x[:, None, None] * e1 + x[None, :, None] * e2
    d = s - point
    r2 = np.einsum("ijk,ijk->ij", d, d)
    cos_r = np.maximum(d @ normal, 0) / np.sqrt(r2)
    cos_s = np.maximum(-(d @ nf), 0) / np.sqrt(r2)
    return float(luminance * area * np.einsum("i,j,ij->", w, w, cos_r * cos_s / r2))


def line_illuminance(start, end, intensity, point, normal) -> float:
    """E from a Lambertian line, dI = I sin(psi) dl, by adaptive quadrature."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    length = np.linalg.norm(end - start)
    axis = (end - start) / length

    def f(t):
        d = start + t * axis - point
        r = np.linalg.norm(d)
        sin_psi = np.linalg.norm(np.cross(axis, d / r))
        return intensity * sin_psi * max(d @ normal, 0) / r**3

    return quad(f, 0.0, length, epsabs=0, epsrel=1e-11, limit=200)[0]


V_ANGLES = np.array([0.0, 45.0, 90.0, 135.0, 180.0])
H_ANGLES = np.array([0.0, 90.0, 180.0, 270.0, 360.0])
CANDELA = np.array(  # one row per horizontal angle: deliberately lopsided so that a wrong C0 or C90 shows
    [[1000, 800, 300, 100, 0], [600, 500, 200, 50, 0], [300, 250, 100, 20, 0], [200, 100, 50, 10, 0], [1000, 800, 300, 100, 0]],
    dtype=float,
)
def ies_text(header: str = "IESNA:LM-63-2002", ballast_lamp: float = 1.0) -> str:
    return f"""{header}
[TEST] synthetic lopsided type C table for tests/test_export.py
TILT=NONE
1 -1 2.0 5 5 1 2 0 0 0
0.8 {ballast_lamp:g} 50
0 45 90 135 180
0 90 180 270 360
""" + "\n".join(" ".join(f"{c:g}" for c in row) for row in CANDELA) + "\n"


def table_candela(gamma, phi):
    """Bilinear interpolation of CANDELA in (gamma, phi), degrees."""
    phi = np.mod(phi, 360.0)
    i = np.clip(np.searchsorted(H_ANGLES, phi, side="right") - 1, 0, len(H_ANGLES) - 2)
    j = np.clip(np.searchsorted(V_ANGLES, gamma, side="right") - 1, 0, len(V_ANGLES) - 2)
    tp = (phi - H_ANGLES[i]) / (H_ANGLES[i + 1] - H_ANGLES[i])
    tg = (gamma - V_ANGLES[j]) / (V_ANGLES[j + 1] - V_ANGLES[j])
    lo = (1 - tg) * CANDELA[i, j] + tg * CANDELA[i, j + 1]
    hi = (1 - tg) * CANDELA[i + 1, j] + tg * CANDELA[i + 1, j + 1]
    return (1 - tp) * lo + tp * hi


def black_box(lo, hi, **extra) -> dict:
    return {"materials": {"black": 0.0}, "room": {"min": list(lo), "max": list(hi), "material": "black"}, **extra}


def gauss_room_sensors(lo, hi, n: int):
    """n x n Gauss-Legendre points on every face of a box room, facing in, with their area weights."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    x, w = np.polynomial.legendre.leggauss(n)
    x, w = (x + 1) / 2, w / 2
    sensors, weights = [], []
    for ax in range(3):
        a1, a2 = [a for a in range(3) if a != ax]
        for side, plane in ((1.0, lo[ax]), (-1.0, hi[ax])):
            for i in range(n):
                for j in range(n):
                    p = np.zeros(3)
                    p[ax] = plane
                    p[a1] = lo[a1] + x[i] * (hi[a1] - lo[a1])
                    p[a2] = lo[a2] + x[j] * (hi[a2] - lo[a2])
                    nrm = np.zeros(3)
                    nrm[ax] = side
                    sensors.append({"name": f"f{ax}{int(side > 0)}-{i}-{j}", "position": p.tolist(), "normal": nrm.tolist()})
                    weights.append(w[i] * w[j] * (hi[a1] - lo[a1]) * (hi[a2] - lo[a2]))
    return sensors, np.array(weights)


def parse_rad(path):
    """Radiance primitives of a .rad file: list of (modifier, type, id, reals)."""
    tokens = []
    with open(path) as fh:
        for line in fh:
            if line.startswith(("#", "!")):
                continue
            tokens.extend(line.split())
    out, k = [], 0
    while k < len(tokens):
        mod, typ, ident = tokens[k : k + 3]
        k += 3
        ns = int(tokens[k])
        k += 1 + ns
        ni = int(tokens[k])
        k += 1 + ni
        nr = int(tokens[k])
        reals = np.array([float(t) for t in tokens[k + 1 : k + 1 + nr]])
        k += 1 + nr
        out.append((mod, typ, ident, reals))
    return out


def ies_scene(tmp_path, aim, c0, sensors, multiplier=1.5, header="IESNA:LM-63-2002", ballast_lamp=1.0) -> Scene:
    path = tmp_path / "lamp.ies"
    path.write_text(ies_text(header, ballast_lamp))
    aim = np.asarray(aim, float) / np.linalg.norm(aim)
    c0 = np.asarray(c0, float) - (np.asarray(c0, float) @ aim) * aim
    c0 /= np.linalg.norm(c0)
    # the file's factors, as the scene reader takes them: candela multiplier 2.0, ballast 0.8, ballast-lamp
    photometry = load_ies(path)
    # factor (LM-63-2019 and earlier); in 2019 the number after the ballast factor is the file-generation type
    lamp_factor = 1.0 if header == "IES:LM-63-2019" else ballast_lamp
    assert (photometry.multiplier, photometry.ballast_factor, photometry.ballast_lamp_factor) == (2.0, 0.8, lamp_factor)
    light = IESPointLight(position=np.array([2.0, 1.5, 2.0]), photometry=photometry, aim=aim, c0=c0,
                          scale=multiplier * 2.0 * 0.8 * lamp_factor, path=str(path))
    room = Surface("room", box_polyhedron([0, 0, 0], [4, 3, 3]), ("black",) * 6, is_room=True)
    return Scene(materials={"black": 0.0}, room=room, lights=(light,), sensors=tuple(sensors))


# ----------------------------------------------------------------------------- the written files (no peer needed)


def test_targets_in_csv_order(tmp_path):
    """The exported points are the solve CSV's rows (`scene_targets`, the one list of targets), unit normals."""
    from nishita_jax.examples import example_path
    from nishita_jax.sensors import scene_targets

    scene = load_scene(example_path("computer-room"))
    files = export_radiance(scene, tmp_path)
    ref = scene_targets(scene)
    with open(files["names"]) as fh:
        assert fh.read().splitlines() == list(ref.names)
    np.testing.assert_array_equal(np.loadtxt(files["points"]).reshape(-1, 6), np.hstack([ref.points, ref.normals]))
    np.testing.assert_allclose(np.linalg.norm(ref.normals, axis=1), 1.0, rtol=1e-15)


def test_radiance_files_orientation_and_units(tmp_path):
    from nishita_jax.examples import example_path

    scene = load_scene(example_path("computer-room"))
    files = export_radiance(scene, tmp_path)
    prims = parse_rad(files["scene"])
    centre = scene.room.polyhedron.centroid
    mats = {p[2]: p[3] for p in prims if p[1] == "plastic"}
    assert sorted(mats) == sorted(f"mat{k}_{m}" for k, m in enumerate(sorted(scene.materials)))
    for ident, reals in mats.items():
        rho = scene.materials[ident.split("_", 1)[1]]
        np.testing.assert_array_equal(reals, [rho, rho, rho, 0, 0])
    room = [p for p in prims if p[2].startswith("room_")]
    assert len(room) == len(scene.room.polyhedron.faces)
    for _, _, _, reals in room:
        v = reals.reshape(-1, 3)
        assert polygon_normal(v) @ (centre - v.mean(axis=0)) > 0  # faces the inside
    for s, solid in enumerate(scene.solids):
        for _, _, _, reals in (p for p in prims if p[2].startswith(f"solid{s}_")):
            v = reals.reshape(-1, 3)
            assert polygon_normal(v) @ (v.mean(axis=0) - solid.polyhedron.centroid) > 0  # faces out
    # every area source: radiance L/179, cut into pieces that tile it and emit on its side
    n_area = 0
    for k, light in enumerate(scene.lights):
        if hasattr(light, "luminance") and hasattr(light, "vertices"):
            n_area += 1
            (mod,) = [p for p in prims if p[2] == f"source{k}"]
            np.testing.assert_allclose(mod[3], [light.luminance / RADIANCE_EFFICACY] * 3, rtol=1e-15)
            pieces = [p[3].reshape(-1, 3) for p in prims if p[0] == f"source{k}"]
            assert len(pieces) == 16  # the shipped sources are rectangles
            assert sum(polygon_area(v) for v in pieces) == pytest.approx(polygon_area(light.vertices), rel=1e-12)
            for v in pieces:
                np.testing.assert_allclose(polygon_normal(v), light.normal, atol=1e-12)
    assert n_area > 0
    names, points, normals = _targets(scene)
    np.testing.assert_array_equal(np.loadtxt(files["points"]).reshape(-1, 6), np.hstack([points, normals]))
    with open(files["names"]) as fh:
        assert fh.read().splitlines() == names
    assert os.access(files["run"], os.X_OK)


@settings(max_examples=25, deadline=None)
@given(
    face=st.integers(0, 5),
    u0=st.floats(0.05, 0.45), u1=st.floats(0.55, 0.95),
    v0=st.floats(0.05, 0.45), v1=st.floats(0.55, 0.95),
    reverse=st.booleans(),
    size=st.floats(0.5, 50.0),
)
def test_patch_lifted_toward_the_inside(tmp_path_factory, face, u0, u1, v0, v1, reverse, size):
    """A patch comes out parallel to its face, 1e-6 of the scene inside the room, facing in."""
    lo, hi = np.zeros(3), size * np.array([1.0, 0.8, 0.6])
    poly = box_polyhedron(lo, hi)
    f = poly.face_polygon(face)
    e1, e2 = f[1] - f[0], f[3] - f[0]
    patch = np.array([f[0] + a * e1 + b * e2 for a, b in ((u0, v0), (u1, v0), (u1, v1), (u0, v1))])
    if reverse:
        patch = patch[::-1]
    d = black_box(lo, hi, patch=[{"vertices": patch.tolist(), "material": "black"}])
    d["materials"]["glass"] = 0.1
    d["patch"][0]["material"] = "glass"
    scene = scene_from_dict(d)
    folder = tmp_path_factory.mktemp("rad")
    (p,) = [q for q in parse_rad(export_radiance(scene, folder)["scene"]) if q[2] == "patch0"]
    assert p[0].endswith("_glass")
    v = p[3].reshape(-1, 3)
    inward = -poly.planes[face, :3]
    np.testing.assert_allclose(polygon_normal(v), inward, atol=1e-12)
    lift = (v - patch if np.allclose(v - v[0], patch - patch[0]) else v - patch[::-1]) @ inward
    np.testing.assert_allclose(lift, 1e-6 * scene.length_scale, rtol=1e-6)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([None, 90.0, -90.0]))
def test_xform_angles_rebuild_the_rotation(seed, lock):
    r = Rotation.random(random_state=seed).as_matrix()
    if lock is not None:  # gimbal lock: the aim along x
        r = Rotation.from_euler("ZYX", [seed % 360, lock, (seed // 7) % 360], degrees=True).as_matrix()
    np.testing.assert_allclose(_euler_matrix(*_xform_angles(r)), r, atol=1e-12)


def test_mitsuba_files(tmp_path):
    from nishita_jax.examples import example_path

    scene = load_scene(example_path("computer-room"))
    path = export_mitsuba(scene, tmp_path / "room.xml", spp=16)
    root = ET.parse(path).getroot()
    meters = root.findall("sensor")
    names, points, normals = _targets(scene)
    assert [m.get("id") for m in meters] == [f"point{k:05d}" for k in range(len(names))]
    assert all(m.find("sampler/integer").get("value") == "16" for m in meters)
    for m, n in zip(meters, normals):
        d = m.find("vector")
        np.testing.assert_allclose([float(d.get(c)) for c in "xyz"], -n)
    # the room's triangles face inwards, the solids' outwards
    centre = scene.room.polyhedron.centroid
    objs = [s.find("string").get("value") for s in root.findall("shape") if s.get("type") == "obj"]
    assert sum(os.path.basename(o).startswith("room_") for o in objs) == len(set(scene.room.face_materials))
    for rel in objs:
        if not os.path.basename(rel).startswith("room_"):
            continue
        text = (tmp_path / rel).read_text().split("\n")
        verts = np.array([[float(x) for x in l.split()[1:]] for l in text if l.startswith("v ")])
        for l in (l for l in text if l.startswith("f ")):
            a, b, c = (verts[int(i) - 1] for i in l.split()[1:])
            assert np.cross(b - a, c - a) @ (centre - a) > 0


def test_refusals(tmp_path):
    scene = ies_scene(tmp_path, [0, 0, -1], [1, 0, 0], [])
    with pytest.raises(ExportError, match="light\\[0\\].*IES"):
        export_mitsuba(scene, tmp_path / "x.xml")
    with pytest.raises(ArgumentError, match="sources"):
        export_radiance(scene, tmp_path, sources="glow")
    with pytest.raises(UsageError, match="no such folder"):
        export_radiance(scene, tmp_path / "missing")
    with pytest.raises(UsageError, match="no run.sh"):
        run_radiance(tmp_path)
    with pytest.raises(ArgumentError, match="rtrace setting"):
        export_radiance(scene, tmp_path, settings={"ab; rm": 1})


def test_missing_mitsuba_is_named(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "mitsuba", None)  # import mitsuba now raises ImportError
    with pytest.raises(PeerMissingError, match="pip install mitsuba"):
        run_mitsuba(tmp_path / "x.xml")


def test_missing_radiance_is_named(monkeypatch, tmp_path):
    export_radiance(area_scene(AREA_POINTS[:1]), tmp_path)
    monkeypatch.setitem(sys.modules, "pyradiance", None)
    monkeypatch.setenv("PATH", str(tmp_path / "nowhere"))
    with pytest.raises(PeerMissingError, match="pip install pyradiance"):
        run_radiance(tmp_path)


# ----------------------------------------------------------------------------- Radiance against closed forms

SQUARE = [[-0.5, -0.5, 2.0], [-0.5, 0.5, 2.0], [0.5, 0.5, 2.0], [0.5, -0.5, 2.0]]  # faces down


def area_scene(points) -> Scene:
    return scene_from_dict(black_box([-2, -2, 0], [2, 2, 3], light=[{"type": "area", "vertices": SQUARE, "luminance": 1000.0}],
                                     sensor=[{"name": f"s{k}", "position": list(p), "normal": [0, 0, 1]} for k, p in enumerate(points)]))


AREA_POINTS = [(0, 0, 0), (1.0, 0.3, 0.5), (-1.5, 1.2, 1.0), (0.2, -0.1, 1.5), (0.2, -0.1, 1.9), (0.7, 0.1, 1.9)]


def area_exact(points):
    return np.array([1000.0 * np.pi * rect_factor(-0.5 - x, 0.5 - x, -0.5 - y, 0.5 - y, 2.0 - z) for x, y, z in points])


@needs_radiance
def test_radiance_square_source_in_black_room(tmp_path):
    """E = pi L F, F the closed-form form factor, near and far.  Radiance cuts a source into a
    bounded number of pieces whatever -ds says; the export's 4 x 4 split keeps the sum within
    0.1 % but 0.1 m from the source's edge (-0.6 %); unsplit, that point reads 6.9 % low."""
    scene = area_scene(AREA_POINTS)
    exact = area_exact(AREA_POINTS)
    errors = {}
    for split in (4, 1):
        folder = tmp_path / f"split{split}"
        folder.mkdir()
        export_radiance(scene, folder, source_split=split)
        lux, seconds = run_radiance(folder)
        errors[split] = lux / exact - 1
        print(f"\nradiance square source, split {split}: relative error {np.round(errors[split], 5)} in {seconds:.2f} s")
    assert np.all(np.abs(errors[4][:-1]) < 1.5e-3)
    assert abs(errors[4][-1]) < 1e-2
    assert errors[1][-1] < -0.03  # the unsplit source: Radiance's own sum, pinned so that the split stays needed


@needs_radiance
def test_radiance_point_linear_polyhedron_sources(tmp_path):
    """A point source as a sphere, a tube as a cylinder (and as a 24-sided prism), a box source as its faces."""
    pts = np.array([[0.3, 0.2, 0.0], [2.5, 1.0, 0.0], [1.0, 2.5, 0.8], [3.2, 0.4, 1.2]])
    nrm = np.array([[0, 0, 1.0], [0, 0, 1.0], [0.3, -0.2, 0.9], [-0.6, 0.2, 0.5]])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    lights = [
        {"type": "point", "position": [1.0, 1.0, 2.5], "intensity": 800.0},
        {"type": "linear", "start": [0.5, 2.0, 2.6], "end": [3.0, 2.0, 2.6], "intensity": 300.0},
        {"type": "polyhedron", "min": [2.0, 0.5, 2.2], "max": [2.6, 0.9, 2.5], "luminance": 2000.0},
    ]
    sensors = [{"name": f"s{k}", "position": p.tolist(), "normal": n.tolist()} for k, (p, n) in enumerate(zip(pts, nrm))]
    for k, (light, sides) in enumerate(zip(lights + lights[1:2], (0, 0, 0, 24))):
        scene = scene_from_dict(black_box([0, 0, 0], [4, 3, 3], light=[light], sensor=sensors))
        folder = tmp_path / f"l{k}"
        folder.mkdir()
        export_radiance(scene, folder, tube_sides=sides)
        lux, _ = run_radiance(folder, ab=0)
        if light["type"] == "point":
            d = np.asarray(light["position"]) - pts
            exact = 800.0 * np.einsum("ij,ij->i", d, nrm) / np.linalg.norm(d, axis=1) ** 3
            tol = 1e-3  # six printed digits and rtrace -I's 1e-4 m offset along the normal
        elif light["type"] == "linear":
            exact = np.array([line_illuminance(light["start"], light["end"], 300.0, p, n) for p, n in zip(pts, nrm)])
            tol = 8e-3 if sides else 1e-3  # the prism's width ripples +0.29 / -0.57 % round the axis
        else:
            poly = scene.lights[0].polyhedron
            exact = np.array([
                sum(face_illuminance(poly.face_polygon(f), 2000.0, p, n) for f in range(6) if poly.planes[f, :3] @ p + poly.planes[f, 3] > 0)
                for p, n in zip(pts, nrm)
            ])
            tol = 3e-3
        print(f"\nradiance {light['type']}{' prism' if sides else ''}: relative error {np.round(lux / exact - 1, 5)}")
        np.testing.assert_allclose(lux, exact, rtol=tol)


@needs_radiance
@pytest.mark.parametrize(
    "aim, c0, header, ballast_lamp",
    [
        ([0, 0, -1], [1, 0, 0], "IESNA:LM-63-2002", 1.0),
        ([0.3, -0.2, -1], [0, 1, 0.1], "IESNA:LM-63-2002", 0.9),  # ies2rad ignores this factor after 1991
        ([1, 0, 0], [0, 0, 1], "IESNA91", 0.9),  # and applies it before
        ([0.3, -0.2, -1], [0, 1, 0.1], "IES:LM-63-2019", 1.1),  # an accredited lab's file: no factor at all
    ],
)
def test_radiance_ies_through_ies2rad(tmp_path, aim, c0, header, ballast_lamp):
    """ies2rad's candela table, multipliers and frame against bilinear interpolation in (gamma, phi)."""
    rng = np.random.default_rng(7)
    pos = np.array([2.0, 1.5, 2.0])
    sensors = []
    while len(sensors) < 12:
        p = rng.uniform([0.2, 0.2, 0.0], [3.8, 2.8, 1.0])
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        u = (pos - p) / np.linalg.norm(pos - p)
        if abs(n @ u) > 0.1:  # off grazing, where rtrace's 1e-4 m offset of the point matters
            sensors.append(Sensor(f"s{len(sensors)}", p, n if n @ u > 0 else -n))
    scene = ies_scene(tmp_path, aim, c0, sensors, header=header, ballast_lamp=ballast_lamp)
    folder = tmp_path / "rad"
    folder.mkdir()
    files = export_radiance(scene, folder)
    with open(files["run"]) as fh:
        assert "ies2rad" in fh.read()
    lux, _ = run_radiance(folder, ab=0)
    light = scene.lights[0]
    _, pts, nrm = _targets(scene)
    d = pts - light.position
    r = np.linalg.norm(d, axis=1)
    u = d / r[:, None]
    b = np.cross(light.c0, light.aim)
    gamma = np.degrees(np.arccos(np.clip(u @ light.aim, -1, 1)))
    phi = np.degrees(np.arctan2(u @ b, u @ light.c0))
    exact = light.scale * table_candela(gamma, phi) * np.maximum(-np.einsum("ij,ij->i", u, nrm), 0) / r**2
    print(f"\nradiance IES aim {aim}: relative error {np.round(lux / exact - 1, 5)}")
    np.testing.assert_allclose(lux, exact, rtol=3e-3)


@needs_radiance
@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), s=st.floats(0.3, 3.0))
def test_radiance_rigid_motion_and_scaling(tmp_path_factory, seed, s):
    """Moving and scaling the whole scene by s moves Radiance's answer to E / s^2 (point source)."""
    rng = np.random.default_rng(seed)
    rot = Rotation.random(random_state=seed).as_matrix()
    shift = rng.uniform(-5, 5, 3)
    box = box_polyhedron([0, 0, 0], [4, 3, 3]).vertices
    pts = np.array([[0.5, 0.5, 0.0], [2.0, 2.5, 1.0], [3.5, 1.0, 0.4]])
    nrm = np.array([[0, 0, 1.0], [0.5, -0.3, 0.8], [-0.4, 0.2, 0.9]])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)

    def scene(f, g):
        return scene_from_dict({
            "materials": {"black": 0.0},
            "room": {"vertices": f(box).tolist(), "material": "black"},
            "light": [{"type": "point", "position": f(np.array([[1.5, 1.2, 2.6]]))[0].tolist(), "intensity": 500.0}],
            "sensor": [{"name": f"s{k}", "position": f(p[None])[0].tolist(), "normal": g(n[None])[0].tolist()} for k, (p, n) in enumerate(zip(pts, nrm))],
        })

    runs = []
    for f, g in ((lambda x: x, lambda n: n), (lambda x: s * x @ rot.T + shift, lambda n: n @ rot.T)):
        folder = tmp_path_factory.mktemp("motion")
        export_radiance(scene(f, g), folder)
        runs.append(run_radiance(folder, ab=0)[0])
    np.testing.assert_allclose(runs[1] * s**2, runs[0], rtol=2e-3)


@needs_radiance
def test_radiance_run_sh_finds_pyradiance(tmp_path):
    """run.sh on its own, with no Radiance on PATH, falls back to the pyradiance wheel's binaries."""
    pytest.importorskip("pyradiance")
    scene = area_scene(AREA_POINTS[:1])
    export_radiance(scene, tmp_path, settings={"ab": 0})
    env = {"PATH": "/usr/bin:/bin", "PYTHON": sys.executable, "HOME": os.environ.get("HOME", "/tmp")}
    if shutil.which("rtrace", path=env["PATH"]):
        pytest.skip("a system Radiance is on /usr/bin")
    subprocess.run(["sh", str(tmp_path / "run.sh")], env=env, check=True, capture_output=True)
    np.testing.assert_allclose(np.loadtxt(tmp_path / "lux.txt"), area_exact(AREA_POINTS[:1]), rtol=3e-3)


# ----------------------------------------------------------------------------- interreflection: the uniform room

ROOM_LO, ROOM_HI, RHO = (0.0, 0.0, 0.0), (4.0, 3.0, 2.5), 0.5


def uniform_room(light: dict, n: int = 5):
    sensors, weights = gauss_room_sensors(ROOM_LO, ROOM_HI, n)
    d = {"materials": {"wall": RHO}, "room": {"min": list(ROOM_LO), "max": list(ROOM_HI), "material": "wall"},
         "light": [light], "sensor": sensors}
    return scene_from_dict(d), weights


POINT_IN_ROOM = {"type": "point", "position": [1.5, 1.2, 1.8], "intensity": 500.0}


def point_direct(scene):
    _, pts, nrm = _targets(scene)
    d = np.asarray(POINT_IN_ROOM["position"]) - pts
    return 500.0 * np.einsum("ij,ij->i", d, nrm) / np.linalg.norm(d, axis=1) ** 3


def flux_balance(scene, weights, bounces=None):
    """Average indirect illuminance of a closed uniform room: rho Phi / ((1 - rho) A), the first `bounces` terms."""
    phi, area = scene.lights[0].flux(), weights.sum()
    series = 1.0 if bounces is None else 1.0 - RHO**bounces
    return RHO * phi / ((1 - RHO) * area) * series


@needs_radiance
def test_radiance_uniform_room_flux_balance(tmp_path):
    """rtrace -ab 8 against the first 8 terms of the flux balance, area-averaged by 5 x 5 Gauss points a face.

    Each value is a Monte Carlo integral of 1024 rays (-aa 0); over 150 points
    the average carries about 0.3 % of noise.  Measured: +0.09 %."""
    scene, weights = uniform_room(POINT_IN_ROOM)
    export_radiance(scene, tmp_path)
    lux, seconds = run_radiance(tmp_path)
    indirect = weights @ (lux - point_direct(scene)) / weights.sum()
    expected = flux_balance(scene, weights, bounces=8)
    print(f"\nradiance uniform room: average indirect {indirect:.4f} lux, flux balance {expected:.4f} ({indirect / expected - 1:+.4%}) in {seconds:.2f} s")
    assert indirect == pytest.approx(expected, rel=0.015)


@needs_radiance
def test_radiance_illum_versus_light(tmp_path):
    """A 1.6 m² panel hung in the uniform room: Radiance ends indirect rays at a source's front
    (illum), or at both sides (light); the contract lets them through.  Measured: -3 % and -9 %."""
    panel = {"type": "area", "vertices": [[1.2, 1.0, 2.0], [1.2, 2.0, 2.0], [2.8, 2.0, 2.0], [2.8, 1.0, 2.0]], "luminance": 2000.0}
    scene, weights = uniform_room(panel)
    _, pts, nrm = _targets(scene)
    exact_direct = np.array([face_illuminance(panel["vertices"], 2000.0, p, n, n=96) if p[2] < 2.0 else 0.0 for p, n in zip(pts, nrm)])
    expected = flux_balance(scene, weights, bounces=10)
    got = {}
    for mode in ("illum", "light"):
        folder = tmp_path / mode
        folder.mkdir()
        export_radiance(scene, folder, sources=mode, source_split=1)  # >= 1 m away: Radiance's direct within 0.1 %
        lux, _ = run_radiance(folder, ab=10, ad=256)
        got[mode] = weights @ (lux - exact_direct) / weights.sum() / expected - 1
    print(f"\nradiance panel in uniform room: illum {got['illum']:+.3%}, light {got['light']:+.3%} against the flux balance")
    assert -0.06 < got["illum"] < 0.0
    assert got["light"] < got["illum"] - 0.03


# ----------------------------------------------------------------------------- Mitsuba


def repeated(points, m):
    return [p for p in points for _ in range(m)]


def mean_and_error(values, m):
    v = values.reshape(-1, m)
    return v.mean(axis=1), v.std(axis=1, ddof=1) / np.sqrt(m)


def test_mitsuba_square_source_in_black_room(tmp_path):
    """Each point rendered 16 times with independent seeds: the mean must lie within 4 standard
    errors.  Mitsuba samples the square by area, so the point 0.1 m from its edge is the noisiest."""
    _mitsuba()
    m = 16
    scene = area_scene(repeated(AREA_POINTS, m))
    path = export_mitsuba(scene, tmp_path / "square.xml")
    lux, seconds = run_mitsuba(path, spp=1024)
    mean, err = mean_and_error(lux, m)
    exact = area_exact(AREA_POINTS)
    print(f"\nmitsuba square source: relative error {np.round(mean / exact - 1, 5)}, standard error {np.round(err / exact, 5)} in {seconds:.2f} s")
    assert np.all(err / exact < 0.02)  # precise enough for the comparison to mean something
    assert np.all(np.abs(mean - exact) < 4 * err + 1e-4 * exact)


def test_mitsuba_point_and_tube(tmp_path):
    """A point emitter is exact (next-event estimation, single precision); a cylinder of radiance
    I/(2R) is the tube, whose Monte Carlo error (about 1 % here) is the test's tolerance."""
    _mitsuba()
    m = 16
    pts = np.array([[0.3, 0.2, 0.0], [2.5, 1.0, 0.0], [1.0, 2.5, 0.8], [3.2, 0.4, 1.2]])
    nrm = np.array([[0, 0, 1.0], [0, 0, 1.0], [0.3, -0.2, 0.9], [-0.6, 0.2, 0.5]])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    sensors = [{"name": f"s{k}", "position": p.tolist(), "normal": n.tolist()} for k, (p, n) in enumerate(zip(repeated(pts, m), repeated(nrm, m)))]
    point = {"type": "point", "position": [1.0, 1.0, 2.5], "intensity": 800.0}
    tube = {"type": "linear", "start": [0.5, 2.0, 2.6], "end": [3.0, 2.0, 2.6], "intensity": 300.0}
    d = np.asarray(point["position"]) - pts
    exact = {
        "point": 800.0 * np.einsum("ij,ij->i", d, nrm) / np.linalg.norm(d, axis=1) ** 3,
        "linear": np.array([line_illuminance(tube["start"], tube["end"], 300.0, p, n) for p, n in zip(pts, nrm)]),
    }
    for light in (point, tube):
        scene = scene_from_dict(black_box([0, 0, 0], [4, 3, 3], light=[light], sensor=sensors))
        path = export_mitsuba(scene, tmp_path / f"{light['type']}.xml")
        lux, _ = run_mitsuba(path, spp=4096)
        mean, err = mean_and_error(lux, m)
        ref = exact[light["type"]]
        print(f"\nmitsuba {light['type']}: relative error {np.round(mean / ref - 1, 5)}, standard error {np.round(err / ref, 5)}")
        assert np.all(np.abs(mean - ref) < 4 * err + 2e-4 * ref)


def test_mitsuba_uniform_room_flux_balance(tmp_path):
    """The unbounded path tracer against the whole flux balance; 1024 paths a point, about 0.2 % of
    noise on the 150-point average.  Measured: -0.1 %."""
    _mitsuba()
    scene, weights = uniform_room(POINT_IN_ROOM)
    path = export_mitsuba(scene, tmp_path / "room.xml")
    lux, seconds = run_mitsuba(path, spp=1024)
    indirect = weights @ (lux - point_direct(scene)) / weights.sum()
    expected = flux_balance(scene, weights)
    print(f"\nmitsuba uniform room: average indirect {indirect:.4f} lux, flux balance {expected:.4f} ({indirect / expected - 1:+.4%}) in {seconds:.2f} s")
    assert indirect == pytest.approx(expected, rel=0.015)


def test_mitsuba_panel_is_transparent(tmp_path):
    """The panel of the illum/light test, as a null-BSDF emitter, lets indirect light through."""
    _mitsuba()
    panel = {"type": "area", "vertices": [[1.2, 1.0, 2.0], [1.2, 2.0, 2.0], [2.8, 2.0, 2.0], [2.8, 1.0, 2.0]], "luminance": 2000.0}
    scene, weights = uniform_room(panel)
    _, pts, nrm = _targets(scene)
    exact_direct = np.array([face_illuminance(panel["vertices"], 2000.0, p, n, n=96) if p[2] < 2.0 else 0.0 for p, n in zip(pts, nrm)])
    lux, _ = run_mitsuba(export_mitsuba(scene, tmp_path / "panel.xml"), spp=256)
    rel = weights @ (lux - exact_direct) / weights.sum() / flux_balance(scene, weights) - 1
    print(f"\nmitsuba panel in uniform room: {rel:+.3%} against the flux balance")
    assert abs(rel) < 0.015
