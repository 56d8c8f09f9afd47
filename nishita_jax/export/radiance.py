"""The Radiance export: a scene for ``oconv`` and ``rtrace -I`` (see `nishita_jax.export`)."""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import re
import shutil
import subprocess
import time
from typing import Any, Mapping

import numpy as np

from .._types import Float, NDArray
from ..daylight import SUN_DIAMETER, SkyLight, SunLight
from ..errors import ArgumentError, ExportError, InternalError, PeerMissingError, UsageError
from ..geometry import polygon_normal
from ..ies import Photometry, format_ies
from ..lights import AreaLight, IESPointLight, LDTPointLight, Light, LinearLight, PointLight, PolyhedronLight
from ..scene import Scene
from ..sensors import scene_targets
from ..sky import CIE_GENERAL_TYPES, SkyModel
from .shapes import material_ids, num, prism, split_parallelogram, surface_polygons, vec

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

_RADIANCE_PATCH_LIFT = 1e-6
_SOURCE_RADIUS = 1e-4
#: ies2rad refuses an illum sphere under half a millimetre
_IES2RAD_MIN_RADIUS = 1e-3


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


def _ies2rad_factor(photometry: Photometry, year: int) -> float:
    """The factor ies2rad itself applies to a file's table: candela multiplier x ballast
    factor, and before 1995 the number after it (the ballast-lamp factor), whatever it
    means in the file: for a 2019 file that ies2rad took for 1986 it is the
    file-generation type, which `export_radiance` must then divide out again."""
    second = photometry.file_generation_type if photometry.file_generation_type is not None else photometry.ballast_lamp_factor
    return float(photometry.multiplier) * float(photometry.ballast_factor) * (float(second) if year < 1995 else 1.0)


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


def _rad_primitive(modifier: str, kind: str, ident: str, reals) -> str:
    reals = list(reals)
    return f"{modifier} {kind} {ident}\n0\n0\n{len(reals)} " + " ".join(num(x) for x in reals) + "\n"


