"""Exporters to the two established peer tools, Radiance and Mitsuba 3, for a second opinion.

`export_radiance` writes a folder that Radiance's ``oconv`` and ``rtrace -I``
turn into illuminance at every sensor and grid point; `export_mitsuba` writes a
Mitsuba 3 XML scene (with OBJ meshes beside it) with one sensor per point.
`run_radiance` and `run_mitsuba` run them and return lux in the order of the
``solve --csv`` rows (sensors, then grid points grid by grid, i fastest).

What each source becomes, and the error of the stand-in
--------------------------------------------------------
The scene is photometric; both peers are radiometric.  Radiance's convention
is 179 lm/W for its white light, so a luminance ``L`` (cd/m²) is written as a
radiance ``L / 179`` W/(sr m²) in each channel and rtrace's irradiance comes
back as lux = 179 (0.265 R + 0.670 G + 0.065 B).  Mitsuba's units are
arbitrary: luminance numbers are written directly as radiance and intensities
(cd) directly as radiant intensity, so its irradiance numbers are lux, with no
179 anywhere.

* area source (convex polygon, luminance L): a polygon, emitting on the side
  from which its vertices run counter-clockwise (both peers use that same
  right-hand rule).  Mitsuba samples it by Monte Carlo.  Radiance integrates
  a source as a sum over pieces whose number it caps, whatever ``-ds`` asks,
  and the sum is poor close to a large source: a 1 m square seen from 0.1 m
  below and 0.2 m beside its edge reads 6.9 % low.  The export therefore cuts
  each parallelogram source into ``source_split`` x ``source_split`` (4 x 4)
  parallelograms, which brings that case to -0.6 % and points beyond half
  the source's size to within 0.05 %.  Other polygons stay whole: Radiance
  samples a flat source over the rectangle of its principal axes, so
  triangles would do worse.
* polyhedron source: its faces, counter-clockwise seen from outside, cut the
  same way.
* point source (intensity I): in Radiance a sphere of radius ``R`` and
  radiance ``I / (pi R^2)``.  A uniform Lambertian sphere gives exactly
  ``I cos(theta) / d^2`` at any point whose horizon plane does not cut it
  (``cos(theta) >= R / d``), so the stand-in is exact except within ``R`` of
  the point's horizon plane; ``R`` is ``1e-4`` of the scene size by default.
  In Mitsuba a ``point`` emitter (exact).
* linear source (cd per metre ``I``, ``I sin(psi)`` at angle psi from the
  axis): an open cylinder of radius ``R`` (1e-4 of the scene) and radiance
  ``I / (2 R)``, in both peers, exact up to ``(R/d)^2`` (Radiance samples a
  cylinder source along its axis; the pyradiance build takes cylinders as
  sources, measured within 0.02 % of the line integral).  Mitsuba's tube is
  10 times thicker, 1e-3 of the scene: it samples a cylinder by area, and
  with ``R`` = 1e-4 rare samples of the very bright surface (``I / (2R)``)
  put one point 137 % off at 4096 samples.  For a Radiance that refuses
  cylinder sources, ``tube_sides=N`` writes a prism of N thin rectangles, of
  radiance ``pi I / P`` (P its perimeter: a convex section's mean width is
  ``P / pi``, so the mean intensity across azimuths is exactly ``I``); the
  projected width of a 24-gon ripples by +0.29 % / -0.57 % about that mean.
* IES source: Radiance goes through the usual route, ``ies2rad`` (run by
  ``run.sh``; the pyradiance wheel ships it) with ``-i R``, an illum sphere of
  radius R carrying the file's candela table through ``source.cal`` (linear
  interpolation in the table, type C symmetries), rotated and moved into
  place with ``xform``.  ies2rad applies the file's candela multiplier and
  ballast factor itself, and the ballast-lamp factor only for files older
  than LM-63-1995; ``-m`` carries the rest of the scene's ``scale`` so that
  the product is the same (an IES source is an illum whatever ``sources``
  says).  Mitsuba 3 has no goniometric point emitter: an IES source is
  refused by `export_mitsuba` with an `ExportError`.

The scene format says sources neither block nor reflect; neither peer can
quite do that.  In Radiance (``m_light`` in ``src/rt/source.c``) an ambient
(indirect) ray that hits the emitting side of any source, ``light`` or
``illum``, is ended as black, because the source's light is counted by the
direct calculation; behind a source, a ``light`` is black too while an
``illum`` without alternate material lets the ray through; an ``illum`` is
invisible to camera rays and to shadow rays aimed at ``light`` sources, but a
shadow ray aimed at another ``illum`` stops at its front.  So
with the default ``sources="illum"`` a source's front is a black patch for
interreflected light only, and with ``sources="light"`` the whole source is a
black body that also casts shadows.  In a closed room of reflectance 0.5 with
a 1.6 m² panel hung 0.5 m under the ceiling (tests/test_export.py) the
average indirect illuminance comes out 3 % low with illum and 9 % low with
light; for point and tube sources (1e-4 of the scene) neither matters.  In
Mitsuba an emitter is a shape with a ``null`` BSDF: rays go through it and it
reflects nothing, as the contract says, but the path tracer's shadow rays
stop at it, so one source can still shadow another.

Surfaces and patches
--------------------
Every surface is a grey Lambertian: Radiance ``plastic`` with specularity 0
and roughness 0, Mitsuba ``diffuse``.  Polygons face their receiving side:
the room's faces inwards (its vertices reversed), solids' faces outwards.
A patch lies in the plane of a face, so it is lifted off it toward the
receiving side (``1e-6`` of the scene size in Radiance, whose geometry is
double precision, ``1e-5`` in Mitsuba, whose intersections are single
precision) so that it wins the ray test; the lift moves the patch, and its
light, by that fraction of the scene.

Sensors
-------
Radiance: ``points.txt`` holds ``x y z nx ny nz`` per line, the input of
``rtrace -I`` (which itself measures 1e-4 scene units off the point along the
normal).  Mitsuba: its ``irradiancemeter`` only sees light that its own rays
hit, so it reads 0 from a point emitter, and the path tracer never samples the
light sources from the meter itself.  Each point is therefore measured the
way a photometrist calibrates a luminance meter: a white (reflectance 1)
Lambertian card, a disk of radius ``1e-4`` of the scene size lifted
``2e-5`` of it along the normal, seen head-on by a ``radiancemeter``;
``E = pi L_card``.  The card is lit with full next-event estimation.  It is a
real (if tiny) surface: it casts a shadow of its own area and reflects the
light it gets, an effect of order ``(r/d)^2`` on the other points, 1e-8 at
1 % of the scene size.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import re
import shutil
import subprocess
import time
import xml.sax.saxutils as saxutils
from typing import Any, Mapping

import numpy as np

from ._tolerance import TOL
from ._types import Float, NDArray
from .errors import ArgumentError, ExportError, InternalError, PeerMissingError, UsageError
from .geometry import plane_basis, polygon_normal
from .lights import AreaLight, IESPointLight, Light, LinearLight, PointLight, PolyhedronLight
from .scene import Scene
from .sensors import scene_targets

__all__ = [
    "RADIANCE_EFFICACY",
    "RADIANCE_DEFAULTS",
    "export_radiance",
    "export_mitsuba",
    "RadianceSources",
    "RadianceLight",
    "radiance_light",
    "MitsubaSources",
    "MitsubaLight",
    "mitsuba_light",
    "run_radiance",
    "run_mitsuba",
    "radiance_env",
    "radiance_options",
]

#: lm/W of Radiance's white light: luminance L (cd/m²) is radiance L/179 W/(sr m²).
RADIANCE_EFFICACY = 179.0

#: rtrace settings of ``run.sh``: 8 ambient bounces of 1024 divisions without
#: the ambient cache (-aa 0: every indirect value is a fresh Monte Carlo
#: integral, unbiased), every source tested (-dt 0, -dc 1), area sources cut
#: into pieces of at most 2 % of their distance, up to Radiance's own cap on
#: their number (see ``source_split``), each sampled at its centre (-dj 0: a
#: quadrature, not noise), Russian roulette past 10 reflections and weights
#: down to 1e-4.
RADIANCE_DEFAULTS: dict[str, float] = {
    "ab": 8,
    "ad": 1024,
    "aa": 0,
    "as": 0,
    "lr": -10,
    "lw": 1e-4,
    "dt": 0,
    "dc": 1,
    "ds": 0.02,
    "dj": 0,
}

#: lifts and sizes, relative to the scene size (`Scene.length_scale`)
_RADIANCE_PATCH_LIFT = 1e-6
_MITSUBA_PATCH_LIFT = 1e-5
_MITSUBA_CARD_LIFT = 2e-5
_MITSUBA_CARD_RADIUS = 1e-4
_MITSUBA_METER_DISTANCE = 1e-3
_SOURCE_RADIUS = 1e-4
#: thinner Mitsuba tubes (radiance I/(2R)) give rare samples bright enough to spoil a mean
_MITSUBA_TUBE_RADIUS = 1e-3
#: ies2rad refuses an illum sphere under half a millimetre
_IES2RAD_MIN_RADIUS = 1e-3


# ----------------------------------------------------------------------------- shared pieces


@dataclasses.dataclass(frozen=True)
class _Polygon:
    label: str
    vertices: Float[NDArray, "m 3"]  # counter-clockwise seen from the receiving side
    material: str


def _oriented(vertices: NDArray, normal: NDArray) -> NDArray:
    """The polygon with its vertices counter-clockwise seen from `normal`'s side."""
    v = np.asarray(vertices, dtype=np.float64)
    return v if polygon_normal(v) @ normal > 0.0 else v[::-1].copy()


