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
    apex_on_face: float = 10.0 * 1e-9
    #: relative to the length scale: solids are shrunk by this before a linear
    #: source's hidden intervals are cut, so that a segment that only grazes a
    #: face or starts on it is not blocked; the intervals move by about as
    #: much (1e-3 on_surface).
    graze: float = 1e-3 * 1e-9
    #: sin of the angle under which two lines of the source plane are parallel.
    parallel_lines: float = 1e-14
    #: a plane whose trace on the source plane has a normal shorter than this
    #: (the sine of their angle) is parallel to the source plane.
    parallel_source_plane: float = 1e-12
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
    #: relative to a cell's width: two pieces of one cell whose boundaries share a stretch
    #: longer than this are one part of it (one point), else each is its own
    piece_joint: float = 1e-9
    in_piece: float = 1e-9
    #: relative to the largest illuminance: a linear solve whose smallest
    #: illuminance lies below minus this (for E0 >= 0) has no physical
    #: solution (Perron-Frobenius: (I - G diag(rho))^-1 >= 0 if it has one).
    negative_illuminance: float = 1e-6


TOL = Tolerance()
