"""What each stage skipped, and the stress cases of numerical stability (the slow variants of tests/test_stress.py)."""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from functools import partial
from typing import Callable

import numpy as np

from .._types import Float, NDArray
from ..examples import load_example
from ..examples.builders import closed_room_scene, coincident_boxes, coincident_desk, scene_toml, with_width
from ..geometry import plane_basis, polygon_normal
from ..pipeline import Method, Result, evaluate, prepare
from ..scene import AreaLight, Scene
from ..scenefile import scene_from_dict, scene_to_dict
from ..solve import LinearSolve, Series
from ..stats import JSONValue
from .core import Bench
from .known import absorbed_flux
from .measure import load_average, method_of, spawn
from .metrics import max_abs, relative_errors

__all__ = ["suite_skips", "suite_stress", "stress_cases", "stress_flux_balance", "hemisphere_direct", "edge_scene_pair",
           "EDGE_SENSORS", "grazing_cases", "grazing_errors"]

#: one stress case's figures: quantity -> value
Figures = dict[str, JSONValue]


def suite_skips(bench: Bench) -> None:
    """What each stage skipped and what that saved, per shipped scene."""
    print(f"\n# skips (load {load_average()})")
    names = ("computer-room",) if bench.quick else ("computer-room", "computer-room-day", "closed-room", "integrating-sphere", "empty-room")
    rows = []
    for name in names:
        scene = load_example(name)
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
        max_b = getattr(method_of("auto", scene), "max_bounces", None)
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


def stress_flux_balance(scene: Scene, method: Method | None = None, width: float | None = None) -> tuple[Result, float]:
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


def stress_cases(quick: bool = False) -> list[tuple[str, Callable[[], Figures]]]:
    """The stress checks as (name, function -> {quantity: value}); tests/test_stress.py pins the fast ones.

    Every case uses the closed room of `closed_room_scene` (4 x 3 x 2.5 m,
    reflectance 0.5, one point source) or a variation of it, so that its
    flux balance (absorbed = emitted) is an exact check of the interreflection.
    """
    w = 0.5 if quick else 0.25
    return [("reflectance up to 0.999", partial(_case_high_rho, w)), ("1 mm to 1 km", partial(_case_scale, w)),
            ("float32 against float64", partial(_case_float32, w, quick)), ("sensors on edges and corners", partial(_case_edges, w)),
            ("nearly coincident faces", partial(_case_coincident, w)), ("slivers", partial(_case_sliver, w)),
            ("sources grazing a face or cutting its plane", partial(_case_grazing, w, quick)),
            ("a source a hair's breadth from a face", partial(_case_hair, w))]


def _case_high_rho(w: float) -> Figures:
    out: Figures = {}
    for rho in (0.9, 0.99, 0.999):
        scene = closed_room_scene(rho=rho)
        p = prepare(scene, width=w)
        emitted = sum(l.flux() for l in scene.lights)
        for name, method in (("auto", Series(rtol=1e-3)), ("solve", LinearSolve())):
            r = evaluate(p, method=method)
            out[f"rho {rho} {name}: result, bounces"] = f"{r.result_code}, {r.bounces}"
            out[f"rho {rho} {name}: absorbed/emitted - 1"] = absorbed_flux(r) / emitted - 1.0
    return out


def _case_scale(w: float) -> Figures:
    base = evaluate(prepare(closed_room_scene(width=w)))
    diag = float(np.linalg.norm([4.0, 3.0, 2.5]))
    out: Figures = {}
    for across in (1e-3, 1.0, 1e3):
        s = across / diag
        r = evaluate(prepare(closed_room_scene(width=w, scale=s)))
        out[f"{across:g} m across: max |s^2 E(s) / E - 1|"] = max_abs(relative_errors(r.target_total * s * s, base.target_total))
    return out


def _case_float32(w: float, quick: bool) -> Figures:
    out: Figures = {}
    for label, scene in (("closed room", closed_room_scene(width=w)),
                         ("computer room", with_width(load_example("computer-room"), 0.6 if quick else 0.3))):
        path = os.path.join(tempfile.mkdtemp(prefix="nj-stress-"), "scene.toml")
        with open(path, "w") as fh:
            fh.write(scene_toml(scene))
        a = spawn("nishita", {"scene": path, "width": None, "methods": ["auto"], "warm": 0}, x64=False)
        b = spawn("nishita", {"scene": path, "width": None, "methods": ["auto"], "warm": 0}, x64=True)
        out[f"{label}: max |E32 / E64 - 1|"] = max_abs(relative_errors(a["rows"][0]["lux"], b["rows"][0]["lux"]))
        shutil.rmtree(os.path.dirname(path), ignore_errors=True)
    return out


def _case_edges(w: float) -> Figures:
    r, far = edge_scene_pair(w)
    return {f"{name}: |E / E(1e-6 m away) - 1|": float(abs(a / b - 1.0)) for name, a, b in zip(r, far[0], far[1])}


def _case_coincident(w: float) -> Figures:
    out: Figures = {}
    for label, make, gaps in (("desk", coincident_desk, (0.0, 1e-6, 1e-3)), ("two solids", coincident_boxes, (0.0, 1e-9, 1e-6))):
        base = None
        for gap in gaps:
            r, bal = stress_flux_balance(make(gap), width=w)
            base = r.sensor_total if base is None else base
            out[f"{label} {gap:g} m apart: max |E / E(touching) - 1|"] = max_abs(relative_errors(r.sensor_total, base))
            out[f"{label} {gap:g} m apart: absorbed/emitted - 1"] = bal
    return out


def _case_sliver(w: float) -> Figures:
    out: Figures = {}
    for thick in (1e-3, 1e-2):
        fin = [{"name": "fin", "min": [0.5, 1.5, 0.0], "max": [5.5, 1.5 + thick, 0.72], "material": "uniform"}]
        extra = [{"name": "by the fin", "position": [3.0, 1.4, 0.0], "normal": [0, 0, 1]}]
        r, bal = stress_flux_balance(closed_room_scene(size=(6.0, 4.0, 2.5), light=(3.0, 1.0, 2.0), solid=fin, sensor=extra), width=w)
        out[f"5 m x {thick * 1e3:g} mm fin: absorbed/emitted - 1"] = bal
        out[f"5 m x {thick * 1e3:g} mm fin: sensors"] = r.sensor_total.tolist()
    return out


def _case_grazing(w: float, quick: bool) -> Figures:
    out: Figures = grazing_errors(n=500 if quick else 2000)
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


def _case_hair(w: float) -> Figures:
    out: Figures = {}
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
def grazing_cases() -> list[tuple[str, NDArray, NDArray, NDArray]]:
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


def grazing_errors(n: int = 1000) -> Figures:
    """Exact unshadowed direct light of grazing and plane-cutting sources against `hemisphere_direct`."""
    out: Figures = {}
    for name, v, pts, nrm in grazing_cases():
        light = AreaLight(v, 1000.0)
        exact = np.asarray(light.illuminance(pts, nrm), dtype=np.float64)
        quad = hemisphere_direct(v, 1000.0, pts, nrm, n=n)
        out[f"{name}: finite"] = bool(np.all(np.isfinite(exact)))
        scale = max(float(np.max(np.abs(quad))), 1e-300)
        out[f"{name}: max |E - quadrature| / max E"] = float(np.max(np.abs(exact - quad)) / scale)
        out[f"{name}: E (exact)"] = exact.tolist()
    return out


def suite_stress(bench: Bench) -> None:
    print(f"\n# stress (load {load_average()})")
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
