"""The paper's procedure (§2, steps 1-8) from a scene to numbers and pictures.

The work splits in two, and the split is the point of the design:

* `prepare` does everything that depends on geometry alone, in NumPy, once:
  the mesh (§3.4), direct illuminance per light at the mesh points and at the
  sensors with umbrae and penumbrae (Appendix), the binary shadow functions
  v_ij (§3.2), the form factors (eq. 7, with an exact near field), and the
  weights that carry mesh values to sensors and grid points (eqs. 11-13, or a
  gather with visibility for points off the meshed faces).
* `illuminance_model` is a pure JAX function of the reflectances (one per
  material) and of a scale per light, built on those arrays: E0 = scale ·
  direct, the bounce series or linear solve (eqs. 8-9), and the sensor values.
  It is what `solve`, `fit` and `solve_batch` all call; changing reflectances
  recomputes nothing geometric and, once compiled, traces nothing again.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Iterator, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh as DeviceMesh
from numpy.typing import DTypeLike

from ._types import Array, Float, NDArray
from .celldirect import mean_direct
from .colour import LUMINANCE, Channels, material_channels
from .devices import Devices, device_mesh, replicate, shard_operator
from .en12464 import check_requirements, surface_results
from .errors import ArgumentError, InternalError, SceneError
from .formfactor import AbstractFormFactors, DenseFormFactors, mesh_operator
from .geometry import ConvexPolyhedron
from .hierarchy import hierarchical_links, hierarchical_operator
from .lights import DirectResult, direct_illuminance
from .volumes import VolumeStore
from .mesh import Mesh, build_mesh
from .model import Method, ModelArrays, illuminance_model, warm_started
from .refine import REFINEMENT, Refinement, importance, node_count, node_variation, proximity, refined_plans
from .nearfield import mesh_positions
from .precision import check_float, default_float
from .render import Picture, render
from .scene import MeshSettings, Scene
from .subsurfaces import FacePlan, default_width, plan_faces
from .sensors import TargetLight, Targets, target_light, target_weights, targets_on_faces
from .solve import RESULTS, LinearSolve, Series, result_name
from .twogrid import aggregate
from .stats import JSONValue, Skipped, TargetCounts, WarmStartStats, plain, stage_summary
from .visibility import Occluders, PackedVisibility, visibility_matrix
from .warmstart import ReflectanceBasis, reflectance_basis

__all__ = ["Prepared", "Result", "ModelArrays", "Method", "prepare", "illuminance_model", "evaluate",
           "solve_scene", "render_scene", "method_for", "error_estimate_of", "ERROR_SAFETY", "ERROR_FLOOR"]

@dataclasses.dataclass(frozen=True, eq=False)
class Prepared:
    """Everything `prepare` computed from the geometry; `evaluate` adds the reflectances.

    seconds: wall time per stage ('mesh', 'direct', 'visibility',
    'form_factors', 'sensors'[, 'warm_start']); stats: what each stage
    skipped (the JSON's ``skipped``); basis: the warm start's basis when
    prepared with ``warm_start=True``.
    """

    scene: Scene
    mesh: Mesh
    targets: Targets
    arrays: ModelArrays
    operator: AbstractFormFactors
    operator_unshadowed: AbstractFormFactors | None
    material_names: tuple[str, ...]
    light_names: tuple[str, ...]
    seconds: dict[str, float]
    stats: Skipped
    basis: ReflectanceBasis | None = None
    #: a coarser solution of the same scene (the refinement's first pass), for `Result.target_error`
    coarse: "Prepared | None" = None
    #: the devices the operator's rows are spread over (`devices.device_mesh`), None for one
    device_mesh: DeviceMesh | None = None

    def reflectance_vector(self, reflectance: dict[str, float] | None = None) -> Float[NDArray, " M"]:
        mats = {**self.scene.materials, **(reflectance or {})}
        return np.array([mats[m] for m in self.material_names], dtype=np.float64)

    def channel_reflectances(self, reflectance: dict[str, float] | None = None) -> Float[NDArray, "3 M"]:
        """(3, M) per channel (`colour.material_channels`); materials in `reflectance` grey."""
        s = self.scene
        return material_channels(s.materials, s.material_colours, self.material_names, reflectance)


def _owner_of_points(scene: Scene, surface_index: NDArray) -> NDArray:
    """Solid index (into scene.solids) of the surface a point lies on, -1 for the room."""
    offset = 1 if scene.room is not None else 0
    return np.where(surface_index >= offset, surface_index - offset, -1)


def method_for(scene: Scene) -> Method:
    """The interreflection method the scene's ``[solve]`` table asks for."""
    s = scene.solve
    if s.method == "solve":
        return LinearSolve()
    return Series(bounces=None if s.bounces == "auto" else int(s.bounces), rtol=s.tol)


class _Clock:
    """Seconds per stage: `lap` charges the time since the last lap to a stage."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self._last = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.seconds[name] = self.seconds.get(name, 0.0) + now - self._last
        self._last = now


def prepare(scene: Scene, *, width: float | None = None, unshadowed_operator: bool = False, dtype: DTypeLike | None = None,
            warm_start: bool = False, error_estimate: bool | None = None, devices: Devices = None,
            max_memory: int | None = None, targets: bool = True, mesh: Mesh | None = None) -> Prepared:
    """All the geometry-only work for `scene` (see the module docstring).

    width: the mesh width W of eq. (10), default the scene's.  With
    ``mesh.refine = true`` the mesh is refined where the answer needs it, in
    two passes (`nishita_jax.refine`), at the node count of the uniform mesh
    of that width; otherwise it is uniform.
    unshadowed_operator: also build the form factors without shadow functions
    (every v_ij = 1), for the lower-left panel of Fig. 5e.
    dtype: of the form factors, float32 or float64; default float64 when
    JAX's float64 is on (`nishita_jax.enable_float64`), else float32.
    float64 while it is off is refused (`ArgumentError`) before any work.
    The other arrays are always in `precision.default_float`.
    warm_start: also build a `warmstart.ReflectanceBasis` at the scene's
    reflectances (dense form factors only; one product G U), so that every
    `evaluate` with other reflectances starts its series from a Galerkin
    guess: 2-3 products with G instead of about 10, for loops such as a fit.
    error_estimate: keep a coarser solution beside the final one, whose
    difference is `Result.target_error` (default: when refining, where the
    coarse pass is there anyway; on a uniform mesh it is the final mesh's
    cells grouped two by two, `twogrid.aggregate`).
    devices: spread the operator's rows over this many devices (a count or
    "all", `devices.device_mesh`; default one): every later solve on the
    result runs sharded, with the one-device numbers to rounding.
    max_memory: the bytes the job may take (``--max-memory``): the dense
    operator only where it fits in half of it, else the tiled one, which
    streams G in tiles (the rule `budget.estimate_job` follows with
    ``dense_limit=max_memory // 2``); default: the memory free.
    targets: False for a job that reads no sensor or grid (a picture): none
    are computed.  A refined mesh keeps them: they steer the refinement.
    mesh: this scene's `mesh.build_mesh` at this width, built already (the command line's, for the
    job's estimate: the floor's took 4-5 s), not built again; a refined mesh builds its own passes.
    """
    dtype = check_float(dtype)
    spread = device_mesh(devices)
    dense_limit = None if max_memory is None else int(max_memory) // 2
    given = scene.mesh.width if width is None else width
    refine = scene.mesh.refine
    if error_estimate is None:
        error_estimate = bool(refine)
    base = default_width(scene) if given is None else MeshSettings(width=given).width
    assert base is not None
    if mesh is not None and mesh.width != base:
        raise ArgumentError(f"mesh: built at width {mesh.width:g} m, but this prepare meshes at {base:g} m")
    # what no mesh changes (the targets' direct light) once, for both passes of a refined mesh too,
    # charged to the final one's direct stage
    lit = target_light(scene, read=targets or bool(refine))
    if not refine:
        final = _prepare_on(scene, base, lit, unshadowed_operator=unshadowed_operator, dtype=dtype, warm_start=warm_start,
                            dense_limit=dense_limit, mesh=mesh)
        final = _spread(final, spread)
        t1 = time.perf_counter()
        # the coarse solution on the final mesh's geometry (twogrid): no second mesh, light or operator
        coarse = None if not error_estimate else dataclasses.replace(
            final, operator=aggregate(final.mesh, final.operator), operator_unshadowed=None, basis=None)
        seconds = {**({} if coarse is None else {"coarse": time.perf_counter() - t1}), **lit.charged(final.seconds)}
        return dataclasses.replace(final, coarse=coarse, seconds=seconds)
    t0 = time.perf_counter()
    settings = REFINEMENT
    coarse_width = settings.coarse * base
    coarse = _prepare_on(scene, coarse_width, lit, dtype=dtype, devices=spread, dense_limit=dense_limit)
    plans = _refined(scene, coarse, base, coarse_width, settings)
    t1 = time.perf_counter()
    final = _prepare_on(scene, coarse_width, lit, plans, unshadowed_operator=unshadowed_operator,
                        dtype=dtype, warm_start=warm_start, devices=spread, dense_limit=dense_limit)
    seconds = {"refine": t1 - t0, **lit.charged(final.seconds)}
    return dataclasses.replace(final, coarse=coarse if error_estimate else None, seconds=seconds)


def _refined(scene: Scene, coarse: "Prepared", base: float, coarse_width: float, settings: Refinement) -> list[FacePlan]:
    """The refined mesh's plans, from the coarse pass solved at the scene's reflectances."""
    r = evaluate(coarse)
    a = coarse.arrays
    rho = coarse.mesh.reflectance(scene.materials)
    lam = importance(coarse.operator, rho, r.target_total, np.asarray(a.gather_targets), np.asarray(a.gather_rows),
                     np.asarray(a.bilinear_index), np.asarray(a.bilinear_weight), settings)
    eta = lam * node_variation(coarse.mesh, r.mesh_total) * proximity(scene, coarse.mesh)
    budget = int(settings.budget * node_count(plan_faces(scene, base)[0]))
    return refined_plans(plan_faces(scene, coarse_width)[0], coarse.mesh, eta, budget, settings)


def _prepare_on(scene: Scene, width: float, lit: TargetLight, plans: list[FacePlan] | None = None, *, unshadowed_operator: bool = False,
                dtype: DTypeLike | None = None, warm_start: bool = False, devices: DeviceMesh | None = None, dense_limit: int | None = None,
                mesh: Mesh | None = None) -> "Prepared":  # long: the stages in order
    """`prepare` on the mesh of `width` (of `plans`, `mesh.build_mesh`; or `mesh`) for `lit`'s targets, rows over `devices`."""
    clock = _Clock()
    scale = scene.length_scale
    mesh = build_mesh(scene, width, plans=plans) if mesh is None else mesh
    clock.lap("mesh")

    # Every mesh quantity (E0, v_ij, form factors) is evaluated at the area
    # centroid of what the point stands for, not at its node: a node on a room
    # edge lies in the adjacent wall's plane and would see only half the room.
    positions = mesh_positions(mesh)
    occluder_polys = [s.polyhedron for s in scene.solids]
    shadows = scene.solve.shadows
    targets, direct_targets = lit.targets, lit.direct
    target_face, _, covered = targets_on_faces(scene, mesh, targets)
    direct_mesh = _direct_light(scene, mesh, positions, occluder_polys, lit.store)
    clock.lap("direct")

    occluders = Occluders(occluder_polys)
    operator_unshadowed: AbstractFormFactors | None = None
    if hierarchical_links(scene.mesh.links):
        # the links bring their own rays: visibility and form factors are one stage
        operator, vis_stats = hierarchical_operator(mesh, occluders, shadows=shadows, dtype=dtype)
        clock.lap("visibility")
        if unshadowed_operator:
            operator_unshadowed, _ = hierarchical_operator(mesh, occluders, shadows=False, dtype=dtype)
    else:
        if shadows:
            vis = visibility_matrix(occluders, positions, mesh.normals, length_scale=scale)
        else:
            vis = PackedVisibility.all_ones(mesh.n)
        vis_stats = vis.stats
        clock.lap("visibility")
        operator = mesh_operator(mesh, vis, dtype=dtype, memory_budget_bytes=dense_limit)
        if unshadowed_operator:
            operator_unshadowed = mesh_operator(mesh, PackedVisibility.all_ones(mesh.n), dtype=dtype, memory_budget_bytes=dense_limit)
    clock.lap("form_factors")

    idx, w, gather_targets, rows = target_weights(mesh, positions, targets, target_face, covered, occluders, length_scale=scale, shadows=shadows,
                                                  surfaces=scene.surfaces)
    clock.lap("sensors")

    arrays = _model_arrays(mesh, len(scene.lights), len(targets.points), direct_mesh, direct_targets, idx, w, rows, gather_targets)
    basis, warm = None, None
    if warm_start:
        basis, warm = _warm_basis(scene, mesh, operator, arrays)
        clock.lap("warm_start")
    T = len(targets.points)
    stats = Skipped(mesh=stage_summary(mesh.stats), direct_mesh=stage_summary(direct_mesh.stats),
                    direct_targets=stage_summary(direct_targets.stats), visibility=stage_summary(vis_stats),
                    form_factors=stage_summary(operator.stats),
                    targets=TargetCounts(interpolated=int(T - len(gather_targets)), gathered=int(len(gather_targets))), warm_start=warm)
    light_names = tuple(f"light[{k}]" for k in range(len(scene.lights)))
    # after the warm start's basis, which reads the one-device operator
    return _spread(Prepared(scene, mesh, targets, arrays, operator, operator_unshadowed, tuple(mesh.material_names), light_names,
                            clock.seconds, stats, basis), devices)


