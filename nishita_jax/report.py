"""What the commands print and write: readable summaries, the CSV and the JSON.

Numbers in files are written with `repr` of a Python float, the shortest
string that reads back as the same float; summaries round for the eye only.
"""

from __future__ import annotations

import csv
import functools
import json
from typing import IO

import numpy as np

from ._tolerance import TOL
from ._types import Float, NDArray
from .budget import Job, estimate_job
from .colour import CHANNELS
from .daylight import SunLight
from .en12464 import REQUIREMENTS, requirement_line
from .hierarchy import hierarchical_links
from .ies import FILE_GENERATION_TYPES
from .lights import IESPointLight, LDTPointLight, Light
from .mesh import Mesh
from .neighbours import close_pairs
from .nearfield import NEAR_FIELD_CELLS, mesh_positions
from .placement import far_from_origin, point_warnings
from .pipeline import Result
from .scene import Scene
from .sensors import Targets, scene_targets, targets_on_faces
from .skysettings import daylight_statistics
from .stats import JSONValue, plain
from .uncertainty import FitResult

__all__ = ["scene_warnings", "scene_job", "describe_scene", "describe_mesh", "solve_summary", "write_solve_csv", "write_solve_json", "fit_summary", "write_fit_json", "CSV_HEADER"]

CSV_HEADER = ["name", "x", "y", "z", "nx", "ny", "nz", "direct", "indirect", "total"]


def _num(x: float) -> str:
    """The shortest text that reads back as the same float; a NaN or an infinity is refused (`stats.plain`)."""
    return repr(plain(float(x)))


def _material_text(scene: Scene, name: str) -> str:
    """A material's reflectance as `check` prints it: one number, or its RGB and their luminance Y."""
    if name in scene.material_colours:
        return "[" + ", ".join(f"{v:g}" for v in scene.material_colours[name]) + f"] (Y {scene.materials[name]:.4g})"
    return f"{scene.materials[name]:g}"


