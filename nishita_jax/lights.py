# long: the protocol and its six kinds side by side, so that a new kind is one class beside the others
"""Light sources: one protocol, six kinds (in the spirit of pbrt-v4's ``base/light.h``).

Every source is a small frozen dataclass deriving from `Light` and answers the
same questions:

* `Light.flux` (lm), `Light.bounds` ((2, 3) box), `Light.corners` (hull: `placement`);
* `Light.illuminance`: the unshadowed exact illuminance at points, by the
  closed form of its kind (`nishita_jax.direct`);
* `Light.shadowed`: its shadow test, given those values, the occluders, the
  solid each point lies on and the length scale, as one `shadows.Shadowed`
  (the shadowed values, and which points were lit, in umbra or took the exact
  path), by the mechanisms of `nishita_jax.shadows` and `nishita_jax.penumbra`;
* `Light.seen`: what a camera ray sees of it (area and polyhedron sources show
  their luminance; point and linear sources have no area and are never seen);
* `Light.to_dict` and `Light.read`: its ``[[light]]`` table of the scene file,
  written and read (`read_light` dispatches on the table's ``type``; ``type =
  "point"`` gives a `PointLight`, with ``ies = ...`` an `IESPointLight`, with
  ``ldt = ...`` an `LDTPointLight`).

A light validates its fields when it is built (from Python or by the scene
reader): each field has one rule (`Light.RULES`), and the scene reader calls
the same rules on the values it reads, so that its messages name the table
and key (``light[1].vertices: polygon is not planar (3.2 mm off its plane)``)
and a light built in Python names its class and field (``AreaLight.vertices:
...``).  Both raise `SceneError`.

`direct_illuminance` sums the lights at a set of points: a loop over the
lights asking each its questions.

A new source kind is a class here, registered with `reads` if it has a
``type`` of its own, plus one registered function per exporter
(`nishita_jax.export.radiance_light`, `nishita_jax.export.mitsuba_light`).
"""

from __future__ import annotations

import abc
import dataclasses
import itertools
import time
from typing import Callable, ClassVar, Mapping, Sequence

import numpy as np

from . import rules as rule
from .rules import FieldChecks, LightTable, Rule
from ._tolerance import TOL
from ._types import Bool, Float, Int, NDArray
from .budget import Progress
from .direct import point_illuminance, polygon_illuminance, polyhedron_illuminance, segment_illuminance
from .errors import ArgumentError, IESError
from .geometry import ConvexPolyhedron, inside_polygon, polygon_area, polygon_normal, ray_polyhedron_hits
from .ies import MAX_CANDELA, Photometry, c0_across_aim, ies_candela_toward, load_ies
from .ldt import Eulumdat, load_ldt
from .penumbra import polygon_source_shadowed
from .shadows import Shadowed, linear_source_shadowed, point_source_shadowed
from .volumes import VolumeStore

__all__ = [
    "Light",
    "PointLight",
    "IESPointLight",
    "LDTPointLight",
    "LinearLight",
    "AreaLight",
    "PolyhedronLight",
    "Seen",
    "LightTable",
    "reads",
    "read_light",
    "light_types",
    "DirectResult",
    "direct_illuminance",
]


@dataclasses.dataclass(frozen=True, eq=False)
class Seen:
    """What camera rays see of one source.

    rows:      (R,) int, the rays that see it before the surface they hit
    t:         (R,) float, where along each ray
    luminance: cd/m², what they see
    """

    rows: Int[NDArray, " R"]
    t: Float[NDArray, " R"]
    luminance: float = 0.0

    @classmethod
    def nothing(cls) -> "Seen":
        return cls(np.zeros(0, dtype=np.int64), np.zeros(0))


# ---------------------------------------------------------------------------
# the protocol