def _spread(prepared: Prepared, devices: DeviceMesh | None) -> Prepared:
    """The prepared pass with its operator's rows over the `devices` mesh (None: as it is)."""
    if devices is None:
        return prepared
    alt = prepared.operator_unshadowed
    return dataclasses.replace(prepared, operator=shard_operator(prepared.operator, devices), arrays=replicate(prepared.arrays, devices),
                               basis=replicate(prepared.basis, devices), device_mesh=devices, operator_unshadowed=None if alt is None else shard_operator(alt, devices))


def _direct_light(scene: Scene, mesh: Mesh, positions: Float[NDArray, "n 3"], occluders: list[ConvexPolyhedron],
                  store: VolumeStore) -> DirectResult:
    """Direct illuminance with shadows (Appendix) at the mesh points, each varying cell's its mean over the cell;
    the sources' shadow volumes from `store`."""
    scale, shadows = scene.length_scale, scene.solve.shadows
    mesh_owner = _owner_of_points(scene, mesh.surface)
    direct_mesh = direct_illuminance(positions, mesh.normals, scene.lights, occluders, owner=mesh_owner,
                                     length_scale=scale, shadows=shadows, store=store)
    # what a cell emits is its mean direct light: integrate it where it varies across the cell
    def direct_at(light: int, points: NDArray, own: NDArray) -> NDArray:
        return direct_illuminance(points, mesh.normals[own], scene.lights[light : light + 1], occluders,
                                  owner=mesh_owner[own], length_scale=scale, shadows=shadows, store=store).total

    L = len(scene.lights)
    if mesh.n and L:
        per_light = mean_direct(mesh, np.asarray(direct_mesh.per_light).reshape(L, mesh.n), direct_at)
        direct_mesh = dataclasses.replace(direct_mesh, per_light=per_light, total=per_light.sum(axis=0))
    return direct_mesh


