"""Small convex polytopes without qhull or a linear-program solver.

The shadow volumes (hull of an occluder and its stretched copies: 40 points
for a box under a quad) and the Embree frames (a box grown or shrunk: 6
planes) are tiny; an incremental hull, and brute force over triples or
quadruples of planes, answer them in a millisecond of NumPy, where scipy's import alone costs 0.8 s of a cold
start. Larger inputs go to qhull and HiGHS (`nishita_jax._lazy`): the
callers pick by size with `SMALL_POINTS` and `SMALL_PLANES`.
"""

from __future__ import annotations

import itertools

import numpy as np

from ._types import Float, Int, NDArray

__all__ = ["SMALL_POINTS", "SMALL_PLANES", "hull_planes", "facet_planes", "chebyshev_ball", "halfspace_triangles"]

#: the incremental hull up to this many points ...
SMALL_POINTS = 64
#: ... or planes (C(25, 4) = 12 650 candidate balls)
SMALL_PLANES = 24
#: relative to the polytope's size (inputs here are near unit size: the callers scale them)
_EPS = 1e-9


def _triples(n: int) -> Int[NDArray, "k 3"]:
    return np.array(list(itertools.combinations(range(n), 3)), dtype=np.int64).reshape(-1, 3)


def _planes(p: Float[NDArray, "n 3"], f: list[tuple[int, int, int]]) -> Float[NDArray, "k 4"]:
    """The planes of the triangles `f` (indices into p), unit normals by the right-hand rule."""
    t = np.asarray(f, dtype=np.int64).reshape(-1, 3)
    a, b, c = p[t[:, 0]], p[t[:, 1]], p[t[:, 2]]
    u, v = b - a, c - a
    n = np.stack([u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1], u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2],
                  u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]], axis=1)
    n /= np.sqrt(np.einsum("ij,ij->i", n, n))[:, None]
    return np.concatenate([n, -np.einsum("ij,ij->i", n, a)[:, None]], axis=1)


def _start(p: Float[NDArray, "n 3"], tol: float) -> list[int] | None:
    """Four points spanning a tetrahedron (the farthest apart first), or None where all are flat."""
    a = int(np.argmin(p[:, 0]))
    b = int(np.argmax(np.linalg.norm(p - p[a], axis=1)))
    ab = p[b] - p[a]
    if np.linalg.norm(ab) <= tol:
        return None
    off = np.linalg.norm(np.cross(p - p[a], ab), axis=1) / np.linalg.norm(ab)
    c = int(np.argmax(off))
    if off[c] <= tol:
        return None
    n = np.cross(ab, p[c] - p[a])
    n /= np.linalg.norm(n)
    h = (p - p[a]) @ n
    d = int(np.argmax(np.abs(h)))
    if abs(h[d]) <= tol:
        return None
    return [a, b, c, d] if h[d] < 0 else [a, c, b, d]  # facet (a, b, c) then faces away from d


