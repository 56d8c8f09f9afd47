"""Benchmarks that print figures: accuracy against run time, against the peers, on the workloads users run.

Run ``nishita-jax bench [SUITE ...] [--quick] [--out DIR]`` (or ``python -m
nishita_jax.bench``).  With no SUITE every suite runs (with ``--quick``:
peers, w1, w4 and skips, in under two minutes).  Tables go to stdout and to
``DIR/bench.md``, every measured point to ``DIR/bench.json``, the plot of time
against error to ``DIR/bench.png`` (if matplotlib is installed).

Suites on scenes with known answers (kept from the first version)
------------------------------------------------------------------
* ``energy``: closed room of uniform reflectance, point source: the flux
  absorbed by all surfaces, sum (1 - rho) E dA, against the flux emitted;
* ``convergence``: the computer room, night and day, at each mesh width
  against the finest;
* ``sphere``: integrating spheres: uniformity of the indirect illuminance,
  its mean against rho Phi / ((1 - rho) A);
* ``stages``: seconds per stage and peak memory at 1 000 - 20 000 mesh points.

``peers``: nishita-jax against Radiance and Mitsuba 3 on the same scene
-------------------------------------------------------------------------
Scenes: the computer room at night and by day, the closed room and the
integrating sphere.  nishita-jax sweeps the mesh width W (eq. 10) with
"auto" bounces, the number of bounces K = 1..8, "auto" and the linear solve
at the default width, in float64 and in float32 (a separate process with
``NISHITA_JAX_X64=0``).  Radiance runs ``rtrace -I`` (`export.run_radiance`)
with ``-ab 8 -aa 0`` and ``-ad`` 128..4096, again with ``-lw 1e-3`` (paths
end sooner: several times faster, biased low), and once with the ambient
cache (``-aa 0.2 -ad 1024``); Mitsuba 3 (`export.run_mitsuba`, ``scalar_rgb``,
which is as fast as ``llvm_ad_rgb`` for one-pixel sensors and needs no
libLLVM) a ladder of samples per point up to 2^18 (at 2^20 its float32
pixel sums read 0.4 % high in the integrating sphere: measured, not used).  Every setting runs in its own fresh
process: *cold* is the wall time from nothing to numbers (nishita-jax:
importing the package and JAX, reading the scene, `pipeline.prepare` and
`pipeline.evaluate` with JIT compilation, no persistent compilation cache;
Radiance: ``oconv`` + ``rtrace`` + ``rcalc``; Mitsuba: importing it, loading
the scene and rendering every point); *warm* is the best of the repeats in
that same process (nishita-jax: prepare again and evaluate compiled code;
Radiance: the same run again; Mitsuba: load and render again).  Peak memory
is the process's high-water mark (``VmHWM``; for Radiance that of its
largest child).  Errors are of the sensor totals: RMS and max over points of
(E - E_ref) / E_ref.

The peers do not model the shipped computer room as nishita-jax (and the
scene format) does.  Its luminaires lie flush in the ceiling and its day
window is an area source lying on the window's glass patch; sources neither
block nor reflect, so the ceiling behind a luminaire reflects.  Radiance
(``illum``, `export`) ends an ambient ray that meets a source's front as
black, and its patch lift puts the glass in front of the window source,
which then casts no light at all; Mitsuba's coplanar emitter and ceiling
triangles let indirect rays out of the room.  The comparison is therefore
made on `peer_compatible` copies: each area source that lies on a face is
moved 1e-4 of the scene size off it, into the room, and the face behind it
becomes black (a patch of reflectance 0), which all three systems model
alike; sensors that the moved source would cover are left out.  The shipped
scenes' own mismatch is measured and printed too.

References: ``integrating-sphere``: closed form at every point, the exact
direct illuminance I cos(theta) / d^2 plus rho Phi / ((1 - rho) A) for the
polyhedron's own area A (the flux balance of a closed uniform enclosure; the
indirect illuminance of the polyhedron is uniform to the spread printed).
Elsewhere no closed form gives the sensors: the reference is the per-point
median of the finest settings of the three systems (so that one system's
outlier, such as nishita-jax's discretisation next to a contact line or a
Monte Carlo outlier, does not move it), and their mutual spread is printed;
errors below that spread are not resolved.  For ``closed-room`` the mean is
also checked against the exact flux balance (absorbed = emitted).

Workloads (the targets of the issue are checked on these)
---------------------------------------------------------
* ``w1`` meter readings: the computer room's sensors from the command line,
  ``python -m nishita_jax.cli solve``, timed from outside (best of 3), once
  with an empty compilation cache and once with the cache warmed by a first
  run; against Radiance's cold time at the same RMS error (interpolated in
  log-log along its ``-ad`` ladder, extrapolated as error ~ time^-1/2 past
  it).  Target: 1 % RMS or better, cold time at most twice Radiance's.
* ``w2`` calculation surfaces: every room and solid face at 0.1 m spacing
  (cell centres) and a 0.25 m workplane grid at 0.8 m, tens of thousands of
  points, as grids in a scene dict.  nishita-jax solves all of them; the
  peers solve a random subset of the points outside solids, and their time
  for all points is extrapolated linearly from it (their cost per point is
  constant with ``-aa 0`` and per-point sensors; a one-point run gives the
  fixed cost).  Target: at 1 % and at 0.3 % RMS at least 30 times faster
  than the faster peer.
* ``w3`` a picture: the camera view at 640 x 480.  nishita-jax: `render_scene`
  with the camera's samples; Mitsuba: a perspective sensor (``llvm_ad_rgb``
  when libLLVM is found, it is then faster); Radiance: ``rtrace`` over the
  camera rays of a random subset of pixels, time extrapolated to all pixels
  (``rpict -ab 8`` with the ambient cache did not finish a 160 x 120 picture
  in 5 minutes, and ``-aa 0`` over 307 200 pixels would take hours).  Errors
  of the luminance at interior pixels (a 3 x 3 block on one face and one
  material, no source seen) against rho E_ref / pi, E_ref as for the points.
* ``w4`` a fit: 50 evaluations of W1 with changed reflectances in one
  process: `pipeline.prepare` once, `pipeline.evaluate` 50 times, with G
  in float64; in float64 with the series warm-started (`warmstart`,
  ``prepare(scene, warm_start=True)``: 2-3 products with G instead of ~10);
  and in float32, warm-started (``dtype=jnp.float32`` halves the bytes of
  each memory-bound product).  The target is read on the last, its
  difference from float64 printed.  The peers
  are re-run 3 times with changed reflectances (scene written again and
  run) at the sample count that reaches nishita-jax's W1 error (from their
  W1 ladder, error ~ samples^-1/2), and 50 runs extrapolated from those.  Target: each
  re-evaluation after the first 100 times faster than re-running the faster
  peer.

``skips``: what each stage skipped and what that saved, from
``Result.summary()["skipped"]``.  ``stress``: the slower variants of
``tests/test_stress.py`` (reflectance 0.999, 1 mm to 1 km, float32, edges
and corners, near-coincident faces, slivers, grazing sources, a source a
hair's breadth from a wall), each printing its error.

Timings on a shared machine are noisy: the load average is printed before
and after each suite and stored in the JSON.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime
import json
import math
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from ._types import Float, NDArray
from .pipeline import evaluate, prepare
from .scenefile import load_scene, scene_from_dict, scene_to_dict

__all__ = [
    "BenchError",
    "energy_balance",
    "convergence_table",
    "sphere_scene",
    "sphere_table",
    "stage_table",
    "absorbed_flux",
    "peer_compatible",
    "with_centroid_sensors",
    "surface_grid_scene",
    "points_scene",
    "scene_toml",
    "closed_room_scene",
    "sphere_reference",
    "relative_errors",
    "time_at_error",
    "setting_for_error",
    "main",
]

#: lm/W and RGB weights of Radiance's luminance (`export` uses the same)
_RADIANCE_Y = (0.265, 0.670, 0.065)
_MITSUBA_Y = (0.2126, 0.7152, 0.0722)
_LLVM = "/usr/lib/x86_64-linux-gnu/libLLVM-19.so"
#: the material `peer_compatible` puts behind a source lying on a face
BLACK = "behind-source"


class BenchError(ValueError):
    """A benchmark that cannot run as asked (a missing peer, a failed worker, a bad option)."""


# ----------------------------------------------------------------------------- scenes


def _example(name: str):
    from .cli import example_path

    return load_scene(example_path(name))


def _with_width(scene, width):
    from .scene import MeshSettings

    return dataclasses.replace(scene, mesh=MeshSettings(width=width))


def _strip_targets(d: dict) -> dict:
    for key in ("sensor", "grid", "camera"):
        d.pop(key, None)
    return d


def peer_compatible(scene, gap: float = 1e-4) -> tuple[Any, tuple[str, ...]]:
    """A copy of `scene` that Radiance and Mitsuba model as nishita-jax does; and the sensors left out.

    Every area source lying on a face of the room or of a solid is moved
    ``gap`` times the scene size off it along its emitting normal, and the
    face behind it becomes black: the patch that coincides with it takes
    the material `BLACK` (reflectance 0), or such a patch is added.  Sensors
    on the face within the source's outline are left out (the source, now in
    front of them, hides them from the peers' meters).  See the module
    docstring for why.
    """
    from .geometry import polygon_normal
    from .scene import AreaLight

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


def with_centroid_sensors(scene, every: int = 8):
    """`scene` plus a sensor at the centroid of every `every`-th face of the room, facing inwards."""
    poly = scene.room.polyhedron
    d = scene_to_dict(scene)
    sensors = d.setdefault("sensor", [])
    for k in range(0, len(poly.faces), every):
        c = poly.face_polygon(k).mean(axis=0)
        sensors.append({"name": f"face {k} centroid", "position": c.tolist(), "normal": (-poly.planes[k, :3]).tolist()})
    return scene_from_dict(d)


def closed_room_scene(rho: float = 0.5, size: Sequence[float] = (4.0, 3.0, 2.5), light: Sequence[float] = (1.3, 1.1, 1.9),
                      intensity: float = 500.0, scale: float = 1.0, width: float | None = None, **extra) -> Any:
    """A closed box room of uniform reflectance with one point source, scaled by `scale`.

    The scene of the flux balance: sum (1 - rho) E dA = 4 pi I exactly.
    Sensors at the floor centre, a ceiling corner (0.2 m in) and a wall.
    `extra` entries are merged into the scene dict (solids, lights, sensors).
    """
    sx, sy, sz = (float(x) * scale for x in size)
    d: dict[str, Any] = {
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


def _face_frames(scene) -> list[tuple[str, NDArray, NDArray, NDArray, NDArray]]:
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


def _inside_solids(scene, points: Float[NDArray, "N 3"], normals: Float[NDArray, "N 3"]) -> NDArray:
    """(N,) bool: the point, lifted a hair along its normal, is inside a solid or outside the room
    (a covered point: a desk's underside on the floor, a bookcase's back on the wall)."""
    from .geometry import points_inside

    lifted = points + 1e-6 * scene.length_scale * normals
    inside = np.zeros(len(points), dtype=bool)
    for s in scene.solids:
        inside |= points_inside(lifted, s.polyhedron.planes)
    if scene.room is not None:
        inside |= ~points_inside(lifted, scene.room.polyhedron.planes)
    return inside


def _behind_sources(scene, points: Float[NDArray, "N 3"]) -> NDArray:
    """(N,) bool: the point lies on a face within the outline of an area source a hair in front of it."""
    from .scene import AreaLight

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


def surface_grid_scene(scene, spacing: float = 0.1, workplane: float | None = 0.25, height: float = 0.8):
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
        if _inside_solids(scene, centre[None], n[None])[0]:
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


def points_scene(scene, points: Float[NDArray, "N 3"], normals: Float[NDArray, "N 3"], prefix: str = "p"):
    """`scene` with sensors at `points` (names prefix00000...), no grids and no camera."""
    d = _strip_targets(scene_to_dict(scene))
    d["sensor"] = [{"name": f"{prefix}{k:05d}", "position": p.tolist(), "normal": n.tolist()}
                   for k, (p, n) in enumerate(zip(np.asarray(points, float), np.asarray(normals, float)))]
    return scene_from_dict(d)


def _toml_value(x: Any) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        if not math.isfinite(float(x)):
            raise BenchError("a non-finite number cannot be written to a scene file")
        return repr(float(x))
    if isinstance(x, str):
        return json.dumps(x)
    if isinstance(x, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(v) for v in x) + "]"
    if isinstance(x, dict):
        return "{ " + ", ".join(f"{json.dumps(str(k))} = {_toml_value(v)}" for k, v in x.items()) + " }"
    raise BenchError(f"cannot write a {type(x).__name__} to a scene file")


def scene_toml(scene) -> str:
    """The scene file text of `scene` (through `scene_to_dict`), for the command line and the workers."""
    d = scene_to_dict(scene)
    head = [f"{k} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, (dict, list))]
    body = []
    for k, v in d.items():
        if isinstance(v, dict):
            body.append(f"\n[{k}]")
            body.extend(f"{json.dumps(str(a))} = {_toml_value(b)}" for a, b in v.items())
        elif isinstance(v, list):
            for item in v:
                body.append(f"\n[[{k}]]")
                body.extend(f"{json.dumps(str(a))} = {_toml_value(b)}" for a, b in item.items())
    return "\n".join(head + body) + "\n"


# ----------------------------------------------------------------------------- the first version's suites


def absorbed_flux(result) -> float:
    mesh = result.prepared.mesh
    rho = mesh.reflectance(result.scene.materials)
    return float(np.sum((1.0 - rho) * result.mesh_total * mesh.area))


def energy_balance(widths=(0.8, 0.5, 0.35, 0.25, 0.18)) -> list[dict]:
    scene = _example("closed-room")
    emitted = sum(l.flux() for l in scene.lights)
    rows = []
    for w in widths:
        t0 = time.perf_counter()
        r = evaluate(prepare(_with_width(scene, w)))
        a = absorbed_flux(r)
        rows.append({"width": w, "points": r.mesh_points, "absorbed_lm": a, "emitted_lm": emitted,
                     "rel_error": a / emitted - 1.0, "seconds": time.perf_counter() - t0})
    return rows


def convergence_table(name: str, widths=(0.6, 0.4, 0.3, 0.2, 0.15), reference_width: float = 0.1) -> list[dict]:
    scene = _example(name)
    ref = evaluate(prepare(_with_width(scene, reference_width)))
    ceiling = np.array(["ceiling" in n for n in ref.sensor_names])
    rows = []
    for w in list(widths) + [None]:
        t0 = time.perf_counter()
        r = evaluate(prepare(_with_width(scene, w) if w is not None else scene))
        secs = time.perf_counter() - t0
        rel = (r.target_total - ref.target_total) / np.maximum(ref.target_total, 1e-9 * ref.target_total.max())
        rows.append({
            "width": r.prepared.mesh.width, "default": w is None, "points": r.mesh_points, "seconds": secs,
            "rms_rel": float(np.sqrt(np.mean(rel**2))), "max_rel": float(np.max(np.abs(rel))),
            "ceiling_rms_rel": float(np.sqrt(np.mean(rel[: len(ceiling)][ceiling] ** 2))) if ceiling.any() else None,
        })
    return rows


def sphere_scene(subdivisions: int, radius: float = 2.0, rho: float = 0.8, intensity: float = 100.0, width: float | None = None):
    import trimesh

    ico = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    d = {
        "name": f"integrating sphere {subdivisions}",
        "materials": {"coating": rho},
        "room": {"vertices": ico.vertices.tolist(), "material": "coating"},
        "light": [{"type": "point", "position": [0.0, 0.0, 0.0], "intensity": intensity}],
    }
    if width is not None:
        d["mesh"] = {"width": width}
    return scene_from_dict(d)


def sphere_table(subdivisions=(1, 2, 3), radius=2.0, rho=0.8, intensity=100.0) -> list[dict]:
    rows = []
    for s in subdivisions:
        scene = sphere_scene(s, radius, rho, intensity)
        t0 = time.perf_counter()
        r = evaluate(prepare(scene))
        mesh = r.prepared.mesh
        ind = r.mesh_indirect
        A = float(scene.room.polyhedron.face_areas().sum())
        mean = float(np.sum(ind * mesh.area) / np.sum(mesh.area))
        phi = 4 * np.pi * intensity
        rows.append({
            "subdivisions": s, "faces": len(scene.room.polyhedron.faces), "points": r.mesh_points, "seconds": time.perf_counter() - t0,
            "uniformity_spread": float((ind.max() - ind.min()) / mean),
            "mean_vs_polyhedron": mean / (rho * phi / ((1 - rho) * A)) - 1.0,
            "mean_vs_sphere": mean / (rho * intensity / (radius**2 * (1 - rho))) - 1.0,
        })
    return rows


def stage_table(targets=(1000, 5000, 20000)) -> list[dict]:
    from .mesh import build_mesh

    scene = _example("computer-room")
    base = build_mesh(scene)
    rows = []
    for n in targets:
        w = base.width * np.sqrt(base.n / n)
        _reset_peak()
        r = evaluate(prepare(_with_width(scene, float(w))))
        rows.append({"target_points": n, "points": r.mesh_points, "form_factors": r.operator_kind, **{k: v for k, v in r.seconds.items()},
                     "peak_mib": _peak_mib()})
    return rows


# ----------------------------------------------------------------------------- measuring


def _peak_mib() -> float:
    """High-water mark of this process's resident memory since the last `_reset_peak`, MiB."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _reset_peak() -> None:
    # Linux: writing 5 to clear_refs resets VmHWM, so that each setting gets its own peak
    with contextlib.suppress(OSError):
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _method(spec, scene):
    from .solve import LinearSolve, Series

    if spec == "solve":
        return LinearSolve()
    if spec == "auto":
        return Series(bounces=None, rtol=scene.solve.tol)
    return Series(bounces=int(spec), rtol=scene.solve.tol)