def _model_arrays(mesh: Mesh, n_lights: int, T: int, direct_mesh: DirectResult, direct_targets: DirectResult, idx: NDArray,
                  w: NDArray, rows: NDArray, gather_targets: NDArray) -> ModelArrays:
    ftype = default_float()
    return ModelArrays(
        direct_mesh=jnp.asarray(np.asarray(direct_mesh.per_light).reshape(n_lights, mesh.n), dtype=ftype),
        point_material=jnp.asarray(mesh.material, dtype=jnp.int32),
        direct_targets=jnp.asarray(np.asarray(direct_targets.per_light).reshape(n_lights, T), dtype=ftype),
        bilinear_index=jnp.asarray(idx, dtype=jnp.int32),
        bilinear_weight=jnp.asarray(w, dtype=ftype),
        gather_rows=jnp.asarray(rows, dtype=ftype),
        gather_targets=jnp.asarray(gather_targets, dtype=jnp.int32),
    )


def _warm_basis(scene: Scene, mesh: Mesh, operator: AbstractFormFactors, arrays: ModelArrays) -> tuple[ReflectanceBasis | None, WarmStartStats]:
    """The warm start's basis at the scene's reflectances (dense form factors only)."""
    if isinstance(operator, DenseFormFactors) and mesh.n:
        rho0 = np.array([scene.materials[m] for m in mesh.material_names], dtype=np.float64)
        basis = reflectance_basis(operator, arrays.point_material, arrays.direct_mesh, rho0)
        return basis, WarmStartStats(basis_vectors=int(basis.gu.shape[1]))
    return None, WarmStartStats(basis_vectors=0, why="tiled form factors (or no mesh): no basis, cold starts")


