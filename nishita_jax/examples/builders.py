"""Scenes built in code, shared by the tests and the benchmark (as mitsuba3 keeps its test scenes).

* `closed_room_scene`, `coincident_desk`, `coincident_boxes`: a closed box
  room of uniform reflectance with one point source (its flux balance,
  absorbed = emitted, is exact), and variations of it;
* `peer_compatible`, `with_centroid_sensors`, `surface_grid_scene`,
  `points_scene`: copies of a scene that the peer renderers model alike, or
  with other calculation points;
* `survey_text`, `make_survey`: the lux-meter survey of the computer room,
  ``computer-room-survey.toml`` (``python -m nishita_jax.examples.builders
  survey --out PATH`` writes it again);
* `scene_toml`: the scene file text of a `Scene`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import sys
import tomllib
from typing import Sequence

import numpy as np

from .._types import Float, NDArray
from ..errors import ArgumentError
from ..geometry import points_inside, polygon_normal
from ..pipeline import evaluate, prepare
from ..precision import enable_float64
from ..scene import AreaLight, MeshSettings, Scene, Sensor
from ..scenefile import load_scene, scene_from_dict, scene_to_dict
from . import example_path

__all__ = [
    "BLACK",
    "behind_sources",
    "closed_room_scene",
    "coincident_boxes",
    "coincident_desk",
    "inside_solids",
    "make_survey",
    "peer_compatible",
    "points_scene",
    "scene_toml",
    "surface_grid_scene",
    "survey_text",
    "toml_value",
    "with_centroid_sensors",
    "with_width",
    "SURVEY_GUESS",
    "SURVEY_TRUTH",
]

#: the material `peer_compatible` puts behind a source lying on a face
BLACK = "behind-source"


def with_width(scene: Scene, width: float | None) -> Scene:
    """`scene` with the mesh width `width` (None: the default of eq. 10)."""
    return dataclasses.replace(scene, mesh=MeshSettings(width=width))


def _strip_targets(d: dict) -> dict:
    for key in ("sensor", "grid", "camera"):
        d.pop(key, None)
    return d


def peer_compatible(scene: Scene, gap: float = 1e-4) -> tuple[Scene, tuple[str, ...]]:
    """A copy of `scene` that Radiance and Mitsuba model as nishita-jax does; and the sensors left out.

    Every area source lying on a face of the room or of a solid is moved
    ``gap`` times the scene size off it along its emitting normal, and the
    face behind it becomes black: the patch that coincides with it takes
    the material `BLACK` (reflectance 0), or such a patch is added.  Sensors
    on the face within the source's outline are left out (the source, now in
    front of them, hides them from the peers' meters).  See the module
    docstring of `nishita_jax.bench` for why.
    """
    d = scene_to_dict(scene)
    scale = scene.length_scale
    moved: list[tuple[NDArray, NDArray]] = []
    patches = d.setdefault("patch", [])
    for k, light in enumerate(scene.lights):
        if not isinstance(light, AreaLight):
            continue
        v = np.asarray(light.vertices, dtype=np.float64)
        n = polygon_normal(v)
        on_face = False
        for surface in scene.surfaces:
            planes = surface.polyhedron.planes
            parallel = np.abs(planes[:, :3] @ n) > 1.0 - 1e-9
            dist = np.max(np.abs(v @ planes[:, :3].T + planes[:, 3]), axis=0)
            on_face |= bool(np.any(parallel & (dist <= 1e-9 * scale)))
        if not on_face:
            continue
        same = [p for p in patches if len(p["vertices"]) == len(v)
                and all(np.min(np.linalg.norm(np.asarray(p["vertices"]) - q, axis=1)) <= 1e-9 * scale for q in v)]
        for p in same:
            p["material"] = BLACK
        if not same:
            patches.append({"vertices": v.tolist(), "material": BLACK})
        d["light"][k]["vertices"] = (v + gap * scale * n).tolist()
        moved.append((v, n))
    if not patches:
        d.pop("patch")
    if not moved:
        return scene, ()
    d["materials"] = {**d.get("materials", {}), BLACK: 0.0}
    dropped = []
    kept = []
    for s in d.get("sensor", []):
        p = np.asarray(s["position"], dtype=np.float64)
        if any(_in_polygon(p, v, n, 2.0 * gap * scale) for v, n in moved):
            dropped.append(s["name"])
        else:
            kept.append(s)
    if "sensor" in d:
        d["sensor"] = kept
    d["name"] = (scene.name or "scene") + " (peer-compatible)"
    return scene_from_dict(d), tuple(dropped)


def _in_polygon(p: Float[NDArray, " 3"], v: Float[NDArray, "m 3"], n: Float[NDArray, " 3"], tol: float) -> bool:
    """p within tol of the convex polygon v's plane and inside its outline (tol outside allowed)."""
    if abs((p - v[0]) @ n) > tol:
        return False
    edges = np.roll(v, -1, axis=0) - v
    inward = np.cross(n, edges)
    inward /= np.linalg.norm(inward, axis=1, keepdims=True)
    return bool(np.all(np.einsum("ek,ek->e", inward, p - v) >= -tol))


