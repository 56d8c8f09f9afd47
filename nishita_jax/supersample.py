"""Where a picture needs more than one sample per pixel (``[camera] supersample = "edges"``).

Exact direct light is paid per sample, and in a room at 640 x 480 most
pixels lie inside one face and one region of light, where the light is
smooth at the pixel's scale and the pixel's centre estimates its mean as
well as a sub-grid does (the midpoint rule).  `nishita_jax.render` traces the
centres, gives the sub-grid to the pixels that `edge_pixels` marks, and then
to the pixels `beside` those whose sub-grid showed that the centre did not
stand for them (`mixed_pixels`), until no new pixel is marked.
"""

from __future__ import annotations

import numpy as np

from ._types import Bool, Float, Int, NDArray

__all__ = ["SUPERSAMPLE", "EDGES_FROM_RAYS", "EDGE_CONTRAST", "EDGE_FLOOR", "beside", "edge_pixels", "floors", "mixed_pixels"]

#: ``[camera] supersample``: every pixel gets its ``samples`` rays ("all"), or only the
#: pixels that need them ("edges", the default)
SUPERSAMPLE = ("edges", "all")

#: "edges" traces every sub-grid in a picture of at most this many rays: it finds edges by
#: comparing a pixel's centre with its neighbours', which sees little in a thumbnail (a 1 x 1
#: picture has no neighbour at all), and such a picture costs little either way
EDGES_FROM_RAYS = 1 << 16

#: a bend of more than this fraction marks a pixel (`edge_pixels`, `mixed_pixels`): where the
#: light is smooth, the centre is off the pixel's mean by about a twenty-fourth of the bend
#: along each axis (a quadratic's), so the pixels left at their centre are within a fraction
#: of a per cent of their mean (0.7 % at most in the computer room, night and day: one level
#: of an 8-bit picture); a luminaire's or a hard shadow's edge bends by far more
EDGE_CONTRAST = 0.02

#: below this fraction of the picture's brightest value, differences do not count: they are
#: invisible in 8 bits, and relative to a value near 0 (an umbra) every difference is large
EDGE_FLOOR = 1e-3


def floors(seen: Float[NDArray, "R C"], floor: float = EDGE_FLOOR) -> Float[NDArray, " C"]:
    """(C,) the differences per column of `seen` that count: `floor` of the column's largest value."""
    return floor * np.max(np.abs(seen), axis=0, initial=0.0)


def edge_pixels(face: Int[NDArray, "H W"], seen: Float[NDArray, "H W C"], *, contrast: float = EDGE_CONTRAST,
                floor: float = EDGE_FLOOR) -> Bool[NDArray, "H W"]:
    """The pixels whose centre sample does not stand for the pixel: it meets another face
    (or none) than one of its 8 neighbours, or some column of `seen` bends there: along a
    row, a column or a diagonal, the centre differs from the mean of its two neighbours by
    more than `contrast` of the largest of the three (differences below `floor` times the
    column's largest value do not count).  A smooth gradient (a wall's fall-off) does not
    bend; a step (a shadow's or a luminaire's edge) bends at the pixels on both of its sides.
    """
    h, w = face.shape
    seen = np.abs(np.asarray(seen, dtype=np.float64))
    least = floors(seen.reshape(-1, seen.shape[-1]), floor)
    pf = np.pad(face, 1, mode="edge")
    ps = np.pad(seen, ((1, 1), (1, 1), (0, 0)), constant_values=np.nan)  # no neighbour: no bend

    def at(dy: int, dx: int, a: NDArray) -> NDArray:
        return a[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w]

    marked = np.zeros((h, w), dtype=bool)
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        marked |= (at(dy, dx, pf) != face) | (at(-dy, -dx, pf) != face)
        q1, q2 = at(dy, dx, ps), at(-dy, -dx, ps)
        bend = np.abs(q1 + q2 - 2.0 * seen)
        with np.errstate(invalid="ignore"):
            big = (bend > 2.0 * contrast * np.fmax(np.fmax(q1, q2), seen)) & (bend > 2.0 * least)
        marked |= np.any(big, axis=-1)
    return marked


def mixed_pixels(centre_face: Int[NDArray, " P"], centre: Float[NDArray, "P C"], face: Int[NDArray, "P S"],
                 seen: Float[NDArray, "P S C"], least: Float[NDArray, " C"]) -> Bool[NDArray, " P"]:
    """(P,) bool: the centre did not stand for the pixel after all: its samples meet another
    face, or their mean is off the centre by more than `EDGE_CONTRAST` of the larger (and
    by more than `least`, per column)."""
    mean = seen.mean(axis=1)
    step = np.abs(mean - centre)
    off = (step > EDGE_CONTRAST * np.fmax(np.abs(mean), np.abs(centre))) & (step > least)
    return np.any(face != centre_face[:, None], axis=1) | np.any(off, axis=1)


def beside(marked: Bool[NDArray, "H W"]) -> Bool[NDArray, "H W"]:
    """The pixels within one step (8 neighbours) of a marked one, the marked ones too."""
    h, w = marked.shape
    p = np.pad(marked, 1)
    out = np.zeros_like(marked)
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            out |= p[dy : dy + h, dx : dx + w]
    return out