def _worker_nishita(req: dict, t_start: float) -> dict:
    """Cold then warm: import (timed by the caller's t_start), read, prepare, evaluate every method."""
    t_import = time.perf_counter() - t_start
    _reset_peak()
    t0 = time.perf_counter()
    scene = load_scene(req["scene"])
    t_read = time.perf_counter() - t0
    width = req.get("width")
    t0 = time.perf_counter()
    prepared = prepare(scene, width=width)
    t_prep = time.perf_counter() - t0
    rows = []
    for spec in req["methods"]:
        t0 = time.perf_counter()
        r = evaluate(prepared, method=_method(spec, scene))
        t_eval = time.perf_counter() - t0
        rows.append({"method": spec, "eval_cold": t_eval, "lux": r.target_total.tolist(), "bounces": r.bounces,
                     "result": r.result_code, "mesh_points": r.mesh_points, "form_factors": r.operator_kind,
                     "width": float(prepared.mesh.width), "stage_seconds": dict(prepared.seconds)})
    warm_prep = []
    for _ in range(int(req.get("warm", 1))):
        t0 = time.perf_counter()
        again = prepare(scene, width=width)
        warm_prep.append(time.perf_counter() - t0)
        for row, spec in zip(rows, req["methods"]):
            t0 = time.perf_counter()
            evaluate(again, method=_method(spec, scene))
            row.setdefault("eval_warm", []).append(time.perf_counter() - t0)
        del again
    import jax

    for row in rows:
        row["cold"] = t_import + t_read + t_prep + row["eval_cold"]
        row["warm"] = min(p + e for p, e in zip(warm_prep, row.get("eval_warm", []))) if warm_prep else None
        row["prepare_cold"], row["prepare_warm"] = t_prep, min(warm_prep) if warm_prep else None
    return {"rows": rows, "import": t_import, "peak_mib": _peak_mib(), "x64": bool(jax.config.jax_enable_x64)}


def _worker_radiance(req: dict, t_start: float) -> dict:
    from .export import run_radiance

    times, lux = [], None
    for _ in range(int(req.get("repeats", 1))):
        values, seconds = run_radiance(req["folder"], **req["settings"])
        times.append(seconds)
        lux = values if lux is None else lux
    return {"lux": np.asarray(lux).tolist(), "times": times,
            "peak_mib": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0}


def _worker_radiance_rays(req: dict, t_start: float) -> dict:
    """rtrace over rays (origin, direction), luminance of what each sees, cd/m²."""
    from .export import _radiance_env, _radiance_options

    folder = req["folder"]
    env = _radiance_env()
    opts = _radiance_options(req["settings"])
    times, lum = [], None
    for _ in range(int(req.get("repeats", 1))):
        t0 = time.perf_counter()
        subprocess.run(["sh", "-c", "oconv scene.rad > scene.oct"], cwd=folder, env=env, check=True, capture_output=True)
        with open(os.path.join(folder, req["rays"])) as fin:
            proc = subprocess.run(["sh", "-c", f"rtrace -h {opts} scene.oct"], cwd=folder, env=env, stdin=fin,
                                  capture_output=True, text=True)
        times.append(time.perf_counter() - t0)
        if proc.returncode != 0:
            raise BenchError(f"rtrace failed: {proc.stderr[-1000:]}")
        rgb = np.array([[float(x) for x in line.split()[:3]] for line in proc.stdout.splitlines() if line.strip()])
        lum = 179.0 * rgb @ np.array(_RADIANCE_Y) if lum is None else lum
    return {"lux": np.asarray(lum).tolist(), "times": times,
            "peak_mib": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0}


def _worker_mitsuba(req: dict, t_start: float) -> dict:
    from .export import run_mitsuba

    _reset_peak()
    times, lux = [], None
    for _ in range(int(req.get("repeats", 1))):
        t0 = time.perf_counter()  # the first call also imports mitsuba and sets the variant
        values, _ = run_mitsuba(req["xml"], int(req["spp"]), variant=req.get("variant", "scalar_rgb"))
        times.append(time.perf_counter() - t0)
        lux = values if lux is None else lux
    return {"lux": np.asarray(lux).tolist(), "times": times, "peak_mib": _peak_mib()}


def _worker_mitsuba_image(req: dict, t_start: float) -> dict:
    _reset_peak()
    times = []
    for rep in range(int(req.get("repeats", 1))):
        t0 = time.perf_counter()
        import mitsuba as mi

        mi.set_variant(req["variant"])
        scene = mi.load_file(req["xml"])
        img = np.asarray(mi.render(scene, spp=int(req["spp"]), seed=rep), dtype=np.float64)
        times.append(time.perf_counter() - t0)
        if rep == 0:
            np.save(req["image"], img[..., :3] @ np.array(_MITSUBA_Y))
    return {"times": times, "peak_mib": _peak_mib()}


def _worker_render(req: dict, t_start: float) -> dict:
    from .pipeline import render_scene

    t_import = time.perf_counter() - t_start
    _reset_peak()
    times = []
    for rep in range(int(req.get("repeats", 1))):
        t0 = time.perf_counter()
        scene = load_scene(req["scene"])
        if req.get("width") is not None:
            scene = _with_width(scene, req["width"])
        pic = render_scene(scene, samples=req.get("samples"))
        times.append(time.perf_counter() - t0)
        if rep == 0:
            np.savez(req["image"], luminance=pic.luminance, illuminance=pic.illuminance, face_id=pic.face_id)
    return {"times": times, "import": t_import, "peak_mib": _peak_mib()}


def _worker_w4(req: dict, t_start: float) -> dict:
    """Workload W4 inside one process: prepare once, evaluate once per reflectance set."""
    import jax.numpy as jnp

    scene = load_scene(req["scene"])
    t0 = time.perf_counter()
    prepared = prepare(scene, dtype=jnp.float32 if req.get("float32") else None, warm_start=bool(req.get("warm_start")))
    t_prep = time.perf_counter() - t0
    rhos = req["reflectances"]
    times, lux, bounces = [], [], []
    for rho in rhos:
        t0 = time.perf_counter()
        r = evaluate(prepared, reflectance=rho)
        times.append(time.perf_counter() - t0)
        lux.append(r.sensor_total.tolist())
        bounces.append(r.bounces)
    # the reuse must not change the answer: the last set from scratch
    fresh = evaluate(prepare(scene.with_reflectances(rhos[-1])))
    check = float(np.max(np.abs(fresh.sensor_total - np.asarray(lux[-1])) / np.maximum(np.abs(fresh.sensor_total), 1e-300)))
    return {"prepare": t_prep, "times": times, "lux": lux, "check_rel": check, "seconds": dict(prepared.seconds),
            "bounces": bounces, "mesh_points": int(prepared.mesh.n), "form_factors": r.operator_kind}


_WORKERS: dict[str, Callable[[dict, float], dict]] = {
    "nishita": _worker_nishita,
    "radiance": _worker_radiance,
    "radiance_rays": _worker_radiance_rays,
    "mitsuba": _worker_mitsuba,
    "mitsuba_image": _worker_mitsuba_image,
    "render": _worker_render,
    "w4": _worker_w4,
}


def _worker(kind: str, request: str, response: str, t_start: float) -> None:
    """Entry point of a worker process (see `_spawn`)."""
    with open(request) as fh:
        req = json.load(fh)
    out = _WORKERS[kind](req, t_start)
    with open(response, "w") as fh:
        json.dump(out, fh)


