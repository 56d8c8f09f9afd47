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
"""

from __future__ import annotations

import math
import os
import tomllib
from typing import Any, Mapping

import numpy as np

from ._tolerance import TOL
from .errors import GeometryError, SceneError
from .geometry import (
    BOX_FACE_KEYS,
    ConvexPolyhedron,
    box_polyhedron,
    hull_polyhedron,
    polygon_area,
    polygon_is_convex,
    polygon_normal,
    polygon_plane_deviation,
)
from .scene import (
    AreaLight,
    Camera,
    FitSettings,
    Grid,
    IESPointLight,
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

__all__ = ["load_scene", "loads_scene", "scene_from_dict", "scene_to_dict", "SceneError"]

_TOP_KEYS = {"name", "materials", "mesh", "solve", "room", "solid", "patch", "light", "sensor", "grid", "camera", "fit"}


def load_scene(path: str | os.PathLike) -> Scene:
    """Read and validate a scene file; relative paths inside are relative to it."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except FileNotFoundError:
        raise SceneError(f"{path}: no such scene file") from None
    except OSError as exc:
        raise SceneError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SceneError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    return loads_scene(text, base_dir=os.path.dirname(os.path.abspath(path)), source=path)


def loads_scene(text: str, *, base_dir: str = ".", source: str = "<scene>") -> Scene:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{source}: invalid TOML: {exc}") from None
    return scene_from_dict(data, base_dir=base_dir, source=source)


# ----------------------------------------------------------------------------- readers


class _Table:
    """A TOML table being read: remembers its name for messages and which keys were used."""

    def __init__(self, data: Any, where: str):
        if not isinstance(data, Mapping):
            raise SceneError(f"{where}: must be a table, not {_kind(data)}")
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
        return _number(self.data[key], lambda m: self.err(key, m), lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)

    def integer(self, key: str, default: int | None = None, *, lo: int | None = None, hi: int | None = None) -> int:
        if key not in self.data:
            if default is not None:
                return default
            raise self.err(key, "missing")
        value = self.data[key]
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.err(key, f"must be an integer, not {_kind(value)}")
        if lo is not None and value < lo:
            raise self.err(key, f"must be at least {lo} (got {value})")
        if hi is not None and value > hi:
            raise self.err(key, f"must be at most {hi} (got {value})")
        return value

    def string(self, key: str, default: str | None = None) -> str:
        if key not in self.data:
            if default is not None:
                return default
            raise self.err(key, "missing")
        value = self.data[key]
        if not isinstance(value, str):
            raise self.err(key, f"must be a string, not {_kind(value)}")
        return value

    def boolean(self, key: str, default: bool) -> bool:
        value = self.data.get(key, default)
        if not isinstance(value, bool):
            raise self.err(key, f"must be true or false, not {_kind(value)}")
        return value

    def vector(self, key: str, default: Any = None, *, nonzero: bool = False) -> np.ndarray:
        if key not in self.data:
            if default is not None:
                return np.asarray(default, dtype=np.float64)
            raise self.err(key, "missing")
        v = _points(self.data[key], lambda m: self.err(key, m), single=True)
        if nonzero and not np.linalg.norm(v) > 0.0:
            raise self.err(key, "must not be the zero vector")
        return v

    def points(self, key: str, *, min_count: int) -> np.ndarray:
        p = _points(self.require(key), lambda m: self.err(key, m), single=False)
        if len(p) < min_count:
            raise self.err(key, f"needs at least {min_count} points (got {len(p)})")
        return p


def _kind(value: Any) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "an array", dict: "a table"}.get(
        type(value), type(value).__name__
    )