class Light(abc.ABC):
    """A light source: what it is and what it does, in one place (see the module docstring)."""

    #: the rule of each field, in order (see `Rule`)
    RULES: ClassVar[Mapping[str, Rule]] = {}

    def __post_init__(self) -> None:
        check = FieldChecks(self.RULES, rule.named_by(type(self).__name__))
        for name in self.RULES:
            object.__setattr__(self, name, check(name, getattr(self, name)))

    @abc.abstractmethod
    def flux(self) -> float:
        """Luminous flux (lm)."""

    @abc.abstractmethod
    def bounds(self) -> Float[NDArray, "2 3"]:
        """(2, 3): the lowest and highest corner of the source's bounding box."""

    def corners(self) -> Float[NDArray, "m 3"]:
        """(m, 3): points whose convex hull holds the source; this default: the corners of `bounds`."""
        return np.array(list(itertools.product(*self.bounds().T)))

    @abc.abstractmethod
    def illuminance(self, points: Float[NDArray, "N 3"], normals: Float[NDArray, "N 3"]) -> Float[NDArray, " N"]:
        """Unshadowed illuminance (lux) at points (N, 3) on surfaces with normals (N, 3)."""

    @abc.abstractmethod
    def shadowed(
        self,
        points: Float[NDArray, "N 3"],
        normals: Float[NDArray, "N 3"],
        free: Float[NDArray, " N"],
        *,
        occluders: Sequence[ConvexPolyhedron],
        owner: Int[NDArray, " N"],
        length_scale: float,
        store: VolumeStore | None = None,
    ) -> Shadowed:
        """The shadow test: `free` (N,) is `illuminance` at the points (unit normals).

        owner (N,) is the index into `occluders` of the solid each point lies
        on (-1: none); a point is never shadowed by its own solid.  store: the
        shadow volumes kept between the passes of one prepare (`VolumeStore`);
        a source without volumes ignores it.
        """

    def seen(
        self,
        origins: Float[NDArray, "N 3"],
        directions: Float[NDArray, "N 3"],
        nearest: Float[NDArray, " N"],
        *,
        length_scale: float,
    ) -> Seen:
        """The rays ``o + t d`` that see the source at 0 < t <= nearest (N,).

        A source without area (point, linear) is never seen: this default.
        """
        return Seen.nothing()

    @abc.abstractmethod
    def to_dict(self) -> dict[str, object]:
        """Its ``[[light]]`` table: `read` of it gives an equal light."""

    @classmethod
    @abc.abstractmethod
    def read(cls, table: LightTable) -> "Light":
        """The light of a ``[[light]]`` table, refused with `table.err` naming the key."""


_READERS: dict[str, Callable[[LightTable], Light]] = {}


def reads(kind: str) -> Callable[[type[Light]], type[Light]]:
    """Class decorator: ``type = kind`` tables are read by the class's `Light.read`."""

    def register(cls: type[Light]) -> type[Light]:
        _READERS[kind] = cls.read
        return cls

    return register


def light_types() -> tuple[str, ...]:
    """The ``type`` values a ``[[light]]`` table may have, in the order they were registered."""
    return tuple(_READERS)


def read_light(table: LightTable) -> Light:
    """The light of a ``[[light]]`` table, by its ``type``."""
    kind = table.string("type")
    reader = _READERS.get(kind)
    if reader is None:
        *first, last = light_types()
        raise table.err("type", f"unknown light type '{kind}' (expected {', '.join(first)} or {last})")
    return reader(table)


def _list(a: NDArray) -> list:
    return np.asarray(a, dtype=float).tolist()


# ---------------------------------------------------------------------------
# the kinds