def _surface_polygons(scene: Scene, patch_lift: float) -> list[_Polygon]:
    """Every face of the room and of the solids, then every patch, facing its receiving side."""
    out: list[_Polygon] = []
    for s, surface in enumerate(scene.surfaces):
        poly = surface.polyhedron
        kind = "room" if surface.is_room else f"solid{s - (scene.room is not None)}"
        for k in range(len(poly.faces)):
            v = poly.face_polygon(k)
            out.append(_Polygon(f"{kind}_f{k}", v[::-1].copy() if surface.is_room else v.copy(), surface.face_materials[k]))
    lift = patch_lift * scene.length_scale
    for j, patch in enumerate(scene.patches):
        # drawn on the face that holds it (the scene placed it), facing that face's receiving side
        s, k = scene.surface_face(patch.face)
        surface = scene.surfaces[s]
        n = surface.polyhedron.planes[k, :3] * (-1.0 if surface.is_room else 1.0)
        out.append(_Polygon(f"patch{j}", _oriented(patch.vertices, n) + lift * n, patch.material))
    return out


def _prism(start: NDArray, end: NDArray, radius: float, sides: int) -> list[NDArray]:
    """The side faces of a regular prism round the segment, each counter-clockwise from outside."""
    axis = end - start
    u, v = plane_basis(axis / np.linalg.norm(axis))
    ang = 2.0 * np.pi * np.arange(sides + 1) / sides
    ring = radius * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v)
    return [np.array([start + ring[i], start + ring[i + 1], end + ring[i + 1], end + ring[i]]) for i in range(sides)]


