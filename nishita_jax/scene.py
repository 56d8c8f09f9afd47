"""The scene: small frozen types with NumPy arrays inside.

A `Scene` is what the scene file describes (see ``SCENE_FORMAT.md``): a convex
room seen from inside, convex solids that block and reflect light, patches
(windows, doors, boards) with their own material, light sources, sensors,
grids and a camera.  It is built either by `nishita_jax.load_scene` from TOML,
which validates every key, or directly from Python; either way
`Scene.__post_init__` checks what the parts hold (materials that exist,
reflectances in [0, 1), finite arrays, non-zero normals, counts and settings
in range: the rules of `nishita_jax.rules`, which the reader applies too)
and refuses a broken part with a `SceneError` naming it (``patch[1].vertices:
...``, ``sensor[0].normal: ...``).  Light sources validate themselves.

What the scene decides once, for every stage:

* the length scale, the unit of every tolerance (`TOL`): the diagonal of the
  bounding box of the surfaces and the light sources (`length_scale_of`).
  Sensors and grids measure the scene without shaping it: a sensor far
  away changes no tolerance;
* the global face numbering, room first then the solids (`face_offsets`);
* the face(s) each patch lies on (`place_patch`), kept as `Patch.faces`: the
  mesh, the renderer and the exporters read them and never decide again.

Light sources are kept apart from shapes (as in pbrt): each source type is its
own class in `nishita_jax.lights` (re-exported here), with the geometry and
photometry it needs, and each answers the questions of the `Light` protocol.
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Mapping, Sequence

import numpy as np

from . import rules
from ._polyclip import clip_halfspaces, pad_polygons, polygon_area_batch
from ._tolerance import TOL
from ._types import Bool, Float, Int, NDArray
from .en12464 import requirement_rule
from .placement import check_lights
from .errors import ArgumentError, SceneError
from .geometry import ConvexPolyhedron, inside_polygon, polygon_normal
from .ugr import Observer
from .daylight import Window
from .colour import RGB, checked_colours, light_channels, luminance
from .lights import AreaLight, IESPointLight, LDTPointLight, Light, LinearLight, PointLight, PolyhedronLight
from .settings import MAX_BOUNCES, FitSettings, MeshSettings, SolveSettings
from .skysettings import SkySettings, daylight_factor

__all__ = [
    "SceneError",
    "Surface",
    "Patch",
    "PointLight",
    "IESPointLight",
    "LDTPointLight",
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
    "face_offsets",
    "length_scale_of",
    "place_patch",
    "check_grid_axes",
    "maintenance_rule",
    "MAX_GRID_SIDE",
    "MAX_GRID_POINTS",
    "MAX_BOUNCES",
    "MAX_SAMPLES",
    "MAX_READING",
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

    def __post_init__(self) -> None:
        object.__setattr__(self, "face_materials", tuple(self.face_materials))

    def check(self, where: str, materials: Mapping[str, float]) -> None:
        """Refuse (SceneError naming `where`) a face count that does not match, a
        material without a reflectance, or a polyhedron that is not finite."""
        n = len(self.polyhedron.faces)
        if len(self.face_materials) != n:
            raise SceneError(f"{where}.face_materials: {len(self.face_materials)} materials for {n} faces")
        for k, name in enumerate(self.face_materials):
            rules.known_material(rules.string(name, rules.at(f"{where}.face_materials[{k}]")), materials,
                                 rules.at(f"{where}.face_materials[{k}]"))
        rules.finite(self.polyhedron.vertices, rules.at(f"{where}.polyhedron.vertices"))
        rules.finite(self.polyhedron.planes, rules.at(f"{where}.polyhedron.planes"))


@dataclasses.dataclass(frozen=True, eq=False)
class Patch:
    """A convex polygon lying on a face of the room or of a solid, with its own material.

    vertices: (m, 3) float64, in either orientation.
    faces:    the global face ids (`face_offsets`) of the faces it lies on,
              filled in by the `Scene` that holds it (`place_patch`; a value
              given here is replaced): first the face that holds all of it
              (`face`: the one it is drawn on), then every other coplanar face
              it overlaps, ascending (a rug on the floor also lies on the
              underside of the desk resting there, and the mesh needs both).
    """

    vertices: Float[NDArray, "m 3"]
    material: str
    faces: tuple[int, ...] = ()
    #: glazing: the diffuse transmittance through which the sky and the sun are seen
    #: (on a face of the room; None: opaque)
    transmittance: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices", np.asarray(self.vertices, dtype=np.float64))
        object.__setattr__(self, "faces", tuple(int(g) for g in self.faces))

    @property
    def face(self) -> int:
        """The global id of the face that holds the patch."""
        if not self.faces:
            raise ArgumentError("Patch.face: the patch is not placed on a face yet (a Scene places its patches)")
        return self.faces[0]

    def check(self, where: str, materials: Mapping[str, float]) -> None:
        """Refuse a polygon that is not finite, convex and planar, or an unknown material."""
        v = rules.finite(self.vertices, rules.at(f"{where}.vertices"))
        if v.ndim != 2 or v.shape[1] != 3:
            raise SceneError(f"{where}.vertices: must be an (m, 3) array of points, got shape {v.shape}")
        rules.polygon(v, rules.at(f"{where}.vertices"))
        rules.known_material(rules.string(self.material, rules.at(f"{where}.material")), materials, rules.at(f"{where}.material"))
        if self.transmittance is not None:
            object.__setattr__(self, "transmittance", rules.number(self.transmittance, rules.at(f"{where}.transmittance"), lo=0.0, hi=1.0))


def _unit(vector: object) -> Float[NDArray, " 3"]:
    # a normal as the scene keeps it: float64, of unit length unless it is zero
    # or not finite (those are refused by the check, which can name the part)
    v = np.asarray(vector, dtype=np.float64)
    length = np.linalg.norm(v)
    return v / length if np.isfinite(length) and length > 0.0 else v


def _vector(value: object, where: str) -> Float[NDArray, " 3"]:
    v = rules.finite(value, rules.at(where))
    if v.shape != (3,):
        raise SceneError(f"{where}: must be [x, y, z], got shape {v.shape}")
    return v


#: the largest meter reading believed (lux): full sunlight is about 1.2e5; the
#: fit squares residuals, and far beyond this they overflow
MAX_READING = 1e15


@dataclasses.dataclass(frozen=True, eq=False)
class Sensor:
    """A point and the normal of the surface it measures (normalised when built)."""

    name: str
    position: Float[NDArray, " 3"]
    normal: Float[NDArray, " 3"]
    measured: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", np.asarray(self.position, dtype=np.float64))
        object.__setattr__(self, "normal", _unit(self.normal))
        if rules.is_number(self.measured) and abs(self.measured) <= sys.float_info.max:  # type: ignore[arg-type]
            # beyond float range it stays as given, and `check` refuses it by name
            object.__setattr__(self, "measured", float(self.measured))  # type: ignore[arg-type]

    def check(self, where: str) -> None:
        """Refuse a position or normal that is not finite, a zero normal, a negative reading."""
        _vector(self.position, f"{where}.position")
        rules.nonzero(_vector(self.normal, f"{where}.normal"), rules.at(f"{where}.normal"))
        if self.measured is not None:
            rules.number(self.measured, rules.at(f"{where}.measured"), lo=0.0, hi=MAX_READING)


#: the largest nu or nv of a grid, and the most points one grid may hold.
MAX_GRID_SIDE = 100_000
MAX_GRID_POINTS = 10_000_000


def check_grid_axes(where: str, nu: object, nv: object, u: object, v: object) -> None:
    """A grid's counts in [1, MAX_GRID_SIDE] (at most MAX_GRID_POINTS points), and its u
    (v) finite and, with more than one point along it, not zero."""
    nu = rules.integer(nu, rules.at(f"{where}.nu"), lo=1, hi=MAX_GRID_SIDE)
    nv = rules.integer(nv, rules.at(f"{where}.nv"), lo=1, hi=MAX_GRID_SIDE)
    if nu * nv > MAX_GRID_POINTS:
        raise SceneError(f"{where}.nu: nu * nv = {nu * nv} points is more than 10 million")
    for key, n, axis in (("u", nu, u), ("v", nv, v)):
        if n > 1 and not np.linalg.norm(_vector(axis, f"{where}.{key}")) > 0:
            raise SceneError(f"{where}.{key}: must not be the zero vector when n{key} > 1")


@dataclasses.dataclass(frozen=True, eq=False)
class Grid:
    """nu x nv points: point (i, j) = origin + u i/(nu-1) + v j/(nv-1); normal normalised when built."""

    name: str
    origin: Float[NDArray, " 3"]
    u: Float[NDArray, " 3"]
    v: Float[NDArray, " 3"]
    nu: int
    nv: int
    normal: Float[NDArray, " 3"]
    #: EN 12464-1 minimums on its results, (quantity, value) (`en12464.REQUIREMENTS`)
    require: tuple[tuple[str, float], ...] = ()
    #: a convex polygon (m, 3) in the grid's plane: only the points inside it belong to
    #: the grid (a calculation surface bounded by a face or a polygon, `surfaces.py`); None: all
    within: Float[NDArray, "m 3"] | None = None
    #: also report cylindrical illuminance Ez (and the modelling ratio Ez/Eh) at its points (`cylindrical.py`)
    cylindrical: bool = False
    #: a horizontal direction: also report the semi-cylindrical illuminance facing it
    semicylindrical: Float[NDArray, " 3"] | None = None

    def __post_init__(self) -> None:
        for key in ("origin", "u", "v"):
            object.__setattr__(self, key, np.asarray(getattr(self, key), dtype=np.float64))
        object.__setattr__(self, "normal", _unit(self.normal))
        object.__setattr__(self, "require", tuple(self.require.items()) if isinstance(self.require, Mapping) else tuple(self.require))
        if self.within is not None:
            object.__setattr__(self, "within", np.asarray(self.within, dtype=np.float64))
        if self.semicylindrical is not None:
            object.__setattr__(self, "semicylindrical", np.asarray(self.semicylindrical, dtype=np.float64))

    def check(self, where: str) -> None:
        """Refuse counts out of range, vectors that are not finite, a zero u or v with
        more than one point along it, a zero normal."""
        check_grid_axes(where, self.nu, self.nv, self.u, self.v)
        _vector(self.origin, f"{where}.origin")
        rules.nonzero(_vector(self.normal, f"{where}.normal"), rules.at(f"{where}.normal"))
        requirement_rule(dict(self.require), rules.at(f"{where}.require"))
        if "Ez" in dict(self.require) and not self.cylindrical:
            raise SceneError(f"{where}.require: Ez is the cylindrical illuminance: it needs cylindrical = true on the grid")
        if self.within is not None:
            rules.polygon(rules.finite(self.within, rules.at(f"{where}.within")), rules.at(f"{where}.within"))
            if not self.kept().any():
                raise SceneError(f"{where}.within: no point of the grid lies inside it")
        if self.semicylindrical is not None:
            h = _vector(self.semicylindrical, f"{where}.semicylindrical")
            if not np.hypot(h[0], h[1]) > 0:
                raise SceneError(f"{where}.semicylindrical: must have a horizontal component (the direction the half cylinder faces)")

    def kept(self) -> Bool[NDArray, " N"]:
        """(nu * nv,) bool, i fastest: which points of the parallelogram belong to the grid."""
        full = self._lattice()
        if self.within is None:
            return np.ones(len(full), dtype=bool)
        size = float(np.linalg.norm(self.u) + np.linalg.norm(self.v)) + 1.0
        poly = self.within if polygon_normal(self.within) @ self.normal >= 0 else self.within[::-1]
        return inside_polygon(full, poly, self.normal, 1e-9 * size)

    def _lattice(self) -> Float[NDArray, "N 3"]:
        fi = np.arange(self.nu) / (self.nu - 1) if self.nu > 1 else np.zeros(1)
        fj = np.arange(self.nv) / (self.nv - 1) if self.nv > 1 else np.zeros(1)
        jj, ii = np.meshgrid(fj, fi, indexing="ij")
        return self.origin + ii.reshape(-1, 1) * self.u + jj.reshape(-1, 1) * self.v

    def points(self) -> Float[NDArray, "n 3"]:
        """Points with i (along u) fastest, as in the CSV (those inside `within` only)."""
        full = self._lattice()
        return full if self.within is None else full[self.kept()]

    def indices(self) -> Int[NDArray, "n 2"]:
        jj, ii = np.meshgrid(np.arange(self.nv), np.arange(self.nu), indexing="ij")
        both = np.stack([ii.ravel(), jj.ravel()], axis=1)
        return both if self.within is None else both[self.kept()]

    @property
    def count(self) -> int:
        """The number of points of the grid."""
        return self.nu * self.nv if self.within is None else int(self.kept().sum())

    def to_dict(self) -> dict:
        """The ``[[grid]]`` table of this grid (what differs from the defaults)."""
        def plain(a: NDArray) -> list:
            return np.asarray(a, dtype=float).tolist()
        return {"name": self.name, "origin": plain(self.origin), "u": plain(self.u), "v": plain(self.v), "nu": self.nu, "nv": self.nv,
                "normal": plain(self.normal), **({"require": dict(self.require)} if self.require else {}),
                **({"within": plain(self.within)} if self.within is not None else {}),
                **({"cylindrical": True} if self.cylindrical else {}),
                **({"semicylindrical": plain(self.semicylindrical)} if self.semicylindrical is not None else {})}


#: the most samples per pixel, for ``[camera] samples`` and ``render --samples``
MAX_SAMPLES = 1024


@dataclasses.dataclass(frozen=True, eq=False)
class Camera:
    eye: Float[NDArray, " 3"]
    target: Float[NDArray, " 3"]
    up: Float[NDArray, " 3"]
    fov: float = 60.0
    width: int = 640
    height: int = 480
    samples: int = 4
    supersample: str = "edges"  # `supersample.SUPERSAMPLE`


def face_offsets(surfaces: Sequence[Surface]) -> Int[NDArray, " S1"]:
    """(len(surfaces) + 1,) int64: global face id = offsets[surface] + face.

    The one numbering of faces: the room first (when there is one), then the
    solids, each in the order of its polyhedron's faces.
    """
    counts = [len(s.polyhedron.faces) for s in surfaces]
    return np.concatenate([[0], np.cumsum(counts, dtype=np.int64)]).astype(np.int64)


def maintenance_rule(value: object, err: rules.Err) -> float:
    """A maintenance factor: maintained / initial illuminance, a number in (0, 1]."""
    return rules.number(value, err, lo=0.0, hi=1.0, lo_open=True)


def length_scale_of(surfaces: Sequence[Surface], lights: Sequence["Light"]) -> float:
    """The diagonal of the bounding box of the surfaces and light sources: the unit of every tolerance.

    Sensors and grids are left out: they measure the scene and do not shape
    it, and one far away would loosen every tolerance of the rest (a floor
    grid point moved by 72 % for a sensor 1,000 km off).  A scene without
    extent (nothing, or one point source) measures in metres.
    """
    boxes = [s.polyhedron.bounds for s in surfaces] + [light.bounds() for light in lights]
    if not boxes:
        return 1.0
    extent = float(np.linalg.norm(np.ptp(np.concatenate(boxes), axis=0)))
    return extent if extent > 0.0 else 1.0


def place_patch(vertices: Float[NDArray, "m 3"], surfaces: Sequence[Surface], length_scale: float) -> tuple[int, ...]:
    """The global ids of the faces a patch lies on (see `Patch.faces`); () if none holds it.

    A face holds the patch when every vertex lies within ``tol`` of the
    face's plane and inside its polygon by as much, ``tol`` being
    ``TOL.on_face`` times the length scale, or twice ``TOL.planar`` times the
    patch's extent where the patch's own (accepted) planarity needs more.
    The first face that holds it comes first; then every other face in whose
    plane the patch lies within ``tol`` and which it overlaps with more than
    ``TOL.area`` times the squared length scale.
    """
    v = np.asarray(vertices, dtype=np.float64)
    # a patch is accepted off its own plane by up to TOL.planar times about its
    # diameter (`rules.polygon`): twice its extent leaves that room on any face
    tol = max(TOL.planar * 2 * float(np.ptp(v, axis=0).max()), TOL.on_face * length_scale)
    holder: int | None = None
    others: list[int] = []
    offsets = face_offsets(surfaces)
    for si, surface in enumerate(surfaces):
        poly = surface.polyhedron
        near = np.max(np.abs(v @ poly.planes[:, :3].T + poly.planes[:, 3]), axis=0) <= tol
        for k in np.flatnonzero(near):
            g = int(offsets[si] + k)
            face, normal = poly.face_polygon(k), poly.planes[k, :3]
            if holder is None and np.all(inside_polygon(v, face, normal, tol)):
                holder = g
            elif _overlap_area(v, face, normal) > TOL.area * length_scale**2:
                others.append(g)
    return () if holder is None else (holder, *sorted(others))


def _overlap_area(vertices: Float[NDArray, "m 3"], face: Float[NDArray, "k 3"], normal: Float[NDArray, " 3"]) -> float:
    # the patch clipped to the prism over the face: one half-space per edge, the inside kept
    edges = np.roll(face, -1, axis=0) - face
    outward = np.cross(edges, normal)
    planes = np.concatenate([outward, -np.einsum("ek,ek->e", outward, face)[:, None]], axis=1)
    poly, count = pad_polygons([vertices])
    poly, count = clip_halfspaces(poly, count, planes[None])
    return float(polygon_area_batch(poly, count)[0])


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """A room, its solids, patches, lights, sensors, grids, camera and settings.

    Checked when built (see the module docstring); the patches it holds are
    placed on their faces (`Patch.faces`).
    """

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
    #: CIE 97: the whole installation's maintenance factor, in (0, 1]
    maintenance_factor: float = 1.0
    #: each light's own, in (0, 1] (empty: 1 for every light); it multiplies the scene's
    light_maintenance: tuple[float, ...] = ()
    #: eyes and lines of sight for the unified glare rating (`ugr.Observer`, ``[[observer]]``)
    observers: tuple[Observer, ...] = ()
    #: the ``[sky]`` table: daylight through the glazing patches (`nishita_jax.skysettings`)
    sky: SkySettings | None = None
    #: ``[[obstruction]]``: convex solids outside the room that hide sky and sun (black)
    obstructions: tuple[ConvexPolyhedron, ...] = ()
    #: how many of `lights`, at the end, the scene made from `sky` (set by the scene itself:
    #: a scene rebuilt by dataclasses.replace drops them and makes them again)
    sky_lights: int = 0
    #: materials given as RGB (`nishita_jax.colour`): name -> (r, g, b); `materials` then holds
    #: their luminance Y, the grey value for what takes one number (the mesh, a fit's start)
    material_colours: dict[str, RGB] = dataclasses.field(default_factory=dict)
    #: each light's relative colour [r, g, b] (empty: every light white); the sky's own from [sky] (`skysettings`)
    light_colours: tuple[RGB, ...] = ()

    def __post_init__(self) -> None:
        for key in ("solids", "patches", "sensors", "grids", "observers", "obstructions", "light_colours"):
            object.__setattr__(self, key, tuple(getattr(self, key)))
        self._own_lights()
        self._own_colours()
        self._check()
        scale = self.length_scale
        check_lights(None if self.room is None else self.room.polyhedron, [(s.name, s.polyhedron) for s in self.solids],
                     [light.corners() for light in self.lights], scale)
        placed = []
        for k, patch in enumerate(self.patches):
            faces = place_patch(patch.vertices, self.surfaces, scale)
            if not faces:
                raise SceneError(f"patch[{k}].vertices: the patch lies on no face of the room or of a solid")
            placed.append(patch if patch.faces == faces else dataclasses.replace(patch, faces=faces))
        object.__setattr__(self, "patches", tuple(placed))
        self._add_daylight()

    def _own_lights(self) -> None:
        # the lights made from [sky] (`_add_daylight`) are never kept: made again from this
        # scene's own sky and glazing; a SkyLight given in `lights` is the caller's and stays
        made = rules.integer(self.sky_lights, rules.at("sky_lights"), lo=0, hi=len(self.lights))
        own = tuple(self.lights[: len(self.lights) - made])
        if made and len(self.light_maintenance) == len(self.lights):
            object.__setattr__(self, "light_maintenance", tuple(self.light_maintenance[: len(own)]))
        if made and len(self.light_colours) == len(self.lights):
            object.__setattr__(self, "light_colours", tuple(self.light_colours[: len(own)]))
        object.__setattr__(self, "lights", own)
        object.__setattr__(self, "sky_lights", 0)

    def _own_colours(self) -> None:
        """Check the colours and put each RGB material's luminance into `materials` (`colour.checked_colours`)."""
        colours, lights = checked_colours(self.material_colours, self.light_colours, len(self.lights))
        object.__setattr__(self, "material_colours", colours)
        object.__setattr__(self, "light_colours", lights)
        if colours and isinstance(self.materials, Mapping):
            object.__setattr__(self, "materials", {**self.materials, **{n: float(luminance(np.array(c))) for n, c in colours.items()}})

    @property
    def has_colour(self) -> bool:
        """Does any material or light carry a colour?  Then `pipeline.evaluate` solves three channels."""
        return bool(self.material_colours) or bool(self.light_colours)

    def light_channels(self) -> Float[NDArray, "3 L"]:
        """(3, L) each light's factor per channel, c / Y(c) (`colour.light_channels`; 1 for white)."""
        return light_channels(self.light_colours, len(self.lights))

    def windows(self) -> tuple[Window, ...]:
        """The glazing patches as windows, counter-clockwise seen from inside the room."""
        out = []
        faces = 0 if self.room is None else len(self.room.polyhedron.faces)
        for k, patch in enumerate(self.patches):
            if patch.transmittance is None:
                continue
            if patch.face >= faces:
                raise SceneError(f"patch[{k}].transmittance: glazing must lie on a face of the room (this patch is on a solid)")
            outward = self.room.polyhedron.planes[patch.face, :3]
            v = patch.vertices if polygon_normal(patch.vertices) @ outward < 0.0 else patch.vertices[::-1]
            out.append(Window(v, float(patch.transmittance)))
        return tuple(out)

    def _add_daylight(self) -> None:
        if not isinstance(self.sky, SkySettings | None):
            raise SceneError(f"sky: must be a SkySettings, not {rules.kind(self.sky)}")
        for k, o in enumerate(self.obstructions):
            if not isinstance(o, ConvexPolyhedron):
                raise SceneError(f"obstruction[{k}]: must be a ConvexPolyhedron, not {rules.kind(o)}")
            inside: ConvexPolyhedron | None = o
            for plane in (() if self.room is None else self.room.polyhedron.planes):
                inside = None if inside is None else inside.clipped(plane)
            if inside is not None and inside.volume() > (TOL.on_face * self.length_scale) ** 3:
                raise SceneError(f"obstruction[{k}]: reaches inside the room (an obstruction stands outside; "
                                 "inside, a [[solid]] blocks and reflects)")
        windows = self.windows()
        if self.sky is None:
            return
        if not windows:
            raise SceneError("sky: the scene has no glazing (a [[patch]] with transmittance on a face of the room)")
        daylight, colours = self.sky.lights(windows, self.obstructions)
        if self.light_maintenance:
            object.__setattr__(self, "light_maintenance", tuple(self.light_maintenance) + (1.0,) * len(daylight))
        if self.light_colours or colours:  # white: a sky without a colour, lamps without one beside a coloured sky
            object.__setattr__(self, "light_colours", (tuple(self.light_colours) or ((1.0,) * 3,) * len(self.lights))
                               + (colours or ((1.0,) * 3,) * len(daylight)))
        object.__setattr__(self, "lights", self.lights + daylight)
        object.__setattr__(self, "sky_lights", len(daylight))

    def daylight_lights(self) -> tuple[Light, ...]:
        """The lights made from ``[sky]`` (the sky with its ground, the sun): the last `sky_lights` of `lights`."""
        return tuple(self.lights[len(self.lights) - self.sky_lights:])

    def daylight_factor_of(self, illuminance: Float[NDArray, "..."]) -> Float[NDArray, "..."]:
        """DF (%) = 100 E / E_h,out under the scene's sky (`skysettings.daylight_factor`)."""
        if self.sky is None:
            raise SceneError("sky: the scene has no [sky], so no daylight factor")
        return daylight_factor(illuminance, self.sky.outdoor_horizontal())

    def _check(self) -> None:
        if not isinstance(self.materials, Mapping):
            raise SceneError(f"materials: must be a table of name = reflectance, not {rules.kind(self.materials)}")
        for name, value in self.materials.items():
            rules.reflectance(value, rules.at(f"materials.{name}"))
        for part, kind in ((self.mesh, MeshSettings), (self.solve, SolveSettings), (self.fit, FitSettings)):
            if not isinstance(part, kind):
                raise SceneError(f"{kind.__name__}: the scene's settings must be a {kind.__name__}, not {rules.kind(part)}")
        if self.room is not None:
            self.room.check("room", self.materials)
        for k, solid in enumerate(self.solids):
            solid.check(f"solid[{k}]", self.materials)
        for k, patch in enumerate(self.patches):
            patch.check(f"patch[{k}]", self.materials)
        for k, sensor in enumerate(self.sensors):
            sensor.check(f"sensor[{k}]")
        for k, grid in enumerate(self.grids):
            grid.check(f"grid[{k}]")
        for k, observer in enumerate(self.observers):
            observer.check(f"observer[{k}]")
        object.__setattr__(self, "maintenance_factor", maintenance_rule(self.maintenance_factor, rules.at("maintenance_factor")))
        if self.light_maintenance:
            if len(self.light_maintenance) != len(self.lights):
                raise SceneError(f"light_maintenance: one factor per light ({len(self.lights)}), got {len(self.light_maintenance)}")
            object.__setattr__(self, "light_maintenance", tuple(
                maintenance_rule(m, rules.at(f"light[{k}].maintenance_factor")) for k, m in enumerate(self.light_maintenance)))

    def maintenance_factors(self) -> Float[NDArray, " L"]:
        """(L,) each light's maintenance factor times the scene's (CIE 97): the light
        scales of maintained values, which `pipeline.evaluate` applies by default."""
        own = np.asarray(self.light_maintenance, dtype=np.float64) if self.light_maintenance else np.ones(len(self.lights))
        return self.maintenance_factor * own

    @property
    def surfaces(self) -> tuple[Surface, ...]:
        """The room first (if any), then the solids."""
        return ((self.room,) if self.room is not None else ()) + self.solids

    def face_offsets(self) -> Int[NDArray, " S1"]:
        """(len(surfaces) + 1,) int64: global face id = offsets[surface] + face (see `face_offsets`)."""
        return face_offsets(self.surfaces)

    def surface_face(self, global_face: int) -> tuple[int, int]:
        """(index into `surfaces`, face of that polyhedron) of a global face id."""
        offsets = self.face_offsets()
        if not 0 <= global_face < offsets[-1]:
            raise SceneError(f"face {global_face}: the scene has faces 0 to {int(offsets[-1]) - 1}")
        s = int(np.searchsorted(offsets, global_face, side="right") - 1)
        return s, int(global_face - offsets[s])

    def bounds(self) -> Float[NDArray, "2 3"]:
        """The box that holds the surfaces, the lights and the sensors (what `check` shows)."""
        boxes = [s.polyhedron.bounds for s in self.surfaces] + [l.bounds() for l in self.lights]
        boxes += [np.stack([s.position, s.position]) for s in self.sensors]
        if not boxes:
            return np.zeros((2, 3))
        b = np.concatenate(boxes)
        return np.stack([b.min(axis=0), b.max(axis=0)])

    @property
    def length_scale(self) -> float:
        """The unit of every tolerance: the diagonal of the box of the surfaces and
        light sources (`length_scale_of`; sensors and grids do not count)."""
        return length_scale_of(self.surfaces, self.lights)

    def with_reflectances(self, reflectance: dict[str, float]) -> "Scene":
        """The scene with these grey reflectances (a material named here loses its colour)."""
        colours = {m: c for m, c in self.material_colours.items() if m not in reflectance}
        return dataclasses.replace(self, materials={**self.materials, **reflectance}, material_colours=colours)