@reads("point")
@dataclasses.dataclass(frozen=True, eq=False)
class PointLight(Light):
    """Isotropic point source; `intensity` in cd."""

    position: Float[NDArray, " 3"]
    intensity: float

    RULES: ClassVar[Mapping[str, Rule]] = {"position": rule.point, "intensity": rule.non_negative}

    def flux(self) -> float:
        return 4.0 * np.pi * self.intensity

    def bounds(self) -> Float[NDArray, "2 3"]:
        return np.stack([self.position, self.position])

    def illuminance(self, points: Float[NDArray, "N 3"], normals: Float[NDArray, "N 3"]) -> Float[NDArray, " N"]:
        return point_illuminance(points, normals, self.position, self.intensity)

    def shadowed(self, points, normals, free, *, occluders, owner, length_scale, store=None) -> Shadowed:
        return point_source_shadowed(free, points, self.position, occluders, owner, length_scale)

    def to_dict(self) -> dict[str, object]:
        return {"type": "point", "position": _list(self.position), "intensity": self.intensity}

    @classmethod
    def read(cls, table: LightTable) -> Light:
        table.check_keys({"type", "position", "intensity", "ies", "ldt", "aim", "c0", "multiplier"})
        if table.has("ies") and table.has("ldt"):
            raise table.err("ldt", "give either ies or ldt, not both")
        if table.has("ies"):
            return IESPointLight.read(table)
        if table.has("ldt"):
            return LDTPointLight.read(table)
        check = FieldChecks(cls.RULES, table.err)
        position = check("position", table.vector("position"))
        for key in ("aim", "c0", "multiplier"):
            if table.has(key):
                raise table.err(key, "only for a photometric light (give ies = \"file.ies\" or ldt = \"file.ldt\")")
        return cls(position=position, intensity=check("intensity", table.number("intensity")))


@dataclasses.dataclass(frozen=True, eq=False)
class IESPointLight(Light):
    """Goniometric point source from an IES LM-63 file (type C).

    `aim` is the direction of vertical angle 0, `c0` that of horizontal angle
    0 (made orthogonal to aim); `scale` is the file's candela multiplier times
    its ballast factors times the scene's multiplier.  `path` is the file as
    the scene names it.  Read from a ``type = "point"`` table with ``ies``.
    """

    position: Float[NDArray, " 3"]
    photometry: Photometry
    aim: Float[NDArray, " 3"]
    c0: Float[NDArray, " 3"]
    scale: float
    path: str = ""

    RULES: ClassVar[Mapping[str, Rule]] = {
        "position": rule.point,
        "photometry": rule.instance_of(Photometry, "a Photometry (nishita_jax.ies)"),
        "aim": rule.direction,
        "c0": rule.ies_c0,
        "scale": rule.non_negative,
        "path": rule.instance_of(str, "a string"),
    }

    def flux(self) -> float:
        return self.scale * float(self.photometry.flux())

    def bounds(self) -> Float[NDArray, "2 3"]:
        return np.stack([self.position, self.position])

    def intensity_toward(self, points: Float[NDArray, "N 3"]) -> Float[NDArray, " N"]:
        """Intensity (cd) toward each point, `scale` included."""
        return ies_candela_toward(self.photometry, self.aim, self.c0, self.scale, self.position, points)

    def illuminance(self, points: Float[NDArray, "N 3"], normals: Float[NDArray, "N 3"]) -> Float[NDArray, " N"]:
        return point_illuminance(points, normals, self.position, self.intensity_toward(points))

    def shadowed(self, points, normals, free, *, occluders, owner, length_scale, store=None) -> Shadowed:
        return point_source_shadowed(free, points, self.position, occluders, owner, length_scale)

    #: the scene-file key that names the file
    FILE_KEY: ClassVar[str] = "ies"

    def to_dict(self) -> dict[str, object]:
        factor = self.photometry.factor
        # a file whose factors are 0 gives no light whatever the scene's multiplier
        mult = self.scale / factor if factor > 0.0 else 1.0
        return {"type": "point", "position": _list(self.position), self.FILE_KEY: self.path,
                "aim": _list(self.aim), "c0": _list(self.c0), "multiplier": mult}

    @classmethod
    def load_file(cls, path: str) -> dict[str, object]:
        """The fields the file gives (raises `IESError`)."""
        return {"photometry": load_ies(path)}

    @classmethod
    def read(cls, table: LightTable) -> Light:
        """A ``type = "point"`` table with ``ies`` (or ``ldt``; keys already checked by `PointLight.read`)."""
        check = FieldChecks(cls.RULES, table.err)
        position = check("position", table.vector("position"))
        key = cls.FILE_KEY
        if table.has("intensity"):
            raise table.err("intensity", f"give either intensity or {key}, not both")
        rel, path = table.file(key)
        try:
            fields = cls.load_file(path)
        except IESError as exc:
            raise table.err(key, f"{rel}: {exc}") from None
        photometry = fields["photometry"]
        assert isinstance(photometry, Photometry)
        aim = check("aim", table.vector("aim", [0.0, 0.0, -1.0]))
        aim = aim / np.linalg.norm(aim)
        c0 = c0_across_aim(aim, check("c0", table.vector("c0", [1.0, 0.0, 0.0])))
        multiplier = rule.non_negative(table.number("multiplier", 1.0), "multiplier", table.err, check.fields)
        scale = multiplier * photometry.factor
        for where, peak in ((key, photometry.factor * float(photometry.table.max())), ("multiplier", scale * float(photometry.table.max()))):
            if not peak <= MAX_CANDELA:
                raise table.err(where, f"{rel} times its factors{' and this multiplier' if where == 'multiplier' else ''} peaks at "
                                     f"{peak:g} cd, more than any lamp gives (at most {MAX_CANDELA:g} cd)")
        return cls(position=position, aim=aim, c0=c0 / np.linalg.norm(c0), scale=scale, path=rel, **fields)