def _spawn(kind: str, req: dict, *, x64: bool = True, timeout: float = 1800.0, env: dict | None = None) -> dict:
    """Run one measurement in a fresh Python process; its JSON answer.

    The process starts its clock before importing nishita_jax (and with it
    JAX), so that a cold time includes the imports and compilation.
    """
    with tempfile.TemporaryDirectory(prefix="nj-bench-") as tmp:
        rq, rs = os.path.join(tmp, "request.json"), os.path.join(tmp, "response.json")
        with open(rq, "w") as fh:
            json.dump(req, fh)
        code = ("import time; t0 = time.perf_counter(); import nishita_jax.bench as b; "
                f"b._worker({kind!r}, {rq!r}, {rs!r}, t0)")
        full_env = {**os.environ, "NISHITA_JAX_X64": "1" if x64 else "0", "JAX_PLATFORMS": os.environ.get("JAX_PLATFORMS", "cpu")}
        full_env.pop("JAX_ENABLE_X64", None)
        full_env.update(env or {})
        try:
            proc = subprocess.run([sys.executable, "-c", code], env=full_env, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            raise BenchError(f"{kind} worker ran past {timeout:.0f} s") from None
        if proc.returncode != 0 or not os.path.exists(rs):
            raise BenchError(f"{kind} worker failed (exit {proc.returncode}): {proc.stderr.strip()[-1500:]}")
        with open(rs) as fh:
            return json.load(fh)


def _llvm_env() -> dict:
    if "DRJIT_LIBLLVM_PATH" in os.environ:
        return {}
    return {"DRJIT_LIBLLVM_PATH": _LLVM} if os.path.exists(_LLVM) else {}


def _mitsuba_image_variant() -> str:
    return "llvm_ad_rgb" if (os.environ.get("DRJIT_LIBLLVM_PATH") or os.path.exists(_LLVM)) else "scalar_rgb"


def peers_available() -> dict[str, bool]:
    """Which peers can run here: Radiance (rtrace on PATH or pyradiance) and Mitsuba 3."""
    out = {}
    try:
        from .export import _radiance_env

        _radiance_env()
        out["radiance"] = True
    except ImportError:
        out["radiance"] = False
    try:
        import importlib.util

        out["mitsuba"] = importlib.util.find_spec("mitsuba") is not None
    except (ImportError, ValueError):
        out["mitsuba"] = False
    return out


# ----------------------------------------------------------------------------- errors and references


def relative_errors(values: Float[NDArray, " T"], reference: Float[NDArray, " T"]) -> Float[NDArray, " T"]:
    """(E - E_ref) / E_ref, the denominator floored at 1e-3 of the largest reference (dark points)."""
    ref = np.asarray(reference, dtype=np.float64)
    floor = 1e-3 * float(np.max(np.abs(ref))) if ref.size else 1.0
    return (np.asarray(values, dtype=np.float64) - ref) / np.maximum(np.abs(ref), max(floor, 1e-300))


def _rms(rel: NDArray) -> float:
    return float(np.sqrt(np.mean(rel**2))) if rel.size else 0.0


def _max(rel: NDArray) -> float:
    return float(np.max(np.abs(rel))) if rel.size else 0.0


def sphere_reference(scene) -> tuple[Float[NDArray, " T"], str]:
    """Closed form at every target of a uniform closed polyhedron with point sources and no solids.

    E = sum_l I_l max(0, n . (s_l - p)) / |s_l - p|^3 + rho Phi / ((1 - rho) A): the
    indirect part is the flux balance of a closed enclosure of uniform
    reflectance, exact for the mean and uniform on a sphere.
    """
    from .export import sensor_targets
    from .scene import PointLight

    rhos = {scene.materials[m] for m in scene.room.face_materials}
    if len(rhos) != 1 or scene.solids or not all(isinstance(l, PointLight) for l in scene.lights):
        raise BenchError("sphere_reference: needs one reflectance, no solids and point sources only")
    rho = rhos.pop()
    _, p, n = sensor_targets(scene)
    direct = np.zeros(len(p))
    for light in scene.lights:
        d = light.position - p
        r = np.linalg.norm(d, axis=1)
        direct += light.intensity * np.maximum(np.einsum("ij,ij->i", n, d), 0.0) / r**3
    area = float(scene.room.polyhedron.face_areas().sum())
    phi = sum(l.flux() for l in scene.lights)
    return direct + rho * phi / ((1.0 - rho) * area), f"closed form: I cos/d^2 + rho Phi/((1-rho) A), A = {area:.4g} m^2"


def median_reference(finest: dict[str, NDArray]) -> tuple[NDArray, dict]:
    """Per-point median of the finest results of the systems, and their spread about it."""
    names = sorted(finest)
    stack = np.stack([np.asarray(finest[k], dtype=np.float64) for k in names])
    ref = np.median(stack, axis=0)
    spread = {f"{k} vs reference (RMS)": _rms(relative_errors(stack[i], ref)) for i, k in enumerate(names)}
    spread["max - min (RMS over points)"] = _rms((stack.max(axis=0) - stack.min(axis=0)) / np.maximum(np.abs(ref), 1e-3 * np.abs(ref).max()))
    return ref, spread


def time_at_error(points: Iterable[tuple[float, float]], error: float, *, monte_carlo: bool = True) -> tuple[float | None, str]:
    """Seconds a system needs to reach `error`, from its (error, seconds) ladder.

    Log-log interpolation on the lower envelope of the ladder (the best
    error reached by each time); below the cheapest point and past the
    finest one, a Monte Carlo peer is extrapolated as error ~ time^-1/2
    (flagged), a deterministic one is "not reached" past its finest.
    """
    pts = sorted((t, e) for e, t in points if t is not None and e is not None and e > 0 and t > 0)
    if not pts:
        return None, "no points"
    env, best = [], math.inf
    for t, e in pts:
        if e < best:
            env.append((t, e))
            best = e
    if env[0][1] <= error:
        t0, e0 = env[0]
        if monte_carlo:
            return t0 * (e0 / error) ** 2, "extrapolated below the cheapest setting"
        return t0, "reached by the cheapest setting (an upper bound)"
    for (t0, e0), (t1, e1) in zip(env, env[1:]):
        if e1 <= error < e0:
            f = (math.log(error) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return math.exp(math.log(t0) + f * (math.log(t1) - math.log(t0))), "interpolated"
    t1, e1 = env[-1]
    if monte_carlo:
        return t1 * (e1 / error) ** 2, "extrapolated past the finest setting"
    return None, "not reached"


def setting_for_error(ladder: Iterable[tuple[float, float]], error: float) -> tuple[int, str]:
    """The sample count (spp, -ad) a Monte Carlo peer needs for `error`, from its (setting, error) ladder.

    Error ~ setting^-1/2: from the dearest setting still above `error`,
    capped by the cheapest one that reaches it; past the finest, extrapolated.
    """
    pts = sorted((float(s), float(e)) for s, e in ladder if e is not None)
    if not pts:
        raise BenchError("setting_for_error: an empty ladder")
    reach = [(s, e) for s, e in pts if e <= error]
    if reach:
        hi = min(reach)[0]
        below = [(s, e) for s, e in pts if s < hi and e > error]
        if not below:
            return int(hi), "the cheapest setting reaches it"
        s0, e0 = max(below)
        return int(math.ceil(min(s0 * (e0 / error) ** 2, hi))), "interpolated as error ~ setting^-1/2"
    s0, e0 = max(pts)
    return int(math.ceil(s0 * (e0 / error) ** 2)), "extrapolated past the finest setting"


# ----------------------------------------------------------------------------- the bench


@dataclasses.dataclass
class Row:
    """One measured point: a system at one setting on one problem."""

    problem: str
    system: str
    settings: str
    points: int
    cold: float | None
    warm: float | None
    peak_mib: float | None
    lux: list = dataclasses.field(default_factory=list, repr=False)
    rms: float | None = None
    max: float | None = None
    extra: dict = dataclasses.field(default_factory=dict)

    def public(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("lux")
        return d


@dataclasses.dataclass
class Bench:
    """What one ``bench`` invocation measured, and where it writes."""

    out: str
    quick: bool = False
    rows: list[Row] = dataclasses.field(default_factory=list)
    references: dict = dataclasses.field(default_factory=dict)
    workloads: dict = dataclasses.field(default_factory=dict)
    targets: list = dataclasses.field(default_factory=list)
    tables: list = dataclasses.field(default_factory=list)
    notes: list = dataclasses.field(default_factory=list)
    sections: dict = dataclasses.field(default_factory=dict)
    peers: dict = dataclasses.field(default_factory=peers_available)

    def folder(self, *parts: str) -> str:
        path = os.path.join(self.out, "work", *parts)
        os.makedirs(path, exist_ok=True)
        return path

    def say(self, text: str) -> None:
        print(text)
        sys.stdout.flush()
        self.notes.append(text)

    def table(self, title: str, rows: list[dict], keys: Sequence[str] | None = None) -> None:
        self.tables.append((title, rows, keys))
        print(_markdown(title, rows, keys))
        sys.stdout.flush()


def _fmt(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        if x == 0.0:
            return "0"
        if abs(x) >= 1e4 or abs(x) < 1e-3:
            return f"{x:.3g}"
        return f"{x:.4g}"
    return str(x)


def _markdown(title: str, rows: list[dict], keys: Sequence[str] | None = None) -> str:
    lines = [f"\n## {title}\n"]
    if not rows:
        return "\n".join(lines + ["(nothing)"])
    keys = list(keys or rows[0])
    lines.append("| " + " | ".join(keys) + " |")
    lines.append("|" + "---|" * len(keys))
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(k)) for k in keys) + " |")
    return "\n".join(lines)


def _write_scene(bench: Bench, name: str, scene) -> str:
    path = os.path.join(bench.folder("scenes"), f"{name}.toml")
    with open(path, "w") as fh:
        fh.write(scene_toml(scene))
    return path


def _nishita_rows(bench: Bench, problem: str, path: str, npoints: int, widths: Sequence[float | None],
                  default_methods: Sequence, x64_list: Sequence[bool] = (True, False), warm: int = 1,
                  pick: NDArray | None = None, f32_widths: Sequence[float | None] | None = None) -> list[Row]:
    """nishita-jax at each width ("auto"), and every method of `default_methods` at the default width."""
    rows = []
    for x64 in x64_list:
        for w in (widths if x64 or f32_widths is None else f32_widths):
            methods = list(default_methods) if w is None else ["auto"]
            try:
                res = _spawn("nishita", {"scene": path, "width": w, "methods": methods, "warm": warm}, x64=x64)
            except BenchError as exc:
                bench.say(f"  nishita-jax {problem} w={w}: {exc}")
                continue
            for r in res["rows"]:
                lux = np.asarray(r["lux"])
                lux = lux[pick] if pick is not None else lux
                label = f"{'default ' if w is None else ''}w={r['width']:g} {'K=' + str(r['method']) if isinstance(r['method'], int) else r['method']} {'f64' if x64 else 'f32'}"
                rows.append(Row(problem, "nishita-jax" if x64 else "nishita-jax f32", label, npoints, r["cold"], r["warm"], res["peak_mib"],
                                lux.tolist(), extra={"width": r["width"], "method": r["method"], "bounces": r["bounces"], "result": r["result"],
                                                     "mesh_points": r["mesh_points"], "form_factors": r["form_factors"],
                                                     "prepare_cold": r["prepare_cold"], "stage_seconds": r["stage_seconds"],
                                                     "default": w is None, "x64": x64}))
            print(f"  {problem}: nishita-jax {'f64' if x64 else 'f32'} w={w}: cold {res['rows'][0]['cold']:.2f} s "
                  f"warm {res['rows'][0]['warm']:.2f} s ({res['rows'][0]['mesh_points']} mesh points)")
            sys.stdout.flush()
    return rows


def _radiance_rows(bench: Bench, problem: str, scene, npoints: int, ladder: Sequence[dict], repeats: int = 2,
                   long_run: float = 60.0) -> list[Row]:
    from .export import export_radiance

    if not bench.peers.get("radiance"):
        bench.say(f"  {problem}: Radiance is not installed, skipped")
        return []
    folder = bench.folder("radiance", problem)
    export_radiance(scene, folder)
    rows = []
    for settings in ladder:
        first = _spawn("radiance", {"folder": folder, "settings": settings, "repeats": 1})
        times = list(first["times"])
        if repeats > 1 and times[0] < long_run:
            times += _spawn("radiance", {"folder": folder, "settings": settings, "repeats": repeats - 1})["times"]
        label = " ".join(f"-{k} {v:g}" for k, v in settings.items())
        rows.append(Row(problem, "Radiance", label, npoints, times[0], min(times[1:]) if len(times) > 1 else None, first["peak_mib"],
                        first["lux"], extra={"settings": settings, "times": times}))
        print(f"  {problem}: Radiance {label}: {times[0]:.2f} s")
        sys.stdout.flush()
    return rows


def _mitsuba_rows(bench: Bench, problem: str, scene, npoints: int, ladder: Sequence[int], repeats: int = 2,
                  long_run: float = 30.0) -> list[Row]:
    from .export import export_mitsuba

    if not bench.peers.get("mitsuba"):
        bench.say(f"  {problem}: Mitsuba 3 is not installed, skipped")
        return []
    xml = os.path.join(bench.folder("mitsuba", problem), "scene.xml")
    export_mitsuba(scene, xml)
    rows = []
    for spp in ladder:
        res = _spawn("mitsuba", {"xml": xml, "spp": spp, "repeats": 1})
        times = list(res["times"])
        if repeats > 1 and times[0] < long_run:
            times += _spawn("mitsuba", {"xml": xml, "spp": spp, "repeats": repeats})["times"][1:]
        rows.append(Row(problem, "Mitsuba", f"spp {spp}", npoints, times[0], min(times[1:]) if len(times) > 1 else None,
                        res["peak_mib"], res["lux"], extra={"spp": spp, "times": times, "variant": "scalar_rgb"}))
        print(f"  {problem}: Mitsuba spp {spp}: {times[0]:.2f} s")
        sys.stdout.flush()
    return rows


def _finest(rows: list[Row], system: str) -> Row | None:
    """The most expensive setting of a system (by its warm, else cold, time)."""
    mine = [r for r in rows if r.system == system and r.lux]
    if system == "nishita-jax":
        mine = [r for r in mine if r.extra.get("method") == "auto"]
    if not mine:
        return None
    if system == "nishita-jax":
        return min(mine, key=lambda r: r.extra["width"])
    if system == "Mitsuba":
        return max(mine, key=lambda r: r.extra["spp"])
    return max((r for r in mine if r.extra["settings"].get("aa", 0) == 0 and "lw" not in r.extra["settings"]),
               key=lambda r: r.extra["settings"]["ad"], default=None)


def _score(bench: Bench, problem: str, rows: list[Row], reference: NDArray, mask: NDArray | None = None) -> None:
    for r in rows:
        v = np.asarray(r.lux, dtype=np.float64)
        ref = reference
        if mask is not None:
            v, ref = v[mask], ref[mask]
        rel = relative_errors(v, ref)
        r.rms, r.max = _rms(rel), _max(rel)
    bench.rows.extend(rows)


# ----------------------------------------------------------------------------- peers suite


def _peer_scenes(quick: bool) -> list[tuple[str, Any, tuple[str, ...], str]]:
    """(problem name, scene to compare on, sensors left out, what was changed) of the peers suite."""
    out = []
    if not quick:
        closed = _example("closed-room")
        out.append(("closed-room", closed, (), "as shipped: 3 sensors and the 8 x 6 workplane grid"))
        sphere = with_centroid_sensors(_example("integrating-sphere"), every=8)
        out.append(("integrating-sphere", sphere, (), "as shipped, plus a sensor at the centroid of every 8th face"))
    names = ("computer-room",) if quick else ("computer-room", "computer-room-day")
    for name in names:
        shipped = _example(name)
        scene, dropped = peer_compatible(dataclasses.replace(shipped, grids=(), camera=None))
        out.append((name, scene, dropped, "peer-compatible copy (sources lying on faces moved 1e-4 of the scene off them, "
                    "black behind), its sensors only" + (f"; left out: {', '.join(dropped)}" if dropped else "")))
    return out


def _ladders(quick: bool, problem: str) -> dict:
    rooms = problem.startswith("computer-room")
    if quick:
        return {"widths": [0.8 if not rooms else 0.6, None], "methods": [1, "auto"], "x64": (True, False), "f32_widths": [None],
                "radiance": [{"ab": 8, "ad": 128, "aa": 0}], "mitsuba": [1024]}
    widths = {"closed-room": [0.8, 0.5, 0.35, 0.25, None, 0.1, 0.08],
              "integrating-sphere": [0.6, 0.45, None, 0.25, 0.15, 0.1]}.get(problem, [0.6, 0.45, None, 0.2, 0.15, 0.12])
    return {"widths": widths, "methods": [1, 2, 3, 4, 5, 6, 7, 8, "auto", "solve"], "x64": (True, False),
            # -lw 1e-3 ends paths ten times sooner than the exporter's 1e-4: several
            # times faster, and biased low by the deep bounces it drops
            "radiance": [{"ab": 8, "ad": ad, "aa": 0} for ad in (128, 256, 512, 1024, 2048, 4096)]
                        + [{"ab": 8, "ad": ad, "aa": 0, "lw": 1e-3} for ad in (256, 1024, 4096)] + [{"ab": 8, "ad": 1024, "aa": 0.2}],
            "mitsuba": [256, 1024, 4096, 16384, 65536, 262144]}


def suite_peers(bench: Bench, only: Sequence[str] | None = None) -> None:
    from .export import sensor_targets

    for problem, scene, dropped, how in _peer_scenes(bench.quick):
        if only is not None and problem not in only:
            continue
        if problem in bench.references:
            continue
        print(f"\n# peers: {problem} (load {_load()})")
        lad = _ladders(bench.quick, problem)
        path = _write_scene(bench, problem, scene)
        n = len(sensor_targets(scene)[0])
        rows = _nishita_rows(bench, problem, path, n, lad["widths"], lad["methods"], lad["x64"], f32_widths=lad.get("f32_widths"))
        rows += _radiance_rows(bench, problem, scene, n, lad["radiance"], repeats=1 if bench.quick else 2)
        rows += _mitsuba_rows(bench, problem, scene, n, lad["mitsuba"], repeats=1 if bench.quick else 2)
        info: dict[str, Any] = {"scene": how, "points": n}
        if problem == "integrating-sphere":
            ref, kind = sphere_reference(scene)
            info["reference"] = kind
            finest = {s: _finest(rows, s) for s in ("nishita-jax", "Radiance", "Mitsuba")}
            info["spread"] = {f"{s} finest ({r.settings}) vs closed form (RMS)": _rms(relative_errors(r.lux, ref))
                              for s, r in finest.items() if r is not None}
        else:
            finest = {s: _finest(rows, s) for s in ("nishita-jax", "Radiance", "Mitsuba")}
            finest = {s: r for s, r in finest.items() if r is not None}
            if len(finest) < 2:
                nj = finest.get("nishita-jax")
                if nj is None:
                    bench.say(f"  {problem}: no result to compare against")
                    continue
                ref, info["reference"], info["spread"] = np.asarray(nj.lux), f"nishita-jax {nj.settings} alone (no peer ran)", {}
            else:
                ref, spread = median_reference({f"{s} ({r.settings})": np.asarray(r.lux) for s, r in finest.items()})
                info["reference"] = "per-point median of " + ", ".join(f"{s} {r.settings}" for s, r in finest.items())
                info["spread"] = spread
        if problem == "closed-room":
            info["flux_balance"] = _flux_balance_rows(scene, [r for r in rows if r.system == "nishita-jax" and r.extra.get("method") == "auto"])
        if problem.startswith("computer-room") and not bench.quick:
            info["shipped_scene_mismatch"] = _shipped_mismatch(bench, problem, scene, ref)
        _score(bench, problem, rows, ref)
        info["lux"] = ref.tolist()
        bench.references[problem] = info
        print(f"  reference: {info['reference']}")
        for k, v in info.get("spread", {}).items():
            print(f"    {k}: {v:.3%}")
        if dropped:
            print(f"  left out: {', '.join(dropped)}")


def _flux_balance_rows(scene, rows: list[Row]) -> list[dict]:
    """Absorbed over emitted flux at each width of the closed room (exact: 1), in-process."""
    emitted = sum(l.flux() for l in scene.lights)
    out = []
    for w in sorted({r.extra["width"] for r in rows}, reverse=True):
        r = evaluate(prepare(scene, width=w))
        mesh = r.prepared.mesh
        mean_ind = float(np.sum(r.mesh_indirect * mesh.area) / np.sum(mesh.area))
        rho_u = float(next(iter(scene.materials.values())))
        closed = rho_u * emitted / ((1 - rho_u) * float(np.sum(mesh.area)))
        out.append({"width": w, "mesh_points": r.mesh_points, "absorbed/emitted - 1": absorbed_flux(r) / emitted - 1.0,
                    "mean indirect / (rho Phi/((1-rho)A)) - 1": mean_ind / closed - 1.0})
    return out


def _shipped_mismatch(bench: Bench, problem: str, compat, reference: NDArray) -> dict:
    """How far the peers are from nishita-jax on the shipped scene (no peer_compatible change)."""
    from .export import export_mitsuba, export_radiance, sensor_targets

    shipped = dataclasses.replace(_example(problem), grids=(), camera=None)
    names = sensor_targets(shipped)[0]
    keep = np.array([nm in set(sensor_targets(compat)[0]) for nm in names])
    nj = evaluate(prepare(shipped, width=0.15)).sensor_total
    out = {"nishita-jax w=0.15 on the shipped scene vs the compatible reference (RMS)": _rms(relative_errors(nj[keep], reference))}
    if bench.peers.get("radiance"):
        folder = bench.folder("radiance", problem + "-shipped")
        export_radiance(shipped, folder)
        lux = np.asarray(_spawn("radiance", {"folder": folder, "settings": {"ab": 8, "ad": 1024, "aa": 0}})["lux"])
        out["Radiance -ad 1024 on the shipped scene vs nishita-jax (mean rel)"] = float(np.mean(relative_errors(lux, nj)))
    if bench.peers.get("mitsuba"):
        xml = os.path.join(bench.folder("mitsuba", problem + "-shipped"), "scene.xml")
        export_mitsuba(shipped, xml)
        lux = np.asarray(_spawn("mitsuba", {"xml": xml, "spp": 65536})["lux"])
        out["Mitsuba spp 65536 on the shipped scene vs nishita-jax (mean rel)"] = float(np.mean(relative_errors(lux, nj)))
    return out


# ----------------------------------------------------------------------------- workloads


def _system_points(bench: Bench, problem: str, system: str, time_key: str = "cold") -> list[tuple[float, float]]:
    """(RMS error, seconds) of a system's ladder; every Radiance run is a fresh process, so its best run counts."""
    def seconds(r: Row) -> float | None:
        if system == "Radiance":
            return _best_time(r)
        value = getattr(r, time_key)
        return value if value is not None else r.cold

    return [(r.rms, seconds(r)) for r in bench.rows
            if r.problem == problem and r.system == system and r.rms is not None
            and not (system == "Radiance" and r.extra.get("settings", {}).get("aa", 0) != 0)
            and not (system == "nishita-jax" and r.extra.get("method") != "auto")]


def _best_time(r: Row) -> float | None:
    ts = [t for t in (r.cold, r.warm) if t is not None]
    return min(ts) if ts else None


def suite_w1(bench: Bench) -> None:
    """W1: the computer room's sensors from the command line, cold."""
    suite_peers(bench, only=("computer-room",))
    ref = bench.references.get("computer-room")
    if ref is None:
        bench.say("W1: no reference for the computer room")
        return
    print(f"\n# W1 meter readings (load {_load()})")
    compat, _ = peer_compatible(dataclasses.replace(_example("computer-room"), grids=(), camera=None))
    path = _write_scene(bench, "w1-computer-room", compat)
    out_json = os.path.join(bench.folder("w1"), "solve.json")
    repeats = 1 if bench.quick else 3

    def cli(cache: str) -> tuple[float, dict]:
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "nishita_jax.cli", "solve", path, "--json", out_json],
                              env={**os.environ, "NISHITA_JAX_CACHE": cache, "NISHITA_JAX_X64": "1"}, capture_output=True, text=True)
        seconds = time.perf_counter() - t0
        if proc.returncode != 0:
            raise BenchError(f"nishita-jax solve failed: {proc.stderr[-1500:]}")
        with open(out_json) as fh:
            return seconds, json.load(fh)

    empty = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory(prefix="nj-cache-") as cache:
            empty.append(cli(cache))
    warm_cache = bench.folder("w1", "jax-cache")
    cli(warm_cache)  # fills the compilation cache
    warmed = [cli(warm_cache) for _ in range(repeats)]
    summary = warmed[0][1]
    lux = np.array([s["total"] for s in summary["sensors"]])
    rel = relative_errors(lux, np.asarray(ref["lux"]))
    err = _rms(rel)
    t_empty = min(t for t, _ in empty)
    t_warm = min(t for t, _ in warmed)
    rad, how = time_at_error(_system_points(bench, "computer-room", "Radiance"), err)
    mit, how_m = time_at_error(_system_points(bench, "computer-room", "Mitsuba", "cold"), err)
    stage = summary["seconds"]
    w1 = {"rms": err, "max": _max(rel), "mesh_points": summary["mesh_points"], "bounces": summary["bounces"],
          "cold_empty_cache_s": t_empty, "cold_warm_cache_s": t_warm, "all_empty": [t for t, _ in empty], "all_warm": [t for t, _ in warmed],
          "stage_seconds": stage, "radiance_s_at_same_error": rad, "radiance_how": how, "mitsuba_s_at_same_error": mit, "mitsuba_how": how_m}
    bench.workloads["W1"] = w1
    bench.table("W1 meter readings: the computer room's 32 sensors, `python -m nishita_jax.cli solve` (best of %d)" % repeats, [
        {"system": "nishita-jax default", "settings": f"w={summary['mesh_width']:g} auto ({summary['mesh_points']} points, {summary['bounces']} bounces)",
         "cold s (empty JAX cache)": t_empty, "cold s (warm JAX cache)": t_warm, "RMS rel": err, "max rel": _max(rel)},
        {"system": "Radiance", "settings": f"-ab 8 -aa 0 at the same RMS ({how})", "cold s (empty JAX cache)": rad, "cold s (warm JAX cache)": rad,
         "RMS rel": err, "max rel": None},
        {"system": "Mitsuba", "settings": f"at the same RMS ({how_m})", "cold s (empty JAX cache)": mit, "cold s (warm JAX cache)": mit,
         "RMS rel": err, "max rel": None},
    ])
    inside = sum(v for k, v in stage.items() if k != "total")
    bench.say(f"W1: stages inside the run {', '.join(f'{k} {v:.2f} s' for k, v in stage.items() if k != 'total')} (sum {inside:.2f} s); "
              f"outside them (Python start, importing JAX and the package, reading, compiling) {t_warm - inside:.2f} s with the "
              f"compilation cache warm, {t_empty - inside:.2f} s with it empty")
    for label, t in (("empty JAX cache", t_empty), ("warm JAX cache", t_warm)):
        ok = err <= 0.01 and rad is not None and t <= 2.0 * rad
        _target(bench, "W1", f"default reaches <= 1 % RMS in a cold wall time <= 2x Radiance's at that error ({label})", ok,
                f"RMS {err:.3%}; cold {t:.2f} s vs Radiance {_fmt(rad)} s ({how}): {t / rad if rad else math.inf:.2f}x (limit 2x)")