_model_jit = eqx.filter_jit(illuminance_model)


@dataclasses.dataclass(frozen=True, eq=False)
class Result:
    """One evaluation: illuminance in lux at the mesh points and at the targets (sensors, then grid points).

    bounces: summed (-1 for a linear solve); method: what ran; result_code:
    the series' or solve's `solve.result_name`; seconds: the prepare's
    stages and 'bounces'.
    """

    scene: Scene
    prepared: Prepared
    mesh_total: Float[NDArray, " n"]
    mesh_direct: Float[NDArray, " n"]
    target_direct: Float[NDArray, " T"]
    target_indirect: Float[NDArray, " T"]
    bounces: int
    method: str
    result_code: str
    seconds: dict[str, float]
    #: (T,) lux, the estimated discretisation error of target_total (`error_estimate`), None without a coarse pass
    target_error: Float[NDArray, " T"] | None = None
    #: the initial values (every light scale 1) where the scene's maintenance
    #: factors are not all 1: this result is then the maintained one
    initial: "Result | None" = None
    #: per channel (R, G, B) where the scene has colour (`nishita_jax.colour`); the fields above are their Y
    channels: Channels | None = None

    @property
    def maintenance_factors(self) -> Float[NDArray, " L"]:
        """(L,) the maintenance factor of each light in this result (CIE 97; 1: initial values)."""
        return np.ones(len(self.scene.lights)) if self.initial is None else self.scene.maintenance_factors()

    @property
    def mesh_points(self) -> int:
        return int(self.prepared.mesh.n)

    @property
    def mesh_indirect(self) -> Float[NDArray, " n"]:
        return self.mesh_total - self.mesh_direct

    @property
    def operator_kind(self) -> str:
        return self.prepared.operator.kind

    @property
    def target_total(self) -> Float[NDArray, " T"]:
        return self.target_direct + self.target_indirect

    @property
    def sensor_names(self) -> tuple[str, ...]:
        return self.prepared.targets.names[: self.prepared.targets.n_sensors]

    @property
    def sensor_direct(self) -> Float[NDArray, " S"]:
        return self.target_direct[: self.prepared.targets.n_sensors]

    @property
    def sensor_indirect(self) -> Float[NDArray, " S"]:
        return self.target_indirect[: self.prepared.targets.n_sensors]

    @property
    def sensor_total(self) -> Float[NDArray, " S"]:
        return self.target_total[: self.prepared.targets.n_sensors]

    @property
    def sensor_error(self) -> Float[NDArray, " S"] | None:
        return None if self.target_error is None else self.target_error[: self.prepared.targets.n_sensors]

    def rows(self) -> Iterator[tuple[str, Float[NDArray, " 3"], Float[NDArray, " 3"], float, float, float]]:
        """(name, point, normal, direct, indirect, total) per target: the rows of the CSV."""
        t = self.prepared.targets
        for k, name in enumerate(t.names):
            yield name, t.points[k], t.normals[k], self.target_direct[k], self.target_indirect[k], self.target_total[k]

    def grid_stats(self) -> list[dict[str, JSONValue]]:
        """Per grid: name, min, mean, max (lux), uniformity min / mean, the EN 12464-1 results
        (`en12464.surface_results`: Em, Emin, Emax, U0, Ud) and, where the grid sets
        requirements, each one's check and ``pass``."""
        out: list[dict[str, JSONValue]] = []
        for grid, (name, sl) in zip(self.scene.grids, self.prepared.targets.grid_slices):
            en = surface_results(self.target_total[sl])
            entry: dict[str, JSONValue] = {"name": name, "min": en["Emin"], "mean": en["Em"], "max": en["Emax"], "uniformity": en["U0"], **en}
            checks = check_requirements(en, grid.require)  # Ez is checked where it is computed (`quality.assess`)
            if checks:
                entry.update(require=dict(grid.require), checks=checks, **{"pass": all(c["pass"] for c in checks)})
            out.append(entry)
        return out

    def summary(self) -> dict[str, JSONValue]:
        """The JSON of ``nishita-jax solve --json`` (JSON values only; a NaN is refused)."""
        out = plain({
            "scene": self.scene.name,
            "mesh_points": self.mesh_points,
            "mesh_width": float(self.prepared.mesh.width),
            # a linear solve sums all bounces: there is no count to report
            "bounces": int(self.bounces) if self.bounces >= 0 else "all",
            "method": self.method,
            "result": self.result_code,
            "form_factors": self.operator_kind,
            "seconds": {**self.seconds, "total": float(sum(self.seconds.values()))},
            "grids": self.grid_stats(),
            "sensors": [
                {"name": n, "direct": float(d), "indirect": float(i), "total": float(d + i)}
                | ({} if self.sensor_error is None else {"total_error": float(self.sensor_error[k])})
                for k, (n, d, i) in enumerate(zip(self.sensor_names, self.sensor_direct, self.sensor_indirect))
            ],
            "skipped": self.prepared.stats.summary(),
            **self._maintenance(),
            **self._colour(),
        })
        assert isinstance(out, dict)
        return out

    def _colour(self) -> dict[str, JSONValue]:
        """The JSON's ``colour`` where the scene has colour: the channels' space and, per sensor and
        per grid, the total per channel (lux of each channel; the values above are their Y)."""
        if self.channels is None:
            return {}
        total = self.channels.target_total
        s = self.prepared.targets.n_sensors
        return {"colour": {
            "space": "linear sRGB (ITU-R BT.709 primaries, D65)",
            "luminance_weights": [float(w) for w in LUMINANCE],
            "sensors": [{"name": n, "total_rgb": [float(v) for v in total[:, k]]} for k, n in enumerate(self.sensor_names)],
            "grids": [{"name": name, "mean_rgb": [float(v) for v in total[:, sl].mean(axis=1)]}
                      for name, sl in self.prepared.targets.grid_slices if sl.stop > sl.start],
        }}

    def _maintenance(self) -> dict[str, JSONValue]:
        """The JSON's maintenance factors and, where they are not all 1, the initial values."""
        if self.initial is None:
            return {}
        init = self.initial
        return {"maintenance_factor": float(self.scene.maintenance_factor),
                "light_maintenance_factors": [float(m) for m in self.maintenance_factors],
                "initial": {"grids": init.grid_stats(),
                            "sensors": [{"name": n, "direct": float(d), "indirect": float(i), "total": float(d + i)}
                                        for n, d, i in zip(init.sensor_names, init.sensor_direct, init.sensor_indirect)]}}


