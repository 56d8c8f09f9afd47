"""One set of tolerances for the whole package.

Every geometric decision (is this polygon planar, does this point lie on that
face, how far to lift a ray off a surface) is made relative to a length scale,
so that a 1 mm model and a 1 km model take the same decisions.  The scale of a
scene is the diagonal of the bounding box of its surfaces and light sources
(`Scene.length_scale`; sensors and grids do not count).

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

    #: relative to the length scale: a point lies on a face when it is this
    #: close to the face's plane and inside its polygon (by as much).  It
    #: decides which faces a patch lies on (`scene.place_patch`, with the
    #: allowance its own planarity needs), which face a sensor or grid point
    #: lies on, and which patch a ray's hit point lies in.  Looser than
    #: `on_surface`: these points are typed by people, to the millimetre.
    on_face: float = 1e-6
    #: relative to a polygon's size (its largest vertex distance from the
    #: vertex mean): a polygon whose area is below (polygon_area * size)^2
    #: has no area (collinear or coincident vertices).
    polygon_area: float = 1e-9
    #: relative to the squared longest edge: a turn of a polygon's boundary
    #: against its normal smaller than this is straight, not reflex
    #: (`geometry.polygon_is_convex`); an edge shorter than this times the
    #: longest is a repeated vertex.
    convex_turn: float = 1e-9
    #: hull facets whose unit normals differ by less than this, and whose
    #: offsets (relative to the points' extent) too, are one face.
    hull_coplanar: float = 1e-9
    #: relative to the squared extent of the points: a hull vertex whose two
    #: face edges have a smaller cross product lies on an edge, not a corner.
    hull_collinear: float = 1e-12
    #: relative to the cubed extent of the points: a hull with less volume
    #: encloses none.
    hull_volume: float = 1e-12
    #: relative to |u| |v|: a grid's u x v shorter than this gives it no normal.
    grid_normal: float = 1e-12
    #: the sine of the angle below which a camera's up is parallel to its view.
    camera_up: float = 1e-6
    #: relative to a mesh cell's area w_u w_v: less area than this is
    #: rounding, not area (a piece, a node's share of a face, a footprint).
    cell_area: float = 1e-12
    #: relative to the area of a face's bounding rectangle in its mesh axes:
    #: a face this close to it fills it, and its cells are clipped by clamping.
    fills_rectangle: float = 1e-13
    #: edges within this fraction of a face's longest edge are equally long
    #: (the mesh axes follow the longest; a tie goes to the smaller rectangle).
    edge_tie: float = 1e-9
    #: the length of a unit normal's part within a face's plane below which
    #: that plane is parallel to the face (a solid's face above or below it).
    parallel_plane: float = 1e-9
    #: in cell widths: a lookup point this close to a node line is on it, so
    #: that a node's own position returns the node itself (eqs. 11-13).
    node_snap: float = 1e-9
    #: relative to a face's larger cell width: a mesh point this close to its
    #: node stands at it (a bilinear lookup needs all four corners there).
    at_node: float = 1e-6
    #: 1 minus the cosine below which a target's normal does not look the
    #: same way as a face's receiving side (it measures another side).
    same_side: float = 1e-3
    #: 1 minus the |cosine| above which a target's normal is parallel to a
    #: face's plane normal (the face through it is its own, not an edge's).
    parallel_normal: float = 1e-9
    #: relative to the length scale: a target lifted this far along its
    #: normal and inside a solid looks into it (covered: no light reaches it).
    covered_lift: float = 1e-4
    #: relative to the length scale: how far a gathering target on an edge
    #: steps off the planes of the faces it sees edge-on (`sensors.off_edges`).
    edge_step: float = 1e-6

    # --- lights, direct light and shadows --------------------------------

    # --- visibility and form factors -------------------------------------


TOL = Tolerance()