def _target(bench: Bench, workload: str, what: str, ok: bool | None, numbers: str) -> None:
    bench.targets.append({"workload": workload, "target": what, "met": ok, "numbers": numbers})
    print(f"  target {workload}: {what}: {'MET' if ok else ('NOT MET' if ok is not None else 'stated')} -- {numbers}")


def _w2_scene(bench: Bench):
    compat, _ = peer_compatible(dataclasses.replace(_example("computer-room"), camera=None))
    return surface_grid_scene(compat, spacing=0.1, workplane=0.25, height=0.8)


def suite_w2(bench: Bench, subset: int = 200, widths: Sequence[float | None] = (0.45, 0.3, None, 0.2, 0.15, 0.12),
             rad_ads: Sequence[int] = (256, 1024, 4096), mit_spps: Sequence[int] = (1024, 16384, 262144)) -> None:
    """W2: calculation surfaces, tens of thousands of points."""
    from .export import sensor_targets

    print(f"\n# W2 calculation surfaces (load {_load()})")
    scene = _w2_scene(bench)
    names, pts, nrm = sensor_targets(scene)
    total = len(pts)
    # points inside solids, and points behind a source that peer_compatible moved off its face
    # (the peers' meters would look through the source), are solved but not compared
    valid = ~_inside_solids(scene, pts, nrm) & ~_behind_sources(scene, pts)
    rng = np.random.default_rng(7)
    pick = np.sort(rng.choice(np.flatnonzero(valid), size=min(subset, int(valid.sum())), replace=False))
    path = _write_scene(bench, "w2-surfaces", scene)
    sub = points_scene(scene, pts[pick], nrm[pick])
    print(f"  {total} points ({int(valid.sum())} outside solids), {len(scene.grids)} grids; peers on {len(pick)} of them")
    rows = _nishita_rows(bench, "W2", path, total, list(widths), ["auto"], (True,), warm=1, pick=pick)
    one = points_scene(scene, pts[pick[:1]], nrm[pick[:1]])
    peer_rows = []
    rad_ladder = [{"ab": 8, "ad": ad, "aa": 0} for ad in rad_ads] + [{"ab": 8, "ad": ad, "aa": 0, "lw": 1e-3} for ad in rad_ads[:2]]
    mit_ladder = list(mit_spps)
    if bench.peers.get("radiance"):
        fixed = _radiance_rows(bench, "W2-one", one, 1, rad_ladder[:1], repeats=1)
        peer_rows += _extrapolate(_radiance_rows(bench, "W2", sub, len(pick), rad_ladder, repeats=1), fixed[0].cold if fixed else 0.0, total)
    if bench.peers.get("mitsuba"):
        fixed = _mitsuba_rows(bench, "W2-one", one, 1, mit_ladder[:1], repeats=1)
        peer_rows += _extrapolate(_mitsuba_rows(bench, "W2", sub, len(pick), mit_ladder, repeats=1), fixed[0].cold if fixed else 0.0, total)
    finest = {s: _finest(rows + peer_rows, s) for s in ("nishita-jax", "Radiance", "Mitsuba")}
    finest = {s: r for s, r in finest.items() if r is not None}
    ref, spread = median_reference({f"{s} ({r.settings})": np.asarray(r.lux) for s, r in finest.items()})
    bench.references["W2"] = {"scene": f"peer-compatible computer room, {total} grid points", "points": int(len(pick)),
                              "reference": "per-point median of " + ", ".join(f"{s} {r.settings}" for s, r in finest.items()),
                              "spread": spread, "lux": ref.tolist()}
    _score(bench, "W2", rows + peer_rows, ref)
    w2: dict[str, Any] = {"points": total, "subset": int(len(pick)), "spread": spread}
    for level in (0.01, 0.003):
        nj, how = time_at_error(_system_points(bench, "W2", "nishita-jax"), level, monte_carlo=False)
        peers = {s: time_at_error(_system_points(bench, "W2", s), level) for s in ("Radiance", "Mitsuba")}
        peers = {s: v for s, v in peers.items() if v[0] is not None}
        faster = min(peers.items(), key=lambda kv: kv[1][0]) if peers else None
        ratio = faster[1][0] / nj if (faster and nj) else None
        w2[f"{level:.1%}"] = {"nishita-jax_s": nj, "how": how, "peers": peers, "ratio": ratio}
        _target(bench, "W2", f"at {level:.1%} RMS at least 30x faster than the faster peer", (ratio is not None and ratio >= 30) if nj else False,
                f"nishita-jax {_fmt(nj)} s ({how}) vs {faster[0] if faster else '-'} {_fmt(faster[1][0]) if faster else '-'} s "
                f"({faster[1][1] if faster else '-'}, extrapolated to {total} points): {_fmt(ratio)}x (spread of the reference {spread['max - min (RMS over points)']:.2%})")
        if nj is None or (ratio is not None and ratio < 30):
            near = min((r for r in rows if r.rms is not None), key=lambda r: abs(math.log(max(r.rms, 1e-12) / level)))
            bench.say(f"  W2 at {level:.1%}: where the time goes at {near.settings} (RMS {near.rms:.2%}): "
                      + ", ".join(f"{k} {v:.2f} s" for k, v in near.extra["stage_seconds"].items()))
    bench.workloads["W2"] = w2