def evaluate(prepared: Prepared, reflectance: dict[str, float] | None = None, light_scale: Float[NDArray, " L"] | Sequence[float] | None = None,
             method: Method | None = None) -> Result:
    """The interreflection at `reflectance` (materials not named keep the scene's) and `light_scale` (L,),
    default the scene's maintenance factors (`Scene.maintenance_factors`: 1 unless the scene gives them).

    method: default from the scene (`method_for`).  An "auto" series that
    does not converge is replaced by the linear solve (said in `Result.method`).
    A scene with colour (`Scene.has_colour`) is solved per channel, the three
    vmapped over one geometry (`nishita_jax.colour`): the result's lux are their
    luminance Y, the channels in `Result.channels`.
    """
    scene = prepared.scene
    method = method if method is not None else method_for(scene)
    t0 = time.perf_counter()
    scale = np.asarray(scene.maintenance_factors() if light_scale is None else light_scale, dtype=np.float64)
    if scene.has_colour:
        rho = jnp.asarray(prepared.channel_reflectances(reflectance))
        scale = jnp.asarray(scene.light_channels() * scale[None, :], dtype=rho.dtype)
    else:
        rho = jnp.asarray(prepared.reflectance_vector(reflectance))
        scale = jnp.asarray(scale, dtype=rho.dtype)
    rho, scale = replicate((rho, scale), prepared.device_mesh)
    (total, e0, d_t, i_t), bounces, name, code = _solved(prepared, rho, scale, method)
    seconds = dict(prepared.seconds)
    seconds["bounces"] = time.perf_counter() - t0
    for arr in (total, d_t, i_t):
        if not np.all(np.isfinite(arr)):
            raise InternalError(f"the interreflection did not give finite values ({code})")
    channels = None
    if rho.ndim == 2:
        channels = Channels(target_direct=d_t, target_indirect=i_t, mesh_total=total, mesh_direct=e0)
        # Y is linear: the photometric values are exactly the luminance of the channels'
        total, e0, d_t, i_t = (LUMINANCE @ a for a in (total, e0, d_t, i_t))
    error = None
    if prepared.coarse is not None:
        coarse = evaluate(prepared.coarse, reflectance, light_scale, method)
        error = error_estimate_of(d_t + i_t, coarse.target_total, i_t)
        seconds["error_estimate"] = coarse.seconds["bounces"]
    return Result(scene, prepared, total, e0, d_t, i_t, bounces, name, code, seconds, error, channels=channels)


