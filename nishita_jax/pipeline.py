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
from typing import Any, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._tolerance import TOL
from ._types import Array, Float, Int, NDArray
from .errors import InternalError, SceneError
from .formfactor import AbstractFormFactors, DenseFormFactors
from .scene import Scene
from .sensors import Targets, scene_targets, target_weights, targets_on_faces
from .solve import Series

__all__ = ["Prepared", "Result", "prepare", "illuminance_model", "evaluate", "solve_scene", "render_scene", "method_for"]


class ModelArrays(eqx.Module):
    """Geometry-only arrays the JAX model reads (passed as arguments, never closed over)."""

    direct_mesh: Float[Array, "L n"]
    point_material: Int[Array, " n"]
    direct_targets: Float[Array, "L T"]
    bilinear_index: Int[Array, "T 4"]
    bilinear_weight: Float[Array, "T 4"]
    gather_rows: Float[Array, "Tg n"]
    gather_targets: Int[Array, " Tg"]


@dataclasses.dataclass(frozen=True, eq=False)
class Prepared:
    scene: Scene
    mesh: Any
    targets: Targets
    arrays: ModelArrays
    operator: AbstractFormFactors
    operator_unshadowed: AbstractFormFactors | None
    material_names: tuple[str, ...]
    light_names: tuple[str, ...]
    seconds: dict
    stats: dict
    # a `warmstart.ReflectanceBasis` when prepared with warm_start=True
    basis: Any | None = None

    def reflectance_vector(self, reflectance: dict[str, float] | None = None) -> Float[NDArray, " M"]:
        mats = {**self.scene.materials, **(reflectance or {})}
        return np.array([mats[m] for m in self.material_names], dtype=np.float64)


def _owner_of_points(scene: Scene, surface_index: NDArray) -> NDArray:
    """Solid index (into scene.solids) of the surface a point lies on, -1 for the room."""
    offset = 1 if scene.room is not None else 0
    return np.where(surface_index >= offset, surface_index - offset, -1)


def method_for(scene: Scene):
    from .solve import LinearSolve, Series

    s = scene.solve
    if s.method == "solve":
        return LinearSolve()
    return Series(bounces=None if s.bounces == "auto" else int(s.bounces), rtol=s.tol)