@dataclasses.dataclass(frozen=True, eq=False)
class LDTPointLight(IESPointLight):
    """Goniometric point source from an EULUMDAT file: `IESPointLight` on the file's
    `ldt.Eulumdat.photometry` (cd/klm x lamp flux / 1000 as the table's multiplier),
    keeping the file's record (`eulumdat`: LOR, lamp sets, dimensions).  Read from
    a ``type = "point"`` table with ``ldt``."""

    eulumdat: Eulumdat | None = None

    RULES: ClassVar[Mapping[str, Rule]] = {
        **IESPointLight.RULES, "eulumdat": rule.instance_of(Eulumdat, "an Eulumdat (nishita_jax.ldt)"),
    }
    FILE_KEY: ClassVar[str] = "ldt"

    @classmethod
    def load_file(cls, path: str) -> dict[str, object]:
        eulumdat = load_ldt(path)
        return {"photometry": eulumdat.photometry(), "eulumdat": eulumdat}


@reads("linear")
@dataclasses.dataclass(frozen=True, eq=False)
class LinearLight(Light):
    """Thin diffuse tube from `start` to `end`; `intensity` in cd per metre,
    seen perpendicular to the tube (at angle psi from the axis: intensity sin psi)."""

    start: Float[NDArray, " 3"]
    end: Float[NDArray, " 3"]
    intensity: float

    RULES: ClassVar[Mapping[str, Rule]] = {"start": rule.point, "end": rule.tube_end, "intensity": rule.non_negative}

    def flux(self) -> float:
        # a Lambertian line: dI = I sin(psi) dl, flux = pi^2 I L
        return float(np.pi**2 * self.intensity * np.linalg.norm(self.end - self.start))

    def bounds(self) -> Float[NDArray, "2 3"]:
        p = np.stack([self.start, self.end])
        return np.stack([p.min(axis=0), p.max(axis=0)])

    def corners(self) -> Float[NDArray, "m 3"]:
        return np.stack([self.start, self.end])

    def illuminance(self, points: Float[NDArray, "N 3"], normals: Float[NDArray, "N 3"]) -> Float[NDArray, " N"]:
        return segment_illuminance(points, normals, self.start, self.end, self.intensity)

    def shadowed(self, points, normals, free, *, occluders, owner, length_scale, store=None) -> Shadowed:
        return linear_source_shadowed(free, points, normals, self.start, self.end, self.intensity, occluders, owner, length_scale, store)

    def to_dict(self) -> dict[str, object]:
        return {"type": "linear", "start": _list(self.start), "end": _list(self.end), "intensity": self.intensity}

    @classmethod
    def read(cls, table: LightTable) -> Light:
        table.check_keys({"type", "start", "end", "intensity"})
        check = FieldChecks(cls.RULES, table.err)
        start = check("start", table.vector("start"))
        end = check("end", table.vector("end"))
        return cls(start=start, end=end, intensity=check("intensity", table.number("intensity")))


