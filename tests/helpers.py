"""Independent references used by the tests: quadrature and Monte Carlo, written here
and sharing no code with the package beyond the data types."""

import contextlib as _contextlib

import jaxtyping as _jaxtyping


@_contextlib.contextmanager
def unchecked():
    """Calls made without the annotation checks of tests/conftest.py: for the tests of the
    package's own refusal of a bad value, which is what a user (who runs no hook) sees."""
    was = _jaxtyping.config.jaxtyping_disable
    _jaxtyping.config.update("jaxtyping_disable", True)
    try:
        yield
    finally:
        _jaxtyping.config.update("jaxtyping_disable", was)


# ---------------------------------------------------------------------------
# formfactor / solve: small rectangle meshes written independently of
# nishita_jax.mesh (nodes at subsurface corners, dual cells as area weights),
# and shadow bits packed here into the package's visibility type.

import numpy as _ff_np

from nishita_jax.visibility import PackedVisibility as _PackedVisibility


class FormfactorVisibility:
    """A `PackedVisibility` of shadow bits packed here, by default as
    np.packbits(axis=1) gives them (bitorder 'big', not the package's own)."""

    def __new__(cls, n, bits=None, all_visible=False, bitorder="big"):
        return _PackedVisibility(n=n, bits=bits, all_visible=all_visible or bits is None, pairs_total=n * (n - 1) // 2,
                                 pairs_facing=None, pairs_tested=0, pairs_blocked=0, seconds=0.0, backend="none",
                                 bitorder=bitorder)

    @classmethod
    def from_dense(cls, v):
        v = _ff_np.asarray(v, dtype=bool)
        return cls(n=v.shape[0], bits=_ff_np.packbits(v, axis=1))

    @classmethod
    def ones(cls, n):
        return cls(n=n)