def _split(vertices: NDArray, n: int) -> list[NDArray]:
    """A parallelogram cut into n x n parallelograms of its orientation; any other polygon whole.

    Radiance samples a flat source over the rectangle of its principal axes,
    so only pieces that fill their rectangle (parallelograms, and best
    rectangles) integrate well; triangles would be worse than the whole.
    """
    v = np.asarray(vertices, dtype=np.float64)
    scale = float(np.max(np.linalg.norm(v - v[0], axis=1)))
    if n <= 1 or len(v) != 4 or np.linalg.norm(v[0] + v[2] - v[1] - v[3]) > TOL.parallelogram * scale:
        return [v]
    e1, e2 = v[1] - v[0], v[3] - v[0]
    t = np.arange(n + 1) / n
    return [
        np.array([v[0] + t[i] * e1 + t[j] * e2, v[0] + t[i + 1] * e1 + t[j] * e2,
                  v[0] + t[i + 1] * e1 + t[j + 1] * e2, v[0] + t[i] * e1 + t[j + 1] * e2])
        for i in range(n)
        for j in range(n)
    ]


def _name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.+-]", "_", text) or "_"


def _num(x: float) -> str:
    x = float(x)
    if not math.isfinite(x):
        raise InternalError("a non-finite number was about to be written")
    return repr(x)


def _vec(v) -> str:
    return " ".join(_num(x) for x in np.asarray(v, dtype=np.float64).ravel())


def _material_ids(scene: Scene) -> dict[str, str]:
    return {m: f"mat{k}_{_name(m)}" for k, m in enumerate(sorted(scene.materials))}


def _ies_file(scene: Scene, light: IESPointLight) -> str:
    path = light.path
    if not os.path.isabs(path):
        base = os.path.dirname(os.path.abspath(scene.source_path)) if scene.source_path else os.getcwd()
        path = os.path.join(base, path)
    if not os.path.isfile(path):
        raise ExportError(f"IES light: no such file: {path}")
    return path


def _ies_version(path: str) -> int:
    """The LM-63 version year as ies2rad reads it (first non-blank line, exact tag)."""
    tags = {"IESNA91": 1991, "IESNA:LM-63-1995": 1995, "IESNA:LM-63-2002": 2002, "IES:LM-63-2019": 2019}
    with open(path, encoding="latin-1") as fh:
        for line in fh:
            if line.strip():
                return tags.get(line.rstrip(), 1986)
    return 1986


def _xform_angles(rotation: NDArray) -> tuple[float, float, float]:
    """Degrees (a, b, c) with Rz(c) Ry(b) Rx(a) = rotation: ``xform -rx a -ry b -rz c``."""
    r = np.asarray(rotation, dtype=np.float64)
    b = math.atan2(-r[2, 0], math.hypot(r[0, 0], r[1, 0]))  # asin would lose half the digits near +-90 deg
    if abs(r[2, 0]) < 1.0 - 1e-12:
        a = math.atan2(r[2, 1], r[2, 2])
        c = math.atan2(r[1, 0], r[0, 0])
    else:  # gimbal lock: only a - c (or a + c) is defined; put it all in c
        a = 0.0
        c = math.atan2(-r[0, 1], r[1, 1])
    return math.degrees(a), math.degrees(b), math.degrees(c)