def hull_planes(points: Float[NDArray, "n 3"]) -> Float[NDArray, "F 4"] | None:
    """(F, 4) the facet planes n.x + d = 0 of the points' convex hull (unit outward normals, each
    once), or None where the points are flat or collinear (no volume); points near unit size.

    Incremental: each point outside the hull so far replaces the facets it sees by a cone to
    their horizon; a point within the tolerance of a facet's plane is not outside it."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 4:
        return None
    size = float(np.abs(p - p.mean(axis=0)).max())
    tol = _EPS * max(size, np.finfo(np.float64).tiny)
    first = _start(p, tol)
    if first is None:
        return None
    a, b, c, d = first
    facets = [(a, b, c), (a, d, b), (b, d, c), (c, d, a)]
    planes = _planes(p, facets)
    for k in np.argsort(-np.linalg.norm(p - p[first].mean(axis=0), axis=1), kind="stable"):
        if k in first:
            continue
        seen = planes[:, :3] @ p[k] + planes[:, 3] > tol
        if not np.any(seen):
            continue
        edges = {(f[e], f[(e + 1) % 3]) for i, f in enumerate(facets) if seen[i] for e in range(3)}
        horizon = [(u, v) for u, v in edges if (v, u) not in edges]
        facets = [f for i, f in enumerate(facets) if not seen[i]] + [(u, v, int(k)) for u, v in horizon]
        planes = np.concatenate([planes[~seen], _planes(p, facets[len(facets) - len(horizon):])])
    # coplanar triangles of one facet: one plane
    key = np.round(planes / (1e3 * _EPS), 0)
    _, once = np.unique(key, axis=0, return_index=True)
    return planes[np.sort(once)]


def facet_planes(points: Float[NDArray, "B n 3"], directions: Float[NDArray, "B K 3"]) -> list[Float[NDArray, "F 4"] | None]:
    """For each of B point sets, the facet planes n.x + d = 0 of its convex hull whose normals lie
    among its candidate `directions` (either sign), unit outward normals, each once; None where the
    points are flat or collinear.

    For hulls whose facet normals are known to lie among a few hundred candidates (shadow
    volumes: their normals come from the occluder's and the source's edges and faces), products
    of the points with the candidates, over many hulls at once, replace the incremental hull's
    loop over points.  Each candidate's plane is pushed out to the farthest point, so every plane
    returned supports the hull whatever the candidates; one is kept where it touches three points
    not on one line, which makes it a facet.  A facet whose normal is missing from `directions`
    is missing here: the planes then bound a set larger than the hull, never a smaller one."""
    p = np.asarray(points, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    out: list[Float[NDArray, "F 4"] | None] = []
    # in blocks of hulls: the tests hold (hulls, points, candidates) at once
    step = max(1, 2**21 // max(1, p.shape[1] * d.shape[1]))
    for b0 in range(0, len(p), step):
        out += _facet_block(p[b0:b0 + step], d[b0:b0 + step])
    return out


def _facet_block(p: Float[NDArray, "B n 3"], d: Float[NDArray, "B K 3"]) -> list[Float[NDArray, "F 4"] | None]:
    B, n = p.shape[:2]
    if n < 4:
        return [None] * B
    centre = p.mean(axis=1)
    size = np.abs(p - centre[:, None, :]).max(axis=(1, 2))
    solid = size > 0.0
    x = (p - centre[:, None, :]) / np.where(solid, size, 1.0)[:, None, None]
    solid &= np.linalg.svd(x, compute_uv=False)[:, -1] > _EPS * np.sqrt(n)  # flat: no volume
    ln = np.sqrt(np.einsum("bkc,bkc->bk", d, d))
    ok = (ln > _EPS * ln.max(axis=1, keepdims=True)) & solid[:, None]
    d = d / np.where(ok, ln, 1.0)[..., None]
    h = x @ np.swapaxes(d, 1, 2)  # (B, n, K); matmul: 20 times einsum's speed here
    # both signs of each candidate: its plane on the side of the largest and of the smallest value
    top, bottom = h.max(axis=1), h.min(axis=1)
    up, down = h >= top[:, None, :] - _EPS, h <= bottom[:, None, :] + _EPS
    bu, ku = np.nonzero(ok & (up.sum(axis=1) >= 3))
    bd, kd = np.nonzero(ok & (down.sum(axis=1) >= 3))
    bb = np.concatenate([bu, bd])
    nrm = np.concatenate([d[bu, ku], -d[bd, kd]])
    lift = np.concatenate([top[bu, ku], -bottom[bd, kd]])
    t = np.concatenate([up[bu, :, ku], down[bd, :, kd]])  # (M, n): the points each plane touches
    # one facet is found from several candidates: once (the first), before the costlier test below
    key = np.round(np.concatenate([nrm, lift[:, None]], axis=1) / (1e3 * _EPS)).astype(np.int64)
    order = np.lexsort((np.arange(len(bb)), key[:, 3], key[:, 2], key[:, 1], key[:, 0], bb))
    repeat = np.zeros(len(order), bool)
    repeat[1:] = (bb[order][1:] == bb[order][:-1]) & np.all(key[order][1:] == key[order][:-1], axis=1)
    once = np.sort(order[~repeat])
    bb, nrm, lift, t = bb[once], nrm[once], lift[once], t[once]
    # three touching points not on one line: from the first, the farthest, then off their line
    # (coordinate by coordinate: np.cross and a gathered (M, n, 3) array cost three times as much)
    first, m = np.argmax(t, axis=1), np.arange(len(bb))
    rel = [x[bb, :, c] - x[bb, first, c][:, None] for c in range(3)]  # (M, n) each
    far = np.argmax(np.where(t, rel[0] * rel[0] + rel[1] * rel[1] + rel[2] * rel[2], -1.0), axis=1)
    ab = [r[m, far][:, None] for r in rel]
    span2 = ((rel[1] * ab[2] - rel[2] * ab[1]) ** 2 + (rel[2] * ab[0] - rel[0] * ab[2]) ** 2
             + (rel[0] * ab[1] - rel[1] * ab[0]) ** 2)  # (|ab| times the distance to the line)^2
    ab2 = (ab[0] ** 2 + ab[1] ** 2 + ab[2] ** 2)[:, 0]
    facet = np.where(t, span2, 0.0).max(axis=1) > _EPS**2 * np.maximum(ab2, _EPS**2)
    bb, nrm, lift = bb[facet], nrm[facet], lift[facet]
    order = np.argsort(bb, kind="stable")
    bb, nrm, lift = bb[order], nrm[order], lift[order]
    offset = -lift * size[bb] - np.einsum("mc,mc->m", nrm, centre[bb])
    planes = np.split(np.concatenate([nrm, offset[:, None]], axis=1), np.cumsum(np.bincount(bb, minlength=B))[:-1])
    return [q if solid[i] and len(q) >= 4 else None for i, q in enumerate(planes)]


def chebyshev_ball(planes: Float[NDArray, "F 4"]) -> tuple[Float[NDArray, " 3"], float]:
    """Centre and radius of the largest ball in {n.x + d <= 0} (unit normals), by the vertices of the
    linear program max r s.t. n.x + r <= -d, r >= 0; (0, 0) where the set is empty or unbounded."""
    pl = np.asarray(planes, dtype=np.float64)
    rows = np.concatenate([np.concatenate([pl[:, :3], np.ones((len(pl), 1))], axis=1), [[0.0, 0.0, 0.0, -1.0]]])
    rhs = np.concatenate([-pl[:, 3], [0.0]])
    quads = np.array(list(itertools.combinations(range(len(rows)), 4)), dtype=np.int64).reshape(-1, 4)
    m = rows[quads]
    det = np.linalg.det(m)
    regular = np.abs(det) > 1e-12
    if not np.any(regular):
        return np.zeros(3), 0.0
    x = np.linalg.solve(m[regular], rhs[quads[regular]][..., None])[..., 0]
    feasible = np.all(x @ rows.T <= rhs + _EPS * (1.0 + np.abs(rhs)), axis=1)
    if not np.any(feasible):
        return np.zeros(3), 0.0
    x = x[feasible]
    best = int(np.argmax(x[:, 3]))
    return x[best, :3], float(x[best, 3])


def halfspace_triangles(planes: Float[NDArray, "F 4"]) -> Float[NDArray, "T 3 3"] | None:
    """Triangles bounding {n.x + d <= 0} (unit normals, a bounded set with the origin inside, near
    unit size), each face fanned from its corners in order around it; None where it has no volume."""
    pl = np.asarray(planes, dtype=np.float64)
    t = _triples(len(pl))
    m = pl[t][:, :, :3]
    regular = np.abs(np.linalg.det(m)) > 1e-12
    corners = np.linalg.solve(m[regular], -pl[t[regular]][:, :, 3][..., None])[..., 0]
    inside = np.all(corners @ pl[:, :3].T + pl[:, 3] <= _EPS, axis=1)
    corners = corners[inside]
    if len(corners) < 4:
        return None
    _, first = np.unique(np.round(corners / (1e3 * _EPS)), axis=0, return_index=True)
    corners = corners[np.sort(first)]
    on = np.abs(corners @ pl[:, :3].T + pl[:, 3]) <= 1e3 * _EPS  # (corners, planes)
    tris: list[NDArray] = []
    for f in range(len(pl)):
        c = corners[on[:, f]]
        if len(c) < 3:
            continue
        mid = c.mean(axis=0)
        u = c[0] - mid
        u /= np.linalg.norm(u)
        v = np.cross(pl[f, :3], u)
        ring = c[np.argsort(np.arctan2((c - mid) @ v, (c - mid) @ u))]
        tris.append(np.stack([np.repeat(ring[:1], len(ring) - 2, axis=0), ring[1:-1], ring[2:]], axis=1))
    if not tris:
        return None
    return np.concatenate(tris)