def _extrapolate(rows: list[Row], fixed: float, total: int) -> list[Row]:
    """Peer times on a subset of points, stretched to `total` points: fixed + per point x total."""
    for r in rows:
        r.extra["measured_cold"], r.extra["subset"] = r.cold, r.points
        per_point = max(r.cold - fixed, 0.0) / max(r.points - 1, 1)
        r.cold = fixed + per_point * (total - 1)
        if r.warm is not None:
            r.warm = fixed + max(r.warm - fixed, 0.0) / max(r.points - 1, 1) * (total - 1)
        r.settings += f" (x{total / r.points:.0f} extrapolated)"
        r.points = total
    return rows


def _camera_points(scene) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Pixel-centre rays of the camera and what they hit: (origins, directions, hit points, normals), H*W each."""
    from .render import camera_rays, cast_rays

    o, d = camera_rays(scene.camera, 1)
    hit = cast_rays(scene.surfaces, o, d)
    return o, d, hit.point, hit.normal


def suite_w3(bench: Bench, subset: int = 200, widths: Sequence[float | None] = (None, 0.15), finest_width: float = 0.12,
             mit_spps: Sequence[int] = (4, 16, 64, 256), mit_points_spp: int = 131072, rad_ads: Sequence[int] = (128, 512, 2048)) -> None:
    """W3: the camera view at 640 x 480, all three systems."""
    from .export import export_mitsuba, export_radiance
    from .mesh import default_width

    print(f"\n# W3 a picture (load {_load()})")
    shipped = _example("computer-room")
    compat, _ = peer_compatible(dataclasses.replace(shipped, grids=()))
    compat = dataclasses.replace(compat, sensors=(), camera=shipped.camera)
    cam = shipped.camera
    h, w = int(cam.height), int(cam.width)
    path = _write_scene(bench, "w3-picture", compat)
    folder = bench.folder("w3")
    rows = []
    pics = {}
    for width in widths:
        image = os.path.join(folder, f"nishita-{width}.npz")
        res = _spawn("render", {"scene": path, "width": width, "image": image, "repeats": 2})
        pics[width] = np.load(image)
        label = f"{'default w=' + format(default_width(compat), 'g') if width is None else f'w={width:g}'} samples {cam.samples}"
        rows.append(Row("W3", "nishita-jax", label, h * w, res["import"] + res["times"][0], min(res["times"][1:]), res["peak_mib"], extra={"width": width}))
        print(f"  W3: nishita-jax {label}: cold {rows[-1].cold:.2f} s, warm {rows[-1].warm:.2f} s")
    pic = pics[None]
    lum, ill, face = pic["luminance"], pic["illuminance"], pic["face_id"]
    ratio = np.where(ill > 0, np.pi * lum / np.where(ill > 0, ill, 1.0), -1.0)
    good = (face >= 0) & (ill > 0)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            good &= np.roll(np.roll(face, di, 0), dj, 1) == face
            good &= np.abs(np.roll(np.roll(ratio, di, 0), dj, 1) - ratio) <= 1e-9
    good[[0, -1], :] = False
    good[:, [0, -1]] = False
    good &= (ratio > 0) & (ratio < 1)  # a pixel that sees a source has L > rho E / pi
    rng = np.random.default_rng(11)
    pick = np.sort(rng.choice(np.flatnonzero(good.ravel()), size=min(subset, int(good.sum())), replace=False))
    o, d, hp, hn = _camera_points(compat)
    rho = ratio.ravel()[pick]
    pts_scene = points_scene(compat, hp[pick], hn[pick])
    pts_path = _write_scene(bench, "w3-points", pts_scene)
    print(f"  {int(good.sum())} interior pixels of {h * w}; errors on {len(pick)} of them")
    # E at the pixels' points from the three systems' finest settings -> the reference luminance
    finest = {}
    nj = _spawn("nishita", {"scene": pts_path, "width": finest_width, "methods": ["auto"], "warm": 0})
    finest[f"nishita-jax w={finest_width:g}"] = rho * np.asarray(nj["rows"][0]["lux"]) / np.pi
    ray_file = os.path.join(folder, "rays.txt")
    np.savetxt(ray_file, np.hstack([o[pick], d[pick]]), fmt="%.17g")
    if bench.peers.get("mitsuba"):
        xml = os.path.join(bench.folder("w3", "mitsuba-points"), "scene.xml")
        export_mitsuba(pts_scene, xml)
        finest[f"Mitsuba spp {mit_points_spp}"] = rho * np.asarray(_spawn("mitsuba", {"xml": xml, "spp": mit_points_spp})["lux"]) / np.pi
        cam_xml = _mitsuba_camera_xml(compat, bench.folder("w3", "mitsuba-camera"))
        variant = _mitsuba_image_variant()
        for spp in mit_spps:
            image = os.path.join(folder, f"mitsuba-{spp}.npy")
            res = _spawn("mitsuba_image", {"xml": cam_xml, "spp": spp, "variant": variant, "image": image, "repeats": 2 if spp <= 16 else 1},
                         env=_llvm_env())
            img = np.load(image)
            rows.append(Row("W3", "Mitsuba", f"spp {spp} ({variant})", h * w, res["times"][0], min(res["times"][1:]) if len(res["times"]) > 1 else None,
                            res["peak_mib"], img.ravel()[pick].tolist(), extra={"spp": spp, "variant": variant}))
            print(f"  W3: Mitsuba spp {spp}: {res['times'][0]:.2f} s")
    if bench.peers.get("radiance"):
        rfolder = bench.folder("w3", "radiance")
        export_radiance(dataclasses.replace(compat, camera=None), rfolder)
        shutil.copyfile(ray_file, os.path.join(rfolder, "rays.txt"))
        np.savetxt(os.path.join(rfolder, "one.txt"), np.hstack([o[pick[:1]], d[pick[:1]]]), fmt="%.17g")
        for ad in rad_ads:
            settings = {"ab": 8, "ad": ad, "aa": 0}
            one = _spawn("radiance_rays", {"folder": rfolder, "rays": "one.txt", "settings": settings})
            res = _spawn("radiance_rays", {"folder": rfolder, "rays": "rays.txt", "settings": settings})
            row = Row("W3", "Radiance", f"rtrace -ab 8 -ad {ad} -aa 0", len(pick), res["times"][0], None, res["peak_mib"], res["lux"],
                      extra={"settings": settings})
            rows += _extrapolate([row], one["times"][0], h * w)
            print(f"  W3: Radiance -ad {ad}: {res['times'][0]:.2f} s on {len(pick)} rays")
        finest[f"Radiance rtrace -ad {rad_ads[-1]}"] = np.asarray(rows[-1].lux)
    ref, spread = median_reference(finest)
    bench.references["W3"] = {"scene": "peer-compatible computer room, camera view 640 x 480", "points": int(len(pick)),
                              "reference": "luminance rho E / pi at interior pixels, E the per-point median of " + ", ".join(finest),
                              "spread": spread, "lux": ref.tolist()}
    for r in rows:
        if r.system == "nishita-jax":
            p = pics[r.extra["width"]]
            r.lux = p["luminance"].ravel()[pick].tolist()
    _score(bench, "W3", rows, ref)
    bench.workloads["W3"] = {"pixels": h * w, "interior_pixels": int(good.sum()), "subset": int(len(pick)), "spread": spread,
                             "rows": [r.public() for r in rows]}
    for r in rows:
        _target(bench, "W3", f"{r.system} {r.settings}", None, f"cold {_fmt(r.cold)} s, warm {_fmt(r.warm)} s, RMS {_fmt(r.rms)}, max {_fmt(r.max)}")


def _mitsuba_camera_xml(scene, folder: str) -> str:
    """The scene exported for Mitsuba with a perspective sensor of its camera in place of point sensors."""
    from .export import export_mitsuba

    xml = os.path.join(folder, "camera.xml")
    export_mitsuba(dataclasses.replace(scene, sensors=(), grids=(), camera=None), xml)
    cam = scene.camera

    def v(a) -> str:
        return ", ".join(repr(float(x)) for x in a)

    sensor = (f'  <sensor type="perspective"><float name="fov" value="{float(cam.fov)!r}"/><string name="fov_axis" value="x"/>'
              f'<transform name="to_world"><lookat origin="{v(cam.eye)}" target="{v(cam.target)}" up="{v(cam.up)}"/></transform>'
              '<sampler type="independent"><integer name="sample_count" value="4"/></sampler>'
              f'<film type="hdrfilm"><integer name="width" value="{int(cam.width)}"/><integer name="height" value="{int(cam.height)}"/>'
              '<string name="pixel_format" value="rgb"/><rfilter type="box"/></film></sensor>\n</scene>')
    with open(xml) as fh:
        text = fh.read()
    with open(xml, "w") as fh:
        fh.write(text.replace("</scene>", sensor))
    return xml


def _level(r: Row, key: str) -> int:
    return int(r.extra["settings"]["ad"] if key == "ad" else r.extra["spp"])


def _cheapest_setting(cands: list[Row], key: str, err: float) -> tuple[int, str, Row]:
    """(samples, how, a row of its family): the cheapest setting of a peer expected to reach `err`.

    A family shares every setting but the sample count (Radiance's -lw makes
    two); within one, error ~ samples^-1/2 (`setting_for_error`) and time ~
    samples, scaled from the nearest rung measured.
    """
    families: dict[tuple, list[Row]] = {}
    for r in cands:
        rest = tuple(sorted((k, v) for k, v in r.extra.get("settings", {}).items() if k != "ad"))
        families.setdefault(rest, []).append(r)
    best = None
    for rows in families.values():
        level, how = setting_for_error([(_level(r, key), r.rms) for r in rows], err)
        near = min(rows, key=lambda r: abs(math.log(_level(r, key) / level)))
        t = (_best_time(near) or math.inf) * level / _level(near, key)
        if best is None or t < best[0]:
            best = (t, level, how, near)
    return best[1], best[2], best[3]


def suite_w4(bench: Bench, evaluations: int = 50) -> None:
    """W4: a fit's inner loop, W1 with changed reflectances, 50 times in one process."""
    from .export import export_mitsuba, export_radiance, run_mitsuba, run_radiance

    suite_peers(bench, only=("computer-room",))
    print(f"\n# W4 a fit (load {_load()})")
    compat, _ = peer_compatible(dataclasses.replace(_example("computer-room"), grids=(), camera=None))
    path = _write_scene(bench, "w4-computer-room", compat)
    rng = np.random.default_rng(3)
    free = [m for m in compat.materials if compat.materials[m] > 0]
    sets = [{m: float(np.clip(compat.materials[m] * rng.uniform(0.8, 1.2), 0.01, 0.95)) for m in free} for _ in range(evaluations)]
    # a fit may store the form factors in float32 (prepare(scene, dtype=jnp.float32)):
    # half the bytes of the memory-bound bounces; both are measured, the target is read on it
    res64 = _spawn("w4", {"scene": path, "reflectances": sets})
    res64w = _spawn("w4", {"scene": path, "reflectances": sets, "warm_start": True})
    res = _spawn("w4", {"scene": path, "reflectances": sets, "float32": True, "warm_start": True})
    lux32, lux64 = np.asarray(res["lux"]), np.asarray(res64["lux"])
    f32_vs_f64 = float(np.max(np.abs(lux32 - lux64) / np.maximum(np.abs(lux64), 1e-300)))
    times = np.asarray(res["times"])
    after = times[1:]
    after64 = np.asarray(res64["times"])[1:]
    w1 = bench.workloads.get("W1", {})
    err = w1.get("rms")
    if err is None:
        nj = [r for r in bench.rows if r.problem == "computer-room" and r.system == "nishita-jax" and r.extra.get("default") and r.extra.get("method") == "auto"]
        err = nj[0].rms if nj else 0.01
    peers = {}
    for system in ("Radiance", "Mitsuba"):
        cands = [r for r in bench.rows if r.problem == "computer-room" and r.system == system and r.rms is not None
                 and not r.extra.get("settings", {}).get("aa")]
        if not cands:
            continue
        key = "ad" if system == "Radiance" else "spp"
        level, how, base = _cheapest_setting(cands, key, err)
        times_p = []
        for k in range(3):
            changed = compat.with_reflectances(sets[k])
            # a fit re-writes the scene and re-runs the peer; Mitsuba stays imported between runs
            t0 = time.perf_counter()
            if system == "Radiance":
                folder = bench.folder("w4", f"radiance-{k}")
                export_radiance(changed, folder)
                run_radiance(folder, **{**base.extra["settings"], "ad": level})
            else:
                xml = os.path.join(bench.folder("w4", f"mitsuba-{k}"), "scene.xml")
                export_mitsuba(changed, xml)
                run_mitsuba(xml, level)
            times_p.append(time.perf_counter() - t0)
        label = " ".join(f"-{k} {v:g}" for k, v in {**base.extra["settings"], "ad": level}.items()) if system == "Radiance" else f"spp {level}"
        peers[system] = {"settings": f"{label} ({how})", key: level, "runs": times_p,
                         "per_run": float(np.median(times_p)), "fifty_runs_extrapolated": 50 * float(np.median(times_p))}
    faster = min(peers.items(), key=lambda kv: kv[1]["per_run"]) if peers else None
    w4 = {"prepare_s": res["prepare"], "first_s": float(times[0]), "after_first_median_s": float(np.median(after)),
          "after_first_max_s": float(after.max()), "total_s": float(res["prepare"] + times.sum()), "check_rel": res["check_rel"],
          "peers": peers, "stage_seconds": res["seconds"], "operator": "float32", "float32_vs_float64_max_rel": f32_vs_f64,
          "float64": {"prepare_s": res64["prepare"], "first_s": float(res64["times"][0]), "after_first_median_s": float(np.median(after64)),
                      "after_first_max_s": float(after64.max()), "total_s": float(res64["prepare"] + np.sum(res64["times"]))}}
    bench.workloads["W4"] = w4
    table = [{"system": "nishita-jax", "settings": f"prepare once, evaluate 50x, G in {name}", "per evaluation s (after the first)": float(np.median(a)),
              "slowest after the first s": float(a.max()), "first s": float(r["times"][0]), "prepare s": r["prepare"],
              "50 evaluations s": float(r["prepare"] + np.sum(r["times"]))}
             for name, r, a in (("float64", res64, after64), ("float64, warm start", res64w, np.asarray(res64w["times"])[1:]),
                                ("float32, warm start", res, after))]
    for s, p in peers.items():
        table.append({"system": s, "settings": p["settings"],
                      "per evaluation s (after the first)": p["per_run"], "slowest after the first s": max(p["runs"]),
                      "first s": p["runs"][0], "prepare s": None, "50 evaluations s": p["fifty_runs_extrapolated"]})
    bench.table(f"W4 a fit: 50 evaluations with changed reflectances (peers: 50 runs extrapolated from 3 timed re-runs at the setting "
                f"that reaches nishita-jax's W1 RMS {err:.2%})", table)
    bench.say(f"W4: the reused answer against a fresh prepare + evaluate (float64, cold series): {res64['check_rel']:.1e} (float64), "
              f"{res64w['check_rel']:.1e} (float64, warm start), {res['check_rel']:.1e} (float32, warm start); float32 warm against "
              f"float64 cold, all 50 x {lux64.shape[1]} sensor totals: {f32_vs_f64:.1e} (max relative; the series stops at rtol 1e-3)")
    b = float(np.median(res["bounces"]))
    bench.say(f"W4: where an evaluation's time goes: {b:g} bounces (median) of the {res['form_factors']} form factors of "
              f"{res['mesh_points']} mesh points, {np.median(after) / max(b, 1.0) * 1e3:.2f} ms a bounce "
              f"(one matrix-vector product, memory-bound), plus the sensors; prepare (not repeated): "
              + ", ".join(f"{k} {v:.2f} s" for k, v in res["seconds"].items()))
    if faster:
        ratio = faster[1]["per_run"] / float(after.max())
        _target(bench, "W4", "each re-evaluation after the first >= 100x faster than re-running the faster peer", ratio >= 100,
                f"G in float32, warm start: slowest re-evaluation {after.max():.4f} s (median {np.median(after):.4f} s) vs {faster[0]} "
                f"{faster[1]['per_run']:.3f} s per run: {ratio:.0f}x (G in float64: slowest {after64.max():.4f} s, "
                f"{faster[1]['per_run'] / float(after64.max()):.0f}x)")


