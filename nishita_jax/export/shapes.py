"""What both peers are given: the scene's polygons facing their receiving side, numbers and names."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

from .._tolerance import TOL
from .._types import Float, NDArray
from ..errors import InternalError
from ..geometry import plane_basis, polygon_normal
from ..scene import Scene

__all__ = ["Polygon", "oriented", "surface_polygons", "prism", "split_parallelogram", "safe_name", "num", "vec", "material_ids"]

@dataclasses.dataclass(frozen=True)
class Polygon:
    label: str
    vertices: Float[NDArray, "m 3"]  # counter-clockwise seen from the receiving side
    material: str


def oriented(vertices: NDArray, normal: NDArray) -> NDArray:
    """The polygon with its vertices counter-clockwise seen from `normal`'s side."""
    v = np.asarray(vertices, dtype=np.float64)
    return v if polygon_normal(v) @ normal > 0.0 else v[::-1].copy()


def surface_polygons(scene: Scene, patch_lift: float) -> list[Polygon]:
    """Every face of the room and of the solids, then every patch, facing its receiving side."""
    out: list[Polygon] = []
    for s, surface in enumerate(scene.surfaces):
        poly = surface.polyhedron
        kind = "room" if surface.is_room else f"solid{s - (scene.room is not None)}"
        for k in range(len(poly.faces)):
            v = poly.face_polygon(k)
            out.append(Polygon(f"{kind}_f{k}", v[::-1].copy() if surface.is_room else v.copy(), surface.face_materials[k]))
    lift = patch_lift * scene.length_scale
    for j, patch in enumerate(scene.patches):
        # drawn on the face that holds it (the scene placed it), facing that face's receiving side
        s, k = scene.surface_face(patch.face)
        surface = scene.surfaces[s]
        n = surface.polyhedron.planes[k, :3] * (-1.0 if surface.is_room else 1.0)
        out.append(Polygon(f"patch{j}", oriented(patch.vertices, n) + lift * n, patch.material))
    return out


def prism(start: NDArray, end: NDArray, radius: float, sides: int) -> list[NDArray]:
    """The side faces of a regular prism round the segment, each counter-clockwise from outside."""
    axis = end - start
    u, v = plane_basis(axis / np.linalg.norm(axis))
    ang = 2.0 * np.pi * np.arange(sides + 1) / sides
    ring = radius * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v)
    return [np.array([start + ring[i], start + ring[i + 1], end + ring[i + 1], end + ring[i]]) for i in range(sides)]


def split_parallelogram(vertices: NDArray, n: int) -> list[NDArray]:
    """A parallelogram cut into n x n parallelograms of its orientation; any other polygon whole.

    Radiance samples a flat source over the rectangle of its principal axes,
    so only pieces that fill their rectangle (parallelograms, and best
    rectangles) integrate well; triangles would be worse than the whole.
    """
    v = np.asarray(vertices, dtype=np.float64)
    scale = float(np.max(np.linalg.norm(v - v[0], axis=1)))
    if n <= 1 or len(v) != 4 or np.linalg.norm(v[0] + v[2] - v[1] - v[3]) > TOL.parallelogram * scale:
        return [v]
    e1, e2 = v[1] - v[0], v[3] - v[0]
    t = np.arange(n + 1) / n
    return [
        np.array([v[0] + t[i] * e1 + t[j] * e2, v[0] + t[i + 1] * e1 + t[j] * e2,
                  v[0] + t[i + 1] * e1 + t[j + 1] * e2, v[0] + t[i] * e1 + t[j + 1] * e2])
        for i in range(n)
        for j in range(n)
    ]


def safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.+-]", "_", text) or "_"


def num(x: float) -> str:
    x = float(x)
    if not math.isfinite(x):
        raise InternalError("a non-finite number was about to be written")
    return repr(x)


def vec(v) -> str:
    return " ".join(num(x) for x in np.asarray(v, dtype=np.float64).ravel())


def material_ids(scene: Scene) -> dict[str, str]:
    return {m: f"mat{k}_{safe_name(m)}" for k, m in enumerate(sorted(scene.materials))}