def prepare(scene: Scene, *, width: float | None = None, unshadowed_operator: bool = False, dtype=None,
            warm_start: bool = False) -> Prepared:
    """All the geometry-only work for `scene` (see the module docstring).

    warm_start: also build a `warmstart.ReflectanceBasis` at the scene's
    reflectances (dense form factors only; one product G U), so that every
    `evaluate` with other reflectances starts its series from a Galerkin
    guess: 2-3 products with G instead of about 10, for loops such as a fit.
    """
    from .formfactor import mesh_operator
    from .mesh import build_mesh
    from .lights import direct_illuminance
    from .nearfield import mesh_positions
    from .visibility import Occluders, PackedVisibility, visibility_matrix

    seconds: dict[str, float] = {}
    stats: dict[str, Any] = {}
    clock = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        seconds[name] = seconds.get(name, 0.0) + now - clock
        clock = now

    scale = scene.length_scale
    mesh = build_mesh(scene, width if width is not None else scene.mesh.width)
    stats["mesh"] = mesh.stats.summary()
    lap("mesh")

    # Every mesh quantity (E0, v_ij, form factors) is evaluated at the area
    # centroid of what the point stands for, not at its node: a node on a room
    # edge lies in the adjacent wall's plane and would see only half the room.
    positions = mesh_positions(mesh)
    occluder_polys = [s.polyhedron for s in scene.solids]
    shadows = scene.solve.shadows
    mesh_owner = _owner_of_points(scene, mesh.surface)
    direct_mesh = direct_illuminance(positions, mesh.normals, scene.lights, occluder_polys, owner=mesh_owner,
                                     length_scale=scale, shadows=shadows)
    targets = scene_targets(scene)
    target_face, target_owner, covered = targets_on_faces(scene, mesh, targets)
    direct_targets = direct_illuminance(targets.points, targets.normals, scene.lights, occluder_polys, owner=target_owner,
                                        length_scale=scale, shadows=shadows)
    stats["direct"] = {"mesh": getattr(direct_mesh, "stats", {}), "targets": getattr(direct_targets, "stats", {})}
    lap("direct")

    occluders = Occluders(occluder_polys)
    if shadows:
        vis = visibility_matrix(occluders, positions, mesh.normals, length_scale=scale)
    else:
        vis = PackedVisibility.all_ones(mesh.n)
    stats["visibility"] = vis.stats
    lap("visibility")

    operator = mesh_operator(mesh, vis, dtype=dtype)
    operator_unshadowed = None
    if unshadowed_operator:
        operator_unshadowed = mesh_operator(mesh, PackedVisibility.all_ones(mesh.n), dtype=dtype)
    stats["form_factors"] = operator.stats
    lap("form_factors")

    T = len(targets.points)
    idx, w, gather_targets, rows = target_weights(mesh, positions, targets, target_face, covered, occluders, length_scale=scale, shadows=shadows,
                                                  surfaces=scene.surfaces)
    stats["targets"] = {"interpolated": int(T - len(gather_targets)), "gathered": int(len(gather_targets))}
    lap("sensors")

    material_names = tuple(mesh.material_names)
    ftype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    arrays = ModelArrays(
        direct_mesh=jnp.asarray(np.asarray(direct_mesh.per_light).reshape(len(scene.lights), mesh.n), dtype=ftype),
        point_material=jnp.asarray(mesh.material, dtype=jnp.int32),
        direct_targets=jnp.asarray(np.asarray(direct_targets.per_light).reshape(len(scene.lights), T), dtype=ftype),
        bilinear_index=jnp.asarray(idx, dtype=jnp.int32),
        bilinear_weight=jnp.asarray(w, dtype=ftype),
        gather_rows=jnp.asarray(rows, dtype=ftype),
        gather_targets=jnp.asarray(gather_targets, dtype=jnp.int32),
    )
    light_names = tuple(f"light[{k}]" for k in range(len(scene.lights)))
    basis = None
    if warm_start:
        from .warmstart import reflectance_basis

        if isinstance(operator, DenseFormFactors) and mesh.n:
            rho0 = np.array([scene.materials[m] for m in material_names], dtype=np.float64)
            basis = reflectance_basis(operator, arrays.point_material, arrays.direct_mesh, rho0)
            stats["warm_start"] = {"basis_vectors": int(basis.gu.shape[1])}
        else:
            stats["warm_start"] = {"basis_vectors": 0, "why": "tiled form factors (or no mesh): no basis, cold starts"}
        lap("warm_start")
    return Prepared(scene, mesh, targets, arrays, operator, operator_unshadowed, material_names, light_names, seconds, stats, basis)


def _warm(basis, method) -> bool:
    """Does this solve start from the basis' guess?  Only an "auto" series: a fixed K is the
    K-bounce sum itself, and a linear solve needs no start."""
    return basis is not None and isinstance(method, Series) and method.bounces is None


def illuminance_model(arrays: ModelArrays, operator, rho_materials: Float[Array, " M"], light_scale: Float[Array, " L"], method,
                      basis=None):
    """Pure JAX: (E at mesh points, E0 at mesh points, direct, indirect at targets, solution).

    Everything geometric comes in through `arrays` and `operator`; only the
    reflectances and the light scales are variables.  basis: a
    `warmstart.ReflectanceBasis`, whose guess starts an "auto" series.
    """
    from .solve import solve_interreflection
    from .warmstart import basis_guess

    rho = rho_materials[arrays.point_material]
    e0 = light_scale @ arrays.direct_mesh
    guess = basis_guess(basis, rho_materials, light_scale, e0) if _warm(basis, method) else None
    sol = solve_interreflection(operator, rho, e0, method=method, throw=False, guess=guess)
    indirect_mesh = sol.total - e0
    direct_t = light_scale @ arrays.direct_targets
    if arrays.bilinear_index.shape[1] and indirect_mesh.shape[0]:
        ind_t = jnp.sum(arrays.bilinear_weight * indirect_mesh[arrays.bilinear_index], axis=1)
    else:
        ind_t = jnp.zeros_like(direct_t)
    if arrays.gather_rows.shape[0]:
        ind_t = ind_t.at[arrays.gather_targets].set(arrays.gather_rows @ (rho * sol.total))
    return sol.total, e0, direct_t, ind_t, sol


_model_jit = eqx.filter_jit(illuminance_model)