@reads("area")
@dataclasses.dataclass(frozen=True, eq=False)
class AreaLight(Light):
    """Convex planar Lambertian polygon, `luminance` in cd/m², emitting on the
    side from which its vertices run counter-clockwise."""

    vertices: Float[NDArray, "m 3"]
    luminance: float

    RULES: ClassVar[Mapping[str, Rule]] = {"vertices": rule.convex_polygon, "luminance": rule.non_negative}

    @property
    def normal(self) -> Float[NDArray, " 3"]:
        return polygon_normal(self.vertices)

    def flux(self) -> float:
        return float(np.pi * self.luminance * polygon_area(self.vertices))

    def bounds(self) -> Float[NDArray, "2 3"]:
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    def corners(self) -> Float[NDArray, "m 3"]:
        return self.vertices

    def illuminance(self, points: Float[NDArray, "N 3"], normals: Float[NDArray, "N 3"]) -> Float[NDArray, " N"]:
        return polygon_illuminance(points, normals, self.vertices, self.luminance)

    def shadowed(self, points, normals, free, *, occluders, owner, length_scale, store=None) -> Shadowed:
        return polygon_source_shadowed(free, points, normals, self.vertices, self.luminance, occluders, owner, length_scale, store)

    def seen(self, origins, directions, nearest, *, length_scale) -> Seen:
        """Seen from its emitting (counter-clockwise) side, within `TOL.on_surface` of its outline."""
        v = self.vertices
        n = self.normal
        den = directions @ n
        facing = den < 0.0  # the ray meets the emitting (counter-clockwise) side
        t = np.where(facing, ((v[0] - origins) @ n) / np.where(facing, den, -1.0), np.inf)
        ahead = np.flatnonzero(facing & (t > 0.0) & (t <= nearest))
        inside = inside_polygon(origins[ahead] + t[ahead, None] * directions[ahead], v, n, TOL.on_surface * length_scale)
        return Seen(ahead[inside], t[ahead[inside]], float(self.luminance))

    def to_dict(self) -> dict[str, object]:
        return {"type": "area", "vertices": _list(self.vertices), "luminance": self.luminance}

    @classmethod
    def read(cls, table: LightTable) -> Light:
        table.check_keys({"type", "vertices", "luminance"})
        check = FieldChecks(cls.RULES, table.err)
        vertices = check("vertices", table.points("vertices", min_count=3))
        return cls(vertices=vertices, luminance=check("luminance", table.number("luminance")))


