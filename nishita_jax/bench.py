"""Benchmarks that print figures: accuracy against run time, on scenes with known answers.

Run ``python -m nishita_jax.bench SUITE [--quick]`` (or ``nishita-jax bench``):

* ``energy``: closed room of uniform reflectance, point source: the flux
  absorbed by all surfaces, sum (1 - rho) E dA, against the flux emitted,
  as the mesh width shrinks;
* ``convergence``: the shipped computer room, night and day: sensor and grid
  totals at each mesh width against the finest (the converged answer), with
  the ceiling (lit only indirectly at night) reported on its own;
* ``sphere``: integrating spheres of increasing refinement: uniformity of the
  indirect illuminance, its area mean against rho Phi / ((1 - rho) A) for the
  polyhedron, and against the true sphere's rho I / (R^2 (1 - rho));
* ``stages``: seconds per stage and peak memory at about 1 000, 5 000 and
  20 000 mesh points in the computer room.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time

import numpy as np

from .pipeline import evaluate, prepare
from .scenefile import load_scene, scene_from_dict, scene_to_dict

__all__ = ["energy_balance", "convergence_table", "sphere_table", "stage_table", "main"]


def _example(name: str):
    from .cli import example_path

    return load_scene(example_path(name))


def _with_width(scene, width):
    import dataclasses

    from .scene import MeshSettings

    return dataclasses.replace(scene, mesh=MeshSettings(width=width))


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
            "ceiling_rms_rel": float(np.sqrt(np.mean(rel[: len(ceiling)][ceiling] ** 2))) if ceiling.any() else float("nan"),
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
        r = evaluate(prepare(_with_width(scene, float(w))))
        rows.append({"target_points": n, "points": r.mesh_points, "form_factors": r.operator_kind, **{k: v for k, v in r.seconds.items()},
                     "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0})
    return rows


def _print(title: str, rows: list[dict]) -> None:
    print(f"\n## {title}")
    if not rows:
        return
    keys = list(rows[0])
    print(" | ".join(keys))
    for r in rows:
        print(" | ".join(f"{r[k]:.4g}" if isinstance(r[k], float) else str(r[k]) for k in keys))
    sys.stdout.flush()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="nishita-jax bench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("suite", nargs="*", default=["energy", "convergence", "sphere", "stages"])
    p.add_argument("--quick", action="store_true", help="small settings, for a smoke test")
    args = p.parse_args(argv)
    for suite in args.suite:
        if suite == "energy":
            _print("energy balance, closed room (rho 0.5, point source)", energy_balance((0.8, 0.5) if args.quick else (0.8, 0.5, 0.35, 0.25, 0.18)))
        elif suite == "convergence":
            for name in ("computer-room", "computer-room-day"):
                widths = (0.6, 0.4) if args.quick else (0.6, 0.4, 0.3, 0.2, 0.15)
                _print(f"convergence, {name} (reference: width {0.3 if args.quick else 0.1} m)",
                       convergence_table(name, widths, 0.3 if args.quick else 0.1))
        elif suite == "sphere":
            _print("integrating sphere (rho 0.8, R 2 m)", sphere_table((1, 2) if args.quick else (1, 2, 3)))
        elif suite == "stages":
            _print("seconds per stage, computer room", stage_table((1000,) if args.quick else (1000, 5000, 20000)))
        else:
            p.error(f"unknown suite {suite}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
