"""The scene: small frozen types with NumPy arrays inside.

A `Scene` is what the scene file describes (see ``SCENE_FORMAT.md``): a convex
room seen from inside, convex solids that block and reflect light, patches
(windows, doors, boards) with their own material, light sources, sensors,
grids and a camera.  It is built either by `nishita_jax.load_scene` from TOML,
which validates every key, or directly from Python, where the same checks run
in `Scene.__post_init__` via `nishita_jax.scenefile.validate`.

Light sources are kept apart from shapes (as in pbrt): each source type is its
own class with the geometry and photometry it needs, and each answers
`flux()` and `bounds()`; the illuminance they give is the business of
`nishita_jax.direct`.
"""

from __future__ import annotations

import dataclasses
from typing import Literal, Union

import numpy as np

from ._types import Float, Int, NDArray
from .errors import SceneError
from .geometry import ConvexPolyhedron, polygon_area, polygon_normal

__all__ = [
    "SceneError",
    "Surface",
    "Patch",
    "PointLight",
    "IESPointLight",
    "LinearLight",
    "AreaLight",
    "PolyhedronLight",
    "Light",
    "Sensor",
    "Grid",
    "Camera",
    "MeshSettings",
    "SolveSettings",
    "FitSettings",
    "Scene",
]


@dataclasses.dataclass(frozen=True, eq=False)
class Surface:
    """A convex polyhedron with one material per face.

    For the room (`is_room=True`) the receiving side of each face is the
    inside: its normals as seen by the light point inwards.
    """

    name: str
    polyhedron: ConvexPolyhedron
    face_materials: tuple[str, ...]
    is_room: bool = False


@dataclasses.dataclass(frozen=True, eq=False)
class Patch:
    """A convex polygon lying on a face of the room or of a solid."""

    vertices: Float[NDArray, "m 3"]
    material: str


@dataclasses.dataclass(frozen=True, eq=False)
class PointLight:
    """Isotropic point source; `intensity` in cd."""

    position: Float[NDArray, " 3"]
    intensity: float

    def flux(self) -> float:
        return 4.0 * np.pi * self.intensity

    def bounds(self) -> Float[NDArray, "2 3"]:
        return np.stack([self.position, self.position])


@dataclasses.dataclass(frozen=True, eq=False)
class IESPointLight:
    """Goniometric point source from an IES LM-63 file (type C).

    `aim` is the direction of vertical angle 0, `c0` that of horizontal angle
    0 (made orthogonal to aim); `scale` is the file's candela multiplier times
    its ballast factors times the scene's multiplier.  `photometry` is an
    `nishita_jax.ies.Photometry`.
    """

    position: Float[NDArray, " 3"]
    photometry: object
    aim: Float[NDArray, " 3"]
    c0: Float[NDArray, " 3"]
    scale: float
    path: str = ""

    def flux(self) -> float:
        return self.scale * float(self.photometry.flux())  # type: ignore[attr-defined]

    def bounds(self) -> Float[NDArray, "2 3"]:
        return np.stack([self.position, self.position])


@dataclasses.dataclass(frozen=True, eq=False)
class LinearLight:
    """Thin diffuse tube from `start` to `end`; `intensity` in cd per metre,
    seen perpendicular to the tube (at angle psi from the axis: intensity sin psi)."""

    start: Float[NDArray, " 3"]
    end: Float[NDArray, " 3"]
    intensity: float

    def flux(self) -> float:
        # a Lambertian line: dI = I sin(psi) dl, flux = pi^2 I L
        return float(np.pi**2 * self.intensity * np.linalg.norm(self.end - self.start))

    def bounds(self) -> Float[NDArray, "2 3"]:
        p = np.stack([self.start, self.end])
        return np.stack([p.min(axis=0), p.max(axis=0)])


@dataclasses.dataclass(frozen=True, eq=False)
class AreaLight:
    """Convex planar Lambertian polygon, `luminance` in cd/m², emitting on the
    side from which its vertices run counter-clockwise."""

    vertices: Float[NDArray, "m 3"]
    luminance: float

    @property
    def normal(self) -> Float[NDArray, " 3"]:
        return polygon_normal(self.vertices)

    def flux(self) -> float:
        return float(np.pi * self.luminance * polygon_area(self.vertices))

    def bounds(self) -> Float[NDArray, "2 3"]:
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])