def formfactor_rect_mesh(origin, U, V, width):
    """Mesh the parallelogram origin + s U + t V (s, t in [0, 1]); receiving side U x V.

    Returns a dict of points, normals, area, cell_polygons (N, 4, 3),
    cell_counts, cell_size, and the face's (u, v) node coordinates.
    """
    origin, U, V = (_ff_np.asarray(a, dtype=float) for a in (origin, U, V))
    lu, lv = _ff_np.linalg.norm(U), _ff_np.linalg.norm(V)
    nu = max(1, int(lu / width + 0.5))
    nv = max(1, int(lv / width + 0.5))
    normal = _ff_np.cross(U, V)
    normal /= _ff_np.linalg.norm(normal)
    i, j = _ff_np.meshgrid(_ff_np.arange(nu + 1), _ff_np.arange(nv + 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    s0 = _ff_np.clip((i - 0.5) / nu, 0, 1)
    s1 = _ff_np.clip((i + 0.5) / nu, 0, 1)
    t0 = _ff_np.clip((j - 0.5) / nv, 0, 1)
    t1 = _ff_np.clip((j + 0.5) / nv, 0, 1)
    at = lambda s, t: origin + s[:, None] * U + t[:, None] * V  # noqa: E731
    poly = _ff_np.stack([at(s0, t0), at(s1, t0), at(s1, t1), at(s0, t1)], axis=1)
    cross_uv = _ff_np.linalg.norm(_ff_np.cross(U, V))
    n_pts = len(i)
    return {
        "points": at(i / nu, j / nv),
        "normals": _ff_np.tile(normal, (n_pts, 1)),
        "area": (s1 - s0) * (t1 - t0) * cross_uv,
        "cell_polygons": poly,
        "cell_counts": _ff_np.full(n_pts, 4),
        "cell_size": _ff_np.full(n_pts, max(lu / nu, lv / nv)),
        "positions": at(0.5 * (s0 + s1), 0.5 * (t0 + t1)),
    }


def formfactor_concat(parts):
    keys = parts[0].keys()
    out = {k: _ff_np.concatenate([p[k] for p in parts]) for k in keys}
    out["face"] = _ff_np.concatenate([_ff_np.full(len(p["area"]), k) for k, p in enumerate(parts)])
    return out


def formfactor_box_faces(lo, hi, inward):
    """(origin, U, V) of the six faces of a box, receiving side inside (room) or outside (solid)."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    dx, dy, dz = x1 - x0, y1 - y0, z1 - z0
    X, Y, Z = _ff_np.array([dx, 0, 0.0]), _ff_np.array([0, dy, 0.0]), _ff_np.array([0, 0, dz])
    faces = [  # inward-facing: floor, ceiling, x-, x+, y-, y+
        ((x0, y0, z0), X, Y),
        ((x0, y0, z1), Y, X),
        ((x0, y0, z0), Y, Z),
        ((x1, y0, z0), Z, Y),
        ((x0, y0, z0), Z, X),
        ((x0, y1, z0), X, Z),
    ]
    if not inward:
        faces = [(o, V, U) for o, U, V in faces]
    return faces


def formfactor_box_room(lo, hi, width):
    return formfactor_concat([formfactor_rect_mesh(o, U, V, width) for o, U, V in formfactor_box_faces(lo, hi, True)])


def _formfactor_rect_minus(u0, u1, v0, v1, a0, a1, b0, b1):
    """[u0,u1]x[v0,v1] minus [a0,a1]x[b0,b1] as disjoint rectangles (lists of (u0,u1,v0,v1))."""
    out = []
    cands = [
        (u0, min(u1, a0), v0, v1),
        (max(u0, a1), u1, v0, v1),
        (max(u0, a0), min(u1, a1), v0, min(v1, b0)),
        (max(u0, a0), min(u1, a1), max(v0, b1), v1),
    ]
    for r in cands:
        if r[1] - r[0] > 1e-12 and r[3] - r[2] > 1e-12:
            out.append(r)
    return out


def formfactor_furnished_room(lo, hi, desk_lo, desk_hi, width):
    """A box room with a box desk standing on its floor.

    The floor under the desk carries no points.  A floor point on the desk's
    footprint boundary keeps its whole dual cell as its cell polygon, but its
    area, its pieces (mesh["pieces"] = polygons, counts, owner: the uncovered
    part of every cell as rectangles) and its position (the pieces'
    centroid) exclude the covered part.  The desk's underside carries no
    points.  Also returns v (n, n) from a segment-versus-box test between the
    positions.
    """
    room = [formfactor_rect_mesh(o, U, V, width) for o, U, V in formfactor_box_faces(lo, hi, True)]
    floor = room[0]
    d_lo, d_hi = _ff_np.asarray(desk_lo, float), _ff_np.asarray(desk_hi, float)
    z = floor["points"][0, 2]
    pieces, owner, keep, area, pos = [], [], [], [], []
    for k, poly in enumerate(floor["cell_polygons"]):
        u0, v0 = poly[0, :2]
        u1, v1 = poly[2, :2]
        rects = _formfactor_rect_minus(u0, u1, v0, v1, d_lo[0], d_hi[0], d_lo[1], d_hi[1])
        a = sum((r[1] - r[0]) * (r[3] - r[2]) for r in rects)
        if a <= 1e-12 * (u1 - u0) * (v1 - v0):
            continue
        keep.append(k)
        area.append(a)
        pos.append([sum((r[0] + r[1]) / 2 * (r[1] - r[0]) * (r[3] - r[2]) for r in rects) / a,
                    sum((r[2] + r[3]) / 2 * (r[1] - r[0]) * (r[3] - r[2]) for r in rects) / a, z])
        for r in rects:
            pieces.append([[r[0], r[2], z], [r[1], r[2], z], [r[1], r[3], z], [r[0], r[3], z]])
            owner.append(len(keep) - 1)
    keep = _ff_np.array(keep)
    floor = {k: v[keep] for k, v in floor.items()}
    floor["area"] = _ff_np.array(area)
    floor["positions"] = _ff_np.array(pos)
    room[0] = floor
    desk = [formfactor_rect_mesh(o, U, V, width) for o, U, V in formfactor_box_faces(d_lo, d_hi, False)]
    del desk[0]  # underside, flush on the floor
    mesh = formfactor_concat(room + desk)
    n_floor = len(keep)
    rest = _ff_np.arange(n_floor, len(mesh["area"]))
    mesh["pieces"] = (
        _ff_np.concatenate([_ff_np.array(pieces), mesh["cell_polygons"][rest]]),
        _ff_np.full(len(pieces) + len(rest), 4),
        _ff_np.concatenate([_ff_np.array(owner), rest]),
    )
    v = formfactor_box_visibility(mesh["positions"], d_lo, d_hi)
    return mesh, v


def formfactor_box_visibility(points, lo, hi):
    """v_ij: the open segment between nodes does not cross the open box (slab test)."""
    p = _ff_np.asarray(points, float)
    n = len(p)
    a = p[:, None, :]
    d = p[None, :, :] - a
    lo = _ff_np.asarray(lo, float)
    hi = _ff_np.asarray(hi, float)
    eps = 1e-9 * _ff_np.linalg.norm(hi - lo)
    t_in = _ff_np.zeros((n, n))
    t_out = _ff_np.ones((n, n))
    outside = _ff_np.zeros((n, n), dtype=bool)
    for k in range(3):
        dk = d[..., k]
        ak = _ff_np.broadcast_to(a[..., k], (n, n))
        small = _ff_np.abs(dk) < 1e-300
        with _ff_np.errstate(divide="ignore", invalid="ignore"):
            t1 = (lo[k] + eps - ak) / dk
            t2 = (hi[k] - eps - ak) / dk
        tmin = _ff_np.where(small, -_ff_np.inf, _ff_np.minimum(t1, t2))
        tmax = _ff_np.where(small, _ff_np.inf, _ff_np.maximum(t1, t2))
        outside |= small & ((ak <= lo[k] + eps) | (ak >= hi[k] - eps))
        t_in = _ff_np.maximum(t_in, tmin)
        t_out = _ff_np.minimum(t_out, tmax)
    blocked = (t_in < t_out) & ~outside
    return ~blocked


# ---------------------------------------------------------------------------
# fit / batch: a small furnished room (fast at [mesh] width 0.5) with two lights
# and sensors that see every material, as TOML text for nishita_jax.scenefile.

FIT_ROOM_TRUTH = {"wall": 0.62, "floor": 0.28, "ceiling": 0.77, "desk": 0.41}


def fit_room_toml(*, materials=None, sensors=None, extra=""):
    """TOML of a 4 x 3 x 2.5 m room with a desk, a point and an area light.

    materials: dict name -> reflectance (default: deliberately off values, the
    starting guess); sensors: list of (name, position, normal, measured or None)
    (default `fit_room_sensors()` without readings); extra: appended text.
    """
    mats = materials or {"wall": 0.5, "floor": 0.4, "ceiling": 0.6, "desk": 0.3, "spare": 0.5}
    lines = ['name = "fit test room"', "[materials]"]
    lines += [f"{k} = {float(v)!r}" for k, v in mats.items()]
    lines += [
        "[mesh]", "width = 0.5",
        "[room]", "min = [0, 0, 0]", "max = [4, 3, 2.5]", 'material = "wall"',
        'faces = { "z-" = "floor", "z+" = "ceiling" }',
        "[[solid]]", 'name = "desk"', "min = [0.8, 0.9, 0]", "max = [2.2, 1.7, 0.75]", 'material = "desk"',
        "[[light]]", 'type = "point"', "position = [2.9, 1.6, 2.3]", "intensity = 500",
        "[[light]]", 'type = "area"',
        "vertices = [[1.0, 1.0, 2.5], [1.0, 1.6, 2.5], [1.6, 1.6, 2.5], [1.6, 1.0, 2.5]]", "luminance = 4000",
    ]
    for name, pos, nrm, measured in (sensors if sensors is not None else fit_room_sensors()):
        lines += ["[[sensor]]", f'name = "{name}"', f"position = {[float(x) for x in pos]}", f"normal = {[float(x) for x in nrm]}"]
        if measured is not None:
            lines.append(f"measured = {float(measured)!r}")
    return "\n".join(lines) + "\n" + extra


def fit_room_sensors():
    """18 sensors: on the floor, walls, ceiling and desk, and in the air facing every way."""
    s = [
        ("floor a", (0.4, 0.4, 0), (0, 0, 1)), ("floor b", (3.5, 2.6, 0), (0, 0, 1)), ("floor c", (3.0, 0.5, 0), (0, 0, 1)),
        ("desk top", (1.5, 1.3, 0.75), (0, 0, 1)), ("desk end", (0.9, 1.0, 0.75), (0, 0, 1)),
        ("wall x-", (0, 1.5, 1.2), (1, 0, 0)), ("wall x+", (4, 2.0, 1.5), (-1, 0, 0)),
        ("wall y-", (2, 0, 1.0), (0, 1, 0)), ("wall y+", (1, 3, 2.0), (0, -1, 0)),
        ("ceiling a", (3.5, 0.5, 2.5), (0, 0, -1)), ("ceiling b", (0.5, 2.5, 2.5), (0, 0, -1)),
        ("air down", (1.5, 1.3, 1.4), (0, 0, -1)), ("air down 2", (3.2, 2.2, 1.0), (0, 0, -1)),
        ("air up", (3.0, 1.0, 1.2), (0, 0, 1)), ("air east", (2.0, 1.5, 1.2), (1, 0, 0)),
        ("air west", (3.0, 2.0, 1.6), (-1, 0, 0)), ("air north", (2.5, 1.0, 0.5), (0, 1, 0)),
        ("air south", (1.2, 2.4, 1.1), (0, -1, 0)),
    ]
    return [(n, p, q, None) for n, p, q in s]