def _rad_polygon(modifier: str, ident: str, vertices: NDArray) -> str:
    v = np.asarray(vertices, dtype=np.float64)
    rows = "\n".join("    " + vec(p) for p in v)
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

    ies:      for an IES source, (the file, its name in the export folder), to copy
    ies_text: for an LDT source, (its IES-equivalent file's text, its name), to write
    ies2rad:  for either, its line in ``run.sh``
    files:    for a sky, its luminance's function file
    """

    text: str
    ies: tuple[str, str] | None = None
    ies2rad: str = ""
    ies_text: tuple[str, str] | None = None
    #: other files it reads, (text, name in the export folder): a sky's function file
    files: tuple[tuple[str, str], ...] = ()


@functools.singledispatch
def radiance_light(light: Light, index: int, options: RadianceSources) -> RadianceLight:
    """Light `index` of the scene in Radiance: one registration per light class.

    An unregistered class is refused with an `ExportError` naming it.
    """
    raise ExportError(f"light[{index}]: the Radiance export has no stand-in for a {type(light).__name__}")


#: lm/W: Radiance's white-light luminous efficacy (179 lm/W), the factor between cd/m^2 and its radiance units
_RADIANCE_EFFICACY = 179.0


def gensky_command(scene: Scene) -> str | None:
    """The ``gensky`` line of the scene's [sky] (zenith brightness ``-b`` = Lz / 179), or None where
    gensky has no such sky (the ISO 15469 general types other than the clear sky)."""
    sky = scene.sky
    if sky is None:
        return None
    model = sky.sky_model()
    flag = {"cie-overcast": "-c", "uniform": "-u", "cie-clear": "+s"}.get(sky.model)
    if flag is None:
        return None
    where = ""
    if model.sun is not None:
        d = model.sun
        north = sky.north
        east = np.cross(north, [0.0, 0.0, 1.0])
        alt = math.degrees(math.asin(max(-1.0, min(1.0, float(d[2])))))
        # gensky's -ang azimuth is west of south
        az = math.degrees(math.atan2(float(d @ -east), float(d @ -north)))
        where = f"-ang {alt:.4f} {az:.4f} "
    return f"gensky {where}{flag} -b {model.zenith_luminance / _RADIANCE_EFFICACY:.6g}"


def _sky_function(sky: SkyModel) -> str:
    """A ``brightfunc`` file of the sky's relative luminance L / Lz toward the ray's direction
    (Dx, Dy, Dz), ISO 15469's formulas as `sky.SkyModel.relative_luminance` has them: the exact
    sky, where nishita-jax integrates its fitted pieces (`sky.FIT_TOLERANCE`)."""
    head = f"{{ nishita-jax: the {sky.model} sky, L / Lz above the horizon }}\n"
    if sky.model == "uniform":
        return head + "skyb = if(Dz, 1, 0);\n"
    if sky.model == "cie-overcast":
        return head + "skyb = if(Dz, (1 + 2*Dz)/3, 0);\n"
    a, b, c, d, e = CIE_GENERAL_TYPES[int(sky.sky_type)]
    sx, sy, sz = (float(x) for x in sky.sun)
    return head + "".join(f"{k} = {v!r};\n" for k, v in zip("abcde", (a, b, c, d, e))) + (
        f"sx = {sx!r}; sy = {sy!r}; sz = {sz!r};\n"
        # calcomp's own functions only (no rayinit.cal), so that rcalc reads it as rtrace does
        f"halfpi = {math.pi / 2!r};\n"
        "ind(x) = 1 + c*(exp(d*x) - exp(d*halfpi)) + e*cos(x)^2;\n"
        "grad(cz) = 1 + a*exp(b/cz);\n"
        "cossun = Dx*sx + Dy*sy + Dz*sz;\n"
        "chi = acos(if(cossun - 1, 1, if(-1 - cossun, -1, cossun)));\n"
        "skyb = if(Dz, ind(chi)*grad(Dz) / (ind(acos(sz))*(1 + a*exp(b))), 0);\n")


@radiance_light.register
def _(light: SkyLight, index: int, options: RadianceSources) -> RadianceLight:
    """The sky as a glow of its luminance over the upper hemisphere and the ground as a uniform one
    over the lower (Radiance's ambient calculation sees both through the glazing: -ab >= 1)."""
    lz, ground = light.sky.zenith_luminance, light.ground_luminance
    text = f"# light[{index}]: the {light.sky.model} sky (Lz {num(lz)} cd/m2) and the ground ({num(ground)} cd/m2)\n"
    files: tuple[tuple[str, str], ...] = ()
    if lz > 0.0:
        text += (f"void brightfunc sky{index}_f\n2 skyb sky{index}.cal\n0\n0\n"
                 + _rad_primitive(f"sky{index}_f", "glow", f"sky{index}_glow", [lz / RADIANCE_EFFICACY] * 3 + [0])
                 + _rad_primitive(f"sky{index}_glow", "source", f"sky{index}", [0, 0, 1, 180]))
        files = ((_sky_function(light.sky), f"sky{index}.cal"),)
    if ground > 0.0:
        text += (_rad_primitive("void", "glow", f"ground{index}_glow", [ground / RADIANCE_EFFICACY] * 3 + [0])
                 + _rad_primitive(f"ground{index}_glow", "source", f"ground{index}", [0, 0, -1, 180]))
    return RadianceLight(text + "\n", files=files)


@radiance_light.register
def _(light: SunLight, index: int, options: RadianceSources) -> RadianceLight:
    """The sun as Radiance's distant disk of 0.533 degrees, of the radiance that gives its normal illuminance."""
    omega = 2.0 * math.pi * (1.0 - math.cos(0.5 * SUN_DIAMETER))
    value = light.illuminance_normal / omega / RADIANCE_EFFICACY
    note = f"the sun, {num(light.illuminance_normal)} lux normal to it"
    shapes = [_rad_primitive(f"source{index}", "source", f"sun{index}", [*light.direction, math.degrees(SUN_DIAMETER)])]
    return _rad_source(index, note, value, shapes, dataclasses.replace(options, modifier="light"))


def _rad_source(index: int, note: str, value: float, shapes: list[str], options: RadianceSources) -> RadianceLight:
    head = f"# light[{index}]: {note}\n" + _rad_primitive("void", options.modifier, f"source{index}", [value] * 3)
    return RadianceLight(head + "".join(shapes) + "\n")


@radiance_light.register
def _(light: PointLight, index: int, options: RadianceSources) -> RadianceLight:
    r = options.radius
    value = light.intensity / (np.pi * r**2) / RADIANCE_EFFICACY
    shapes = [_rad_primitive(f"source{index}", "sphere", f"light{index}", [*light.position, r])]
    return _rad_source(index, f"point source of {num(light.intensity)} cd", value, shapes, options)


@radiance_light.register
def _(light: LinearLight, index: int, options: RadianceSources) -> RadianceLight:
    mod, r, sides = f"source{index}", options.radius, options.tube_sides
    if sides == 0:
        value = light.intensity / (2.0 * r) / RADIANCE_EFFICACY
        shapes = [_rad_primitive(mod, "cylinder", f"light{index}", [*light.start, *light.end, r])]
    else:
        faces = prism(light.start, light.end, r, sides)
        perimeter = 2.0 * sides * r * math.sin(math.pi / sides)
        value = math.pi * light.intensity / perimeter / RADIANCE_EFFICACY
        shapes = [_rad_polygon(mod, f"light{index}_s{i}", f) for i, f in enumerate(faces)]
    return _rad_source(index, f"linear source of {num(light.intensity)} cd/m", value, shapes, options)


@radiance_light.register
def _(light: AreaLight, index: int, options: RadianceSources) -> RadianceLight:
    pieces = split_parallelogram(light.vertices, options.source_split)
    shapes = [
        _rad_polygon(f"source{index}", f"light{index}" + (f"_p{i}" if len(pieces) > 1 else ""), p) for i, p in enumerate(pieces)
    ]
    note = f"area source of {num(light.luminance)} cd/m2"
    return _rad_source(index, note, light.luminance / RADIANCE_EFFICACY, shapes, options)


@radiance_light.register
def _(light: PolyhedronLight, index: int, options: RadianceSources) -> RadianceLight:
    poly = light.polyhedron
    shapes = [
        _rad_polygon(f"source{index}", f"light{index}_f{i}_p{j}", p)
        for i in range(len(poly.faces))
        for j, p in enumerate(split_parallelogram(poly.face_polygon(i), options.source_split))
    ]
    note = f"polyhedron source of {num(light.luminance)} cd/m2"
    return _rad_source(index, note, light.luminance / RADIANCE_EFFICACY, shapes, options)


def _ies2rad(light: IESPointLight, index: int, applied: float, options: RadianceSources, what: str) -> tuple[str, str]:
    """(scene.rad text, run.sh line) of a candela table in ``lamp<index>.ies`` that ies2rad scales by
    `applied` itself: an illum sphere moved into place, given the rest of `light.scale`."""
    mult = light.scale / applied if applied != 0.0 else 0.0
    r_ies = max(options.radius, _IES2RAD_MIN_RADIUS)
    line = f"ies2rad -t default -c 1 1 1 -dm -i {num(r_ies)} -m {num(mult)} -o ./lamp{index} lamp{index}.ies\n"
    a, b, c = _xform_angles(_ies_rotation(light))
    text = (
        f"# light[{index}]: {what}, through ies2rad (run.sh)\n"
        f"!xform -rx {num(a)} -ry {num(b)} -rz {num(c)} -t {vec(light.position)} lamp{index}.rad\n\n"
    )
    return text, line


@radiance_light.register
def _(light: IESPointLight, index: int, options: RadianceSources) -> RadianceLight:
    """Through ies2rad (run by ``run.sh``): the file copied, the factors ies2rad does not apply passed as -m."""
    src = _ies_file(options.scene, light)
    if light.photometry.symmetry == "bilateral-90":  # which ies2rad misreads: the whole circle instead
        ies_text = format_ies(light.photometry, label=f"{light.path}, its 90-270 table as the full circle, by nishita-jax")
        text, line = _ies2rad(light, index, light.photometry.factor, options, f"IES {light.path} (full circle)")
        return RadianceLight(text, None, line, ies_text=(ies_text, f"lamp{index}.ies"))
    text, line = _ies2rad(light, index, _ies2rad_factor(light.photometry, _ies_version(src)), options, f"IES {light.path}")
    return RadianceLight(text, (src, f"lamp{index}.ies"), line)


@radiance_light.register
def _(light: LDTPointLight, index: int, options: RadianceSources) -> RadianceLight:
    """Through ies2rad too, on the IES LM-63-2002 equivalent of the file's table (`ies.format_ies`)."""
    ies_text = format_ies(light.photometry, label=f"EULUMDAT {light.path}, converted by nishita-jax")
    text, line = _ies2rad(light, index, light.photometry.factor, options, f"EULUMDAT {light.path} as IES")
    return RadianceLight(text, None, line, ies_text=(ies_text, f"lamp{index}.ies"))


def _write_ies(folder: str, part: RadianceLight) -> str:
    """The candela file of an ies2rad source in the export folder: the scene's IES file copied, or the text written."""
    if part.ies is not None:
        src, name = part.ies
        shutil.copyfile(src, os.path.join(folder, name))
    else:
        assert part.ies_text is not None
        content, name = part.ies_text
        _write_text(folder, name, content, encoding="latin-1")
    return os.path.join(folder, name)


def _surfaces(scene: Scene, mats: Mapping[str, str]) -> list[str]:
    """The polygons of the room, the solids and the patches (the glazing cut out of its walls
    where there is daylight, `_glazing`) and the obstructions outside, black."""
    out: list[str] = []
    holes, glazing = _glazing(scene, out)
    for p in surface_polygons(scene, _RADIANCE_PATCH_LIFT):
        vertices = _with_holes(p.vertices, holes[p.label]) if p.label in holes else p.vertices
        out.append(_rad_polygon(glazing.get(p.label, mats[p.material]), p.label, vertices))
    if scene.obstructions:
        out.append("\n# the obstructions outside: black\n" + _rad_primitive("void", "plastic", "obstruction", [0, 0, 0, 0, 0]))
        for i, o in enumerate(scene.obstructions):
            out.extend(_rad_polygon("obstruction", f"obstruction{i}_f{k}", o.face_polygon(k)) for k in range(len(o.faces)))
    return out + ["\n"]


def _with_holes(outer: NDArray, holes: list[NDArray]) -> NDArray:
    """One polygon: `outer` with each of `holes` cut out along a seam, as Radiance's manual has
    it (the boundary runs to the hole's nearest corner, round the hole the other way, and back)."""
    normal = polygon_normal(outer)
    for hole in holes:
        hole = hole[::-1] if polygon_normal(hole) @ normal > 0.0 else hole
        gap = np.linalg.norm(outer[:, None] - hole[None], axis=2)
        i, j = np.unravel_index(np.argmin(gap), gap.shape)
        outer = np.concatenate([outer[: i + 1], np.roll(hole, -j, axis=0), hole[j: j + 1], outer[i:]])
    return outer


def _glazing(scene: Scene, out: list[str]) -> tuple[dict[str, list[NDArray]], dict[str, str]]:
    """With daylight, the glazing patches' materials of their own (appended to `out`): Radiance's
    ``trans`` with no specular reflection, all of its transmission specular, so that it passes
    tau at every angle as the scene's glazing does (not ``glass``, whose transmission falls off
    with the angle) and reflects the patch's rho diffusely: colour rho + tau, trans tau / (rho +
    tau).  Returns (room face label -> the glazing to cut out of it, patch label -> modifier)."""
    holes: dict[str, list[NDArray]] = {}
    modifiers: dict[str, str] = {}
    if not any(isinstance(light, (SkyLight, SunLight)) for light in scene.lights):
        return holes, modifiers
    for j, patch in enumerate(scene.patches):
        if patch.transmittance is None:
            continue
        rho, tau = scene.materials[patch.material], float(patch.transmittance)
        if rho + tau > 1.0:
            raise ExportError(f"patch[{j}]: reflectance {num(rho)} and transmittance {num(tau)} of the glazing add up to more "
                              "than 1: Radiance's trans cannot carry it")
        # glazing lies on a room face (`Scene.windows`), whose label is its face id
        holes.setdefault(f"room_f{patch.face}", []).append(patch.vertices)
        colour = rho + tau
        out.append(f"# patch[{j}]: glazing, tau {num(tau)}, rho {num(rho)}\n"
                   + _rad_primitive("void", "trans", f"glazing{j}", [colour] * 3 + [0, 0, tau / colour if colour else 0, 1]))
        modifiers[f"patch{j}"] = f"glazing{j}"
    return holes, modifiers


def _write_text(folder: str, name: str, text: str, encoding: str = "utf-8") -> str:
    with open(os.path.join(folder, name), "w", encoding=encoding) as fh:
        fh.write(text)
    return os.path.join(folder, name)


def _refuse_colour(scene: Scene) -> None:
    """Radiance's RGB has its own primaries and luminance weights (0.265, 0.670, 0.065, run.sh's
    rcalc), not linear sRGB's: written as they are, its lux would not be this scene's Y."""
    if scene.has_colour:
        raise ExportError("the Radiance export does not carry colour (RGB materials or light colours): Radiance's "
                          "primaries are not linear sRGB; export the scene to Mitsuba 3 (an RGB variant) instead")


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
    _refuse_colour(scene)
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
    mats = material_ids(scene)

    out = [
        f"# nishita-jax export of '{scene.name or 'scene'}' for Radiance: metres, radiance in W/(sr m2) at {RADIANCE_EFFICACY:g} lm/W\n",
        f"# sources as '{sources}'; point sources are spheres, linear sources "
        + (f"{tube_sides}-sided prisms" if tube_sides else "cylinders") + f", of radius {num(radius)} m\n\n",
    ]
    for m, ident in mats.items():
        rho = scene.materials[m]
        out.append(f"# material '{m}'\n" + _rad_primitive("void", "plastic", ident, [rho, rho, rho, 0, 0]) + "\n")
    out.extend(_surfaces(scene, mats))

    written: dict[str, str] = {}
    ies_lines = []
    sources_as = RadianceSources(scene, sources, radius, tube_sides, source_split)
    for k, light in enumerate(scene.lights):
        part = radiance_light(light, k, sources_as)
        written.update((name, _write_text(folder, name, text)) for text, name in part.files)
        if part.ies2rad:
            written[f"ies{k}"] = _write_ies(folder, part)
            ies_lines.append(part.ies2rad)
        out.append(part.text)

    written["scene"] = os.path.join(folder, "scene.rad")
    with open(written["scene"], "w") as fh:
        fh.writelines(out)
    written["points"] = os.path.join(folder, "points.txt")
    with open(written["points"], "w") as fh:
        for p, n in zip(points, normals):
            fh.write(vec(p) + " " + vec(n) + "\n")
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