@eqx.filter_jit
def _channels_jit(arrays: ModelArrays, operator: AbstractFormFactors, rho: Float[Array, "C M"], scale: Float[Array, "C L"],
                  method: Method, basis: None = None) -> tuple:
    """The model over a leading channel axis of the reflectances and light scales (geometry shared).

    A series is vmapped: each bounce is one product of G with the channels' three vectors.  A
    linear solve runs the channels one after the other (`lax.map`): vmapped, a dense LU would
    hold one factorised n x n matrix per channel at once, three times what a grey solve needs.
    """
    if isinstance(method, LinearSolve):
        return jax.lax.map(lambda rs: illuminance_model(arrays, operator, rs[0], rs[1], method), (rho, scale))
    return eqx.filter_vmap(illuminance_model, in_axes=(None, None, 0, 0, None))(arrays, operator, rho, scale, method)


def _solved(prepared: Prepared, rho: Float[Array, "*C M"], scale: Float[Array, "*C L"], method: Method
            ) -> tuple[tuple[Float[NDArray, "*C n"], Float[NDArray, "*C n"], Float[NDArray, "*C T"], Float[NDArray, "*C T"]], int, str, str]:
    """((E, E0 at the mesh points, direct, indirect at the targets), bounces, method's name, result code)
    of one solve (rho (M,)) or of one per channel (rho (C, M), no warm start), in float64."""
    channels = rho.ndim == 2
    basis = None if channels else prepared.basis

    def run(m: Method) -> tuple:
        return (_channels_jit if channels else _model_jit)(prepared.arrays, prepared.operator, rho, scale, m, basis)

    total, e0, d_t, i_t, sol = run(method)
    code = _worst(sol.result) if channels else result_name(sol.result)
    name = type(method).__name__
    if warm_started(basis, method):
        name += " (warm start)"
    bounces = int(np.max(np.asarray(sol.bounces_used)))
    if code == "max_bounces_reached" and isinstance(method, Series) and method.bounces is None:
        # "auto" promises the converged sum; near rho = 1 the series would need
        # thousands of bounces, which the linear solve gets in one go
        total, e0, d_t, i_t, sol = run(LinearSolve())
        code = _worst(sol.result) if channels else result_name(sol.result)
        name, bounces = f"Series({bounces} bounces, not converged) -> LinearSolve", -1
    arrays = tuple(np.asarray(jax.block_until_ready(a), dtype=np.float64) for a in (total, e0, d_t, i_t))
    return arrays, bounces, name, code


