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


TOL = Tolerance()