def _euler_matrix(a: float, b: float, c: float) -> NDArray:
    a, b, c = map(math.radians, (a, b, c))
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _ies_rotation(light: IESPointLight) -> NDArray:
    """ies2rad's frame (nadir -z, C0 +x, C90 +y) onto the scene's (aim, c0, c0 x aim)."""
    aim = np.asarray(light.aim, dtype=np.float64)
    aim = aim / np.linalg.norm(aim)
    c0 = np.asarray(light.c0, dtype=np.float64)
    c0 = c0 - (c0 @ aim) * aim
    c0 = c0 / np.linalg.norm(c0)
    return np.stack([c0, np.cross(c0, aim), -aim], axis=1)


# ----------------------------------------------------------------------------- Radiance


def _rad_primitive(modifier: str, kind: str, ident: str, reals) -> str:
    reals = list(reals)
    return f"{modifier} {kind} {ident}\n0\n0\n{len(reals)} " + " ".join(_num(x) for x in reals) + "\n"


def _rad_polygon(modifier: str, ident: str, vertices: NDArray) -> str:
    v = np.asarray(vertices, dtype=np.float64)
    rows = "\n".join("    " + _vec(p) for p in v)
    return f"{modifier} polygon {ident}\n0\n0\n{3 * len(v)}\n{rows}\n"


def radiance_options(settings: Mapping[str, Any] | None) -> str:
    opts = dict(RADIANCE_DEFAULTS)
    for key, value in (settings or {}).items():
        if not re.fullmatch(r"[a-z]{1,3}", key):
            raise ArgumentError(f"rtrace setting '{key}': expected an option name such as 'ab' or 'ad'")
        opts[key] = value
    return " ".join(f"-{k} {v:g}" if isinstance(v, (int, float)) else f"-{k} {v}" for k, v in opts.items())


_RUN_SH = """#!/bin/sh
# Radiance run of a nishita-jax export: irradiance at every line of points.txt
# (x y z nx ny nz, the rows of `nishita-jax solve --csv`), written to lux.txt,
# one value per line.  Uses Radiance on PATH, or else the binaries inside the
# pyradiance wheel.  RTRACE_OPTS overrides the rtrace settings below.
set -e
cd "$(dirname "$0")"
if ! command -v rtrace >/dev/null 2>&1; then
    PYRAD=$(${{PYTHON:-python3}} -c 'import os, pyradiance; print(os.path.dirname(pyradiance.__file__))')
    PATH="$PYRAD/bin:$PATH"
    RAYPATH=".:$PYRAD/lib${{RAYPATH:+:$RAYPATH}}"
    export PATH RAYPATH
fi
RTRACE_OPTS=${{RTRACE_OPTS:-"{options}"}}
{ies}oconv scene.rad > scene.oct
rtrace -I -h $RTRACE_OPTS scene.oct < points.txt > irradiance.txt
# W/m2 at 179 lm/W, Radiance's RGB luminance weights
rcalc -e '$1=179*(0.265*$1+0.670*$2+0.065*$3)' irradiance.txt > lux.txt
"""


@dataclasses.dataclass(frozen=True)
class RadianceSources:
    """How `export_radiance` writes its sources (what each `radiance_light` needs).

    scene:        the scene (for the folder an IES light's file is named from)
    modifier:     "illum" or "light" (see `export_radiance`)
    radius:       m, of the spheres and tubes standing in for point and linear sources
    tube_sides:   0 (a cylinder) or the sides of the prism standing in for a tube
    source_split: each parallelogram source or face is cut into this squared pieces
    """

    scene: Scene
    modifier: str
    radius: float
    tube_sides: int
    source_split: int


@dataclasses.dataclass(frozen=True)
class RadianceLight:
    """One source in Radiance: its text in ``scene.rad``.

    ies:     for an IES source, (the file, its name in the export folder), to copy
    ies2rad: for an IES source, its line in ``run.sh``
    """

    text: str
    ies: tuple[str, str] | None = None
    ies2rad: str = ""


@functools.singledispatch
def radiance_light(light: Light, index: int, options: RadianceSources) -> RadianceLight:
    """Light `index` of the scene in Radiance: one registration per light class.

    An unregistered class is refused with an `ExportError` naming it.
    """
    raise ExportError(f"light[{index}]: the Radiance export has no stand-in for a {type(light).__name__}")


def _rad_source(index: int, note: str, value: float, shapes: list[str], options: RadianceSources) -> RadianceLight:
    head = f"# light[{index}]: {note}\n" + _rad_primitive("void", options.modifier, f"source{index}", [value] * 3)
    return RadianceLight(head + "".join(shapes) + "\n")


@radiance_light.register
def _(light: PointLight, index: int, options: RadianceSources) -> RadianceLight:
    r = options.radius
    value = light.intensity / (np.pi * r**2) / RADIANCE_EFFICACY
    shapes = [_rad_primitive(f"source{index}", "sphere", f"light{index}", [*light.position, r])]
    return _rad_source(index, f"point source of {_num(light.intensity)} cd", value, shapes, options)


