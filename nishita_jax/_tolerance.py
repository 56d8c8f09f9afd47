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

    #: relative to the length scale: in the exact penumbra path, lines of the
    #: source plane closer than this over the whole source are one line (10
    #: on_surface).
    line_snap: float = 10.0 * 1e-9
    #: relative to the length scale: a piece's midpoint closer than this to a
    #: line lies on it, and the line's direction decides its side (1e-4
    #: on_surface).
    on_line: float = 1e-4 * 1e-9
    #: relative to the length scale: a point this close to a face's plane lies
    #: on it (its cone over the solid is the tangent cone there).  Between the
    #: rounding of a silhouette plane through a point that close to an edge
    #: (1e-16 / this) and the error of taking the face's plane (this); 10
    #: on_surface.
    on_face: float = 10.0 * 1e-9
    #: relative to the length scale: solids are shrunk by this before a linear
    #: source's hidden intervals are cut, so that a segment that only grazes a
    #: face or starts on it is not blocked; the intervals move by about as
    #: much (1e-3 on_surface).
    graze: float = 1e-3 * 1e-9
    #: sin of the angle under which two lines of the source plane are parallel.
    parallel_lines: float = 1e-14
    #: a plane whose trace on the source plane has a normal shorter than this
    #: (the sine of their angle) is parallel to the source plane.
    parallel_plane: float = 1e-12
    #: relative to the length scale: an occluder nearer its source than this
    #: gets no penumbra volume (every point near it takes the exact path).
    touch: float = 1e-6
    #: sine of the angle below which an occluder's edge and a source's edge
    #: are parallel: their cross product is no separating axis.
    parallel_axes: float = 1e-9
    #: a point sees a linear source edge-on, and gets no light from it, when
    #: its distance to the tube's line is below this times the tube's length
    #: (the closed form) or the sine of the angle the tube subtends at it is
    #: below this (the shadow test).
    on_tube: float = 1e-12
    #: barycentric weight below which a corner of the triangle (point, tube)
    #: clipped by an occluder is the point itself, which projects onto no
    #: parameter of the tube.
    at_apex: float = 1e-12
    #: relative to the distance along a camera ray: a source this little
    #: farther than the surface the ray meets is seen in front of it (a
    #: luminaire flush with the ceiling).
    flush: float = 1e-9
    #: an IES light's c0 is parallel to its aim when its part across the aim
    #: is shorter than this times its length.
    c0_parallel: float = 1e-9
    #: relative to a polygon's size: a four-sided source is a parallelogram,
    #: which the Radiance export may cut into pieces, within this.
    parallelogram: float = 1e-9

    # --- visibility and form factors -------------------------------------


TOL = Tolerance()