# ----------------------------------------------------------------------------- skips


def suite_skips(bench: Bench) -> None:
    """What each stage skipped and what that saved, per shipped scene."""
    print(f"\n# skips (load {_load()})")
    names = ("computer-room",) if bench.quick else ("computer-room", "computer-room-day", "closed-room", "integrating-sphere", "empty-room")
    rows = []
    for name in names:
        scene = _example(name)
        prepared = prepare(scene)
        r = evaluate(prepared)  # compiles
        t_eval = []
        for k in range(3):
            t0 = time.perf_counter()
            evaluate(prepared, reflectance={m: 0.9 * v for m, v in scene.materials.items()})
            t_eval.append(time.perf_counter() - t0)
        sk = r.summary()["skipped"]
        mesh, vis, ff = sk.get("mesh", {}), sk.get("visibility", {}), sk.get("form_factors", {})
        dm, dt = sk.get("direct", {}).get("mesh", {}), sk.get("direct", {}).get("targets", {})
        pairs = vis.get("pairs_total") or 0
        tested = vis.get("pairs_tested") or 0
        t_prep = sum(prepared.seconds.values())
        max_b = getattr(_method("auto", scene), "max_bounces", None)
        rows.append({
            "scene": name,
            "faces without points (dark+covered / all)": f"{len(mesh.get('faces_dark', []))}+{len(mesh.get('faces_covered', []))} / {mesh.get('global_faces')}",
            "area skipped m^2 (covered, dark)": f"{mesh.get('area_covered', 0):.2f}, {mesh.get('area_dark', 0):.2f}",
            "nodes dropped / examined": f"{mesh.get('nodes_off_face', 0) + mesh.get('nodes_dark', 0) + mesh.get('nodes_covered', 0)} / {mesh.get('nodes')}",
            "shadow pair tests culled": ("never needed (no occluder)" if vis.get("backend") == "none" or not pairs
                                         else f"{pairs - tested} of {pairs} ({(pairs - tested) / pairs:.1%}), blocked {vis.get('pairs_blocked')}"),
            "direct: settled by volumes (mesh; targets)": f"{dm.get('settled_share', 1.0):.1%}; {dt.get('settled_share', 1.0):.1%}",
            "direct: lit/umbra/penumbra/unreachable (mesh)": f"{dm.get('lit')}/{dm.get('umbra')}/{dm.get('penumbra')}/{dm.get('skipped')}",
            "bounces summed (of max)": f"{r.bounces} of {max_b}",
            "rows of G scaled": ff.get("rows_scaled"),
            "prepare s": t_prep,
            "re-evaluate s (new reflectances)": min(t_eval),
            "reuse saves": f"{t_prep / min(t_eval):.0f}x",
        })
    bench.table("What each stage skipped (Result.summary()['skipped']) and what reusing the geometry saves", rows)


