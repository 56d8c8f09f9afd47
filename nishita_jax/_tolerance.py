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
    # --- fitting (fit.py, uncertainty.py) ----------------------------------

    #: a free parameter whose whole range (a reflectance's [0, 1], a light
    #: scale's own value) moves the weighted sensor values by less than this
    #: fraction of the weighted readings is seen by no sensor.
    fit_unseen: float = 1e-7
    #: condition number of the column-normalised Jacobian above which a fit
    #: is called ill-conditioned (standard errors large, parameters correlated) ...
    fit_ill_conditioned: float = 1e4
    #: ... and above which a direction is treated as not determined at all.
    fit_singular: float = 1e10
    #: a parameter whose component in a direction that is not determined
    #: exceeds this is itself not determined.
    fit_null_component: float = 1e-3
    #: a parameter whose component in the weakest direction exceeds this is
    #: named in the ill-conditioning warning.
    fit_weak_component: float = 0.2
    #: start values are pulled this far inside (0, 1) so that their logit is finite.
    fit_edge: float = 1e-6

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