def with_centroid_sensors(scene: Scene, every: int = 8) -> Scene:
    """`scene` plus a sensor at the centroid of every `every`-th face of the room, facing inwards."""
    poly = scene.room.polyhedron
    d = scene_to_dict(scene)
    sensors = d.setdefault("sensor", [])
    for k in range(0, len(poly.faces), every):
        c = poly.face_polygon(k).mean(axis=0)
        sensors.append({"name": f"face {k} centroid", "position": c.tolist(), "normal": (-poly.planes[k, :3]).tolist()})
    return scene_from_dict(d)


def closed_room_scene(rho: float = 0.5, size: Sequence[float] = (4.0, 3.0, 2.5), light: Sequence[float] = (1.3, 1.1, 1.9),
                      intensity: float = 500.0, scale: float = 1.0, width: float | None = None, **extra: object) -> Scene:
    """A closed box room of uniform reflectance with one point source, scaled by `scale`.

    The scene of the flux balance: sum (1 - rho) E dA = 4 pi I exactly.
    Sensors at the floor centre, a ceiling corner (0.2 m in) and a wall.
    `extra` entries are merged into the scene dict (solids, lights, sensors).
    """
    sx, sy, sz = (float(x) * scale for x in size)
    d: dict[str, object] = {
        "name": "closed room",
        "materials": {"uniform": float(rho)},
        "room": {"min": [0.0, 0.0, 0.0], "max": [sx, sy, sz], "material": "uniform"},
        "light": [{"type": "point", "position": [float(x) * scale for x in light], "intensity": float(intensity)}],
        "sensor": [
            {"name": "floor centre", "position": [sx / 2, sy / 2, 0.0], "normal": [0, 0, 1]},
            {"name": "ceiling corner", "position": [0.05 * sx, 0.0667 * sy, sz], "normal": [0, 0, -1]},
            {"name": "wall x+", "position": [sx, sy / 2, 0.48 * sz], "normal": [-1, 0, 0]},
        ],
    }
    if width is not None:
        d["mesh"] = {"width": float(width) * scale}
    for key, value in extra.items():
        if isinstance(value, list) and isinstance(d.get(key), list):
            d[key] = d[key] + value
        elif isinstance(value, dict) and isinstance(d.get(key), dict):
            d[key] = {**d[key], **value}
        else:
            d[key] = value
    return scene_from_dict(d)


def _face_frames(scene: Scene) -> list[tuple[str, NDArray, NDArray, NDArray, NDArray]]:
    """(name, polygon, receiving normal, eu, ev) of every face of every surface."""
    out = []
    for surface in scene.surfaces:
        poly = surface.polyhedron
        sign = -1.0 if surface.is_room else 1.0
        for k in range(len(poly.faces)):
            v = poly.face_polygon(k)
            n = sign * poly.planes[k, :3]
            eu = (v[1] - v[0]) / np.linalg.norm(v[1] - v[0])
            out.append((f"{surface.name}-f{k}", v, n, eu, np.cross(n, eu)))
    return out


def inside_solids(scene: Scene, points: Float[NDArray, "N 3"], normals: Float[NDArray, "N 3"]) -> NDArray:
    """(N,) bool: the point, lifted a hair along its normal, is inside a solid or outside the room
    (a covered point: a desk's underside on the floor, a bookcase's back on the wall)."""
    lifted = points + 1e-6 * scene.length_scale * normals
    inside = np.zeros(len(points), dtype=bool)
    for s in scene.solids:
        inside |= points_inside(lifted, s.polyhedron.planes)
    if scene.room is not None:
        inside |= ~points_inside(lifted, scene.room.polyhedron.planes)
    return inside