# ----------------------------------------------------------------------------- stress


def stress_flux_balance(scene, method=None, width: float | None = None) -> tuple[Any, float]:
    """(result, absorbed / emitted - 1) of a closed scene: 0 for the exact interreflection."""
    r = evaluate(prepare(scene, width=width), method=method)
    return r, absorbed_flux(r) / sum(l.flux() for l in scene.lights) - 1.0


def hemisphere_direct(light_vertices: Float[NDArray, "m 3"], luminance: float, points: Float[NDArray, "N 3"],
                      normals: Float[NDArray, "N 3"], n: int = 1000) -> Float[NDArray, " N"]:
    """Unshadowed illuminance of a Lambertian polygon by the midpoint rule over each point's hemisphere.

    E = L/2 int_0^2pi int_0^1 [the ray of direction (u, phi) meets the source's front] du dphi
    with u = sin^2(theta): an independent check of the contour integral (eq. 14) and of the
    horizon clipping, bounded even where the point touches the source.  Its error is that
    of the hit indicator's edge, about 1/n.
    """
    from .geometry import plane_basis, polygon_normal

    v = np.asarray(light_vertices, dtype=np.float64)
    ns = polygon_normal(v)
    uu = (np.arange(n) + 0.5) / n
    ph = 2.0 * np.pi * (np.arange(2 * n) + 0.5) / (2 * n)
    su, cu = np.sqrt(uu)[:, None], np.sqrt(1.0 - uu)[:, None]
    local = np.stack([np.broadcast_to(su * np.cos(ph), (n, 2 * n)), np.broadcast_to(su * np.sin(ph), (n, 2 * n)),
                      np.broadcast_to(cu, (n, 2 * n))], axis=-1).reshape(-1, 3)
    edges = np.roll(v, -1, axis=0) - v
    inward = np.cross(ns, edges)
    out = np.zeros(len(points))
    for k, (p, nr) in enumerate(zip(np.asarray(points, float), np.asarray(normals, float))):
        nr = nr / np.linalg.norm(nr)
        a, b = plane_basis(nr)
        d = local @ np.stack([a, b, nr])
        den = d @ ns
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(den < 0.0, ((v[0] - p) @ ns) / np.where(den < 0.0, den, -1.0), -1.0)
        hit = p + np.maximum(t, 0.0)[:, None] * d
        inside = np.all(np.einsum("ek,nek->ne", inward, hit[:, None, :] - v[None]) >= 0.0, axis=1)
        frac = np.mean((t > 0.0) & inside)
        out[k] = luminance * np.pi * frac  # (L/2) * 2 pi * the fraction of the (u, phi) square that hits
    return out


def stress_cases(quick: bool = False) -> list[tuple[str, Callable[[], dict]]]:
    """The stress checks as (name, function -> {quantity: value}); tests/test_stress.py pins the fast ones.

    Every case uses the closed room of `closed_room_scene` (4 x 3 x 2.5 m,
    reflectance 0.5, one point source) or a variation of it, so that its
    flux balance (absorbed = emitted) is an exact check of the interreflection.
    """
    from .solve import LinearSolve, Series

    w = 0.5 if quick else 0.25

    def high_rho() -> dict:
        out = {}
        for rho in (0.9, 0.99, 0.999):
            scene = closed_room_scene(rho=rho)
            p = prepare(scene, width=w)
            emitted = sum(l.flux() for l in scene.lights)
            for name, method in (("auto", Series(rtol=1e-3)), ("solve", LinearSolve())):
                r = evaluate(p, method=method)
                out[f"rho {rho} {name}: result, bounces"] = f"{r.result_code}, {r.bounces}"
                out[f"rho {rho} {name}: absorbed/emitted - 1"] = absorbed_flux(r) / emitted - 1.0
        return out

    def scale() -> dict:
        base = evaluate(prepare(closed_room_scene(width=w)))
        diag = float(np.linalg.norm([4.0, 3.0, 2.5]))
        out = {}
        for across in (1e-3, 1.0, 1e3):
            s = across / diag
            r = evaluate(prepare(closed_room_scene(width=w, scale=s)))
            out[f"{across:g} m across: max |s^2 E(s) / E - 1|"] = _max(relative_errors(r.target_total * s * s, base.target_total))
        return out

    def float32() -> dict:
        out = {}
        for label, scene in (("closed room", closed_room_scene(width=w)),
                             ("computer room", _with_width(_example("computer-room"), 0.6 if quick else 0.3))):
            path = os.path.join(tempfile.mkdtemp(prefix="nj-stress-"), "scene.toml")
            with open(path, "w") as fh:
                fh.write(scene_toml(scene))
            a = _spawn("nishita", {"scene": path, "width": None, "methods": ["auto"], "warm": 0}, x64=False)
            b = _spawn("nishita", {"scene": path, "width": None, "methods": ["auto"], "warm": 0}, x64=True)
            out[f"{label}: max |E32 / E64 - 1|"] = _max(relative_errors(a["rows"][0]["lux"], b["rows"][0]["lux"]))
            shutil.rmtree(os.path.dirname(path), ignore_errors=True)
        return out

    def edges() -> dict:
        r, far = edge_scene_pair(w)
        return {f"{name}: |E / E(1e-6 m away) - 1|": float(abs(a / b - 1.0)) for name, a, b in zip(r, far[0], far[1])}

    def coincident() -> dict:
        out = {}
        for label, make, gaps in (("desk", coincident_desk, (0.0, 1e-6, 1e-3)), ("two solids", coincident_boxes, (0.0, 1e-9, 1e-6))):
            base = None
            for gap in gaps:
                r, bal = stress_flux_balance(make(gap), width=w)
                base = r.sensor_total if base is None else base
                out[f"{label} {gap:g} m apart: max |E / E(touching) - 1|"] = _max(relative_errors(r.sensor_total, base))
                out[f"{label} {gap:g} m apart: absorbed/emitted - 1"] = bal
        return out

    def sliver() -> dict:
        out = {}
        for thick in (1e-3, 1e-2):
            fin = [{"name": "fin", "min": [0.5, 1.5, 0.0], "max": [5.5, 1.5 + thick, 0.72], "material": "uniform"}]
            extra = [{"name": "by the fin", "position": [3.0, 1.4, 0.0], "normal": [0, 0, 1]}]
            r, bal = stress_flux_balance(closed_room_scene(size=(6.0, 4.0, 2.5), light=(3.0, 1.0, 2.0), solid=fin, sensor=extra), width=w)
            out[f"5 m x {thick * 1e3:g} mm fin: absorbed/emitted - 1"] = bal
            out[f"5 m x {thick * 1e3:g} mm fin: sensors"] = r.sensor_total.tolist()
        return out

    def grazing() -> dict:
        out = grazing_errors(n=500 if quick else 2000)
        for label, light, share in (
                ("panel standing on the floor", {"type": "area", "vertices": [[1.0, 1.0, 0.0], [1.0, 2.0, 0.0], [1.0, 2.0, 1.0], [1.0, 1.0, 1.0]],
                                                 "luminance": 1000.0}, 1.0),
                ("tube lying in the ceiling's plane", {"type": "linear", "start": [1.0, 1.5, 2.5], "end": [3.0, 1.5, 2.5], "intensity": 100.0}, 0.5)):
            d = scene_to_dict(closed_room_scene())
            d["light"] = [light]
            scene = scene_from_dict(d)
            r = evaluate(prepare(scene, width=w))
            out[f"{label} in the room: finite"] = bool(np.all(np.isfinite(r.mesh_total)))
            # the tube lies in the ceiling: only the half of its flux that goes down enters the room
            out[f"{label} in the room: absorbed / flux into the room - 1"] = absorbed_flux(r) / (share * sum(l.flux() for l in scene.lights)) - 1.0
        return out

    def hair() -> dict:
        out = {}
        L = float(np.linalg.norm([4.0, 3.0, 2.5]))
        for d in (1e-7 * L, 1e-3 * L, 0.1 * L):
            scene = closed_room_scene(light=(2.0, 1.5, 2.5 - d), sensor=[{"name": "under the source", "position": [2.0, 1.5, 2.5], "normal": [0, 0, -1]}])
            r, bal = stress_flux_balance(scene, width=w)
            exact = 500.0 / d**2
            out[f"point source {d / L:g} L from the ceiling: direct under it / (I/d^2) - 1"] = float(r.sensor_direct[-1] / exact - 1.0)
            out[f"point source {d / L:g} L from the ceiling: absorbed/emitted - 1"] = bal
        for d in (1e-7 * L, 1e-3 * L):
            panel = [[1.5, 1.0, 2.5 - d], [2.5, 1.0, 2.5 - d], [2.5, 2.0, 2.5 - d], [1.5, 2.0, 2.5 - d]]  # CCW from above: emits up
            scene = closed_room_scene(light=(2.0, 1.5, 1.0), intensity=1e-9,
                                      sensor=[{"name": "ceiling over the panel", "position": [2.0, 1.5, 2.5], "normal": [0, 0, -1]}])
            d_scene = scene_to_dict(scene)
            d_scene["light"] = [{"type": "area", "vertices": panel, "luminance": 1000.0}]
            r, bal = stress_flux_balance(scene_from_dict(d_scene), width=w)
            out[f"panel {d / L:g} L under the ceiling, facing it: E / (pi L) - 1 at its centre"] = float(r.sensor_direct[-1] / (np.pi * 1000.0) - 1.0)
            out[f"panel {d / L:g} L under the ceiling, facing it: absorbed/emitted - 1"] = bal
        return out

    return [("reflectance up to 0.999", high_rho), ("1 mm to 1 km", scale), ("float32 against float64", float32),
            ("sensors on edges and corners", edges), ("nearly coincident faces", coincident), ("slivers", sliver),
            ("sources grazing a face or cutting its plane", grazing), ("a source a hair's breadth from a face", hair)]


def coincident_desk(gap: float):
    """The closed room with a desk `gap` metres above the floor, sensors round its foot and on its top."""
    desk = [{"name": "desk", "min": [0.5, 1.8, gap], "max": [1.7, 2.6, 0.72], "material": "uniform"}]
    sensors = [{"name": "floor by the desk", "position": [1.1, 1.7, 0.0], "normal": [0, 0, 1]},
               {"name": "desk top", "position": [1.1, 2.2, 0.72], "normal": [0, 0, 1]},
               {"name": "desk side", "position": [1.7, 2.2, 0.3], "normal": [1, 0, 0]}]
    return closed_room_scene(solid=desk, sensor=sensors)


def coincident_boxes(gap: float):
    """The closed room with two 1 m boxes side by side, `gap` metres apart, sensors round the gap."""
    boxes = [{"name": "a", "min": [0.5, 1.8, 0.0], "max": [1.5, 2.8, 1.0], "material": "uniform"},
             {"name": "b", "min": [1.5 + gap, 1.8, 0.0], "max": [2.5, 2.8, 1.0], "material": "uniform"}]
    sensors = [{"name": "floor in front of the gap", "position": [1.5, 1.75, 0.0], "normal": [0, 0, 1]},
               {"name": "top of a by the gap", "position": [1.45, 2.3, 1.0], "normal": [0, 0, 1]},
               {"name": "top of b by the gap", "position": [1.55, 2.3, 1.0], "normal": [0, 0, 1]}]
    return closed_room_scene(solid=boxes, sensor=sensors)


#: sensors of `edge_scene_pair`: (name, position on an edge or corner, normal, direction to step 1e-6 m inside the face)
EDGE_SENSORS = (
    ("room corner, floor", (0.0, 0.0, 0.0), (0, 0, 1), (1, 1, 0)),
    ("room corner, wall", (0.0, 0.0, 0.0), (1, 0, 0), (0, 1, 1)),
    ("room edge, floor", (2.0, 0.0, 0.0), (0, 0, 1), (0, 1, 0)),
    ("room edge, ceiling", (4.0, 1.5, 2.5), (0, 0, -1), (-1, 0, 0)),
    ("desk top corner", (1.0, 1.0, 0.72), (0, 0, 1), (1, 1, 0)),
    ("desk top edge", (1.5, 1.0, 0.72), (0, 0, 1), (0, 1, 0)),
    ("desk side edge", (1.0, 1.4, 0.72), (-1, 0, 0), (0, 0, -1)),
    ("floor at the desk's foot", (1.5, 1.0, 0.0), (0, 0, 1), (0, -1, 0)),
)