def _worst(result: RESULTS) -> str:
    """The worst result code of the channels' solves: "successful" only where every one is."""
    for k in ("nonfinite", "diverging", "max_bounces_reached"):
        if np.any(np.asarray(result == getattr(RESULTS, k))):
            return k
    return "successful"


#: the estimate is this many times the change from the coarse solution (twice the width: the
#: final mesh's two-grid one, `twogrid`, or a refined mesh's first pass) to the final one ...
ERROR_SAFETY = 2.0
#: ... plus this fraction of the indirect illuminance
ERROR_FLOOR = 0.01


def error_estimate_of(fine: Float[NDArray, " T"], coarse: Float[NDArray, " T"], indirect: Float[NDArray, " T"]) -> Float[NDArray, " T"]:
    """(T,) lux: ERROR_SAFETY * |fine - coarse| + ERROR_FLOOR * indirect.

    The mesh's error falls about as its width (first order, as the
    benchmark rooms' convergence against path-traced references shows), so
    the error at width W is about the change from 2W to W.  Convergence is
    not monotone point by point (a node moving across an edge), so against the stored references of
    the benchmark rooms the change alone covers 65-83 % of the points (22 % in the closed room, whose
    errors are tiny) and the floor alone, a percent of the indirect light, 87-100 %; together 98-100 %
    (README, "Accuracy").  The direct part is exact and adds nothing.
    """
    return ERROR_SAFETY * np.abs(np.asarray(fine) - np.asarray(coarse)) + ERROR_FLOOR * np.abs(np.asarray(indirect))