def describe_scene(scene: Scene, mesh: Mesh, *, seconds: float) -> str:
    """What `check` prints: the scene's parts, its mesh face by face, what the mesh skipped, the memory it needs."""
    lines = [f"scene: {scene.name or '(unnamed)'}" + (f"  [{scene.source_path}]" if scene.source_path else "")]
    lo, hi = scene.bounds()
    lines.append(f"extent: {hi[0] - lo[0]:.3g} x {hi[1] - lo[1]:.3g} x {hi[2] - lo[2]:.3g} m")
    if scene.materials:
        lines.append("materials: " + ", ".join(f"{k} {_material_text(scene, k)}" for k in sorted(scene.materials)))
    for s in scene.surfaces:
        kind = "room" if s.is_room else "solid"
        lines.append(f"  {kind} {s.name}: {len(s.polyhedron.faces)} faces, volume {s.polyhedron.volume():.4g} m³")
    glazing = [f"patch[{k}] transmittance {p.transmittance:g}" for k, p in enumerate(scene.patches) if p.transmittance is not None]
    lines.append(f"patches: {len(scene.patches)}" + (f" (glazing: {', '.join(glazing)})" if glazing else ""))
    lines.extend(_sky_lines(scene))
    factors = scene.maintenance_factors()
    for k, light in enumerate(scene.lights):
        lines.append(f"  light[{k}] {type(light).__name__}: flux {light.flux():.5g} lm, maintenance factor {factors[k]:.4g}"
                     + _photometry_note(light)
                     + (f", colour [{', '.join(f'{v:g}' for v in scene.light_colours[k])}]" if scene.light_colours else ""))
    lines.append(f"sensors: {len(scene.sensors)}; grids: " + (", ".join(
        f"{g.name} {g.nu}x{g.nv}" + (f" ({g.count} inside its polygon)" if g.within is not None else "")
        + (" with Ez" if g.cylindrical else "") + (" with Esz" if g.semicylindrical is not None else "") for g in scene.grids) or "none"))
    if scene.observers:
        lines.append("observers (UGR, computed by report): " + ", ".join(
            o.name + (f" (limit {o.limit:g})" if o.limit is not None else "") for o in scene.observers))
    for g in scene.grids:
        if g.require:
            wanted = ", ".join(f"{q} >= {v:g}" + (f" {REQUIREMENTS[q]}" if REQUIREMENTS[q] else "") for q, v in g.require)
            lines.append(f"  grid {g.name} requires (EN 12464-1): {wanted}; pass or fail is printed by solve")
    n = mesh.n
    lines.extend(describe_mesh(scene, mesh, seconds=seconds))
    vis = n * ((n + 7) // 8)
    dense = 8 * n * n
    lines.append(f"memory: visibility bits {_bytes(vis)}; dense form factors {_bytes(dense)} (float64), else tiled")
    return "\n".join(lines)


def _sky_lines(scene: Scene) -> list[str]:
    """`check`'s lines on the [sky]: model, zenith luminance, E_h,out, ground, the sun."""
    sky = scene.sky
    if sky is None:
        return []
    model = sky.sky_model()
    kind = sky.model + (f" type {sky.sky_type}" if sky.sky_type is not None else "")
    lines = [f"sky: {kind}, zenith luminance {model.zenith_luminance:.5g} cd/m², outdoor horizontal illuminance "
             f"{model.horizontal_illuminance():.5g} lux, ground reflectance {sky.ground_reflectance:g}; obstructions: "
             f"{len(scene.obstructions)}"]
    direction, normal = sky.sun_state()
    if direction is not None:
        altitude = float(np.degrees(np.arcsin(np.clip(direction[2], -1.0, 1.0))))
        lines.append(f"  sun: toward [{', '.join(f'{x:.4f}' for x in direction)}], altitude {altitude:.2f}°, "
                     f"{normal:.5g} lux normal to it" + (" (below the horizon: no sun)" if normal == 0.0 else ""))
    return lines


def _photometry_note(light: Light) -> str:
    """Where a photometric light's table came from: the file's version, and what LM-63-2019 or EULUMDAT records."""
    if not isinstance(light, IESPointLight):
        return ""
    ph = light.photometry
    note = f"; {light.path} ({ph.version}"
    if ph.file_generation_type is not None:
        note += f", file-generation type {ph.file_generation_type:.5f}: {FILE_GENERATION_TYPES[ph.file_generation_type]}"
    if isinstance(light, LDTPointLight) and light.eulumdat is not None:
        note += f", LOR {light.eulumdat.lor:g} %, {light.eulumdat.flux:g} lm lamps"
    return note + ")"


def scene_warnings(scene: Scene, targets: Targets | None = None) -> list[str]:
    """What every command warns about before its work: points it cannot measure as given, and
    coordinates too far from the origin for their digits (`placement`); targets: `scene_targets(scene)`."""
    targets = scene_targets(scene) if targets is None else targets
    labels = [f"sensor[{k}] '{s.name}'" for k, s in enumerate(scene.sensors)] + list(targets.names[targets.n_sensors:])
    groups = [(f"grid[{k}] '{name}'", rows) for k, (name, rows) in enumerate(targets.grid_slices)]
    out = point_warnings(targets.names, labels, targets.points, targets.normals,
                         None if scene.room is None else scene.room.polyhedron,
                         [(s.name, s.polyhedron) for s in scene.solids], scene.length_scale, groups)
    corners = [s.polyhedron.vertices for s in scene.surfaces] + [light.corners() for light in scene.lights] + [targets.points]
    far = far_from_origin(np.concatenate(corners), scene.length_scale)
    return out + ([far] if far else [])


def _on_a_face_plane(scene: Scene, grid) -> bool:
    """Whether the grid's corners lie in the plane of some face (its points may read that face's mesh)."""
    corners = np.array([grid.origin, grid.origin + grid.u, grid.origin + grid.v, grid.origin + grid.u + grid.v])
    tol = TOL.on_face * scene.length_scale
    return any(np.all(np.abs(corners @ s.polyhedron.planes[:, :3].T + s.polyhedron.planes[:, 3]) <= tol, axis=0).any()
               for s in scene.surfaces)


def scene_job(scene: Scene, targets: Targets | None, mesh: Mesh | None, command: str, *, pixels: int = 0, samples: int = 0,
              dense_limit: int | None = None, lights: int | None = None) -> Job:
    """The `budget.Job` of `command` on `scene` (its `scene_targets`, or None: from the counts, before
    building them) meshed as `mesh` (None: no mesh, as for ``export``).

    Sensors always gather from every mesh point; grid points gather where they
    lie on no meshed face (those near another surface gather too: the count is
    a lower bound there, the memory constants an upper one).  dense_limit: the
    bytes the dense operator may take (``--max-memory`` / 2; default half the free memory).
    lights: the lights the job solves for, where they are not the scene's (``annual``'s basis).
    """
    lights = len(scene.lights) if lights is None else int(lights)
    if targets is None:  # from the counts alone: every grid point of a grid in no face's plane gathers
        count = len(scene.sensors) + sum(g.count for g in scene.grids)
        gathering = len(scene.sensors) + sum(g.count for g in scene.grids if not _on_a_face_plane(scene, g))
    else:
        count = len(targets.points)
    if mesh is None:
        return estimate_job(command, points=0, targets=count, gathering=0, lights=lights)
    if targets is not None:
        face, _, _ = targets_on_faces(scene, mesh, targets)
        gathering = targets.n_sensors + int(np.count_nonzero(face[targets.n_sensors:] < 0))
    # the mesh pairs close enough for the exact near field (`nearfield`): its cost grows with them
    near = _near_pairs(mesh)
    return estimate_job(command, points=mesh.n, targets=count, gathering=gathering, lights=lights,
                        pixels=pixels, samples=samples, near_pairs=near, dense_limit=dense_limit,
                        hierarchical=hierarchical_links(scene.mesh.links))


@functools.lru_cache(maxsize=1)
def _near_pairs(mesh: Mesh) -> int:
    """How many ordered mesh pairs the exact near field takes (`neighbours.close_pairs`; a mesh hashes by
    identity: the command line estimates its jobs twice on one mesh, before and after building the targets)."""
    return close_pairs(mesh_positions(mesh), mesh.cell_size, NEAR_FIELD_CELLS, count_only=True)


def describe_mesh(scene, mesh, *, seconds: float) -> list[str]:
    """The mesh part of `describe_scene`: each meshed face, then what was skipped, for a reader."""
    st = mesh.stats
    lines = [f"mesh: width {mesh.width:.4g} m, {len(mesh.faces)} faces meshed, {mesh.n} points (built in {seconds:.3f} s)"]
    counts = np.bincount(mesh.face, minlength=len(mesh.faces)) if mesh.n else np.zeros(len(mesh.faces), int)
    names = [s.name for s in scene.surfaces]
    for k, fg in enumerate(mesh.faces):
        lines.append(f"  {names[fg.surface]} face {fg.face} ({fg.material}): {fg.nu}x{fg.nv} cells, {counts[k]} points")

    def faces(pairs) -> str:
        by_surface: dict[int, list[str]] = {}
        for s, k in pairs:
            by_surface.setdefault(s, []).append(str(k))
        return ", ".join(
            f"{names[s]} face{'s' if len(ks) > 1 else ''} {' and '.join(ks)}" for s, ks in by_surface.items()
        ) or "none"

    def area(x: float) -> str:
        # rounded for the eye: the sums carry rounding of either sign, and -0 is 0
        return f"{round(float(x), 4) + 0.0:.4g} m²"

    lines.append(f"  not meshed, reflectance 0: {faces(st.faces_dark)}")
    lines.append(f"  not meshed, covered: {faces(st.faces_covered)}")
    lines.append(
        f"  nodes: {st.nodes} examined, dropped {st.nodes_off_face} off their face, {st.nodes_dark} dark, "
        f"{st.nodes_covered} covered"
    )
    lines.append(
        f"  points: {st.points_moved} moved off their node, {st.points_split} added where a patch edge crosses a cell"
    )
    lines.append(f"  area left out: {area(st.area_covered)} covered, {area(st.area_dark)} of reflectance 0")
    return lines


def _bytes(b: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if b < 1024 or unit == "GiB":
            return f"{b:.3g} {unit}"
        b /= 1024.0
    return f"{b:.3g} GiB"


def solve_summary(result: Result) -> str:
    """What `solve` prints: mesh, bounces, seconds per stage, the sensors' lux and each grid's statistics."""
    lines = [f"scene: {result.scene.name or '(unnamed)'}"]
    lines.append(
        f"mesh points: {result.mesh_points}; bounces: {result.bounces if result.bounces >= 0 else 'all'} ({result.method}); "
        f"form factors: {result.operator_kind}"
    )
    lines.append("seconds: " + ", ".join(f"{k} {v:.3f}" for k, v in result.seconds.items()))
    if result.sensor_names:
        width = max(len(n) for n in result.sensor_names)
        rgb = None if result.channels is None else result.channels.target_total
        lines.append(f"{'sensor':<{width}}  {'direct':>10} {'indirect':>10} {'total':>10}  lux"
                     + ("" if rgb is None else "   total per channel (linear sRGB): " + " ".join(c.upper() for c in CHANNELS)))
        for k, name in enumerate(result.sensor_names):
            lines.append(
                f"{name:<{width}}  {result.sensor_direct[k]:10.1f} {result.sensor_indirect[k]:10.1f} {result.sensor_total[k]:10.1f}"
                + ("" if rgb is None else "      " + " ".join(f"{v:.1f}" for v in rgb[:, k]))
            )
    if result.initial is not None:
        per_light = ", ".join(f"light[{k}] {m:.4g}" for k, m in enumerate(result.maintenance_factors))
        lines.append(f"maintained values (CIE 97), maintenance factors: {per_light}")
    for g in result.grid_stats():
        lines.append(
            f"grid {g['name']}: min {g['min']:.1f}, mean {g['mean']:.1f}, max {g['max']:.1f} lux, uniformity {g['uniformity']:.3f}, "
            f"Emin/Emax {g['Ud']:.3f}"
        )
        if g.get("checks"):
            lines.append(requirement_line(str(g["name"]), g["checks"]))  # type: ignore[arg-type]
    daylight = daylight_summary(result)
    if daylight is not None:
        lines.append(f"sky {daylight['sky']}: outdoor horizontal illuminance {daylight['outdoor_horizontal_illuminance']:.1f} lux")
        if daylight.get("why"):
            lines.append(f"no daylight factor: {daylight['why']}")
        for g in daylight.get("grids", []):  # type: ignore[union-attr]
            lines.append(f"grid {g['name']}: daylight factor mean {g['mean']:.2f} %, median {g['median']:.2f} %, "
                         f"min {g['min']:.2f} %, {100 * g['share_above']:.0f} % of points >= {g['threshold']:g} %")
    return "\n".join(lines)


def daylight_factors(result: Result) -> Float[NDArray, " T"] | None:
    """DF (%) of each target's total, where the scene's light is the sky's alone ([sky], no
    [[light]] and no sun); None otherwise (a lamp's light, or the sun's, is no daylight factor)."""
    return None if _no_daylight_factor(result.scene) else result.scene.daylight_factor_of(result.target_total)


def _no_daylight_factor(scene: Scene) -> str | None:
    """Why the scene's results have no daylight factor, or None where they have one."""
    if scene.sky is None:
        return "the scene has no [sky]"
    if len(scene.daylight_lights()) != len(scene.lights):
        return "the scene has [[light]]s too: a daylight factor is of daylight alone"
    if any(isinstance(light, SunLight) for light in scene.lights):
        return "the scene has a sun: a daylight factor is of the sky alone (the sun's light is not in it)"
    return None


def daylight_summary(result: Result) -> dict[str, JSONValue] | None:
    """The JSON's ``daylight``: E_h,out, each sensor's DF and each grid's DF statistics
    (`skysettings.daylight_statistics`); None without [sky]."""
    scene = result.scene
    if scene.sky is None:
        return None
    out: dict[str, JSONValue] = {"outdoor_horizontal_illuminance": scene.sky.outdoor_horizontal(), "sky": scene.sky.model}
    df = daylight_factors(result)
    if df is None:
        out["daylight_factor"] = None
        out["why"] = _no_daylight_factor(scene)
        return out
    n = result.prepared.targets.n_sensors
    out["sensors"] = [{"name": name, "daylight_factor": float(v)} for name, v in zip(result.sensor_names, df[:n])]
    out["grids"] = [{"name": grid.name, **daylight_statistics(df[sl], scene.sky.daylight_factor_threshold)}
                    for grid, (_, sl) in zip(scene.grids, result.prepared.targets.grid_slices)]
    return out


def write_solve_csv(result: Result, fh: IO[str]) -> None:
    """One row per sensor, then per grid point: `CSV_HEADER` (and ``total_error``, lux, where the result
    carries an error estimate; then ``daylight_factor``, %, where all the light is daylight; then
    ``total_r``, ``total_g``, ``total_b``, the total per channel, where the scene has colour),
    shortest round-trip floats."""
    writer = csv.writer(fh, lineterminator="\n")
    err = result.target_error
    df = daylight_factors(result)
    rgb = None if result.channels is None else result.channels.target_total
    writer.writerow(CSV_HEADER + ([] if err is None else ["total_error"]) + ([] if df is None else ["daylight_factor"])
                    + ([] if rgb is None else [f"total_{c}" for c in CHANNELS]))
    for k, (name, p, n, d, i, t) in enumerate(result.rows()):
        writer.writerow([name, *map(_num, p), *map(_num, n), _num(d), _num(i), _num(t)] + ([] if err is None else [_num(err[k])])
                        + ([] if df is None else [_num(df[k])]) + ([] if rgb is None else [_num(v) for v in rgb[:, k]]))


def write_solve_json(result: Result, fh: IO[str]) -> None:
    """`Result.summary` as indented JSON, with ``daylight`` (`daylight_summary`) under a [sky]."""
    summary = result.summary()
    daylight = daylight_summary(result)
    if daylight is not None:
        summary = {**summary, "daylight": daylight}
    json.dump(plain(summary), fh, indent=2, allow_nan=False)
    fh.write("\n")


def fit_summary(result: FitResult) -> str:
    """What `fit` prints: start, fitted value and standard error per parameter, residuals, warnings."""
    lines = [f"fit: {result.message}"]
    lines.append(f"{'material':<16} {'start':>8} {'fitted':>8} {'std err':>8}")
    for name in result.reflectance:
        lines.append(
            f"{name:<16} {result.start[name]:8.4f} {result.reflectance[name]:8.4f} {result.std_error[name]:8.4f}"
        )
    for name, value in result.light_scale.items():
        lines.append(f"{'scale ' + name:<16} {1.0:8.4f} {value:8.4f} {result.std_error.get('scale ' + name, float('nan')):8.4f}")
    lines.append(f"rms residual: {result.rms_residual:.3f} lux over {len(result.residuals)} sensors")
    width = max([len(n) for n in result.residuals] + [6])
    for name, r in result.residuals.items():
        lines.append(f"  {name:<{width}} {r:+9.2f} lux")
    for w in result.warnings:
        lines.append(f"warning: {w}")
    lines.append("seconds: " + ", ".join(f"{k} {v:.3f}" for k, v in result.seconds.items()))
    return "\n".join(lines)


def write_fit_json(result: FitResult, fh: IO[str]) -> None:
    """`FitResult.summary` as indented JSON."""
    json.dump(plain(result.summary()), fh, indent=2, allow_nan=False)
    fh.write("\n")