@reads("polyhedron")
@dataclasses.dataclass(frozen=True, eq=False)
class PolyhedronLight(Light):
    """Convex solid each of whose faces has `luminance` (cd/m²), seen from outside."""

    polyhedron: ConvexPolyhedron
    luminance: float

    RULES: ClassVar[Mapping[str, Rule]] = {
        "polyhedron": rule.instance_of(ConvexPolyhedron, "a ConvexPolyhedron"),
        "luminance": rule.non_negative,
    }

    def flux(self) -> float:
        return float(np.pi * self.luminance * self.polyhedron.face_areas().sum())

    def bounds(self) -> Float[NDArray, "2 3"]:
        return self.polyhedron.bounds

    def corners(self) -> Float[NDArray, "m 3"]:
        return self.polyhedron.vertices

    def illuminance(self, points: Float[NDArray, "N 3"], normals: Float[NDArray, "N 3"]) -> Float[NDArray, " N"]:
        return polyhedron_illuminance(points, normals, self.polyhedron, self.luminance)

    def shadowed(self, points, normals, free, *, occluders, owner, length_scale, store=None) -> Shadowed:
        """Each face that faces a point is an area source of its own; a point is lit
        (or in umbra) only if it is so for every face that reaches it."""
        n = len(points)
        active = free > 0.0
        total = np.zeros(n)
        all_lit = np.ones(n, dtype=bool)
        all_dark = np.ones(n, dtype=bool)
        exact = np.zeros(n, dtype=bool)
        for k in range(len(self.polyhedron.faces)):
            verts = self.polyhedron.face_polygon(k)
            face_free = polygon_illuminance(points, normals, verts, self.luminance)
            face = polygon_source_shadowed(face_free, points, normals, verts, self.luminance, occluders, owner, length_scale, store)
            total += face.illuminance
            reached = face_free > 0.0
            all_lit &= face.lit | ~reached
            all_dark &= face.umbra | ~reached
            exact |= face.exact
        all_lit &= active
        all_dark &= active & ~all_lit
        e = np.where(all_lit, free, np.where(all_dark, 0.0, np.maximum(total, 0.0)))
        return Shadowed(e, all_lit, all_dark, active & ~all_lit & ~all_dark)

    def seen(self, origins, directions, nearest, *, length_scale) -> Seen:
        """Seen on the face each ray enters."""
        t, _ = ray_polyhedron_hits(self.polyhedron.planes, origins, directions, from_inside=False)
        rows = np.flatnonzero((t > 0.0) & (t <= nearest))
        return Seen(rows, t[rows], float(self.luminance))

    def to_dict(self) -> dict[str, object]:
        return {"type": "polyhedron", "vertices": _list(self.polyhedron.vertices), "luminance": self.luminance}

    @classmethod
    def read(cls, table: LightTable) -> Light:
        table.check_keys({"type", "min", "max", "vertices", "luminance"})
        check = FieldChecks(cls.RULES, table.err)
        polyhedron = check("polyhedron", table.polyhedron())
        return cls(polyhedron=polyhedron, luminance=check("luminance", table.number("luminance")))


# ---------------------------------------------------------------------------
# every light at a set of points


@dataclasses.dataclass(frozen=True, eq=False)
class DirectResult:
    """Direct illuminance of every light at every point, and how it was settled.

    per_light: (L, N) lux, with shadows (or without, with ``shadows=False``)
    total:     (N,) lux, the sum over the lights
    lit:       (L,) int, points settled as seeing the whole source (unoccluded value)
    umbra:     (L,) int, points settled as seeing none of it (0)
    penumbra:  (L,) int, points that took the exact path (visible part of the source)
    skipped:   (L,) int, points the source cannot reach at all (behind them or
               behind the source): 0 with no shadow work
    seconds:   (L,) wall-clock seconds per light
    """

    per_light: Float[NDArray, "L N"]
    total: Float[NDArray, " N"]
    lit: Int[NDArray, " L"]
    umbra: Int[NDArray, " L"]
    penumbra: Int[NDArray, " L"]
    skipped: Int[NDArray, " L"]
    seconds: Float[NDArray, " L"]
    #: (N,) bool: the point took the exact (clipping) path for at least one light
    clipped: Bool[NDArray, " N"] | None = None

    @property
    def stats(self) -> dict:
        """Plain numbers for reports: per light and summed."""
        lights = [{"lit": int(a), "umbra": int(b), "penumbra": int(c), "skipped": int(d), "seconds": float(s)}
                  for a, b, c, d, s in zip(self.lit, self.umbra, self.penumbra, self.skipped, self.seconds)]
        settled = int(self.lit.sum() + self.umbra.sum() + self.skipped.sum())
        work = settled + int(self.penumbra.sum())
        return {
            "lights": lights,
            "lit": int(self.lit.sum()),
            "umbra": int(self.umbra.sum()),
            "penumbra": int(self.penumbra.sum()),
            "skipped": int(self.skipped.sum()),
            "settled_share": settled / work if work else 1.0,
            "points_never_clipped_share": 1.0 - float(self.clipped.mean()) if self.clipped is not None and len(self.clipped) else 1.0,
            "seconds": float(self.seconds.sum()),
        }


