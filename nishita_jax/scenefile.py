"""The scene file (TOML) and its validation.

Every rule of ``SCENE_FORMAT.md`` is checked here, before anything is
computed, and a broken rule raises one `SceneError` whose message starts with
the table, its index and the key (``light[2].vertices: polygon is not planar
(3.2 mm off its plane)``).  A scene can be read from a TOML file
(`load_scene`), from TOML text (`loads_scene`) or from the equivalent nested
dict (`scene_from_dict`), and turned back into that dict (`scene_to_dict`), so
notebooks can build and edit scenes without files.

Unknown keys are refused too: a misspelt ``luminence`` that silently falls
back to a default is the worst kind of lighting error.

The reader parses (keys, types, shapes: what only a file can get wrong) and
builds the parts; what a part must satisfy however it was built (a
reflectance in [0, 1), a finite point, a non-zero normal, a convex planar
patch, counts and settings in range) is each part's own check, on the rules
of `nishita_jax.rules`, which the reader calls as soon as the part is read
and `Scene.__post_init__` calls again for a scene built in Python.  Which
faces a patch lies on is decided once, by the `Scene` (`scene.place_patch`).
"""

from __future__ import annotations

import dataclasses
import io
import os
import tomllib
from typing import Any, Mapping

import numpy as np

from . import rules
from ._lazy import load_trimesh
from ._tolerance import TOL
from .colour import RGB, light_colour, luminance, material_value
from .en12464 import requirement_rule
from .errors import GeometryError, SceneError
from .inputs import check_regular, decode_text, read_bytes
from .geometry import BOX_FACE_KEYS, ConvexPolyhedron, box_polyhedron, hull_polyhedron
from .lights import Light, read_light
from .supersample import SUPERSAMPLE
from .surfaces import read_surface_grid
from .ugr import Observer
from .skysettings import SKY_KEYS, SUN_KEYS, SkySettings, SunSettings
from .scene import (
    MAX_SAMPLES,
    Camera,
    FitSettings,
    Grid,
    MeshSettings,
    Patch,
    Scene,
    Sensor,
    SolveSettings,
    Surface,
    check_grid_axes,
    maintenance_rule,
)

__all__ = ["load_scene", "loads_scene", "scene_from_dict", "scene_to_dict", "SceneError"]

_TOP_KEYS = {"name", "maintenance_factor", "materials", "mesh", "solve", "room", "solid", "patch", "light", "sensor", "grid", "camera", "fit",
             "observer", "sky", "obstruction"}


def load_scene(path: str | os.PathLike) -> Scene:
    """Read and validate a scene file; relative paths inside are relative to it."""
    path = os.fspath(path)
    raw = read_bytes(path, SceneError, "scene file")
    text = decode_text(raw, path, SceneError)
    return loads_scene(text, base_dir=os.path.dirname(os.path.abspath(path)), source=path)


def loads_scene(text: str, *, base_dir: str = ".", source: str = "<scene>") -> Scene:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{source}: invalid TOML: {exc}") from None
    except RecursionError:
        raise SceneError(f"{source}: arrays or tables nested deeper than {MAX_NESTING} levels") from None
    _check_nesting(data, source)
    return scene_from_dict(data, base_dir=base_dir, source=source)


#: the deepest nesting of arrays and tables a scene may have; the contract's
#: deepest is 3 (``[[light]] vertices = [[x, y, z], ...]``)
MAX_NESTING = 16