def solve_scene(scene: Scene, *, width: float | None = None, dtype: DTypeLike | None = None, warm_start: bool = False,
                error_estimate: bool | None = None, devices: Devices = None, max_memory: int | None = None, mesh: Mesh | None = None) -> Result:
    """`evaluate` of `prepare` (same options): what ``nishita-jax solve`` runs (with error_estimate=True).

    Maintained values where the scene gives maintenance factors, with the
    initial ones (every light at 1) in `Result.initial`.
    """
    prepared = prepare(scene, width=width, dtype=dtype, warm_start=warm_start, error_estimate=error_estimate, devices=devices,
                       max_memory=max_memory, mesh=mesh)
    result = evaluate(prepared)
    if np.all(scene.maintenance_factors() == 1.0):
        return result
    return dataclasses.replace(result, initial=evaluate(prepared, light_scale=np.ones(len(scene.lights))))


def render_scene(scene: Scene, *, view: str = "luminance", samples: int | None = None, isolux: bool = False,
                 devices: Devices = None, max_memory: int | None = None, supersample: str | None = None, mesh: Mesh | None = None) -> Picture:
    """The camera's view (`render.render`, its `supersample`) after a prepare and evaluate; "panels" also solves without
    shadows. devices, max_memory, mesh: as for `prepare`. ``metadata["solve_seconds"]``: the solve's stages (`Result.seconds`)."""
    if scene.camera is None:
        raise SceneError("camera: missing (render needs a [camera] table)")
    # a picture reads no sensor or grid: their direct light and weights are not computed
    prepared = prepare(scene, unshadowed_operator=(view == "panels"), devices=devices, max_memory=max_memory, targets=False, mesh=mesh)
    result = evaluate(prepared)
    unshadowed = evaluate(dataclasses.replace(prepared, operator=prepared.operator_unshadowed)).mesh_indirect if view == "panels" else None
    picture = render(scene, prepared.mesh, result.mesh_indirect, view=view, samples=samples, indirect_unshadowed=unshadowed,
                     isolux=isolux, indirect_rgb=None if result.channels is None else result.channels.mesh_indirect,
                     supersample=supersample)
    # the stages before the pixels, for --profile (the render's own are metadata["seconds"])
    return dataclasses.replace(picture, metadata={**picture.metadata, "solve_seconds": dict(result.seconds)})
