"""One set of tolerances for the whole package.

Every geometric decision (is this polygon planar, does this point lie on that
face, how far to lift a ray off a surface) is made relative to a length scale,
so that a 1 mm model and a 1 km model take the same decisions.  The scale of a
scene is the diagonal of its bounding box (`Scene.length_scale`).

Every tolerance of the package is a field here, with what it decides and
relative to what; a module that needs a new one adds a field (in the section
of its stage) rather than a private constant or an inline multiple.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Tolerance:
    # --- shared by every stage -------------------------------------------

    #: a polygon is planar if no vertex is further than this (times its own
    #: diameter) from its best plane.  1e-6 accepts single-precision input.
    planar: float = 1e-6
    #: relative to the length scale: a point is on a plane, two planes are
    #: the same, a segment end is lifted off a surface by this much.
    on_surface: float = 1e-9
    #: relative to the length scale: the distance by which segment ends are
    #: pulled in before an occlusion test, so that a surface never blocks
    #: light that leaves or reaches it.
    ray_offset: float = 1e-7
    #: an area below this (times the squared length scale) is no area at all.
    area: float = 1e-14
    #: relative to the mesh width: a solid this close above a face covers it
    #: (no mesh points under it), as if it rested on it.
    contact: float = 1e-2

    # --- scene, mesh and sensors -----------------------------------------

    # --- lights, direct light and shadows --------------------------------

    # --- visibility and form factors -------------------------------------

    #: relative to the length scale: half of `on_surface`.  A segment end
    #: lies on a face of an occluding solid, and an occluder lies behind a
    #: point's tangent plane, within this: strictly inside the `on_surface` by
    #: which solids are shrunk for the occlusion test, so neither can
    #: contradict it.
    on_occluder: float = 5e-10
    #: relative to the radius M (>= half the length scale) of the float32
    #: frame of Embree: the margin delta by which every solid is shrunk and
    #: grown for Embree, 400 times `ray_offset` and about 40 times the float32
    #: error of a query, so that Embree decides only what float32 cannot get
    #: wrong.
    embree_margin: float = 4e-5
    #: in Embree margins: a segment end this close to a solid is hosted by it,
    #: and a segment leaving its host is past the host's grown mesh once this
    #: far from it.
    embree_host: float = 2.0
    #: in frame radii M: query points further than this from the centre of
    #: the float32 frame are not trusted to float32 (exact test instead).
    embree_safe_radius: float = 4.0
    #: in frame radii M: solids further than this from a segment end are not
    #: looked at when it is classified; it bounds how much of a segment may be
    #: skipped as clear.
    embree_reach: float = 0.02
    #: relative to a solid's diameter: a solid moved in or out by the Embree
    #: margin whose largest inscribed ball has a smaller radius is flat
    #: (qhull would fail on it): it gets no Embree mesh.
    embree_flat: float = 1e-6
    #: relative to the squared longest edge of a convex piece of a cell: a
    #: form-factor position this close outside the piece's edges lies in it.
    in_piece: float = 1e-9
    #: relative to the largest illuminance: a linear solve whose smallest
    #: illuminance lies below minus this (for E0 >= 0) has no physical
    #: solution (Perron-Frobenius: (I - G diag(rho))^-1 >= 0 if it has one).
    negative_illuminance: float = 1e-6


TOL = Tolerance()