@dataclasses.dataclass(frozen=True, eq=False)
class PolyhedronLight:
    """Convex solid each of whose faces has `luminance` (cd/m²), seen from outside."""

    polyhedron: ConvexPolyhedron
    luminance: float

    def flux(self) -> float:
        return float(np.pi * self.luminance * self.polyhedron.face_areas().sum())

    def bounds(self) -> Float[NDArray, "2 3"]:
        return self.polyhedron.bounds


Light = Union[PointLight, IESPointLight, LinearLight, AreaLight, PolyhedronLight]


@dataclasses.dataclass(frozen=True, eq=False)
class Sensor:
    name: str
    position: Float[NDArray, " 3"]
    normal: Float[NDArray, " 3"]
    measured: float | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class Grid:
    """nu x nv points: point (i, j) = origin + u i/(nu-1) + v j/(nv-1)."""

    name: str
    origin: Float[NDArray, " 3"]
    u: Float[NDArray, " 3"]
    v: Float[NDArray, " 3"]
    nu: int
    nv: int
    normal: Float[NDArray, " 3"]

    def points(self) -> Float[NDArray, "n 3"]:
        """Points with i (along u) fastest, as in the CSV."""
        fi = np.arange(self.nu) / (self.nu - 1) if self.nu > 1 else np.zeros(1)
        fj = np.arange(self.nv) / (self.nv - 1) if self.nv > 1 else np.zeros(1)
        jj, ii = np.meshgrid(fj, fi, indexing="ij")
        return self.origin + ii.reshape(-1, 1) * self.u + jj.reshape(-1, 1) * self.v

    def indices(self) -> Int[NDArray, "n 2"]:
        jj, ii = np.meshgrid(np.arange(self.nv), np.arange(self.nu), indexing="ij")
        return np.stack([ii.ravel(), jj.ravel()], axis=1)


@dataclasses.dataclass(frozen=True, eq=False)
class Camera:
    eye: Float[NDArray, " 3"]
    target: Float[NDArray, " 3"]
    up: Float[NDArray, " 3"]
    fov: float = 60.0
    width: int = 640
    height: int = 480
    samples: int = 4


@dataclasses.dataclass(frozen=True)
class MeshSettings:
    #: W of eq. (10) in metres; None: chosen by the program (`mesh.default_width`)
    width: float | None = None


@dataclasses.dataclass(frozen=True)
class SolveSettings:
    bounces: int | Literal["auto"] = "auto"
    tol: float = 1e-3
    method: Literal["series", "solve"] = "series"
    shadows: bool = True


@dataclasses.dataclass(frozen=True)
class FitSettings:
    free: tuple[str, ...] = ()
    light_scale: bool = False


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    materials: dict[str, float]
    room: Surface | None = None
    solids: tuple[Surface, ...] = ()
    patches: tuple[Patch, ...] = ()
    lights: tuple[Light, ...] = ()
    sensors: tuple[Sensor, ...] = ()
    grids: tuple[Grid, ...] = ()
    camera: Camera | None = None
    mesh: MeshSettings = MeshSettings()
    solve: SolveSettings = SolveSettings()
    fit: FitSettings = FitSettings()
    name: str = ""
    source_path: str | None = None
    #: absolute paths of the files the scene was read from (the scene file,
    #: its IES and mesh files): what no command may write over
    inputs: tuple[str, ...] = ()

    @property
    def surfaces(self) -> tuple[Surface, ...]:
        """The room first (if any), then the solids."""
        return ((self.room,) if self.room is not None else ()) + self.solids

    def bounds(self) -> Float[NDArray, "2 3"]:
        boxes = [s.polyhedron.bounds for s in self.surfaces] + [l.bounds() for l in self.lights]
        boxes += [np.stack([s.position, s.position]) for s in self.sensors]
        if not boxes:
            return np.zeros((2, 3))
        b = np.concatenate(boxes)
        return np.stack([b.min(axis=0), b.max(axis=0)])

    @property
    def length_scale(self) -> float:
        """Diagonal of the scene's bounding box: the unit of every tolerance."""
        lo, hi = self.bounds()
        return float(max(np.linalg.norm(hi - lo), 1e-300))

    def with_reflectances(self, reflectance: dict[str, float]) -> "Scene":
        return dataclasses.replace(self, materials={**self.materials, **reflectance})