@radiance_light.register
def _(light: LinearLight, index: int, options: RadianceSources) -> RadianceLight:
    mod, r, sides = f"source{index}", options.radius, options.tube_sides
    if sides == 0:
        value = light.intensity / (2.0 * r) / RADIANCE_EFFICACY
        shapes = [_rad_primitive(mod, "cylinder", f"light{index}", [*light.start, *light.end, r])]
    else:
        faces = _prism(light.start, light.end, r, sides)
        perimeter = 2.0 * sides * r * math.sin(math.pi / sides)
        value = math.pi * light.intensity / perimeter / RADIANCE_EFFICACY
        shapes = [_rad_polygon(mod, f"light{index}_s{i}", f) for i, f in enumerate(faces)]
    return _rad_source(index, f"linear source of {_num(light.intensity)} cd/m", value, shapes, options)


@radiance_light.register
def _(light: AreaLight, index: int, options: RadianceSources) -> RadianceLight:
    pieces = _split(light.vertices, options.source_split)
    shapes = [
        _rad_polygon(f"source{index}", f"light{index}" + (f"_p{i}" if len(pieces) > 1 else ""), p) for i, p in enumerate(pieces)
    ]
    note = f"area source of {_num(light.luminance)} cd/m2"
    return _rad_source(index, note, light.luminance / RADIANCE_EFFICACY, shapes, options)


@radiance_light.register
def _(light: PolyhedronLight, index: int, options: RadianceSources) -> RadianceLight:
    poly = light.polyhedron
    shapes = [
        _rad_polygon(f"source{index}", f"light{index}_f{i}_p{j}", p)
        for i in range(len(poly.faces))
        for j, p in enumerate(_split(poly.face_polygon(i), options.source_split))
    ]
    note = f"polyhedron source of {_num(light.luminance)} cd/m2"
    return _rad_source(index, note, light.luminance / RADIANCE_EFFICACY, shapes, options)


@radiance_light.register
def _(light: IESPointLight, index: int, options: RadianceSources) -> RadianceLight:
    """Through ies2rad (run by ``run.sh``): an illum sphere carrying the candela table, moved into place."""
    src = _ies_file(options.scene, light)
    ies_name = f"lamp{index}.ies"
    ph = light.photometry
    p_factor = float(ph.ballast_lamp_factor) if _ies_version(src) < 1995 else 1.0
    applied = float(ph.multiplier) * float(ph.ballast_factor) * p_factor
    mult = light.scale / applied if applied != 0.0 else 0.0
    r_ies = max(options.radius, _IES2RAD_MIN_RADIUS)
    line = f"ies2rad -t default -c 1 1 1 -dm -i {_num(r_ies)} -m {_num(mult)} -o ./lamp{index} {ies_name}\n"
    a, b, c = _xform_angles(_ies_rotation(light))
    text = (
        f"# light[{index}]: IES {light.path}, through ies2rad (run.sh)\n"
        f"!xform -rx {_num(a)} -ry {_num(b)} -rz {_num(c)} -t {_vec(light.position)} lamp{index}.rad\n\n"
    )
    return RadianceLight(text, (src, ies_name), line)