def edge_scene_pair(width: float = 0.5, step: float = 1e-6) -> tuple[list[str], tuple[NDArray, NDArray]]:
    """Sensors exactly on edges and corners of the closed room and of a desk in it, and the same
    sensors `step` metres inside their face: (names, (E on the edge, E inside))."""
    desk = [{"name": "desk", "min": [1.0, 1.0, 0.0], "max": [2.0, 1.8, 0.72], "material": "uniform"}]
    on, off = [], []
    for name, p, n, t in EDGE_SENSORS:
        t = np.asarray(t, dtype=np.float64)
        on.append({"name": name, "position": list(p), "normal": list(n)})
        off.append({"name": name + " (inside)", "position": (np.asarray(p) + step * t / np.linalg.norm(t)).tolist(), "normal": list(n)})
    r = evaluate(prepare(closed_room_scene(solid=desk, sensor=on + off), width=width))
    k = len(EDGE_SENSORS)
    e = r.sensor_total[3:]
    return [s[0] for s in EDGE_SENSORS], (e[:k], e[k:])


#: (name, polygon source, luminance, receiver points, normals) of `grazing_errors`
def _grazing_cases() -> list[tuple[str, NDArray, NDArray, NDArray]]:
    cases = []
    # a vertical panel standing on the floor, emitting along it (+x): the floor sees it edge-on at its foot
    panel = np.array([[1.0, 1.0, 0.0], [1.0, 2.0, 0.0], [1.0, 2.0, 1.0], [1.0, 1.0, 1.0]])
    pts = np.array([[1.0 + 1e-3, 1.5, 0.0], [1.01, 1.5, 0.0], [1.5, 1.5, 0.0], [1.0 + 1e-6, 1.5, 0.0]])
    cases.append(("panel standing on the floor, floor points at its foot", panel, pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1))))
    # a vertical panel that cuts the plane of a desk top (z = 0.72): the desk sees only what is above its horizon
    panel2 = np.array([[2.2, 1.0, 0.5], [2.2, 1.8, 0.5], [2.2, 1.8, 1.0], [2.2, 1.0, 1.0]])[::-1]  # emits towards -x
    pts2 = np.array([[2.0, 1.4, 0.72], [1.9, 1.4, 0.72], [1.5, 1.4, 0.72]])
    cases.append(("panel cutting a desk top's plane", panel2, pts2, np.tile([0.0, 0.0, 1.0], (len(pts2), 1))))
    # a tilted panel whose plane passes through the receivers: cos at the source goes to 0
    panel3 = np.array([[1.0, 1.0, 1.0], [2.0, 1.0, 1.0], [2.0, 2.0, 2.0], [1.0, 2.0, 2.0]])
    pts3 = np.array([[1.5, 0.5, 0.5], [1.5, 0.4, 0.5], [1.5, 0.45, 0.5], [1.5, 0.5 - 1e-6, 0.5]])
    cases.append(("receivers in a tilted panel's plane", panel3, pts3, np.tile([0.0, 0.0, 1.0], (len(pts3), 1))))
    return cases


def grazing_errors(n: int = 1000) -> dict:
    """Exact unshadowed direct light of grazing and plane-cutting sources against `hemisphere_direct`."""
    from .direct import illuminance
    from .scene import AreaLight

    out = {}
    for name, v, pts, nrm in _grazing_cases():
        light = AreaLight(v, 1000.0)
        exact = np.asarray(illuminance(light, pts, nrm), dtype=np.float64)
        quad = hemisphere_direct(v, 1000.0, pts, nrm, n=n)
        out[f"{name}: finite"] = bool(np.all(np.isfinite(exact)))
        scale = max(float(np.max(np.abs(quad))), 1e-300)
        out[f"{name}: max |E - quadrature| / max E"] = float(np.max(np.abs(exact - quad)) / scale)
        out[f"{name}: E (exact)"] = exact.tolist()
    return out


def suite_stress(bench: Bench) -> None:
    print(f"\n# stress (load {_load()})")
    rows = []
    for name, fn in stress_cases(bench.quick):
        t0 = time.perf_counter()
        try:
            numbers = fn()
        except (ValueError, FloatingPointError) as exc:  # a case the package refuses is itself a finding to print
            numbers = {"raised": f"{type(exc).__name__}: {exc}"}
        seconds = time.perf_counter() - t0
        for k, v in numbers.items():
            rows.append({"case": name, "quantity": k, "value": v if not isinstance(v, list) else ", ".join(f"{x:.6g}" for x in v),
                         "seconds": seconds})
        print(f"  {name}: {seconds:.1f} s")
    bench.table("Stress: errors at the edges of the input space", rows)


# ----------------------------------------------------------------------------- output


def _plot(bench: Bench) -> str | None:
    try:
        import matplotlib
        import matplotlib.ticker

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        bench.say("matplotlib is not installed: no plot (pip install matplotlib)")
        return None
    problems = [p for p in dict.fromkeys(r.problem for r in bench.rows) if not p.endswith("-one")]
    if not problems:
        return None
    cols = min(3, len(problems))
    rows_n = math.ceil(len(problems) / cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(5.2 * cols, 4.2 * rows_n), squeeze=False)
    style = {"nishita-jax": ("C0", "o-"), "nishita-jax f32": ("C0", "x--"), "Radiance": ("C1", "s-"), "Mitsuba": ("C2", "^-")}
    for ax, problem in zip(axes.ravel(), problems):
        for system, (colour, fmt) in style.items():
            pts = [(r.rms, r.cold) for r in bench.rows if r.problem == problem and r.system == system and r.rms and r.cold
                   and r.extra.get("method", "auto") == "auto" and not r.extra.get("settings", {}).get("aa")]
            if pts:
                pts.sort(key=lambda p: p[1])
                ax.plot([p[1] for p in pts], [p[0] for p in pts], fmt, color=colour, label=system, ms=4)
        cache = [(r.rms, r.cold) for r in bench.rows if r.problem == problem and r.system == "Radiance" and r.extra.get("settings", {}).get("aa")]
        if cache:
            ax.plot([c[1] for c in cache], [c[0] for c in cache], "s", mfc="none", color="C1", label="Radiance -aa 0.2")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("cold wall seconds")
        ax.set_ylabel("RMS relative error")
        ax.set_title(problem)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes.ravel()[len(problems):]:
        ax.axis("off")
    fig.tight_layout()
    path = os.path.join(bench.out, "bench.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _peer_table(bench: Bench) -> list[dict]:
    return [{"problem": r.problem, "system": r.system, "settings": r.settings, "points": r.points, "cold s": r.cold, "warm s": r.warm,
             "RMS rel": r.rms, "max rel": r.max, "peak MiB": r.peak_mib} for r in bench.rows if not r.problem.endswith("-one")]


def _versions() -> dict:
    out = {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count()}
    # the commit measured: NISHITA_JAX_COMMIT for a copied tree, else the checkout this package lies in
    commit = os.environ.get("NISHITA_JAX_COMMIT")
    if not commit:
        with contextlib.suppress(OSError, subprocess.SubprocessError):
            proc = subprocess.run(["git", "-C", os.path.dirname(os.path.abspath(__file__)), "rev-parse", "--short", "HEAD"],
                                  capture_output=True, text=True, timeout=10)
            commit = proc.stdout.strip() if proc.returncode == 0 else None
    out["commit"] = commit
    for mod in ("numpy", "jax", "mitsuba", "pyradiance"):
        with contextlib.suppress(Exception):
            out[mod] = __import__(mod).__version__
    return out


def write_outputs(bench: Bench, started: str, load_before: list[float], final: bool = True) -> None:
    """bench.md, bench.json and bench.png into bench.out (final=False: the figures so far, quietly)."""
    os.makedirs(bench.out, exist_ok=True)
    tables = list(bench.tables)
    if bench.rows:
        tables.insert(0, ("Time against error: every system and setting (errors of the sensor totals against the reference)",
                          _peer_table(bench), None))
    plot = _plot(bench)
    lines = [f"# nishita-jax bench{' (quick)' if bench.quick else ''}", "",
             f"Started {started}; load average before {load_before}, after {_load()}; {os.cpu_count()} CPUs; {_versions()}.", ""]
    for name, ref in bench.references.items():
        lines.append(f"* **{name}** ({ref.get('scene')}, {ref.get('points')} points): reference = {ref.get('reference')}; "
                     + "; ".join(f"{k} {v:.3%}" for k, v in ref.get("spread", {}).items()))
        if ref.get("flux_balance"):
            lines.append(_markdown(f"{name}: flux balance of nishita-jax (exact: 0)", ref["flux_balance"]))
        if ref.get("shipped_scene_mismatch"):
            lines.append("  * shipped scene (not peer-compatible): " + "; ".join(f"{k} {v:+.2%}" for k, v in ref["shipped_scene_mismatch"].items()))
    for title, rows, keys in tables:
        lines.append(_markdown(title, rows, keys))
    if bench.targets:
        lines.append(_markdown("Targets of the issue", bench.targets, ["workload", "target", "met", "numbers"]))
    if bench.notes:
        lines += ["", "## Notes", ""] + [f"* {n}" for n in bench.notes]
    if plot:
        lines += ["", f"![time against error]({os.path.basename(plot)})"]
    with open(os.path.join(bench.out, "bench.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    data = {"started": started, "load_before": load_before, "load_after": _load(), "quick": bench.quick, "versions": _versions(),
            "points": [r.public() for r in bench.rows], "references": bench.references, "workloads": bench.workloads,
            "targets": bench.targets, "notes": bench.notes, "tables": [{"title": t, "rows": r} for t, r, _ in tables]}
    with open(os.path.join(bench.out, "bench.json"), "w") as fh:
        json.dump(_finite(data), fh, indent=1)
    if final:
        if bench.rows:
            print(_markdown(tables[0][0], tables[0][1]))
        print(f"\nwrote {os.path.join(bench.out, 'bench.md')}, bench.json" + (", bench.png" if plot else " (no plot)"))


def _finite(x: Any) -> Any:
    """JSON has no NaN or infinity: None in their place."""
    if isinstance(x, dict):
        return {str(k): _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.ndarray):
        return _finite(x.tolist())
    if isinstance(x, np.bool_):
        return bool(x)
    return x


SUITES = ("energy", "convergence", "sphere", "stages", "peers", "w1", "w2", "w3", "w4", "skips", "stress")
QUICK_DEFAULT = ("peers", "w1", "w4", "skips")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="nishita-jax bench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("suite", nargs="*", help=f"any of {', '.join(SUITES)} (default: all; with --quick: {', '.join(QUICK_DEFAULT)})")
    p.add_argument("--quick", action="store_true", help="small ladders and one peer setting each, no W2/W3: under two minutes")
    p.add_argument("--out", default="bench-out", help="folder for bench.md, bench.json and bench.png (default ./bench-out)")
    args = p.parse_args(argv)
    suites = args.suite or list(QUICK_DEFAULT if args.quick else SUITES)
    for s in suites:
        if s not in SUITES:
            p.error(f"unknown suite {s} (choose from {', '.join(SUITES)})")
    if args.quick and ({"w2", "w3"} & set(suites)):
        p.error("--quick leaves out W2 and W3 (they need minutes)")
    bench = Bench(out=os.path.abspath(args.out), quick=args.quick)
    started = datetime.datetime.now().isoformat(timespec="seconds")
    load_before = _load()
    print(f"nishita-jax bench: {', '.join(suites)}{' (quick)' if args.quick else ''}; load {load_before} on {os.cpu_count()} CPUs; "
          f"peers {bench.peers}")
    q = args.quick
    for suite in suites:
        try:
            _run_suite(bench, suite, q)
        except Exception as exc:  # noqa: BLE001
            # one failed suite (a peer's crash, or a bug here) must not lose the figures of the others
            import traceback

            traceback.print_exc()
            bench.say(f"suite {suite} failed: {type(exc).__name__}: {exc}")
        write_outputs(bench, started, load_before, final=False)
    write_outputs(bench, started, load_before)
    if bench.targets:
        print("\n## targets")
        for t in bench.targets:
            state = "MET" if t["met"] else ("NOT MET" if t["met"] is not None else "stated")
            print(f"- {t['workload']}: {t['target']}: {state} -- {t['numbers']}")
    return 0


def _run_suite(bench: Bench, suite: str, q: bool) -> None:
    if suite == "energy":
        bench.table("energy balance, closed room (rho 0.5, point source)", energy_balance((0.8, 0.5) if q else (0.8, 0.5, 0.35, 0.25, 0.18)))
    elif suite == "convergence":
        for name in ("computer-room", "computer-room-day"):
            bench.table(f"convergence, {name} (reference: width {0.3 if q else 0.1} m)",
                        convergence_table(name, (0.6, 0.4) if q else (0.6, 0.4, 0.3, 0.2, 0.15), 0.3 if q else 0.1))
    elif suite == "sphere":
        bench.table("integrating sphere (rho 0.8, R 2 m)", sphere_table((1, 2) if q else (1, 2, 3)))
    elif suite == "stages":
        bench.table("seconds per stage, computer room", stage_table((1000,) if q else (1000, 5000, 20000)))
    else:
        {"peers": suite_peers, "w1": suite_w1, "w2": suite_w2, "w3": suite_w3, "w4": suite_w4,
         "skips": suite_skips, "stress": suite_stress}[suite](bench)


if __name__ == "__main__":
    sys.exit(main())
