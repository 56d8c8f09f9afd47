"""nishita-jax: exact direct illuminance with soft shadows plus diffuse
interreflection in rooms of convex polyhedra, after Nishita & Nakamae (1985).

Importing the package leaves JAX's configuration as it is: JAX computes in
float32 unless float64 is switched on, and the accuracy targets here are set
in float64, so call `enable_float64` first (the command line does; see
`nishita_jax.precision` and the README's "Precision").
"""

import importlib as _importlib

from .batch import BatchResult, solve_batch
from .examples import example_names, example_path, load_example
from .errors import ArgumentError, GeometryError, IESError, InputError, InternalError, NishitaError, SceneError, UsageError
from .formfactor import AbstractFormFactors, DenseFormFactors, TiledFormFactors, make_operator, mesh_operator
from .gather import gather_matrix, mesh_gather_matrix
from .nearfield import mesh_positions
from .geometry import ConvexPolyhedron, box_polyhedron, hull_polyhedron
from .ies import Photometry, load_ies, parse_ies
from .lights import DirectResult, Light, direct_illuminance
from .mesh import FaceGrid, Mesh, MeshStats, build_mesh, default_width, interpolation_weights
from .pipeline import Prepared, Result, evaluate, illuminance_model, prepare, render_scene, solve_scene
from .precision import enable_float64
from .warmstart import ReflectanceBasis, reflectance_basis
from .scene import (
    AreaLight,
    Camera,
    FitSettings,
    Grid,
    IESPointLight,
    LDTPointLight,
    LinearLight,
    MeshSettings,
    Patch,
    PointLight,
    PolyhedronLight,
    Scene,
    Sensor,
    SolveSettings,
    Surface,
)
from .scenefile import load_scene, loads_scene, scene_from_dict, scene_to_dict
from .sensors import Targets, scene_targets
from .solve import RESULTS, InterreflectionSolution, LinearSolve, Series, result_name, solve_interreflection
from .uncertainty import FitResult
from .visibility import Occluders, PackedVisibility, visibility_matrix

__version__ = "0.1.0"

# Fitting pulls in optimistix (slow to import); a cold `nishita-jax solve`
# should not pay for it, so `fit` is imported on first use.
_LAZY = {"fit_scene": "fit", "sensor_jacobian": "fit"}


def __getattr__(name: str) -> object:
    if name in _LAZY:
        value = getattr(_importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'nishita_jax' has no attribute '{name}'")

__all__ = [
    "ArgumentError",
    "InputError",
    "InternalError",
    "NishitaError",
    "UsageError",
    "RESULTS",
    "AreaLight",
    "ReflectanceBasis",
    "reflectance_basis",
    "BatchResult",
    "AbstractFormFactors",
    "DenseFormFactors",
    "FitResult",
    "IESError",
    "Occluders",
    "PackedVisibility",
    "Photometry",
    "Targets",
    "TiledFormFactors",
    "fit_scene",
    "gather_matrix",
    "load_ies",
    "make_operator",
    "mesh_gather_matrix",
    "mesh_operator",
    "mesh_positions",
    "parse_ies",
    "result_name",
    "scene_targets",
    "sensor_jacobian",
    "solve_batch",
    "visibility_matrix",
    "Camera",
    "ConvexPolyhedron",
    "DirectResult",
    "enable_float64",
    "example_names",
    "example_path",
    "load_example",
    "FaceGrid",
    "FitSettings",
    "GeometryError",
    "Grid",
    "IESPointLight",
    "InterreflectionSolution",
    "LDTPointLight",
    "Light",
    "LinearLight",
    "LinearSolve",
    "Mesh",
    "MeshSettings",
    "MeshStats",
    "Patch",
    "PointLight",
    "PolyhedronLight",
    "Prepared",
    "Result",
    "Scene",
    "SceneError",
    "Sensor",
    "Series",
    "SolveSettings",
    "Surface",
    "box_polyhedron",
    "build_mesh",
    "default_width",
    "direct_illuminance",
    "evaluate",
    "hull_polyhedron",
    "illuminance_model",
    "interpolation_weights",
    "load_scene",
    "loads_scene",
    "prepare",
    "render_scene",
    "scene_from_dict",
    "scene_to_dict",
    "solve_interreflection",
    "solve_scene",
]
