"""Exact direct illuminance from unobstructed sources, in NumPy: the closed forms.

Every function takes receiving points ``points`` (N, 3) and the unit normals
``normals`` (N, 3) of the surfaces they lie on, and returns the illuminance in
lux, (N,), zero where the source lies behind the point.  They are pure
formulas over arrays: each light class (`nishita_jax.lights`) calls the one of
its kind, and shadows (`nishita_jax.shadows`, `nishita_jax.penumbra`) sum the
pieces computed here over the visible parts of each source.

Point sources.  E = I cos(theta) / r^2, with I the intensity (cd) toward the
point: constant for a `PointLight`, from the candela table for an
`IESPointLight` (`nishita_jax.ies`).

Area sources: the contour integral (paper, appendix, eq. (14))::

    E = L/2 sum_l beta_l cos(delta_l)

beta_l is the angle that edge Q_l Q_{l+1} subtends at P and delta_l the angle
between the receiving face and the plane of the triangle P Q_l Q_{l+1}.  With
u = Q_l - P, v = Q_{l+1} - P this is L/2 sum beta_l n . unit(v x u) for a
polygon whose vertices run counter-clockwise seen from P (`lambert_edge_terms`
fixes the sign).  Eq. (14) integrates cos(theta) over the solid angle of the
source, which is only right if all of the source lies above the point's
tangent plane; so the polygon is first clipped, per point, to the horizon
{x : n . (x - P) >= 0} (`nishita_jax._polyclip`).  Each term is the line
integral of a 1-form along its edge, so the terms of sub-segments of one edge
add up to the term of the whole edge: this is what the penumbra integration
of the paper's Fig. 8 relies on.

Polyhedron sources.  The contour of the silhouette seen from P (the paper's
remark after eq. (14)) is the union of the faces that face P, which do not
overlap in projection for a convex solid; so the illuminance is the sum over
those faces, each an area source clipped to the horizon.

Linear sources.  A thin diffuse tube of intensity I cd per metre seen
perpendicular gives dE = I sin(psi) cos(theta) / r^2 dl.  With the foot F of
the perpendicular from P onto the tube's line at distance h, t the abscissa
along the tube measured from F, a = n . d (d the unit direction of the tube)
and b = n . (F - P), this is dE = I h (a t + b) / (t^2 + h^2)^2 dt; the horizon
cos(theta) >= 0 is the half-line a t + b >= 0.  With t = h tan(phi)::

    E = I a h (t1^2 - t0^2) / (2 rho0^2 rho1^2)
      + I b / h^2 * (beta + cos(phi0 + phi1) sin(beta)) / 2,

rho_i^2 = t_i^2 + h^2, beta = phi1 - phi0 the angle the piece subtends at P.
Near the line of the tube (h << |t|, both ends on one side of F) the second
bracket is O(h^3) and loses every digit when written this way, so there it is
rewritten as (beta - sin beta)/2 + sin^2(psi/2) sin(beta) with psi = pi -
|phi0 + phi1| computed from atan2(h, |t_i|), and beta - sin(beta) by its series.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ._polyclip import clip_halfspace, padded_edges, polygon_normal_batch
from ._tolerance import TOL
from ._types import ArrayLike, Float, Int, NDArray
from .errors import ArgumentError, GeometryError
from .geometry import ConvexPolyhedron, polygon_normal

__all__ = [
    "lambert_edge_terms",
    "polygon_illuminance",
    "polygon_illuminance_padded",
    "polyhedron_illuminance",
    "point_illuminance",
    "segment_illuminance",
]


def _points_normals(points: ArrayLike, normals: ArrayLike) -> tuple[Float[NDArray, "N 3"], Float[NDArray, "N 3"]]:
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ArgumentError(f"points must have shape (N, 3), got {points.shape}")
    normals = np.broadcast_to(normals, points.shape) if normals.shape == (3,) else normals
    if normals.shape != points.shape:
        raise ArgumentError(f"normals must have shape {points.shape}, got {normals.shape}")
    if not (np.all(np.isfinite(points)) and np.all(np.isfinite(normals))):
        raise ArgumentError("points and normals must be finite")
    length = np.linalg.norm(normals, axis=1)
    if np.any(length == 0.0):
        raise ArgumentError("a normal has zero length")
    return points, normals / length[:, None]


def _per_point(value: NDArray | float, n: int, name: str) -> NDArray:
    value = np.asarray(value, dtype=np.float64)
    if value.ndim > 1 or (value.ndim == 1 and value.shape[0] != n):
        raise ArgumentError(f"{name} must be a number or have shape ({n},), got {value.shape}")
    if not np.all(np.isfinite(value)):
        raise ArgumentError(f"{name} must be finite")
    return np.broadcast_to(value, (n,))


def lambert_edge_terms(
    points: Float[NDArray, "N 3"],
    normals: Float[NDArray, "N 3"],
    a: Float[NDArray, "N K 3"],
    b: Float[NDArray, "N K 3"],
) -> Float[NDArray, "N K"]:
    """The contour-integral term of each directed edge a -> b at each point.

    term = -1/2 * beta * n . unit((a - p) x (b - p))
         = +1/2 * beta * n . unit((b - p) x (a - p)),

    beta = angle(a - p, b - p) in [0, pi], n the unit normal at p (normalised
    here).  Sign convention: for a polygon whose vertices run counter-clockwise
    seen from p (its front faces p) and which lies in p's upper half-space
    n . (x - p) >= 0, L * sum(terms over its edges) is the illuminance at p,
    >= 0 (paper eq. (14)); traversing an edge backwards flips the sign, so a
    clockwise contour (an occluder's silhouette, paper Fig. 8) subtracts.
    Each term is the line integral along a -> b of a 1-form that depends only
    on p and n, hence additive: term(a, b) = term(a, c) + term(c, b) for c on
    the segment ab.  Zero-length edges and edges whose line passes through p
    give 0.  A polygon reaching below the horizon gives a wrong value: clip it
    first (`polygon_illuminance` does).

    points, normals: (N, 3); a, b: (N, K, 3).  Returns (N, K).
    """
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    rows = max(1, _EDGE_BLOCK // max(1, a.shape[1]))
    if len(points) <= rows:
        return _edge_terms(points, normals, a, b)
    # block by block: the dozen temporaries of a block stay in cache; over a picture's 307,200
    # points at once they were 3-10 times slower (fresh pages and memory traffic), same bits
    out = np.empty(a.shape[:2])
    for s in range(0, len(points), rows):
        out[s:s + rows] = _edge_terms(points[s:s + rows], normals[s:s + rows], a[s:s + rows], b[s:s + rows])
    return out


#: edge terms per block of `lambert_edge_terms` (about 128 KiB per temporary)
_EDGE_BLOCK = 1 << 14


def _edge_terms(points: Float[NDArray, "N 3"], normals: Float[NDArray, "N 3"], a: Float[NDArray, "N K 3"],
                b: Float[NDArray, "N K 3"]) -> Float[NDArray, "N K"]:
    normals = normals / np.maximum(np.linalg.norm(normals, axis=-1, keepdims=True), 1e-300)
    # component planes (structure of arrays): several times faster than np.cross
    ux, uy, uz = (a[..., i] - points[:, None, i] for i in range(3))
    ex, ey, ez = (b[..., i] - a[..., i] for i in range(3))
    # u x (b - a) = u x v, but keeps the digits of a short edge far from p
    wx, wy, wz = uy * ez - uz * ey, uz * ex - ux * ez, ux * ey - uy * ex
    wn = np.sqrt(wx * wx + wy * wy + wz * wz)
    u_dot_v = ux * (ux + ex) + uy * (uy + ey) + uz * (uz + ez)
    beta = np.arctan2(wn, u_dot_v)
    ok = wn > 0.0
    n_dot_w = wx * normals[:, None, 0] + wy * normals[:, None, 1] + wz * normals[:, None, 2]
    return np.where(ok, -0.5 * beta * n_dot_w / np.where(ok, wn, 1.0), 0.0)


def _horizon_planes(points: NDArray, normals: NDArray) -> NDArray:
    # keep n . (x - p) >= 0, i.e. -n . x + n . p <= 0
    return np.concatenate([-normals, np.einsum("nc,nc->n", normals, points)[:, None]], axis=1)


def _clipped_contour(points: NDArray, normals: NDArray, poly: NDArray, count: NDArray) -> NDArray:
    """sum of lambert_edge_terms over each polygon clipped to its point's horizon, block by block of
    points (as `lambert_edge_terms`, for the clip's temporaries)."""
    rows = max(1, _EDGE_BLOCK // max(1, poly.shape[1]))
    if len(points) <= rows:
        return _clipped_block(points, normals, poly, count)
    return np.concatenate([_clipped_block(points[s:s + rows], normals[s:s + rows], poly[s:s + rows], count[s:s + rows])
                           for s in range(0, len(points), rows)])


def _clipped_block(points: NDArray, normals: NDArray, poly: NDArray, count: NDArray) -> NDArray:
    out = np.zeros(len(points))
    # a polyhedron's face lights only the points in front of it: skip the rest
    rows = np.flatnonzero(count > 0)
    if len(rows) == 0:
        return out
    # one polygon for every point (a light's, broadcast): its edges are not copied per point
    shared = poly.strides[0] == 0
    p, n, count = points[rows], normals[rows], count[rows]
    poly = np.broadcast_to(poly[0], (len(rows),) + poly.shape[1:]) if shared else poly[rows]
    planes = _horizon_planes(p, n)
    # the polygons wholly above their point's horizon (most: a ceiling lamp over a room) need no
    # clip; the test is `clip_halfspace`'s own, so either way gives the same edges
    m = poly.shape[1]
    s = np.einsum("nmk,nk->nm", poly, planes[:, :3]) + planes[:, 3:4]
    whole = ~np.any((np.arange(m)[None, :] < count[:, None]) & (s > 0.0), axis=1) & (count == m)
    total = np.zeros(len(rows))
    if whole.any():
        w = np.flatnonzero(whole)
        a = poly[:1] if shared else poly[w]
        b = np.broadcast_to(np.roll(a, -1, axis=1), (len(w),) + a.shape[1:])
        total[w] = lambert_edge_terms(p[w], n[w], np.broadcast_to(a, b.shape), b).sum(axis=1)
    cut = np.flatnonzero(~whole)
    if len(cut):
        clipped, ccount = clip_halfspace(poly[cut], count[cut], planes[cut])
        a, b, valid = padded_edges(clipped, ccount)
        total[cut] = np.where(valid, lambert_edge_terms(p[cut], n[cut], a, b), 0.0).sum(axis=1)
    # >= 0 in exact arithmetic; clamp the roundoff of a nearly edge-on polygon
    out[rows] = np.maximum(total, 0.0)
    return out


def polygon_illuminance(
    points: Float[NDArray, "N 3"],
    normals: Float[NDArray, "N 3"],
    vertices: Float[NDArray, "m 3"],
    luminance: float | Float[NDArray, " N"],
) -> Float[NDArray, " N"]:
    """Illuminance (lux) from a convex planar Lambertian polygon of `luminance` (cd/m²).

    The polygon emits on the side from which `vertices` (m, 3) run
    counter-clockwise (the `AreaLight` convention); points behind or in its
    plane get 0.  Clipped per point to the horizon, then eq. (14).
    """
    points, normals = _points_normals(points, normals)
    vertices = np.asarray(vertices, dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 3:
        raise ArgumentError(f"a polygon source needs (m >= 3, 3) vertices, got {vertices.shape}")
    if not np.all(np.isfinite(vertices)):
        raise ArgumentError("a polygon vertex is not finite")
    try:
        ns = polygon_normal(vertices)
    except GeometryError:
        raise ArgumentError("the polygon source has no area") from None
    lum = _per_point(luminance, len(points), "luminance")
    n = len(points)
    front = (points - vertices.mean(axis=0)) @ ns > 0.0
    poly = np.broadcast_to(vertices, (n,) + vertices.shape)
    count = np.where(front, len(vertices), 0)
    return lum * _clipped_contour(points, normals, poly, count)


def polygon_illuminance_padded(
    points: Float[NDArray, "N 3"],
    normals: Float[NDArray, "N 3"],
    poly: Float[NDArray, "N m 3"],
    count: Int[NDArray, " N"],
    luminance: float | Float[NDArray, " N"],
) -> Float[NDArray, " N"]:
    """`polygon_illuminance` with one padded convex polygon per point.

    poly (N, m, 3), count (N,) as in `nishita_jax._polyclip`.  Each polygon
    emits on its counter-clockwise side; a point behind its own polygon gets 0.
    With luminance 1/pi this is the exact point-to-polygon form factor.
    """
    points, normals = _points_normals(points, normals)
    poly = np.asarray(poly, dtype=np.float64)
    count = np.asarray(count)
    if poly.ndim != 3 or poly.shape[0] != len(points) or poly.shape[2] != 3:
        raise ArgumentError(f"poly must have shape ({len(points)}, m, 3), got {poly.shape}")
    if not np.all(np.isfinite(poly)):
        raise ArgumentError("a polygon vertex is not finite")
    lum = _per_point(luminance, len(points), "luminance")
    ns, area = polygon_normal_batch(poly, count)
    used = np.arange(poly.shape[1])[None, :] < count[:, None]
    centre = np.where(used[..., None], poly, 0.0).sum(axis=1) / np.maximum(count, 1)[:, None]
    front = (area > 0.0) & (np.einsum("nc,nc->n", points - centre, ns) > 0.0)
    return lum * _clipped_contour(points, normals, poly, np.where(front, count, 0))


def polyhedron_illuminance(
    points: Float[NDArray, "N 3"],
    normals: Float[NDArray, "N 3"],
    polyhedron: ConvexPolyhedron,
    luminance: float | Float[NDArray, " N"],
) -> Float[NDArray, " N"]:
    """Illuminance from a convex solid every face of which has `luminance` (cd/m²).

    Sum over the faces whose front faces the point (F(S_face, p) > 0), each
    clipped to the horizon.  A point inside the solid gets 0.
    """
    points, normals = _points_normals(points, normals)
    lum = _per_point(luminance, len(points), "luminance")
    n = len(points)
    f = points @ polyhedron.planes[:, :3].T + polyhedron.planes[:, 3]  # (N, F)
    total = np.zeros(n)
    for k, face in enumerate(polyhedron.faces):
        verts = polyhedron.vertices[face]
        poly = np.broadcast_to(verts, (n,) + verts.shape)
        count = np.where(f[:, k] > 0.0, len(face), 0)
        total += _clipped_contour(points, normals, poly, count)
    return lum * total


def point_illuminance(
    points: Float[NDArray, "N 3"],
    normals: Float[NDArray, "N 3"],
    position: Float[NDArray, " 3"] | Sequence[float],
    intensity: float | Float[NDArray, " N"],
) -> Float[NDArray, " N"]:
    """E = I cos(theta) / r^2 from a point source at `position`; I (cd) toward each point.

    0 behind the point's surface and at the source itself.
    """
    points, normals = _points_normals(points, normals)
    intensity = _per_point(intensity, len(points), "intensity")
    d = np.asarray(position, dtype=np.float64) - points
    r2 = np.einsum("nc,nc->n", d, d)
    ok = r2 > 0.0
    r = np.sqrt(r2)
    cos_r = np.maximum(np.einsum("nc,nc->n", d, normals), 0.0)  # r cos(theta)
    return np.where(ok, intensity * cos_r / np.where(ok, r2 * r, 1.0), 0.0)


def _beta_minus_sin(beta: NDArray) -> NDArray:
    """beta - sin(beta) without cancellation for small beta (>= 0)."""
    small = beta < 0.25
    x = np.where(small, beta, 0.0)
    x2 = x * x
    # Taylor series to x^15: the next term is below 1e-21 x^3 on [0, 0.25)
    series = x * x2 / 6.0 * (
        1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0 * (1.0 - x2 / 110.0 * (1.0 - x2 / 156.0 * (1.0 - x2 / 210.0)))))
    )
    return np.where(small, series, beta - np.sin(beta))


def segment_illuminance(
    points: Float[NDArray, "N 3"] | Sequence[Sequence[float]],
    normals: Float[NDArray, "N 3"] | Sequence[Sequence[float]],
    start: Float[NDArray, " 3"] | Sequence[float],
    end: Float[NDArray, " 3"] | Sequence[float],
    intensity: float,
    t0: Float[NDArray, "N K"] | None = None,
    t1: Float[NDArray, "N K"] | None = None,
) -> Float[NDArray, " N"]:
    """Illuminance from a thin diffuse tube start -> end, I = `intensity` cd/m at 90°.

    t0, t1 (N, K): optional parameter intervals [t0, t1] of the tube (0 at
    start, 1 at end; clamped to [0, 1]) whose light is summed, e.g. the pieces
    left visible by occluders; pairs with t1 <= t0 are ignored.  Without them
    the whole tube.  Each piece is clipped to the point's horizon.  Points on
    the tube's line (closer than `TOL.on_tube` times its length) get 0: the
    exact value is 0 off the tube and infinite on it.
    """
    points, normals = _points_normals(points, normals)
    start = np.asarray(start, dtype=np.float64)
    end = np.asarray(end, dtype=np.float64)
    if start.shape != (3,) or end.shape != (3,) or not (np.all(np.isfinite(start)) and np.all(np.isfinite(end))):
        raise ArgumentError("start and end must be finite 3-vectors")
    length = float(np.linalg.norm(end - start))
    if not length > 0.0:
        raise ArgumentError("the linear source has zero length")
    if not np.isfinite(intensity):
        raise ArgumentError("intensity must be finite")
    n = len(points)
    if (t0 is None) != (t1 is None):
        raise ArgumentError("give both t0 and t1, or neither")
    if t0 is None:
        u0, u1 = np.zeros((n, 1)), np.ones((n, 1))
    else:
        u0 = np.asarray(t0, dtype=np.float64)
        u1 = np.asarray(t1, dtype=np.float64)
        if u0.ndim != 2 or u0.shape[0] != n or u1.shape != u0.shape:
            raise ArgumentError(f"t0 and t1 must have the same shape ({n}, K), got {u0.shape}, {u1.shape}")
        if not (np.all(np.isfinite(u0)) and np.all(np.isfinite(u1))):
            raise ArgumentError("t0 and t1 must be finite")
    d = (end - start) / length
    w = points - start
    lp = w @ d  # abscissa of the foot F
    q = lp[:, None] * d - w  # F - P
    h = np.linalg.norm(q, axis=1)
    a = normals @ d
    bq = np.einsum("nc,nc->n", normals, q)

    valid = u1 > u0
    ta = np.clip(u0, 0.0, 1.0) * length - lp[:, None]
    tb = np.clip(u1, 0.0, 1.0) * length - lp[:, None]
    # horizon: a t + b >= 0
    aa, bb = a[:, None], bq[:, None]
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        tc = np.where(aa != 0.0, -bb / np.where(aa != 0.0, aa, 1.0), 0.0)
    ta = np.where(aa > 0.0, np.maximum(ta, tc), ta)
    tb = np.where(aa < 0.0, np.minimum(tb, tc), tb)
    valid &= (aa != 0.0) | (bb > 0.0)
    valid &= (tb > ta) & (h[:, None] > TOL.on_tube * length)
    ta = np.where(valid, ta, 0.0)
    tb = np.where(valid, tb, 1.0)
    hh = np.where(valid, h[:, None], 1.0)

    r0 = ta * ta + hh * hh
    r1 = tb * tb + hh * hh
    along = aa * hh * (tb - ta) * (tb + ta) / (2.0 * r0 * r1)
    beta = np.arctan2(hh * (tb - ta), hh * hh + ta * tb)
    phi_sum = np.arctan2(ta, hh) + np.arctan2(tb, hh)
    far = np.abs(phi_sum) > 0.5 * np.pi
    psi = np.arctan2(hh, np.abs(ta)) + np.arctan2(hh, np.abs(tb))
    bracket = np.where(
        far,
        0.5 * _beta_minus_sin(beta) + np.sin(0.5 * psi) ** 2 * np.sin(beta),
        0.5 * (beta + np.cos(phi_sum) * np.sin(beta)),
    )
    across = bb * bracket / (hh * hh)
    e = np.where(valid, along + across, 0.0).sum(axis=1)
    return float(intensity) * np.maximum(e, 0.0)