def behind_sources(scene: Scene, points: Float[NDArray, "N 3"]) -> NDArray:
    """(N,) bool: the point lies on a face within the outline of an area source a hair in front of it."""
    tol = 3e-4 * scene.length_scale
    out = np.zeros(len(points), dtype=bool)
    for light in scene.lights:
        if isinstance(light, AreaLight):
            v, n = np.asarray(light.vertices, dtype=np.float64), light.normal
            out |= _in_polygons(np.asarray(points, dtype=np.float64), v, n, tol)
    return out


def _in_polygons(points: Float[NDArray, "N 3"], v: Float[NDArray, "m 3"], n: Float[NDArray, " 3"], tol: float) -> NDArray:
    """`_in_polygon` for many points at once."""
    near = np.abs((points - v[0]) @ n) <= tol
    edges = np.roll(v, -1, axis=0) - v
    inward = np.cross(n, edges)
    inward /= np.linalg.norm(inward, axis=1, keepdims=True)
    depth = np.einsum("ek,nek->ne", inward, points[:, None, :] - v[None])
    return near & np.all(depth >= -tol, axis=1)


def surface_grid_scene(scene: Scene, spacing: float = 0.1, workplane: float | None = 0.25, height: float = 0.8) -> Scene:
    """`scene` with its sensors replaced by calculation grids (workload W2).

    One grid per face of the room and of each solid, its points at the
    centres of cells of about `spacing` metres, facing the receiving side;
    faces wholly covered (a desk's underside on the floor) get none.  Plus a
    horizontal workplane grid over the room's floor at `height`, cell
    centres `workplane` apart (None: none).
    """
    d = _strip_targets(scene_to_dict(scene))
    grids = []
    for name, v, n, eu, ev in _face_frames(scene):
        a, b = (v - v[0]) @ eu, (v - v[0]) @ ev
        nu = max(1, int(round((a.max() - a.min()) / spacing)))
        nv = max(1, int(round((b.max() - b.min()) / spacing)))
        du, dv = (a.max() - a.min()) / nu, (b.max() - b.min()) / nv
        origin = v[0] + (a.min() + du / 2) * eu + (b.min() + dv / 2) * ev
        centre = v[0] + (a.min() + a.max()) / 2 * eu + (b.min() + b.max()) / 2 * ev
        if inside_solids(scene, centre[None], n[None])[0]:
            continue
        grids.append({"name": name, "origin": origin.tolist(), "u": ((nu - 1) * du * eu).tolist(),
                      "v": ((nv - 1) * dv * ev).tolist(), "nu": nu, "nv": nv, "normal": n.tolist()})
    if workplane is not None and scene.room is not None:
        lo, hi = scene.room.polyhedron.bounds
        nu = max(1, int(round((hi[0] - lo[0]) / workplane)))
        nv = max(1, int(round((hi[1] - lo[1]) / workplane)))
        du, dv = (hi[0] - lo[0]) / nu, (hi[1] - lo[1]) / nv
        grids.append({"name": "workplane", "origin": [lo[0] + du / 2, lo[1] + dv / 2, lo[2] + height],
                      "u": [(nu - 1) * du, 0.0, 0.0], "v": [0.0, (nv - 1) * dv, 0.0], "nu": nu, "nv": nv, "normal": [0.0, 0.0, 1.0]})
    d["grid"] = grids
    d["name"] = (scene.name or "scene") + f" (surfaces at {spacing:g} m)"
    return scene_from_dict(d)


def points_scene(scene: Scene, points: Float[NDArray, "N 3"], normals: Float[NDArray, "N 3"], prefix: str = "p") -> Scene:
    """`scene` with sensors at `points` (names prefix00000...), no grids and no camera."""
    d = _strip_targets(scene_to_dict(scene))
    d["sensor"] = [{"name": f"{prefix}{k:05d}", "position": p.tolist(), "normal": n.tolist()}
                   for k, (p, n) in enumerate(zip(np.asarray(points, float), np.asarray(normals, float)))]
    return scene_from_dict(d)