def _receivers(points: NDArray, normals: NDArray, occluders: Sequence[ConvexPolyhedron], owner: NDArray | None,
               length_scale: float) -> tuple[NDArray, NDArray, tuple[ConvexPolyhedron, ...], NDArray]:
    """The arguments of `direct_illuminance`, checked: (points, unit normals, occluders, owner)."""
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ArgumentError(f"points must have shape (N, 3), got {points.shape}")
    if normals.shape != points.shape:
        raise ArgumentError(f"normals must have shape {points.shape}, got {normals.shape}")
    if not (np.all(np.isfinite(points)) and np.all(np.isfinite(normals))):
        raise ArgumentError("points and normals must be finite")
    if np.any(np.linalg.norm(normals, axis=1) == 0.0):
        raise ArgumentError("a normal has zero length")
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    if not (np.isfinite(length_scale) and length_scale > 0.0):
        raise ArgumentError(f"length_scale must be a positive number, got {length_scale!r}")
    occluders = tuple(occluders)
    for k, o in enumerate(occluders):
        if not isinstance(o, ConvexPolyhedron):
            raise ArgumentError(f"occluder {k} is a {type(o).__name__}, not a ConvexPolyhedron")
    n = len(points)
    owner = np.full(n, -1, dtype=np.int64) if owner is None else np.asarray(owner)
    if owner.shape != (n,) or not np.issubdtype(owner.dtype, np.integer):
        raise ArgumentError(f"owner must be an integer array of shape ({n},), got {owner.dtype} {owner.shape}")
    if np.any(owner < -1) or np.any(owner >= len(occluders)):
        raise ArgumentError(f"owner values must lie in [-1, {len(occluders) - 1}]")
    return points, normals, occluders, owner


def direct_illuminance(
    points: Float[NDArray, "N 3"],
    normals: Float[NDArray, "N 3"],
    lights: Sequence[Light],
    occluders: Sequence[ConvexPolyhedron],
    *,
    owner: Int[NDArray, " N"] | None = None,
    length_scale: float,
    shadows: bool = True,
    store: VolumeStore | None = None,
) -> DirectResult:
    """Direct illuminance (lux) of every light at every point, with umbrae and penumbrae.

    points, normals: (N, 3), the receiving points and the unit normals of the
        surfaces they lie on (the side they measure).
    lights: scene lights (`Light`: `PointLight`, `IESPointLight`, `LinearLight`,
        `AreaLight`, `PolyhedronLight`).
    occluders: the solids that block light (not the room, not the sources).
    owner: (N,) int, the index into `occluders` of the solid each point lies
        on, or -1; a point is never shadowed by its own solid.
    length_scale: the scene's size (`Scene.length_scale`), the unit of every
        tolerance.
    shadows: False gives the unoccluded values (and counts every reached point as lit).
    store: the sources' shadow volumes, kept between the calls of one prepare (`VolumeStore`).
    """
    points, normals, occluders, owner = _receivers(points, normals, occluders, owner, length_scale)
    n = len(points)
    lights = tuple(lights)
    per_light = np.zeros((len(lights), n))
    counts = np.zeros((4, len(lights)), dtype=np.int64)
    seconds = np.zeros(len(lights))
    clipped = np.zeros(n, dtype=bool)
    progress = Progress(f"direct light at {n} points", len(lights))
    for li, light in enumerate(lights):
        clock = time.perf_counter()
        if not isinstance(light, Light):
            raise ArgumentError(f"light {li} is a {type(light).__name__}, not a scene light")
        free = light.illuminance(points, normals)
        if shadows and occluders and n:
            result = light.shadowed(points, normals, free, occluders=occluders, owner=owner, length_scale=length_scale, store=store)
        else:
            result = Shadowed.unoccluded(free)
        per_light[li] = result.illuminance
        clipped |= result.exact
        counts[:, li] = [result.lit.sum(), result.umbra.sum(), result.exact.sum(), n - (free > 0.0).sum()]
        seconds[li] = time.perf_counter() - clock
        progress.update(li + 1)
    progress.close()
    return DirectResult(
        per_light=per_light,
        total=per_light.sum(axis=0),
        lit=counts[0],
        umbra=counts[1],
        penumbra=counts[2],
        skipped=counts[3],
        seconds=seconds,
        clipped=clipped,
    )