def _number(value: Any, err, *, lo=None, hi=None, lo_open=False, hi_open=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise err(f"must be a number, not {_kind(value)}")
    value = float(value)
    if not math.isfinite(value):
        raise err(f"must be finite (got {value})")
    if lo is not None and (value < lo or (lo_open and value == lo)):
        raise err(f"must be {'above' if lo_open else 'at least'} {lo:g} (got {value:g})")
    if hi is not None and (value > hi or (hi_open and value == hi)):
        raise err(f"must be {'below' if hi_open else 'at most'} {hi:g} (got {value:g})")
    return value


def _points(value: Any, err, *, single: bool) -> np.ndarray:
    rows = [value] if single else value
    if not isinstance(rows, list) or (not single and not all(isinstance(r, list) for r in rows)):
        raise err("must be an array of [x, y, z] points" if not single else f"must be [x, y, z], not {_kind(value)}")
    out = np.empty((len(rows), 3))
    for k, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != 3:
            raise err(f"point {k} must have 3 coordinates" if not single else "must have 3 coordinates")
        for c, x in enumerate(row):
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise err(f"coordinate {c} must be a number, not {_kind(x)}")
            if not math.isfinite(float(x)):
                raise err(f"coordinate {c} is not finite ({x})")
            out[k, c] = float(x)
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
        raise SceneError(f"name: must be a string, not {_kind(name)}")

    materials = _read_materials(data.get("materials", {}))
    scale_points = []

    room = None
    if "room" in data:
        room = _read_surface(_Table(data["room"], "room"), "room", materials, base_dir, is_room=True)
        scale_points.append(room.polyhedron.bounds)
    solids = []
    for k, raw in enumerate(_array_of_tables(data, "solid")):
        t = _Table(raw, f"solid[{k}]")
        solids.append(_read_surface(t, t.string("name", f"solid-{k}"), materials, base_dir))
        scale_points.append(solids[-1].polyhedron.bounds)
    lights = tuple(_read_light(_Table(raw, f"light[{k}]"), base_dir) for k, raw in enumerate(_array_of_tables(data, "light")))
    for light in lights:
        scale_points.append(light.bounds())
    scale = float(np.linalg.norm(np.ptp(np.concatenate(scale_points), axis=0))) if scale_points else 1.0
    scale = max(scale, 1e-300)

    surfaces = ([room] if room else []) + solids
    patches = tuple(
        _read_patch(_Table(raw, f"patch[{k}]"), materials, surfaces, scale) for k, raw in enumerate(_array_of_tables(data, "patch"))
    )
    sensors = []
    for k, raw in enumerate(_array_of_tables(data, "sensor")):
        t = _Table(raw, f"sensor[{k}]")
        t.check_keys({"name", "position", "normal", "measured"})
        normal = t.vector("normal", nonzero=True)
        measured = t.number("measured", lo=0.0, required=False)
        sensors.append(Sensor(t.string("name", f"sensor-{k}"), t.vector("position"), normal / np.linalg.norm(normal), measured))
    grids = tuple(_read_grid(_Table(raw, f"grid[{k}]"), k) for k, raw in enumerate(_array_of_tables(data, "grid")))
    camera = _read_camera(_Table(data["camera"], "camera")) if "camera" in data else None
    mesh = _read_mesh(_Table(data.get("mesh", {}), "mesh"))
    solve = _read_solve(_Table(data.get("solve", {}), "solve"))
    fit = _read_fit(_Table(data.get("fit", {}), "fit"), materials)

    return Scene(
        materials=materials,
        room=room,
        solids=tuple(solids),
        patches=patches,
        lights=lights,
        sensors=tuple(sensors),
        grids=grids,
        camera=camera,
        mesh=mesh,
        solve=solve,
        fit=fit,
        name=name,
        source_path=None if source.startswith("<") else source,
        inputs=_inputs(data, base_dir, source),
    )


def _input_path(base_dir: str, rel: str) -> str:
    """Where a file the scene names (an IES or mesh file) is: relative to the scene's folder."""
    return os.path.join(base_dir, rel)


def _inputs(data: Mapping, base_dir: str, source: str) -> tuple[str, ...]:
    """Absolute paths of the scene file and of the IES and mesh files it names (already read and checked)."""
    named = [raw["ies"] for raw in _array_of_tables(data, "light") if "ies" in raw]
    named += [raw["mesh"] for raw in _array_of_tables(data, "solid") if "mesh" in raw]
    own = [] if source.startswith("<") else [source]
    return tuple(dict.fromkeys(os.path.abspath(p) for p in own + [_input_path(base_dir, rel) for rel in named]))


def _read_materials(raw: Any) -> dict[str, float]:
    t = _Table(raw, "materials")
    out = {}
    for key in t.data:
        out[key] = t.number(key, lo=0.0, hi=1.0, hi_open=True)
    return out


def _material(t: _Table, key: str, materials: Mapping[str, float], value: Any = None) -> str:
    name = t.string(key) if value is None else value
    if not isinstance(name, str):
        raise t.err(key, f"must be a material name, not {_kind(name)}")
    if name not in materials:
        known = ", ".join(sorted(materials)) or "none: the scene has no [materials]"
        raise t.err(key, f"unknown material '{name}' (known: {known})")
    return name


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


def _read_mesh_file(t: _Table, base_dir: str) -> ConvexPolyhedron:
    import trimesh

    rel = t.string("mesh")
    path = _input_path(base_dir, rel)
    if not os.path.isfile(path):
        raise t.err("mesh", f"no such file: {path}")
    try:
        loaded = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise t.err("mesh", f"cannot read {rel}: {exc}") from None
    if not hasattr(loaded, "vertices") or len(loaded.vertices) < 4:
        raise t.err("mesh", f"{rel} holds no solid")
    if not t.boolean("hull", False) and not loaded.is_convex:
        raise t.err("mesh", f"{rel} is not convex (set hull = true to use its convex hull)")
    return hull_polyhedron(np.asarray(loaded.vertices, dtype=np.float64))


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


def _check_polygon(t: _Table, key: str, vertices: np.ndarray) -> None:
    if len(vertices) < 3:
        raise t.err(key, f"a polygon needs at least 3 vertices (got {len(vertices)})")
    size = float(np.max(np.linalg.norm(vertices - vertices.mean(axis=0), axis=1)))
    try:
        polygon_normal(vertices)
    except GeometryError:
        raise t.err(key, "polygon has no area (its vertices are collinear or coincide)") from None
    if polygon_area(vertices) <= (1e-9 * size) ** 2:
        raise t.err(key, "polygon has no area (its vertices are collinear or coincide)")
    dev = polygon_plane_deviation(vertices)
    if dev > TOL.planar * 2 * size:
        raise t.err(key, f"polygon is not planar ({_length(dev)} off its plane)")
    if not polygon_is_convex(vertices):
        raise t.err(key, "polygon is not convex (or has repeated vertices); split it into convex pieces")


def _length(x: float) -> str:
    if x >= 1.0:
        return f"{x:.3g} m"
    if x >= 1e-3:
        return f"{x * 1e3:.3g} mm"
    return f"{x * 1e6:.3g} µm"


def _read_patch(t: _Table, materials, surfaces: list[Surface], scale: float) -> Patch:
    t.check_keys({"vertices", "material"})
    vertices = t.points("vertices", min_count=3)
    _check_polygon(t, "vertices", vertices)
    material = _material(t, "material", materials)
    tol = max(TOL.planar * 2 * float(np.ptp(vertices, axis=0).max()), 1e3 * TOL.on_surface * scale)
    for surface in surfaces:
        poly = surface.polyhedron
        for k in range(len(poly.faces)):
            plane = poly.planes[k]
            if np.max(np.abs(vertices @ plane[:3] + plane[3])) > tol:
                continue
            face = poly.face_polygon(k)
            # inside the face: on the inner side of every edge's in-plane normal
            edges = np.roll(face, -1, axis=0) - face
            inward = np.cross(plane[:3], edges)
            inward /= np.linalg.norm(inward, axis=1, keepdims=True)
            depth = np.einsum("ek,vek->ve", inward, vertices[:, None, :] - face[None, :, :])
            if np.all(depth >= -tol):
                return Patch(vertices=vertices, material=material)
    raise t.err("vertices", "the patch lies on no face of the room or of a solid")


def _read_light(t: _Table, base_dir: str):
    kind = t.string("type")
    if kind == "point":
        t.check_keys({"type", "position", "intensity", "ies", "aim", "c0", "multiplier"})
        position = t.vector("position")
        if t.has("ies"):
            if t.has("intensity"):
                raise t.err("intensity", "give either intensity or ies, not both")
            rel = t.string("ies")
            path = _input_path(base_dir, rel)
            if not os.path.isfile(path):
                raise t.err("ies", f"no such file: {path}")
            from .ies import IESError, load_ies

            try:
                photometry = load_ies(path)
            except IESError as exc:
                raise t.err("ies", f"{rel}: {exc}") from None
            aim = t.vector("aim", [0.0, 0.0, -1.0], nonzero=True)
            aim = aim / np.linalg.norm(aim)
            c0 = t.vector("c0", [1.0, 0.0, 0.0], nonzero=True)
            c0 = c0 - (c0 @ aim) * aim
            if not np.linalg.norm(c0) > 1e-9 * np.linalg.norm(t.vector("c0", [1.0, 0.0, 0.0])):
                raise t.err("c0", "must not be parallel to aim")
            c0 = c0 / np.linalg.norm(c0)
            multiplier = t.number("multiplier", 1.0, lo=0.0)
            scale = multiplier * photometry.multiplier * photometry.ballast_factor * photometry.ballast_lamp_factor
            return IESPointLight(position=position, photometry=photometry, aim=aim, c0=c0, scale=scale, path=rel)
        for key in ("aim", "c0", "multiplier"):
            if t.has(key):
                raise t.err(key, "only for an IES light (give ies = \"file.ies\")")
        return PointLight(position=position, intensity=t.number("intensity", lo=0.0))
    if kind == "linear":
        t.check_keys({"type", "start", "end", "intensity"})
        start, end = t.vector("start"), t.vector("end")
        if not np.linalg.norm(end - start) > 0.0:
            raise t.err("end", "must differ from start: the tube has no length")
        return LinearLight(start=start, end=end, intensity=t.number("intensity", lo=0.0))
    if kind == "area":
        t.check_keys({"type", "vertices", "luminance"})
        vertices = t.points("vertices", min_count=3)
        _check_polygon(t, "vertices", vertices)
        return AreaLight(vertices=vertices, luminance=t.number("luminance", lo=0.0))
    if kind == "polyhedron":
        t.check_keys({"type", "min", "max", "vertices", "luminance"})
        poly, _ = _read_polyhedron(t, base_dir, allow_mesh=False)
        return PolyhedronLight(polyhedron=poly, luminance=t.number("luminance", lo=0.0))
    raise t.err("type", f"unknown light type '{kind}' (expected point, linear, area or polyhedron)")


def _read_grid(t: _Table, k: int) -> Grid:
    t.check_keys({"name", "origin", "u", "v", "nu", "nv", "normal"})
    nu = t.integer("nu", lo=1, hi=100_000)
    nv = t.integer("nv", lo=1, hi=100_000)
    if nu * nv > 10_000_000:
        raise t.err("nu", f"nu * nv = {nu * nv} points is more than 10 million")
    u, v = t.vector("u"), t.vector("v")
    if nu > 1 and not np.linalg.norm(u) > 0:
        raise t.err("u", "must not be the zero vector when nu > 1")
    if nv > 1 and not np.linalg.norm(v) > 0:
        raise t.err("v", "must not be the zero vector when nv > 1")
    if t.has("normal"):
        normal = t.vector("normal", nonzero=True)
    else:
        normal = np.cross(u, v)
        if not np.linalg.norm(normal) > 1e-12 * (np.linalg.norm(u) * np.linalg.norm(v) + 1e-300):
            raise t.err("normal", "missing, and u x v cannot give it (u and v are parallel or zero)")
    return Grid(
        name=t.string("name", f"grid-{k}"), origin=t.vector("origin"), u=u, v=v, nu=nu, nv=nv,
        normal=normal / np.linalg.norm(normal),
    )


def _read_camera(t: _Table) -> Camera:
    t.check_keys({"eye", "target", "up", "fov", "width", "height", "samples"})
    eye, target = t.vector("eye"), t.vector("target")
    up = t.vector("up", [0.0, 0.0, 1.0], nonzero=True)
    if not np.linalg.norm(target - eye) > 0:
        raise t.err("target", "must differ from eye")
    forward = (target - eye) / np.linalg.norm(target - eye)
    if np.linalg.norm(np.cross(forward, up / np.linalg.norm(up))) < 1e-6:
        raise t.err("up", "must not be parallel to the view direction")
    return Camera(
        eye=eye, target=target, up=up,
        fov=t.number("fov", 60.0, lo=0.0, hi=180.0, lo_open=True, hi_open=True),
        width=t.integer("width", 640, lo=1, hi=16384),
        height=t.integer("height", 480, lo=1, hi=16384),
        samples=t.integer("samples", 4, lo=1, hi=1024),
    )


def _read_mesh(t: _Table) -> MeshSettings:
    t.check_keys({"width"})
    return MeshSettings(width=t.number("width", lo=0.0, lo_open=True, required=False))


def _read_solve(t: _Table) -> SolveSettings:
    t.check_keys({"bounces", "tol", "method", "shadows"})
    bounces = t.get("bounces", "auto")
    if bounces != "auto":
        if isinstance(bounces, bool) or not isinstance(bounces, int):
            raise t.err("bounces", f"must be \"auto\" or an integer, not {_kind(bounces)}" if not isinstance(bounces, str) else f"must be \"auto\" or an integer (got '{bounces}')")
        bounces = t.integer("bounces", lo=0, hi=10_000)
    method = t.string("method", "series")
    if method not in ("series", "solve"):
        raise t.err("method", f"must be \"series\" or \"solve\" (got '{method}')")
    return SolveSettings(
        bounces=bounces,
        tol=t.number("tol", 1e-3, lo=0.0, hi=1.0, lo_open=True, hi_open=True),
        method=method,
        shadows=t.boolean("shadows", True),
    )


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


def scene_to_dict(scene: Scene) -> dict:
    """The nested dict of a scene: `scene_from_dict(scene_to_dict(s))` gives `s` back.

    Boxes come back as `vertices` (their convex hull), with per-face materials kept.
    """

    def surface(s: Surface) -> dict:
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

    out: dict[str, Any] = {}
    if scene.name:
        out["name"] = scene.name
    if scene.materials:
        out["materials"] = dict(scene.materials)
    if scene.mesh.width is not None:
        out["mesh"] = {"width": scene.mesh.width}
    out["solve"] = {"bounces": scene.solve.bounces, "tol": scene.solve.tol, "method": scene.solve.method}
    if not scene.solve.shadows:
        out["solve"]["shadows"] = False
    if scene.room is not None:
        out["room"] = surface(scene.room)
    if scene.solids:
        out["solid"] = [{"name": s.name, **surface(s)} for s in scene.solids]
    if scene.patches:
        out["patch"] = [{"vertices": _list(p.vertices), "material": p.material} for p in scene.patches]
    lights = []
    for light in scene.lights:
        if isinstance(light, PointLight):
            lights.append({"type": "point", "position": _list(light.position), "intensity": light.intensity})
        elif isinstance(light, IESPointLight):
            ph = light.photometry
            mult = light.scale / (ph.multiplier * ph.ballast_factor * ph.ballast_lamp_factor)  # type: ignore[attr-defined]
            lights.append({"type": "point", "position": _list(light.position), "ies": light.path,
                           "aim": _list(light.aim), "c0": _list(light.c0), "multiplier": mult})
        elif isinstance(light, LinearLight):
            lights.append({"type": "linear", "start": _list(light.start), "end": _list(light.end), "intensity": light.intensity})
        elif isinstance(light, AreaLight):
            lights.append({"type": "area", "vertices": _list(light.vertices), "luminance": light.luminance})
        elif isinstance(light, PolyhedronLight):
            lights.append({"type": "polyhedron", "vertices": _list(light.polyhedron.vertices), "luminance": light.luminance})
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
        out["grid"] = [
            {"name": g.name, "origin": _list(g.origin), "u": _list(g.u), "v": _list(g.v), "nu": g.nu, "nv": g.nv, "normal": _list(g.normal)}
            for g in scene.grids
        ]
    if scene.camera is not None:
        c = scene.camera
        out["camera"] = {"eye": _list(c.eye), "target": _list(c.target), "up": _list(c.up), "fov": c.fov,
                         "width": c.width, "height": c.height, "samples": c.samples}
    if scene.fit.free or scene.fit.light_scale:
        out["fit"] = {"free": list(scene.fit.free), "light_scale": scene.fit.light_scale}
    return out