def _check_nesting(data: object, source: str) -> None:
    """Refuse arrays and tables nested deeper than `MAX_NESTING` (no recursion: the depth is the input's)."""
    stack: list[tuple[object, int, str]] = [(data, 0, "")]
    while stack:
        value, depth, where = stack.pop()
        if depth > MAX_NESTING:
            raise SceneError(f"{where or source}: arrays or tables nested deeper than {MAX_NESTING} levels")
        if isinstance(value, Mapping):
            stack.extend((v, depth + 1, f"{where}.{k}" if where else str(k)) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((v, depth + 1, f"{where}[{i}]") for i, v in enumerate(value))


# ----------------------------------------------------------------------------- readers


class _Table:
    """A TOML table being read: remembers its name for messages and which keys were used."""

    def __init__(self, data: Any, where: str):
        if not isinstance(data, Mapping):
            raise SceneError(f"{where}: must be a table, not {rules.kind(data)}")
        self.data = data
        self.where = where

    def err(self, key: str | None, message: str) -> SceneError:
        return SceneError(f"{self.where}.{key}: {message}" if key else f"{self.where}: {message}")

    def check_keys(self, allowed: set[str]) -> None:
        for key in self.data:
            if key not in allowed:
                raise self.err(key, f"unknown key (expected one of: {', '.join(sorted(allowed))})")

    def has(self, key: str) -> bool:
        return key in self.data

    def get(self, key: str, default: Any = None) -> Any:
        return self.data.get(key, default)

    def require(self, key: str) -> Any:
        if key not in self.data:
            raise self.err(key, "missing")
        return self.data[key]

    def number(self, key: str, default: float | None = None, *, lo: float | None = None, hi: float | None = None,
               lo_open: bool = False, hi_open: bool = False, required: bool = True) -> float:
        if key not in self.data:
            if default is not None or not required:
                return default  # type: ignore[return-value]
            raise self.err(key, "missing")
        return rules.number(self.data[key], lambda m: self.err(key, m), lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)

    def integer(self, key: str, default: int | None = None, *, lo: int | None = None, hi: int | None = None) -> int:
        if key not in self.data:
            if default is not None:
                return default
            raise self.err(key, "missing")
        return rules.integer(self.data[key], lambda m: self.err(key, m), lo=lo, hi=hi)

    def string(self, key: str, default: str | None = None) -> str:
        if key not in self.data:
            if default is not None:
                return default
            raise self.err(key, "missing")
        return rules.string(self.data[key], lambda m: self.err(key, m))

    def boolean(self, key: str, default: bool) -> bool:
        return rules.boolean(self.data.get(key, default), lambda m: self.err(key, m))

    def vector(self, key: str, default: Any = None, *, nonzero: bool = False) -> np.ndarray:
        if key not in self.data:
            if default is not None:
                return np.asarray(default, dtype=np.float64)
            raise self.err(key, "missing")
        v = _points(self.data[key], lambda m: self.err(key, m), single=True)
        return rules.nonzero(v, lambda m: self.err(key, m)) if nonzero else v

    def points(self, key: str, *, min_count: int) -> np.ndarray:
        p = _points(self.require(key), lambda m: self.err(key, m), single=False)
        if len(p) < min_count:
            raise self.err(key, f"needs at least {min_count} points (got {len(p)})")
        return p


def _points(value: Any, err, *, single: bool) -> np.ndarray:
    rows = [value] if single else value
    if not isinstance(rows, list) or (not single and not all(isinstance(r, list) for r in rows)):
        raise err("must be an array of [x, y, z] points" if not single else f"must be [x, y, z], not {rules.kind(value)}")
    out = np.empty((len(rows), 3))
    for k, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != 3:
            raise err(f"point {k} must have 3 coordinates" if not single else "must have 3 coordinates")
        for c, x in enumerate(row):
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise err(f"coordinate {c} must be a number, not {rules.kind(x)}")
            out[k, c] = rules.as_float(x, lambda m, c=c: err(f"coordinate {c}: {m}"))
    out = rules.finite(out, err)
    return out[0] if single else out


def _array_of_tables(data: Mapping, key: str) -> list:
    value = data.get(key, [])
    if isinstance(value, Mapping):
        raise SceneError(f"{key}: must be an array of tables ([[{key}]]), not a single table ([{key}])")
    if not isinstance(value, list):
        raise SceneError(f"{key}: must be an array of tables ([[{key}]])")
    return value


# ----------------------------------------------------------------------------- the scene


def scene_from_dict(data: Mapping, *, base_dir: str = ".", source: str = "<scene>") -> Scene:
    """Build and validate a scene from the nested dict the TOML file parses into."""
    if not isinstance(data, Mapping):
        raise SceneError(f"{source}: a scene must be a table")
    for key in data:
        if key not in _TOP_KEYS:
            raise SceneError(f"{key}: unknown table or key (expected one of: {', '.join(sorted(_TOP_KEYS))})")
    name = data.get("name", "")
    if not isinstance(name, str):
        raise SceneError(f"name: must be a string, not {rules.kind(name)}")

    materials, colours = _read_materials(data.get("materials", {}))
    room = None
    if "room" in data:
        room = _read_surface(_Table(data["room"], "room"), "room", materials, base_dir, is_room=True)
    solids = []
    for k, raw in enumerate(_array_of_tables(data, "solid")):
        t = _Table(raw, f"solid[{k}]")
        solids.append(_read_surface(t, t.string("name", f"solid-{k}"), materials, base_dir))
    light_tables = [_Table(raw, f"light[{k}]") for k, raw in enumerate(_array_of_tables(data, "light"))]
    lights = tuple(_read_light(t, base_dir) for t in light_tables)
    # a key of every kind of light, read here (not by each kind): the scene's light scales
    own = tuple(maintenance_rule(t.get("maintenance_factor", 1.0), lambda m, t=t: t.err("maintenance_factor", m)) for t in light_tables)
    light_colours = tuple(light_colour(t.get("colour", (1.0, 1.0, 1.0)), lambda m, t=t: t.err("colour", m)) for t in light_tables)
    top = maintenance_rule(data.get("maintenance_factor", 1.0), rules.at("maintenance_factor"))
    # the Scene places each patch on its faces (and refuses one on none)
    patches = tuple(_read_patch(_Table(raw, f"patch[{k}]"), materials) for k, raw in enumerate(_array_of_tables(data, "patch")))
    sensors = tuple(_read_sensor(_Table(raw, f"sensor[{k}]"), k) for k, raw in enumerate(_array_of_tables(data, "sensor")))
    grids = tuple(_read_grid(_Table(raw, f"grid[{k}]"), k, room, solids) for k, raw in enumerate(_array_of_tables(data, "grid")))
    observers = tuple(_read_observer(_Table(raw, f"observer[{k}]"), k) for k, raw in enumerate(_array_of_tables(data, "observer")))
    camera = _read_camera(_Table(data["camera"], "camera")) if "camera" in data else None
    mesh = _read_mesh(_Table(data.get("mesh", {}), "mesh"))
    solve = _read_solve(_Table(data.get("solve", {}), "solve"))
    fit = _read_fit(_Table(data.get("fit", {}), "fit"), materials)
    sky = _read_sky(_Table(data["sky"], "sky")) if "sky" in data else None
    obstructions = tuple(_read_obstruction(_Table(raw, f"obstruction[{k}]"), base_dir)
                         for k, raw in enumerate(_array_of_tables(data, "obstruction")))

    return Scene(
        materials=materials,
        room=room,
        solids=tuple(solids),
        patches=patches,
        lights=lights,
        sensors=sensors,
        grids=grids,
        observers=observers,
        camera=camera,
        mesh=mesh,
        solve=solve,
        fit=fit,
        name=name,
        source_path=None if source.startswith("<") else source,
        inputs=_inputs(data, base_dir, source),
        maintenance_factor=top,
        light_maintenance=own if any(m != 1.0 for m in own) else (),
        sky=sky,
        obstructions=obstructions,
        material_colours=colours,
        light_colours=light_colours if any(t.has("colour") for t in light_tables) else (),  # none given: a grey scene
    )


def _read_sky(t: _Table) -> SkySettings:
    """``[sky]``: keys and types here, values by `SkySettings` (the same messages from Python)."""
    t.check_keys(SKY_KEYS)
    sun = None
    if t.has("sun"):
        st = _Table(t.get("sun"), "sky.sun")
        st.check_keys(SUN_KEYS)
        fields = {k: st.get(k) for k in SUN_KEYS - {"direction", "illuminance", "colour"}}
        for key in ("latitude", "longitude"):
            if st.has(key):
                fields[key] = st.number(key)
        if st.has("timezone") and not isinstance(st.get("timezone"), str):
            fields["timezone"] = st.number("timezone")
        fields["colour"] = st.get("colour")  # checked by SunSettings (colour.light_colour)
        sun = SunSettings(**fields, direction=st.vector("direction") if st.has("direction") else None,
                          illuminance=st.number("illuminance") if st.has("illuminance") else None)
    optional = {key: t.number(key) for key in ("zenith_luminance", "horizontal_illuminance", "ground_reflectance",
                                               "daylight_factor_threshold") if t.has(key)}
    return SkySettings(model=t.string("model"), sky_type=t.integer("type") if t.has("type") else None, sun=sun, colour=t.get("colour"),
                       **({"north": t.vector("north")} if t.has("north") else {}), **optional)


def _read_obstruction(t: _Table, base_dir: str) -> ConvexPolyhedron:
    t.check_keys({"name", "min", "max", "vertices"})
    if t.has("name"):
        t.string("name")
    return _read_polyhedron(t, base_dir, allow_mesh=False)[0]


def _input_path(base_dir: str, rel: str) -> str:
    """Where a file the scene names (an IES or mesh file) is: relative to the scene's folder."""
    return os.path.join(base_dir, rel)


def _inputs(data: Mapping, base_dir: str, source: str) -> tuple[str, ...]:
    """Absolute paths of the scene file and of the IES, LDT and mesh files it names (already read and checked)."""
    named = [raw[key] for raw in _array_of_tables(data, "light") for key in ("ies", "ldt") if key in raw]
    named += [raw["mesh"] for raw in _array_of_tables(data, "solid") if "mesh" in raw]
    own = [] if source.startswith("<") else [source]
    return tuple(dict.fromkeys(os.path.abspath(p) for p in own + [_input_path(base_dir, rel) for rel in named]))


def _read_materials(raw: Any) -> tuple[dict[str, float], dict[str, RGB]]:
    """(grey values, RGB ones) of one number or [r, g, b] each (`colour.material_value`); grey of RGB: its Y."""
    t = _Table(raw, "materials")
    values = {key: material_value(t.data[key], lambda m, key=key: t.err(key, m)) for key in t.data}
    colours = {k: v for k, v in values.items() if isinstance(v, tuple)}
    return {k: float(luminance(np.array(v))) if k in colours else v for k, v in values.items()}, colours


def _material(t: _Table, key: str, materials: Mapping[str, float], value: Any = None) -> str:
    name = t.string(key) if value is None else value
    if not isinstance(name, str):
        raise t.err(key, f"must be a material name, not {rules.kind(name)}")
    return rules.known_material(name, materials, lambda m: t.err(key, m))


def _read_polyhedron(t: _Table, base_dir: str, *, allow_mesh: bool) -> tuple[ConvexPolyhedron, bool]:
    """(polyhedron, is_box) from min/max, vertices or (solids only) a mesh file."""
    shapes = [k for k in ("min", "vertices", "mesh") if t.has(k)]
    if t.has("max") and "min" not in shapes:
        raise t.err("min", "missing (a box needs both min and max)")
    if not shapes:
        raise t.err(None, "needs a shape: min and max (a box), vertices (a convex hull)" + (" or mesh (a file)" if allow_mesh else ""))
    if len(shapes) > 1:
        raise t.err(shapes[1], f"give only one of min/max, vertices{', mesh' if allow_mesh else ''}")
    shape = shapes[0]
    if shape == "mesh" and not allow_mesh:
        raise t.err("mesh", "unknown key here")
    try:
        if shape == "min":
            lo, hi = t.vector("min"), t.vector("max")
            bad = np.nonzero(~(hi > lo))[0]
            if len(bad):
                axis = "xyz"[bad[0]]
                raise t.err("max", f"must exceed min along {axis} ({hi[bad[0]]:g} <= {lo[bad[0]]:g}): the box is degenerate")
            return box_polyhedron(lo, hi), True
        if shape == "vertices":
            return hull_polyhedron(t.points("vertices", min_count=4)), False
        return _read_mesh_file(t, base_dir), False
    except GeometryError as exc:
        raise t.err(shape, f"degenerate solid: {exc}") from None


#: the mesh formats a solid's ``mesh`` may have (trimesh reads them)
MESH_FORMATS = ("obj", "ply", "stl", "off", "glb", "gltf")


def _read_mesh_file(t: _Table, base_dir: str) -> ConvexPolyhedron:
    trimesh = load_trimesh()
    rel = t.string("mesh")
    path = _input_path(base_dir, rel)
    fmt = os.path.splitext(rel)[1].lower().lstrip(".")
    if fmt not in MESH_FORMATS:
        raise t.err("mesh", f"{rel}: unknown mesh format '.{fmt}' (expected .{', .'.join(MESH_FORMATS)})")
    raw = read_bytes(path, lambda m: t.err("mesh", m))
    if fmt in ("obj", "off"):
        decode_text(raw, rel, lambda m: t.err("mesh", m))  # a binary or UTF-16 file named .obj: say so
    try:
        # unprocessed first: processing drops a NaN vertex in silence
        read = trimesh.load(io.BytesIO(raw), file_type=fmt, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise t.err("mesh", f"cannot read {rel} as a .{fmt} mesh: {exc}") from None
    if not hasattr(read, "vertices") or len(read.vertices) < 4:
        raise t.err("mesh", f"{rel} holds no solid")
    vertices = rules.finite(np.asarray(read.vertices, dtype=np.float64), lambda m: t.err("mesh", f"{rel}: a vertex's {m}"))
    loaded = trimesh.Trimesh(vertices=vertices, faces=read.faces)
    if not t.boolean("hull", False) and not loaded.is_convex:
        raise t.err("mesh", f"{rel} is not convex (set hull = true to use its convex hull)")
    return hull_polyhedron(vertices)


def _read_surface(t: _Table, name: str, materials: Mapping[str, float], base_dir: str, *, is_room: bool = False) -> Surface:
    allowed = {"min", "max", "vertices", "material", "faces"} | ({"name", "mesh", "hull"} if not is_room else set())
    t.check_keys(allowed)
    poly, is_box = _read_polyhedron(t, base_dir, allow_mesh=not is_room)
    faces = t.get("faces", {})
    if t.has("faces"):
        if not is_box:
            raise t.err("faces", "per-face materials are for boxes (min/max) only")
        ft = _Table(faces, f"{t.where}.faces")
        ft.check_keys(set(BOX_FACE_KEYS))
        for key in ft.data:
            _material(ft, key, materials)
    default = _material(t, "material", materials) if t.has("material") else None
    face_materials = []
    for k in range(len(poly.faces)):
        key = BOX_FACE_KEYS[k] if is_box else None
        if key is not None and key in faces:
            face_materials.append(faces[key])
        elif default is not None:
            face_materials.append(default)
        else:
            raise t.err("material", "missing (needed for the faces not listed in faces)" if t.has("faces") else "missing")
    return Surface(name=name, polyhedron=poly, face_materials=tuple(face_materials), is_room=is_room)


def _read_patch(t: _Table, materials: Mapping[str, float]) -> Patch:
    t.check_keys({"vertices", "material", "transmittance"})
    patch = Patch(vertices=t.points("vertices", min_count=3), material=t.string("material"),
                  transmittance=t.number("transmittance") if t.has("transmittance") else None)
    patch.check(t.where, materials)
    return patch


def _read_sensor(t: _Table, k: int) -> Sensor:
    t.check_keys({"name", "position", "normal", "measured"})
    normal = t.vector("normal")
    sensor = Sensor(t.string("name", f"sensor-{k}"), t.vector("position"), normal, t.get("measured"))
    sensor.check(t.where)
    return sensor


class _LightTable(_Table):
    """A ``[[light]]`` table for its light's reader (`nishita_jax.lights.LightTable`)."""

    def __init__(self, t: _Table, base_dir: str):
        super().__init__(t.data, t.where)
        self.base_dir = base_dir

    def polyhedron(self) -> ConvexPolyhedron:
        return _read_polyhedron(self, self.base_dir, allow_mesh=False)[0]

    def file(self, key: str) -> tuple[str, str]:
        rel = self.string(key)
        path = _input_path(self.base_dir, rel)
        check_regular(path, lambda m: self.err(key, m))
        return rel, path


def _read_light(t: _Table, base_dir: str) -> Light:
    kind_keys = {k: v for k, v in t.data.items() if k not in ("maintenance_factor", "colour")}
    return read_light(_LightTable(_Table(kind_keys, t.where), base_dir))


def _read_grid(t: _Table, k: int, room: Surface | None, solids: list[Surface]) -> Grid:
    common = {"name", "normal", "require", "cylindrical", "semicylindrical"}
    extras = {"cylindrical": t.boolean("cylindrical", False),
              "semicylindrical": t.vector("semicylindrical") if t.has("semicylindrical") else None}
    if t.has("face") or t.has("polygon"):
        # a calculation surface laid out by EN 12464-1 (`surfaces.py`)
        t.check_keys(common | {"face", "polygon", "offset", "border", "spacing", "rounding"})
        require = requirement_rule(t.get("require", {}), lambda m: t.err("require", m))
        grid = read_surface_grid(t, t.string("name", f"grid-{k}"), room, solids, require)
        grid = dataclasses.replace(grid, **extras)
        grid.check(t.where)
        return grid
    t.check_keys(common | {"origin", "u", "v", "nu", "nv", "within"})
    nu, nv = t.integer("nu"), t.integer("nv")
    origin, u, v = t.vector("origin"), t.vector("u"), t.vector("v")
    check_grid_axes(t.where, nu, nv, u, v)
    if t.has("normal"):
        normal = t.vector("normal")
    else:
        normal = np.cross(u, v)
        if not np.linalg.norm(normal) > TOL.grid_normal * (np.linalg.norm(u) * np.linalg.norm(v) + 1e-300):
            raise t.err("normal", "missing, and u x v cannot give it (u and v are parallel or zero)")
    require = requirement_rule(t.get("require", {}), lambda m: t.err("require", m))
    within = t.points("within", min_count=3) if t.has("within") else None
    grid = Grid(name=t.string("name", f"grid-{k}"), origin=origin, u=u, v=v, nu=nu, nv=nv, normal=normal, require=require,
                within=within, **extras)
    grid.check(t.where)
    return grid


def _read_observer(t: _Table, k: int) -> Observer:
    t.check_keys({"name", "position", "direction", "limit"})
    observer = Observer(t.string("name", f"observer-{k}"), t.vector("position"), t.vector("direction", nonzero=True),
                        t.number("limit", lo=0.0, hi=100.0) if t.has("limit") else None)
    observer.check(t.where)
    return observer


def _read_camera(t: _Table) -> Camera:
    t.check_keys({"eye", "target", "up", "fov", "width", "height", "samples", "supersample"})
    eye, target = t.vector("eye"), t.vector("target")
    up = t.vector("up", [0.0, 0.0, 1.0], nonzero=True)
    if not np.linalg.norm(target - eye) > 0:
        raise t.err("target", "must differ from eye")
    forward = (target - eye) / np.linalg.norm(target - eye)
    if np.linalg.norm(np.cross(forward, up / np.linalg.norm(up))) < TOL.camera_up:
        raise t.err("up", "must not be parallel to the view direction")
    return Camera(
        eye=eye, target=target, up=up, fov=t.number("fov", 60.0, lo=0.0, hi=180.0, lo_open=True, hi_open=True),
        width=t.integer("width", 640, lo=1, hi=16384), height=t.integer("height", 480, lo=1, hi=16384),
        samples=t.integer("samples", 4, lo=1, hi=MAX_SAMPLES),
        supersample=rules.one_of(t.get("supersample", SUPERSAMPLE[0]), SUPERSAMPLE, lambda m: t.err("supersample", m)),
    )


def _read_mesh(t: _Table) -> MeshSettings:
    t.check_keys({"width", "refine", "links"})
    return MeshSettings(width=t.get("width"), refine=t.get("refine", False), links=t.get("links", "all"))


def _read_solve(t: _Table) -> SolveSettings:
    t.check_keys({"bounces", "tol", "method", "shadows"})
    return SolveSettings(bounces=t.get("bounces", "auto"), tol=t.get("tol", 1e-3), method=t.get("method", "series"),
                         shadows=t.get("shadows", True))


def _read_fit(t: _Table, materials: Mapping[str, float]) -> FitSettings:
    t.check_keys({"free", "light_scale"})
    free = t.get("free", [])
    if not isinstance(free, list) or not all(isinstance(x, str) for x in free):
        raise t.err("free", "must be an array of material names")
    for name in free:
        if name not in materials:
            raise t.err("free", f"unknown material '{name}' (known: {', '.join(sorted(materials)) or 'none'})")
    if len(set(free)) != len(free):
        raise t.err("free", "lists a material twice")
    return FitSettings(free=tuple(free), light_scale=t.boolean("light_scale", False))


# ----------------------------------------------------------------------------- back to a dict


def _list(a: np.ndarray) -> list:
    return np.asarray(a, dtype=float).tolist()


def _surface_dict(s: Surface) -> dict:
    """A room or solid as its table: a box as min/max (per-face materials kept), else its vertices."""
    poly = s.polyhedron
    mats = set(s.face_materials)
    d: dict[str, Any] = {}
    lo, hi = poly.bounds
    if len(poly.faces) == 6 and np.allclose(poly.planes[:, :3], box_polyhedron(lo, hi).planes[:, :3]) and len(poly.vertices) == 8:
        d.update(min=_list(lo), max=_list(hi))
        if len(mats) > 1:
            d["faces"] = {k: m for k, m in zip(BOX_FACE_KEYS, s.face_materials)}
            d["material"] = s.face_materials[0]
        else:
            d["material"] = s.face_materials[0]
    else:
        if len(mats) > 1:
            raise SceneError(f"{s.name}: per-face materials of a non-box surface cannot be written to a scene file")
        d.update(vertices=_list(poly.vertices), material=s.face_materials[0])
    return d


def scene_to_dict(scene: Scene) -> dict:
    """The nested dict of a scene: `scene_from_dict(scene_to_dict(s))` gives `s` back.

    Boxes come back as `vertices` (their convex hull), with per-face materials kept.
    """

    out: dict[str, Any] = {}
    if scene.name:
        out["name"] = scene.name
    if scene.materials:
        out["materials"] = {m: list(scene.material_colours[m]) if m in scene.material_colours else v for m, v in scene.materials.items()}
    if scene.mesh.to_dict():
        out["mesh"] = scene.mesh.to_dict()
    out["solve"] = scene.solve.to_dict()
    if scene.room is not None:
        out["room"] = _surface_dict(scene.room)
    if scene.solids:
        out["solid"] = [{"name": s.name, **_surface_dict(s)} for s in scene.solids]
    if scene.patches:
        out["patch"] = [{"vertices": _list(p.vertices), "material": p.material,
                         **({} if p.transmittance is None else {"transmittance": p.transmittance})} for p in scene.patches]
    if scene.sky is not None:
        out["sky"] = scene.sky.to_dict()
    if scene.obstructions:
        out["obstruction"] = [{"vertices": _list(o.vertices)} for o in scene.obstructions]
    # the daylight lights are the [sky] table's, written as it is
    lights = [light.to_dict() for light in scene.lights[: len(scene.lights) - len(scene.daylight_lights())]]
    if scene.maintenance_factor != 1.0:
        out["maintenance_factor"] = scene.maintenance_factor
    for d, m in zip(lights, scene.light_maintenance):
        if m != 1.0:
            d["maintenance_factor"] = m
    for d, c in zip(lights, scene.light_colours):
        d["colour"] = list(c)
    if lights:
        out["light"] = lights
    if scene.sensors:
        out["sensor"] = []
        for s in scene.sensors:
            d = {"name": s.name, "position": _list(s.position), "normal": _list(s.normal)}
            if s.measured is not None:
                d["measured"] = s.measured
            out["sensor"].append(d)
    if scene.grids:
        out["grid"] = [g.to_dict() for g in scene.grids]
    if scene.observers:
        out["observer"] = [o.to_dict() for o in scene.observers]
    if scene.camera is not None:
        c = scene.camera
        out["camera"] = {"eye": _list(c.eye), "target": _list(c.target), "up": _list(c.up), "fov": c.fov, "width": c.width,
                         "height": c.height, "samples": c.samples, "supersample": c.supersample}
    if scene.fit.to_dict():
        out["fit"] = scene.fit.to_dict()
    return out
