"""The peers suite: nishita-jax, Radiance and Mitsuba 3 on the same exported scenes.

Scored against closed forms where there are (the integrating sphere; the
closed room's flux balance besides) and elsewhere against the stored
independent reference of the room (`references`), never a vote among the
systems measured.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Sequence

import numpy as np

from .._types import NDArray
from ..errors import UsageError
from ..examples import load_example
from ..examples.builders import peer_compatible, with_centroid_sensors
from ..export import export_mitsuba, export_radiance
from ..pipeline import evaluate, prepare
from ..scene import Scene
from ..sensors import scene_targets
from ..stats import JSONValue
from .accuracy import reference_values
from .core import Bench, Row, finest_row, mitsuba_rows, nishita_rows, radiance_rows, score, write_scene
from .known import absorbed_flux
from .measure import load_average, spawn
from .metrics import relative_errors, rms, sphere_reference
from .references import load_reference

__all__ = ["suite_peers"]


def _peer_scenes(quick: bool) -> list[tuple[str, Scene, tuple[str, ...], str]]:
    """(problem name, scene to compare on, sensors left out, what was changed) of the peers suite."""
    out = []
    if not quick:
        closed = load_example("closed-room")
        out.append(("closed-room", closed, (), "as shipped: 3 sensors and the 8 x 6 workplane grid"))
        sphere = with_centroid_sensors(load_example("integrating-sphere"), every=8)
        out.append(("integrating-sphere", sphere, (), "as shipped, plus a sensor at the centroid of every 8th face"))
    names = ("computer-room",) if quick else ("computer-room", "computer-room-day")
    for name in names:
        shipped = load_example(name)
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
    """nishita-jax, Radiance and Mitsuba 3 on the peers' scenes (`only`: these problems), scored against the reference."""
    for problem, scene, dropped, how in _peer_scenes(bench.quick):
        if only is not None and problem not in only:
            continue
        if problem in bench.references:
            continue
        print(f"\n# peers: {problem} (load {load_average()})")
        lad = _ladders(bench.quick, problem)
        path = write_scene(bench, problem, scene)
        n = len(scene_targets(scene).names)
        rows = nishita_rows(bench, problem, path, n, lad["widths"], lad["methods"], lad["x64"], f32_widths=lad.get("f32_widths"))
        rows += radiance_rows(bench, problem, scene, n, lad["radiance"], repeats=1 if bench.quick else 2)
        rows += mitsuba_rows(bench, problem, scene, n, lad["mitsuba"], repeats=1 if bench.quick else 2)
        info: dict[str, JSONValue] = {"scene": how, "points": n}
        if problem == "integrating-sphere":
            ref, kind = sphere_reference(scene)
            info["reference"] = kind
            finest = {s: finest_row(rows, s) for s in ("nishita-jax", "Radiance", "Mitsuba")}
            info["spread"] = {f"{s} finest ({r.settings}) vs closed form (RMS)": rms(relative_errors(np.asarray(r.lux, dtype=np.float64), ref))
                              for s, r in finest.items() if r is not None}
        else:
            # the stored independent reference: no system here votes in it
            try:
                stored = load_reference(problem)
            except UsageError as exc:
                bench.say(f"  {problem}: {exc}; its rows are not scored")
                bench.rows.extend(rows)
                continue
            ref, stderr = reference_values(stored, scene_targets(scene).names)
            info["reference"] = (f"stored Mitsuba 3 reference (nishita_jax/examples/references/{problem}.json): {len(stored.seeds)} seeds, "
                                 f"{stored.paths_per_point} paths per point, Mitsuba {stored.mitsuba} {stored.variant}")
            info["reference_stderr_rms"] = rms(stderr / np.maximum(np.abs(ref), 1e-300))
            finest = {s: finest_row(rows, s) for s in ("nishita-jax", "Radiance", "Mitsuba")}
            info["spread"] = {f"{s} finest ({r.settings}) vs reference (RMS)": rms(relative_errors(np.asarray(r.lux, dtype=np.float64), ref))
                              for s, r in finest.items() if r is not None}
        if problem == "closed-room":
            info["flux_balance"] = _flux_balance_rows(scene, [r for r in rows if r.system == "nishita-jax" and r.extra.get("method") == "auto"])
        if problem.startswith("computer-room") and not bench.quick:
            info["shipped_scene_mismatch"] = _shipped_mismatch(bench, problem, scene, ref)
        score(bench, problem, rows, ref)
        info["lux"] = ref.tolist()
        bench.references[problem] = info
        print(f"  reference: {info['reference']}")
        for k, v in info.get("spread", {}).items():
            print(f"    {k}: {v:.3%}")
        if dropped:
            print(f"  left out: {', '.join(dropped)}")


def _flux_balance_rows(scene: Scene, rows: list[Row]) -> list[dict]:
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


def _shipped_mismatch(bench: Bench, problem: str, compat: Scene, reference: NDArray) -> dict:
    """How far the peers are from nishita-jax on the shipped scene (no peer_compatible change)."""
    shipped = dataclasses.replace(load_example(problem), grids=(), camera=None)
    names = scene_targets(shipped).names
    keep = np.array([nm in set(scene_targets(compat).names) for nm in names])
    nj = evaluate(prepare(shipped, width=0.15)).sensor_total
    out = {"nishita-jax w=0.15 on the shipped scene vs the compatible reference (RMS)": rms(relative_errors(nj[keep], reference))}
    if bench.peers.get("radiance"):
        folder = bench.folder("radiance", problem + "-shipped")
        export_radiance(shipped, folder)
        lux = np.asarray(spawn("radiance", {"folder": folder, "settings": {"ab": 8, "ad": 1024, "aa": 0}})["lux"])
        out["Radiance -ad 1024 on the shipped scene vs nishita-jax (mean rel)"] = float(np.mean(relative_errors(lux, nj)))
    if bench.peers.get("mitsuba"):
        xml = os.path.join(bench.folder("mitsuba", problem + "-shipped"), "scene.xml")
        export_mitsuba(shipped, xml)
        lux = np.asarray(spawn("mitsuba", {"xml": xml, "spp": 65536})["lux"])
        out["Mitsuba spp 65536 on the shipped scene vs nishita-jax (mean rel)"] = float(np.mean(relative_errors(lux, nj)))
    return out
