"""The scenes the benchmark runs: closed forms, peer-compatible copies, calculation grids, points."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any, Sequence

import numpy as np

from ..errors import ArgumentError
from .._types import Float, NDArray
from ..scenefile import load_scene, scene_from_dict, scene_to_dict
from .errors import BLACK


def _example(name: str):
    from ..cli import example_path

    return load_scene(example_path(name))


def _with_width(scene, width):
    from ..scene import MeshSettings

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
    from ..geometry import polygon_normal
    from ..scene import AreaLight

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
    from ..geometry import points_inside

    lifted = points + 1e-6 * scene.length_scale * normals
    inside = np.zeros(len(points), dtype=bool)
    for s in scene.solids:
        inside |= points_inside(lifted, s.polyhedron.planes)
    if scene.room is not None:
        inside |= ~points_inside(lifted, scene.room.polyhedron.planes)
    return inside


def _behind_sources(scene, points: Float[NDArray, "N 3"]) -> NDArray:
    """(N,) bool: the point lies on a face within the outline of an area source a hair in front of it."""
    from ..scene import AreaLight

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
            raise ArgumentError("a non-finite number cannot be written to a scene file")
        return repr(float(x))
    if isinstance(x, str):
        return json.dumps(x)
    if isinstance(x, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(v) for v in x) + "]"
    if isinstance(x, dict):
        return "{ " + ", ".join(f"{json.dumps(str(k))} = {_toml_value(v)}" for k, v in x.items()) + " }"
    raise ArgumentError(f"cannot write a {type(x).__name__} to a scene file")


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