def export_radiance(
    scene: Scene,
    folder: str | os.PathLike,
    *,
    sources: str = "illum",
    source_radius: float | None = None,
    tube_sides: int = 0,
    source_split: int = 4,
    settings: Mapping[str, Any] | None = None,
) -> dict[str, str]:
    """Write ``scene.rad``, ``points.txt``, ``run.sh`` (and the IES files) into `folder`.

    sources: "illum" (sources invisible but to the direct calculation: the
    contract) or "light" (Radiance's plain light sources, which block and
    absorb).  source_radius: of the spheres and tubes standing in for point
    and linear sources, metres (default 1e-4 of the scene size).
    source_split: each parallelogram area source and polyhedron face is cut
    into source_split x source_split pieces (see the module docstring).
    settings: rtrace options written into run.sh, on top of
    `RADIANCE_DEFAULTS`.  Returns the written paths by role: "scene",
    "points", "names" (one point name a line), "run" and "ies<k>" (the copy
    of light k's IES file).
    """
    if sources not in ("illum", "light"):
        raise ArgumentError(f"sources must be 'illum' or 'light' (got '{sources}')")
    if source_split < 1:
        raise ArgumentError(f"source_split must be at least 1 (got {source_split})")
    if tube_sides != 0 and tube_sides < 3:
        raise ArgumentError(f"tube_sides must be 0 (a cylinder) or at least 3 (got {tube_sides})")
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise UsageError(f"{folder}: no such folder")
    scale = scene.length_scale
    radius = _SOURCE_RADIUS * scale if source_radius is None else float(source_radius)
    if not radius > 0.0:
        raise ArgumentError(f"source_radius must be positive (got {radius})")
    options = radiance_options(settings)
    targets = scene_targets(scene)
    names, points, normals = targets.names, targets.points, targets.normals
    mats = _material_ids(scene)

    out = [
        f"# nishita-jax export of '{scene.name or 'scene'}' for Radiance: metres, radiance in W/(sr m2) at {RADIANCE_EFFICACY:g} lm/W\n",
        f"# sources as '{sources}'; point sources are spheres, linear sources "
        + (f"{tube_sides}-sided prisms" if tube_sides else "cylinders") + f", of radius {_num(radius)} m\n\n",
    ]
    for m, ident in mats.items():
        rho = scene.materials[m]
        out.append(f"# material '{m}'\n" + _rad_primitive("void", "plastic", ident, [rho, rho, rho, 0, 0]) + "\n")
    for p in _surface_polygons(scene, _RADIANCE_PATCH_LIFT):
        out.append(_rad_polygon(mats[p.material], p.label, p.vertices))
    out.append("\n")

    written: dict[str, str] = {}
    ies_lines = []
    sources_as = RadianceSources(scene, sources, radius, tube_sides, source_split)
    for k, light in enumerate(scene.lights):
        part = radiance_light(light, k, sources_as)
        if part.ies is not None:
            src, ies_name = part.ies
            shutil.copyfile(src, os.path.join(folder, ies_name))
            written[f"ies{k}"] = os.path.join(folder, ies_name)
            ies_lines.append(part.ies2rad)
        out.append(part.text)

    written["scene"] = os.path.join(folder, "scene.rad")
    with open(written["scene"], "w") as fh:
        fh.writelines(out)
    written["points"] = os.path.join(folder, "points.txt")
    with open(written["points"], "w") as fh:
        for p, n in zip(points, normals):
            fh.write(_vec(p) + " " + _vec(n) + "\n")
    written["names"] = os.path.join(folder, "names.txt")
    with open(written["names"], "w") as fh:
        fh.writelines(name.replace("\n", " ") + "\n" for name in names)
    written["run"] = os.path.join(folder, "run.sh")
    with open(written["run"], "w") as fh:
        fh.write(_RUN_SH.format(options=options, ies="".join(ies_lines)))
    os.chmod(written["run"], 0o755)
    return written


def radiance_env() -> dict[str, str]:
    """PATH and RAYPATH for Radiance: the system's, else the pyradiance wheel's."""
    env = dict(os.environ)
    if shutil.which("rtrace") and shutil.which("oconv"):
        return env
    try:
        import pyradiance
    except ImportError:
        raise PeerMissingError(
            "Radiance is not installed: no rtrace on PATH and no pyradiance package (pip install pyradiance)"
        ) from None
    root = os.path.dirname(pyradiance.__file__)
    env["PATH"] = os.path.join(root, "bin") + os.pathsep + env.get("PATH", "")
    env["RAYPATH"] = os.pathsep.join([".", os.path.join(root, "lib")] + [p for p in env.get("RAYPATH", "").split(os.pathsep) if p])
    return env