def toml_value(x: object) -> str:
    """`x` (a number, string, bool, list or dict) as a TOML value; `ArgumentError` for NaN and others."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        if not math.isfinite(float(x)):
            raise ArgumentError("a non-finite number cannot be written to a scene file")
        return repr(float(x))
    if isinstance(x, str):
        return json.dumps(x)
    if isinstance(x, (list, tuple, np.ndarray)):
        return "[" + ", ".join(toml_value(v) for v in x) + "]"
    if isinstance(x, dict):
        return "{ " + ", ".join(f"{json.dumps(str(k))} = {toml_value(v)}" for k, v in x.items()) + " }"
    raise ArgumentError(f"cannot write a {type(x).__name__} to a scene file")


def scene_toml(scene: Scene) -> str:
    """The scene file text of `scene` (through `scene_to_dict`), for the command line and the workers."""
    d = scene_to_dict(scene)
    head = [f"{k} = {toml_value(v)}" for k, v in d.items() if not isinstance(v, (dict, list))]
    body = []
    for k, v in d.items():
        if isinstance(v, dict):
            body.append(f"\n[{k}]")
            body.extend(f"{json.dumps(str(a))} = {toml_value(b)}" for a, b in v.items())
        elif isinstance(v, list):
            for item in v:
                body.append(f"\n[[{k}]]")
                body.extend(f"{json.dumps(str(a))} = {toml_value(b)}" for a, b in item.items())
    return "\n".join(head + body) + "\n"


def coincident_desk(gap: float) -> Scene:
    """The closed room with a desk `gap` metres above the floor, sensors round its foot and on its top."""
    desk = [{"name": "desk", "min": [0.5, 1.8, gap], "max": [1.7, 2.6, 0.72], "material": "uniform"}]
    sensors = [{"name": "floor by the desk", "position": [1.1, 1.7, 0.0], "normal": [0, 0, 1]},
               {"name": "desk top", "position": [1.1, 2.2, 0.72], "normal": [0, 0, 1]},
               {"name": "desk side", "position": [1.7, 2.2, 0.3], "normal": [1, 0, 0]}]
    return closed_room_scene(solid=desk, sensor=sensors)


def coincident_boxes(gap: float) -> Scene:
    """The closed room with two 1 m boxes side by side, `gap` metres apart, sensors round the gap."""
    boxes = [{"name": "a", "min": [0.5, 1.8, 0.0], "max": [1.5, 2.8, 1.0], "material": "uniform"},
             {"name": "b", "min": [1.5 + gap, 1.8, 0.0], "max": [2.5, 2.8, 1.0], "material": "uniform"}]
    sensors = [{"name": "floor in front of the gap", "position": [1.5, 1.75, 0.0], "normal": [0, 0, 1]},
               {"name": "top of a by the gap", "position": [1.45, 2.3, 1.0], "normal": [0, 0, 1]},
               {"name": "top of b by the gap", "position": [1.55, 2.3, 1.0], "normal": [0, 0, 1]}]
    return closed_room_scene(solid=boxes, sensor=sensors)


# ----------------------------------------------------------------------------- the survey

# computer-room-survey.toml: the night computer room (computer-room.toml) with
# 40 sensors whose `measured` readings nishita-jax itself made at known
# ("true") reflectances, at the scene's own settings (default mesh width, auto
# bounces), times (1 + 0.02 N(0, 1)) with a fixed seed: a meter with 2 %
# error.  The five materials under [fit] free are written with deliberately
# wrong [materials] values: the starting guess of `nishita-jax fit`.  The
# shipped file was made at commit 4017f68; the mesh has changed since, so
# `make_survey` now gives readings up to a few per cent away from it (the
# shipped file is kept: the fit tests and the README's figures are on it).

SURVEY_SEED = 1985
SURVEY_NOISE = 0.02
#: the reflectances the readings are made with
SURVEY_TRUTH = {"wall": 0.62, "floor": 0.22, "ceiling": 0.83, "desk": 0.48, "bookcase": 0.31}
#: what the survey file says: the starting guess
SURVEY_GUESS = {"wall": 0.5, "floor": 0.35, "ceiling": 0.7, "desk": 0.35, "bookcase": 0.45}

#: sensors added to the 32 of computer-room.toml: vertical and downward-facing
#: meter positions, so that the bookcases, the desks and the floor are seen
SURVEY_EXTRA_SENSORS = (
    ("above desk-12 facing down", [4.0, 1.6, 1.6], [0, 0, -1]),
    ("above desk-22 facing down", [4.0, 3.8, 1.6], [0, 0, -1]),
    ("aisle at 0.8 m facing down", [4.0, 2.7, 0.8], [0, 0, -1]),
    ("west aisle at 0.8 m facing down", [0.5, 3.0, 0.8], [0, 0, -1]),
    ("facing bookcase-1 at 1.2 m", [1.5, 4.6, 1.2], [0, 1, 0]),
    ("facing bookcase-2 at 1.0 m", [6.5, 4.6, 1.0], [0, 1, 0]),
    ("floor in front of bookcase-1", [1.5, 5.0, 0.0], [0, 0, 1]),
    ("at 2 m facing up", [4.0, 1.0, 2.0], [0, 0, 1]),
)


def _sensor_table(name: str, position: Sequence[float], normal: Sequence[float], measured: float) -> str:
    pos = ", ".join(repr(float(x)) for x in position)
    nrm = ", ".join(repr(float(x)) for x in normal)
    return f'[[sensor]]\nname = "{name}"\nposition = [{pos}]\nnormal = [{nrm}]\nmeasured = {float(measured)!r}\n'


def survey_text(readings: dict[str, float], sensors: Sequence[tuple[str, Sequence[float], Sequence[float]]], source: str) -> str:
    """The survey TOML: the source room without its sensors, with wrong materials, the read sensors and [fit]."""
    text = source.replace('name = "computer room (night)"', 'name = "computer room (night), lux-meter survey"', 1)
    truth = ", ".join(f"{k} = {v}" for k, v in SURVEY_TRUTH.items())
    header = (
        "# A survey of the night computer room: 40 lux-meter readings with 2 % meter error,\n"
        f"# made by nishita-jax itself (nishita_jax/examples/builders.py, seed {SURVEY_SEED}) with the true\n"
        f"# reflectances {truth}.\n"
        "# The [materials] values of the [fit] free materials are deliberately wrong: they\n"
        "# are the starting guess of `nishita-jax fit --example computer-room-survey`.\n"
    )
    text = re.sub(r"^(name = .*\n)", lambda m: m.group(1) + header, text, count=1)
    for key, value in SURVEY_GUESS.items():
        text, n = re.subn(rf"(?m)^{key} = [0-9.]+$", f"{key} = {value}", text, count=1)
        if n != 1:
            raise ArgumentError(f"survey_text: no '{key} = ...' line in the [materials] of the source scene")
    # drop the source's sensors, keep the rest (grid, camera) in place
    text = re.sub(r"(?ms)^\[\[sensor\]\]\n.*?(?=^\[|\Z)", "", text)
    tables = "".join(_sensor_table(n, p, q, readings[n]) + "\n" for n, p, q in sensors)
    free = ", ".join(f'"{k}"' for k in SURVEY_TRUTH)
    return text.rstrip("\n") + "\n\n" + tables + f"[fit]\nfree = [{free}]\n"


def make_survey() -> str:
    """The text of computer-room-survey.toml made afresh (float64 must be on: `enable_float64`)."""
    source = example_path("computer-room")
    with open(source, "rb") as fh:
        data = tomllib.load(fh)
    sensors = [(s["name"], s["position"], s["normal"]) for s in data["sensor"]] + list(SURVEY_EXTRA_SENSORS)
    if len(sensors) != 40 or len({n for n, _, _ in sensors}) != 40:
        raise ArgumentError(f"make_survey: need 40 sensors with distinct names, have {len(sensors)}")
    scene = dataclasses.replace(
        load_scene(source).with_reflectances(SURVEY_TRUTH),
        sensors=tuple(Sensor(n, np.asarray(p, float), np.asarray(q, float) / np.linalg.norm(q)) for n, p, q in sensors),
    )
    result = evaluate(prepare(scene, dtype=np.float64))
    rng = np.random.default_rng(SURVEY_SEED)
    noisy = result.sensor_total * (1.0 + SURVEY_NOISE * rng.standard_normal(len(sensors)))
    readings = {n: float(round(v, 2)) for (n, _, _), v in zip(sensors, noisy)}
    with open(source) as fh:
        return survey_text(readings, sensors, fh.read())


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m nishita_jax.examples.builders survey [--out PATH]``: write the survey afresh."""
    parser = argparse.ArgumentParser(prog="python -m nishita_jax.examples.builders", description="write a built scene file")
    parser.add_argument("what", choices=("survey",))
    parser.add_argument("--out", default="computer-room-survey.toml", help="where to write it (default ./computer-room-survey.toml)")
    args = parser.parse_args(argv)
    enable_float64()
    text = make_survey()
    with open(args.out, "w") as fh:
        fh.write(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