@dataclasses.dataclass(frozen=True, eq=False)
class Result:
    scene: Scene
    prepared: Prepared
    mesh_total: NDArray
    mesh_direct: NDArray
    target_direct: NDArray
    target_indirect: NDArray
    bounces: int
    method: str
    result_code: str
    seconds: dict

    @property
    def mesh_points(self) -> int:
        return int(self.prepared.mesh.n)

    @property
    def mesh_indirect(self) -> NDArray:
        return self.mesh_total - self.mesh_direct

    @property
    def operator_kind(self) -> str:
        return self.prepared.operator.kind

    @property
    def target_total(self) -> NDArray:
        return self.target_direct + self.target_indirect

    @property
    def sensor_names(self) -> tuple[str, ...]:
        return self.prepared.targets.names[: self.prepared.targets.n_sensors]

    @property
    def sensor_direct(self) -> NDArray:
        return self.target_direct[: self.prepared.targets.n_sensors]

    @property
    def sensor_indirect(self) -> NDArray:
        return self.target_indirect[: self.prepared.targets.n_sensors]

    @property
    def sensor_total(self) -> NDArray:
        return self.target_total[: self.prepared.targets.n_sensors]

    def rows(self):
        t = self.prepared.targets
        for k, name in enumerate(t.names):
            yield name, t.points[k], t.normals[k], self.target_direct[k], self.target_indirect[k], self.target_total[k]

    def grid_stats(self) -> list[dict]:
        out = []
        for name, sl in self.prepared.targets.grid_slices:
            e = self.target_total[sl]
            mean = float(e.mean())
            out.append({"name": name, "min": float(e.min()), "mean": mean, "max": float(e.max()),
                        "uniformity": float(e.min() / mean) if mean > 0 else 0.0})
        return out

    def summary(self) -> dict:
        return {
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
                for n, d, i in zip(self.sensor_names, self.sensor_direct, self.sensor_indirect)
            ],
            "skipped": _plain(self.prepared.stats),
        }


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        return float(x)
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (int, str, bool)) or x is None:
        return x
    return str(x)


def evaluate(prepared: Prepared, reflectance: dict[str, float] | None = None, light_scale: Sequence[float] | None = None,
             method=None) -> Result:
    scene = prepared.scene
    method = method if method is not None else method_for(scene)
    t0 = time.perf_counter()
    rho = jnp.asarray(prepared.reflectance_vector(reflectance))
    scale = jnp.ones(len(scene.lights)) if light_scale is None else jnp.asarray(light_scale, dtype=rho.dtype)
    total, e0, d_t, i_t, sol = _model_jit(prepared.arrays, prepared.operator, rho, scale, method, prepared.basis)
    code = _result_name(sol)
    name = type(method).__name__
    if _warm(prepared.basis, method):
        name += " (warm start)"
    bounces = int(np.asarray(sol.bounces_used))
    if code == "max_bounces_reached" and isinstance(method, Series) and method.bounces is None:
        # "auto" promises the converged sum; near rho = 1 the series would need
        # thousands of bounces, which the linear solve gets in one go
        from .solve import LinearSolve

        total, e0, d_t, i_t, sol = _model_jit(prepared.arrays, prepared.operator, rho, scale, LinearSolve())
        code, name, bounces = _result_name(sol), f"Series({bounces} bounces, not converged) -> LinearSolve", -1
    total, e0, d_t, i_t = (np.asarray(jax.block_until_ready(a), dtype=np.float64) for a in (total, e0, d_t, i_t))
    seconds = dict(prepared.seconds)
    seconds["bounces"] = time.perf_counter() - t0
    for arr in (total, d_t, i_t):
        if not np.all(np.isfinite(arr)):
            raise InternalError(f"the interreflection did not give finite values ({code})")
    return Result(scene, prepared, total, e0, d_t, i_t, bounces, name, code, seconds)


def _result_name(sol) -> str:
    from . import solve as _solve

    name_of = getattr(_solve, "result_name", None)
    if name_of is not None:
        return str(name_of(sol.result))
    return str(np.asarray(sol.result))


def solve_scene(scene: Scene, **kwargs) -> Result:
    return evaluate(prepare(scene, **kwargs))


def render_scene(scene: Scene, *, view: str = "luminance", samples: int | None = None, isolux: bool = False):
    from .render import render

    if scene.camera is None:
        raise SceneError("camera: missing (render needs a [camera] table)")
    prepared = prepare(scene, unshadowed_operator=(view == "panels"))
    result = evaluate(prepared)
    unshadowed = None
    if view == "panels":
        alt = dataclasses.replace(prepared, operator=prepared.operator_unshadowed)
        unshadowed = evaluate(alt).mesh_indirect
    return render(scene, prepared.mesh, result.mesh_indirect, view=view, samples=samples, indirect_unshadowed=unshadowed,
                  isolux=isolux)