def run_radiance(folder: str | os.PathLike, **settings: Any) -> tuple[Float[NDArray, " T"], float]:
    """Run the exported ``run.sh`` in `folder`; (lux per point in CSV order, wall seconds).

    settings are rtrace options (``ab=4, ad=512``, ``n=2`` for two processes)
    on top of `RADIANCE_DEFAULTS`; they replace the ones written into run.sh.
    Raises `PeerMissingError` where neither Radiance nor pyradiance is there.
    """
    folder = os.fspath(folder)
    run = os.path.join(folder, "run.sh")
    if not os.path.isfile(run):
        raise UsageError(f"{folder}: no run.sh (write it with export_radiance)")
    env = radiance_env()
    env["RTRACE_OPTS"] = radiance_options(settings)
    with open(os.path.join(folder, "points.txt")) as fh:
        count = sum(1 for line in fh if line.strip())
    t0 = time.perf_counter()
    proc = subprocess.run(["sh", run], env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        raise InternalError(f"Radiance failed (exit {proc.returncode}): {proc.stderr.strip()[-2000:]}")
    lux = np.loadtxt(os.path.join(folder, "lux.txt"), ndmin=1) if count else np.zeros(0)
    if lux.shape != (count,) or not np.all(np.isfinite(lux)):
        raise InternalError(f"Radiance returned {lux.size} finite values for {count} points: {proc.stderr.strip()[-2000:]}")
    return lux, seconds


# ----------------------------------------------------------------------------- Mitsuba 3


def _obj(polygons: list[NDArray]) -> str:
    """Wavefront OBJ of convex polygons, fan-triangulated, each with its own vertices."""
    lines, base = [], 1
    for v in polygons:
        lines.extend("v " + _vec(p) for p in v)
        lines.extend(f"f {base} {base + i} {base + i + 1}" for i in range(1, len(v) - 1))
        base += len(v)
    return "\n".join(lines) + "\n"


def _rgb(value: float) -> str:
    return ", ".join([_num(value)] * 3)


def _xml_point(name: str, p) -> str:
    x, y, z = (_num(c) for c in p)
    return f'<point name="{name}" x="{x}" y="{y}" z="{z}"/>'


@dataclasses.dataclass(frozen=True)
class MitsubaSources:
    """How `export_mitsuba` writes its sources: the scene's length scale (m) and the meshes' folder."""

    scale: float
    mesh_dir: str


@dataclasses.dataclass(frozen=True)
class MitsubaLight:
    """One source in Mitsuba 3: its XML, and the OBJ meshes it names (path relative to the XML -> polygons)."""

    xml: str
    meshes: dict[str, list[NDArray]] = dataclasses.field(default_factory=dict)


@functools.singledispatch
def mitsuba_light(light: Light, index: int, options: MitsubaSources) -> MitsubaLight:
    """Light `index` of the scene in Mitsuba 3: one registration per light class.

    An unregistered class is refused with an `ExportError` naming it.
    """
    raise ExportError(f"light[{index}]: the Mitsuba export has no emitter for a {type(light).__name__}")


@mitsuba_light.register
def _(light: PointLight, index: int, options: MitsubaSources) -> MitsubaLight:
    return MitsubaLight(
        f'  <emitter type="point">{_xml_point("position", light.position)}<rgb name="intensity" value="{_rgb(light.intensity)}"/></emitter>'
    )


@mitsuba_light.register
def _(light: IESPointLight, index: int, options: MitsubaSources) -> MitsubaLight:
    raise ExportError(f"light[{index}]: Mitsuba 3 has no goniometric (IES) point emitter; export the scene to Radiance instead")


@mitsuba_light.register
def _(light: LinearLight, index: int, options: MitsubaSources) -> MitsubaLight:
    r = _MITSUBA_TUBE_RADIUS * options.scale
    return MitsubaLight(
        f'  <shape type="cylinder">{_xml_point("p0", light.start)}{_xml_point("p1", light.end)}'
        f'<float name="radius" value="{_num(r)}"/><bsdf type="null"/>'
        f'<emitter type="area"><rgb name="radiance" value="{_rgb(light.intensity / (2.0 * r))}"/></emitter></shape>'
    )


def _mitsuba_emitting(index: int, polys: list[NDArray], luminance: float, options: MitsubaSources) -> MitsubaLight:
    """Polygons of one luminance, as one OBJ shape with a null BSDF and an area emitter."""
    rel = f"{options.mesh_dir}/light{index}.obj"
    xml = (
        f'  <shape type="obj"><string name="filename" value={saxutils.quoteattr(rel)}/><boolean name="face_normals" value="true"/><bsdf type="null"/>'
        f'<emitter type="area"><rgb name="radiance" value="{_rgb(luminance)}"/></emitter></shape>'
    )
    return MitsubaLight(xml, {rel: polys})


def _write_meshes(folder: str, meshes: dict[str, list[NDArray]]) -> None:
    for rel, polys in meshes.items():
        with open(os.path.join(folder, rel), "w") as fh:
            fh.write(_obj(polys))


@mitsuba_light.register
def _(light: AreaLight, index: int, options: MitsubaSources) -> MitsubaLight:
    return _mitsuba_emitting(index, [np.asarray(light.vertices, dtype=np.float64)], light.luminance, options)


@mitsuba_light.register
def _(light: PolyhedronLight, index: int, options: MitsubaSources) -> MitsubaLight:
    polys = [light.polyhedron.face_polygon(i) for i in range(len(light.polyhedron.faces))]
    return _mitsuba_emitting(index, polys, light.luminance, options)


def export_mitsuba(
    scene: Scene,
    path: str | os.PathLike,
    *,
    spp: int = 1024,
    max_depth: int = -1,
) -> str:
    """Write a Mitsuba 3 XML scene at `path` and its meshes in ``<stem>_meshes/`` beside it.

    One ``radiancemeter`` per sensor and grid point (ids ``point00000``... in
    CSV order) looks at a white card at the point; pi times the radiance it
    reads is the illuminance in lux (see the module docstring).  spp: the
    sampler's count written into the file; max_depth: the path tracer's
    (-1: unbounded, with Russian roulette).  Returns `path`.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise UsageError(f"{path}: the folder {folder} does not exist")
    stem = os.path.splitext(os.path.basename(path))[0]
    mesh_dir = f"{stem}_meshes"
    scale = scene.length_scale
    # every source first: one that Mitsuba cannot model is refused before anything is written
    sources = [mitsuba_light(light, k, MitsubaSources(scale, mesh_dir)) for k, light in enumerate(scene.lights)]
    os.makedirs(os.path.join(folder, mesh_dir), exist_ok=True)
    targets = scene_targets(scene)
    names, points, normals = targets.names, targets.points, targets.normals
    mats = _material_ids(scene)
    esc = saxutils.quoteattr

    def write_obj(name: str, polygons: list[NDArray]) -> str:
        rel = f"{mesh_dir}/{name}.obj"
        with open(os.path.join(folder, rel), "w") as fh:
            fh.write(_obj(polygons))
        return rel

    x = [
        '<?xml version="1.0" encoding="utf-8"?>',
        f"<!-- nishita-jax export of {esc(scene.name or 'scene')[1:-1]} for Mitsuba 3 (scalar_rgb or llvm_ad_rgb).",
        "     Units: luminance numbers are radiance, candela are radiant intensity: irradiance comes out in lux.",
        "     Each sensor is a radiancemeter looking at a white card at the point: E = pi * its value. -->",
        '<scene version="3.0.0">',
        f'  <integrator type="path"><integer name="max_depth" value="{int(max_depth)}"/></integrator>',
        '  <bsdf type="diffuse" id="card"><rgb name="reflectance" value="1, 1, 1"/></bsdf>',
    ]
    for m, ident in mats.items():
        x.append(f'  <bsdf type="diffuse" id="{ident}"><rgb name="reflectance" value="{_rgb(scene.materials[m])}"/></bsdf>')
    groups: dict[tuple[str, str], list[NDArray]] = {}
    for p in _surface_polygons(scene, _MITSUBA_PATCH_LIFT):
        groups.setdefault((p.label.split("_")[0], p.material), []).append(p.vertices)
    for (owner, m), polys in groups.items():
        rel = write_obj(f"{owner}_{mats[m]}", polys)
        x.append(f'  <shape type="obj"><string name="filename" value={esc(rel)}/><boolean name="face_normals" value="true"/><ref id="{mats[m]}"/></shape>')

    for source in sources:
        _write_meshes(folder, source.meshes)
        x.append(source.xml)

    r_card = _MITSUBA_CARD_RADIUS * scale
    for t, (name, p, n) in enumerate(zip(names, points, normals)):
        card = p + _MITSUBA_CARD_LIFT * scale * n
        eye = card + _MITSUBA_METER_DISTANCE * scale * n
        up = plane_basis(n)[0]
        x.append(f"  <!-- {esc(name)[1:-1].replace('--', '- -')} -->")
        x.append(
            f'  <shape type="disk"><transform name="to_world"><scale value="{_num(r_card)}"/>'
            f'<lookat origin="{_vec(card).replace(" ", ", ")}" target="{_vec(card + n).replace(" ", ", ")}" up="{_vec(up).replace(" ", ", ")}"/>'
            f'</transform><ref id="card"/></shape>'
        )
        x.append(
            f'  <sensor type="radiancemeter" id="point{t:05d}">{_xml_point("origin", eye)}'
            f'<vector name="direction" x="{_num(-n[0])}" y="{_num(-n[1])}" z="{_num(-n[2])}"/>'
            f'<sampler type="independent"><integer name="sample_count" value="{int(spp)}"/></sampler>'
            '<film type="hdrfilm"><integer name="width" value="1"/><integer name="height" value="1"/>'
            '<string name="pixel_format" value="rgb"/><rfilter type="box"/></film></sensor>'
        )
    x.append("</scene>")
    with open(path, "w") as fh:
        fh.write("\n".join(x) + "\n")
    return path


def run_mitsuba(path: str | os.PathLike, spp: int = 1024, *, variant: str = "scalar_rgb") -> tuple[Float[NDArray, " T"], float]:
    """Render every point sensor of an `export_mitsuba` scene; (lux in CSV order, wall seconds).

    variant: "scalar_rgb" needs no LLVM; "llvm_ad_rgb" is faster but needs a
    libLLVM that Dr.Jit can drive (``DRJIT_LIBLLVM_PATH``, LLVM 16 or newer).
    Sensor k is rendered with seed k, so points are independent samples.
    """
    try:
        import mitsuba as mi
    except ImportError:
        raise PeerMissingError("Mitsuba 3 is not installed (pip install mitsuba)") from None
    if spp < 1:
        raise ArgumentError(f"spp must be at least 1 (got {spp})")
    mi.set_variant(variant)
    t0 = time.perf_counter()
    scene = mi.load_file(os.fspath(path))
    sensors = sorted((s for s in scene.sensors() if s.id().startswith("point")), key=lambda s: s.id())
    weights = np.array([0.2126, 0.7152, 0.0722])  # linear sRGB luminance: a grey scene has equal channels
    lux = np.empty(len(sensors))
    for k, sensor in enumerate(sensors):
        img = np.asarray(mi.render(scene, sensor=sensor, spp=int(spp), seed=k), dtype=np.float64).reshape(-1)[:3]
        lux[k] = np.pi * float(img @ weights)
    seconds = time.perf_counter() - t0
    if not np.all(np.isfinite(lux)):
        raise InternalError("Mitsuba returned a non-finite value")
    return lux, seconds
