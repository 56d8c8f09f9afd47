"""The mesh of points (§3.4, eq. 10, Fig. 3) and its bilinear lookup (§3.5, eqs. 11-13).

Area weights are checked against an independent reference: each dual cell
(the wu x wv box around a node) intersected with the face, minus the covered
footprints, by shapely.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest
import shapely
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.transform import Rotation

from nishita_jax.errors import ArgumentError, SceneError
from nishita_jax._tolerance import TOL
from nishita_jax.geometry import GeometryError, box_polyhedron, hull_polyhedron, points_inside, polygon_area
from nishita_jax.mesh import (
    MAX_NODES,
    TARGET_CELLS,
    Mesh,
    build_mesh,
    default_width,
    interpolation_weights,
    mesh_face_of,
)
from nishita_jax.scene import MeshSettings, Patch, Scene, Surface

MATERIALS = {"wall": 0.6, "floor": 0.25, "ceiling": 0.8, "desk": 0.45, "glass": 0.1, "black": 0.0, "rug": 0.3}
BOX6 = ("x-", "x+", "y-", "y+", "z-", "z+")


def box_room(lo, hi, **faces) -> Surface:
    mats = tuple(faces.get(k.replace("-", "m").replace("+", "p"), "wall") for k in BOX6)
    return Surface("room", box_polyhedron(lo, hi), mats, is_room=True)


def box_solid(lo, hi, material="desk", name="solid") -> Surface:
    return Surface(name, box_polyhedron(lo, hi), (material,) * 6)


def hull_solid(points, material="desk", name="solid") -> Surface:
    poly = hull_polyhedron(np.asarray(points, dtype=np.float64))
    return Surface(name, poly, (material,) * len(poly.faces))


def safe_prism(*args, **kw) -> Surface:
    """A prism, or a hypothesis rejection where the hull merges nearly coplanar sides."""
    try:
        return prism(*args, **kw)
    except GeometryError:
        assume(False)


def prism(poly2d, height, rotation=None, offset=None, scale=1.0) -> Surface:
    p = np.asarray(poly2d, dtype=np.float64)
    pts = np.concatenate([np.c_[p, np.zeros(len(p))], np.c_[p, np.full(len(p), height)]]) * scale
    if rotation is not None:
        pts = pts @ rotation.T
    if offset is not None:
        pts = pts + offset
    return hull_solid(pts)


def face_points(mesh: Mesh, surface: int, face: int) -> np.ndarray:
    fi = [k for k, g in enumerate(mesh.faces) if g.surface == surface and g.face == face]
    return np.nonzero(mesh.face == fi[0])[0] if fi else np.zeros(0, np.int64)


def grid_of(mesh: Mesh, surface: int, face: int):
    return next(g for g in mesh.faces if g.surface == surface and g.face == face)


def to_2d(grid, pts) -> np.ndarray:
    rel = np.asarray(pts) - grid.origin
    return np.stack([rel @ grid.eu, rel @ grid.ev], axis=-1)


def reference_weights(mesh: Mesh, fi: int, region) -> np.ndarray:
    """shapely: area of each point's dual cell inside `region` (a shapely geometry in the face's 2-D frame)."""
    g = mesh.faces[fi]
    rows = np.nonzero(mesh.face == fi)[0]
    i, j = mesh.node[rows, 0], mesh.node[rows, 1]
    boxes = shapely.box((i - 0.5) * g.wu, (j - 0.5) * g.wv, (i + 0.5) * g.wu, (j + 0.5) * g.wv)
    return shapely.area(shapely.intersection(boxes, region))


def face_region(grid):
    return shapely.Polygon(to_2d(grid, grid.polygon))


# --------------------------------------------------------------------------
# rectangles: the paper's weights and eq. (10)
# --------------------------------------------------------------------------


def test_rectangle_floor_has_the_papers_weights_and_eq10_widths():
    room = box_room([0, 0, 0], [4, 3, 2.5], zm="floor", zp="ceiling")
    mesh = build_mesh(Scene(materials=MATERIALS, room=room), width=0.7)
    g = grid_of(mesh, 0, 4)
    # eu along the 4 m edge; eq. (10): trunc(4/0.7 + 0.5) = 6, trunc(3/0.7 + 0.5) = 4
    assert abs(abs(g.eu[0]) - 1.0) < 1e-15
    assert (g.nu, g.nv) == (6, 4)
    assert g.wu == pytest.approx(4 / 6, rel=1e-15) and g.wv == pytest.approx(0.75, rel=1e-15)
    np.testing.assert_allclose(g.normal, [0, 0, 1])
    np.testing.assert_allclose(np.cross(g.eu, g.ev), g.normal, atol=1e-15)
    rows = face_points(mesh, 0, 4)
    assert len(rows) == 7 * 5 and np.all(g.node_index >= 0)
    i, j = mesh.node[rows].T
    on_u = (i == 0) | (i == g.nu)
    on_v = (j == 0) | (j == g.nv)
    expected = np.where(on_u & on_v, 0.25, np.where(on_u | on_v, 0.5, 1.0)) * g.wu * g.wv
    np.testing.assert_allclose(mesh.area[rows], expected, rtol=1e-13)
    np.testing.assert_allclose(mesh.points[rows], g.origin + np.outer(i * g.wu, g.eu) + np.outer(j * g.wv, g.ev), atol=1e-14)
    np.testing.assert_allclose(mesh.normals[rows], np.broadcast_to([0, 0, 1], (len(rows), 3)))
    assert np.all(mesh.cell_size[rows] == max(g.wu, g.wv))
    # every room face: receiving normal inward, weights sum to the area
    for fi, grid in enumerate(mesh.faces):
        centre = np.array([2.0, 1.5, 1.25])
        assert np.dot(centre - grid.polygon.mean(axis=0), grid.normal) > 0
        assert mesh.area[mesh.face == fi].sum() == pytest.approx(polygon_area(grid.polygon), rel=1e-13)


def test_eq10_gives_at_least_one_cell():
    room = box_room([0, 0, 0], [4, 3, 2.5])
    mesh = build_mesh(Scene(materials=MATERIALS, room=room), width=50.0)
    for fi, g in enumerate(mesh.faces):
        assert (g.nu, g.nv) == (1, 1)
        np.testing.assert_allclose(mesh.area[mesh.face == fi], polygon_area(g.polygon) / 4, rtol=1e-14)


def test_width_from_the_scene_then_default():
    room = box_room([0, 0, 0], [8, 6, 3])
    scene = Scene(materials=MATERIALS, room=room, mesh=MeshSettings(width=0.5))
    assert build_mesh(scene).width == 0.5
    assert build_mesh(scene, width=0.4).width == 0.4
    plain = Scene(materials=MATERIALS, room=room)
    assert build_mesh(plain).width == default_width(plain)


# --------------------------------------------------------------------------
# other shapes: weights are the area of the dual cell inside the face
# --------------------------------------------------------------------------

SHAPES = {
    "rectangle": [[0, 0], [3, 0], [3, 1.3], [0, 1.3]],
    "parallelogram": [[0, 0], [2.5, 0], [3.4, 1.1], [0.9, 1.1]],
    "triangle": [[0, 0], [2.2, 0.3], [0.7, 1.9]],
    "hexagon": [[np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 7)[:-1] + 0.2],
    "strip": [[0, 0], [10, 0], [10, 0.01], [0, 0.01]],
    "thin-triangle": [[0, 0], [10, 0], [4, 0.02]],
}


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_weights_are_dual_cells_clipped_to_the_face(shape):
    rot = Rotation.from_euler("xyz", [0.3, -0.7, 1.1]).as_matrix()
    solid = prism(SHAPES[shape], 0.35, rot, np.array([1.0, -2.0, 0.5]))
    mesh = build_mesh(Scene(materials=MATERIALS, solids=(solid,)), width=0.23)
    assert len(mesh.faces) == len(solid.polyhedron.faces)
    for fi, g in enumerate(mesh.faces):
        rows = np.nonzero(mesh.face == fi)[0]
        area = polygon_area(g.polygon)
        assert abs(mesh.area[rows].sum() - area) <= 1e-12 * area
        region = face_region(g)
        np.testing.assert_allclose(mesh.area[rows], reference_weights(mesh, fi, region), rtol=0, atol=1e-12 * g.wu * g.wv)
        # points lie on the face: on its plane, inside its polygon
        p2 = to_2d(g, mesh.points[rows])
        assert np.max(np.abs((mesh.points[rows] - g.origin) @ g.normal)) < 1e-12
        assert np.all(shapely.distance(region, shapely.points(p2)) < 1e-12)
        # a node off the face stands at the centroid of its clipped dual cell (Fig. 3a)
        i, j = mesh.node[rows].T
        node2 = np.stack([i * g.wu, j * g.wv], axis=1)
        off = shapely.distance(region, shapely.points(node2)) > 1e-9
        if np.any(off):
            boxes = shapely.box((i - 0.5) * g.wu, (j - 0.5) * g.wv, (i + 0.5) * g.wu, (j + 0.5) * g.wv)
            cents = shapely.centroid(shapely.intersection(boxes[off], region))
            np.testing.assert_allclose(p2[off], shapely.get_coordinates(cents), atol=1e-9 * g.wu)
        np.testing.assert_allclose(p2[~off], node2[~off], atol=1e-12)
        # cell polygons: the clipped dual cells, on the face's plane, counter-clockwise
        for r in rows[:: max(1, len(rows) // 20)]:
            cp = mesh.cell_polygons[r, : mesh.cell_counts[r]]
            c2 = to_2d(g, cp)
            assert shapely.Polygon(c2).area == pytest.approx(mesh.area[r], rel=1e-9)
            d1, d2 = c2[1] - c2[0], c2[2] - c2[0]
            assert d1[0] * d2[1] - d1[1] * d2[0] > 0
    assert mesh.stats.points_moved > 0 or shape in ("rectangle", "strip")


def test_fig3a_weights_on_a_triangle_are_area_fractions():
    # the triangle (0,0), (4,0), (1,2) on unit cells: eu along its longest edge, +x
    solid = prism([[0, 0], [4, 0], [1, 2]], 1.0)
    mesh = build_mesh(Scene(materials=MATERIALS, solids=(solid,)), width=1.0)
    g = next(g for g in mesh.faces if g.normal[2] > 0.5)
    np.testing.assert_allclose(g.eu, [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(g.origin, [0, 0, 1], atol=1e-15)
    assert (g.nu, g.nv) == (4, 2)
    rows = np.nonzero(mesh.face == mesh.faces.index(g))[0]
    by_node = {tuple(n): r for n, r in zip(mesh.node[rows], rows)}
    # worked by hand: the area of each unit dual cell inside the triangle
    expected = {(0, 0): 0.1875, (2, 0): 0.5, (2, 1): 0.8125, (4, 0): 1 / 12, (0, 1): 0.0625}
    for node, a in expected.items():
        assert mesh.area[by_node[node]] == pytest.approx(a, rel=1e-14)
    # nodes whose cells miss the triangle are dropped; the rest sum to its area
    assert set(by_node) == {(i, j) for i in range(5) for j in range(3)} - {(4, 1), (4, 2), (0, 2), (3, 2)}
    assert g.node_index[4, 1] == -1 and g.node_index[0, 2] == -1
    assert mesh.area[rows].sum() == pytest.approx(4.0, rel=1e-14)
    # node (0, 1) lies off the face: its point is the centroid of its clipped cell
    np.testing.assert_allclose(mesh.points[by_node[(0, 1)]], [5 / 12, 2 / 3, 1.0], atol=1e-14)
    np.testing.assert_allclose(mesh.points[by_node[(2, 1)]], [2.0, 1.0, 1.0], atol=1e-14)


def test_slivers_keep_their_area():
    for poly in (SHAPES["strip"], SHAPES["thin-triangle"], [[0, 0], [1e-3, 0], [1e-3, 7.0]]):
        solid = prism(poly, 2e-3)
        mesh = build_mesh(Scene(materials=MATERIALS, solids=(solid,)), width=0.25)
        for fi, g in enumerate(mesh.faces):
            a = polygon_area(g.polygon)
            assert abs(mesh.area[mesh.face == fi].sum() - a) <= 1e-12 * a
            assert g.nu >= 1 and g.nv >= 1
        assert np.all(mesh.area > 0) and np.all(np.isfinite(mesh.points))


# --------------------------------------------------------------------------
# patches and reflectance zero
# --------------------------------------------------------------------------


def test_window_gives_each_material_exactly_its_own_area():
    """A node on the window's edge has a glass point and a wall point, each standing for its
    own half of the cell.  Regression: one material per node (glass on the closed edge) made the
    window of the computer room 12 % too large at a 0.1 m mesh, whose nodes fall on its edges."""
    room = box_room([0, 0, 0], [8, 6, 3])
    window = Patch(np.array([[8, 2, 1], [8, 4, 1], [8, 4, 2.25], [8, 2, 2.25]], float), "glass")
    mesh = build_mesh(Scene(materials=MATERIALS, room=room, patches=(window,)), width=0.25)
    rows = face_points(mesh, 0, 1)
    p = mesh.points[rows]
    closed = (p[:, 1] >= 2 - 1e-9) & (p[:, 1] <= 4 + 1e-9) & (p[:, 2] >= 1 - 1e-9) & (p[:, 2] <= 2.25 + 1e-9)
    open_ = (p[:, 1] > 2 + 1e-9) & (p[:, 1] < 4 - 1e-9) & (p[:, 2] > 1 + 1e-9) & (p[:, 2] < 2.25 - 1e-9)
    names = np.array(mesh.material_names)[mesh.material[rows]]
    assert np.all(names[open_] == "glass") and np.all(names[~closed] == "wall")
    edge = closed & ~open_
    # the window's 9 x 6 nodes: 7 x 4 inside, 26 on its edge, each of those with two points
    assert open_.sum() == 7 * 4 and edge.sum() == 2 * 26
    assert (names[edge] == "glass").sum() == 26 and (names[edge] == "wall").sum() == 26
    assert mesh.stats.points_split == 26
    assert mesh.area[rows][names == "glass"].sum() == pytest.approx(2.0 * 1.25, rel=1e-12)
    assert mesh.area[rows].sum() == pytest.approx(18.0, rel=1e-13)
    # a node's lookup reads one of its points, the larger
    g = mesh.faces[mesh.face[rows[0]]]
    assert len(np.unique(g.node_index[g.node_index >= 0])) == len(rows) - 26
    rho = mesh.reflectance(MATERIALS)
    np.testing.assert_array_equal(rho[rows], np.where(names == "glass", 0.1, 0.6))
    # other walls know nothing of the window
    assert np.all(np.array(mesh.material_names)[mesh.material[face_points(mesh, 0, 0)]] == "wall")


@pytest.mark.parametrize("width", [0.1, 0.12, 0.25])
def test_the_shipped_window_has_its_own_area_at_every_width(width):
    """Regression (bench W2): at 0.1 m the grid's node lines fall on the computer room's window
    edges, and the 3 x 1.2 m glass counted as 4.03 m^2 (a floor point 1 m away read 3 % low)."""
    from nishita_jax.examples import example_path
    from nishita_jax.scenefile import load_scene

    mesh = build_mesh(load_scene(example_path("computer-room")), width=width)
    glass = np.array(mesh.material_names)[mesh.material] == "glass"
    assert mesh.area[glass].sum() == pytest.approx(3.0 * 1.2, rel=1e-12)


def test_later_patch_wins_where_patches_overlap():
    room = box_room([0, 0, 0], [8, 6, 3])
    a = Patch(np.array([[8, 1, 0.5], [8, 4, 0.5], [8, 4, 2], [8, 1, 2]], float), "glass")
    b = Patch(np.array([[8, 3, 1], [8, 5, 1], [8, 5, 2.5], [8, 3, 2.5]], float), "rug")
    mesh = build_mesh(Scene(materials=MATERIALS, room=room, patches=(a, b)), width=0.25)
    rows = face_points(mesh, 0, 1)
    p = mesh.points[rows]
    names = np.array(mesh.material_names)[mesh.material[rows]]
    def inside(y0, y1, z0, z1, pad):
        return (p[:, 1] > y0 - pad) & (p[:, 1] < y1 + pad) & (p[:, 2] > z0 - pad) & (p[:, 2] < z1 + pad)

    # strictly inside (edges carry a point per material, see the window test)
    in_b, in_a = inside(3, 5, 1, 2.5, -1e-9), inside(1, 4, 0.5, 2, -1e-9)
    near_b, near_a = inside(3, 5, 1, 2.5, 1e-9), inside(1, 4, 0.5, 2, 1e-9)
    assert np.all(names[in_b] == "rug")
    assert np.all(names[in_a & ~near_b] == "glass")
    assert np.all(names[~near_a & ~near_b] == "wall")
    # b whole, a less its overlap with b (Fig. 3b), the wall the rest
    area = {m: mesh.area[rows][names == m].sum() for m in ("rug", "glass", "wall")}
    assert area["rug"] == pytest.approx(2.0 * 1.5, rel=1e-12)
    assert area["glass"] == pytest.approx(3.0 * 1.5 - 1.0 * 1.0, rel=1e-12)
    assert area["wall"] == pytest.approx(6.0 * 3.0 - 3.0 - 3.5, rel=1e-12)


def test_dark_face_carries_no_points():
    room = box_room([0, 0, 0], [4, 3, 2.5], zm="black")
    mesh = build_mesh(Scene(materials=MATERIALS, room=room), width=0.3)
    assert (0, 4) in mesh.stats.faces_dark
    assert len(face_points(mesh, 0, 4)) == 0
    assert mesh_face_of(mesh, np.array([4]))[0] == -1
    assert np.all(mesh.reflectance(MATERIALS) > 0)


def test_dark_face_with_a_bright_patch_meshes_only_the_patch():
    room = box_room([0, 0, 0], [4, 3, 2.5], zm="black")
    rug = np.array([[0.6, 0.7, 0], [2.9, 0.4, 0], [3.3, 2.1, 0], [0.9, 2.5, 0]], float)
    mesh = build_mesh(Scene(materials=MATERIALS, room=room, patches=(Patch(rug, "rug"),)), width=0.3)
    rows = face_points(mesh, 0, 4)
    g = grid_of(mesh, 0, 4)
    region = shapely.Polygon(to_2d(g, rug))
    assert mesh.area[rows].sum() == pytest.approx(region.area, rel=1e-12)
    np.testing.assert_allclose(mesh.area[rows], reference_weights(mesh, mesh.faces.index(g), region), atol=1e-12)
    assert np.all(np.array(mesh.material_names)[mesh.material[rows]] == "rug")
    assert np.all(shapely.distance(region, shapely.points(to_2d(g, mesh.points[rows]))) < 1e-12)


def test_black_patch_on_a_bright_wall_is_a_hole():
    room = box_room([0, 0, 0], [8, 6, 3])
    board = np.array([[0, 1.1, 0.9], [0, 1.1, 2.05], [0, 4.3, 2.05], [0, 4.3, 0.9]], float)
    mesh = build_mesh(Scene(materials=MATERIALS, room=room, patches=(Patch(board, "black"),)), width=0.25)
    g = grid_of(mesh, 0, 0)
    fi = mesh.faces.index(g)
    rows = np.nonzero(mesh.face == fi)[0]
    region = face_region(g).difference(shapely.Polygon(to_2d(g, board)))
    assert mesh.area[rows].sum() == pytest.approx(18.0 - 3.2 * 1.15, rel=1e-12)
    np.testing.assert_allclose(mesh.area[rows], reference_weights(mesh, fi, region), atol=1e-12)
    assert np.all(mesh.reflectance(MATERIALS)[rows] == 0.6)
    assert mesh.stats.nodes_dark > 0 and mesh.stats.area_dark == pytest.approx(3.68, rel=1e-12)


# --------------------------------------------------------------------------
# covered parts: solids resting on faces and pressed against the room
# --------------------------------------------------------------------------


def furnished_room():
    room = box_room([0, 0, 0], [4, 3, 2.5], zm="floor", zp="ceiling")
    desk = box_solid([1, 0.5, 0], [2, 1.5, 0.75], name="desk")
    # a second box through the first (their footprints overlap) and a rotated one
    side = box_solid([1.7, 1.2, 0], [2.6, 1.9, 0.6], name="side")
    rot = Rotation.from_euler("z", 0.4).as_matrix()
    corners = np.array([[x, y, z] for x in (-0.3, 0.3) for y in (-0.2, 0.2) for z in (0.0, 0.5)])
    stool = hull_solid(corners @ rot.T + [3.0, 2.2, 0.0], name="stool")
    shelf = box_solid([0, 2.0, 0.3], [0.4, 2.9, 2.2], name="shelf")  # back against the x- wall
    monitor = box_solid([1.2, 0.7, 0.75], [1.6, 0.9, 1.1], name="monitor")  # on the desk
    return Scene(materials=MATERIALS, room=room, solids=(desk, side, stool, shelf, monitor))


def footprint(solid: Surface, grid) -> shapely.Polygon:
    """The solid's face pointing straight down, in the grid's frame."""
    k = int(np.argmin(solid.polyhedron.planes[:, 2]))
    assert solid.polyhedron.planes[k, 2] < -1 + 1e-12
    return shapely.Polygon(to_2d(grid, solid.polyhedron.face_polygon(k)))


def test_floor_under_furniture_is_not_meshed_and_weights_exclude_it():
    scene = furnished_room()
    mesh = build_mesh(scene, width=0.25)
    g = grid_of(mesh, 0, 4)
    fi = mesh.faces.index(g)
    rows = np.nonzero(mesh.face == fi)[0]
    desk, side, stool = scene.solids[0], scene.solids[1], scene.solids[2]
    covered = shapely.union_all([footprint(s, g) for s in (desk, side, stool)])
    region = face_region(g).difference(covered)
    assert mesh.area[rows].sum() == pytest.approx(region.area, rel=1e-12)
    np.testing.assert_allclose(mesh.area[rows], reference_weights(mesh, fi, region), atol=1e-12)
    # the desk lies on nodes: its edge nodes keep half a cell, its corners three quarters
    a_cell = g.wu * g.wv
    at = {tuple(np.round(mesh.points[r, :2], 9)): mesh.area[r] for r in rows}
    assert at[(1.0, 1.0)] == pytest.approx(a_cell / 2, rel=1e-12)
    assert at[(1.0, 0.5)] == pytest.approx(3 * a_cell / 4, rel=1e-12)
    assert at[(1.5, 0.5)] == pytest.approx(a_cell / 2, rel=1e-12)
    assert (1.25, 1.0) not in at and (1.5, 1.0) not in at
    # undersides on the floor, the shelf's back on the wall: no points
    bottoms = {s: int(np.argmin(scene.surfaces[s].polyhedron.planes[:, 2])) for s in (1, 2, 3, 5)}
    for s, k in bottoms.items():
        assert len(face_points(mesh, s, k)) == 0
        assert (s, k) in mesh.stats.faces_covered
    assert (4, 0) in mesh.stats.faces_covered and len(face_points(mesh, 4, 4)) > 0
    assert mesh.stats.nodes_covered > 0 and mesh.stats.area_covered > 0


def test_no_point_is_covered_and_every_face_sums_to_its_uncovered_area():
    scene = furnished_room()
    mesh = build_mesh(scene, width=0.2)
    length = scene.length_scale
    lifted = mesh.points + 1e3 * TOL.on_surface * length * mesh.normals
    for si, s in enumerate(scene.surfaces):
        if s.is_room:
            # not outside (a point on an edge of the room stays on the other face's plane)
            planes = s.polyhedron.planes
            assert np.all(lifted @ planes[:, :3].T + planes[:, 3] <= 1e-12)
        else:
            others = mesh.surface != si
            # nodes on a footprint's edge are kept (to rounding: 4 - 7 * 0.2 < 2.6)
            assert not np.any(points_inside(lifted[others], s.polyhedron.planes, margin=TOL.on_surface * length))
    # reference: each face minus the cross-sections of the other solids, by shapely
    for fi, g in enumerate(mesh.faces):
        region = face_region(g)
        for sj, other in enumerate(scene.solids, start=1):
            if sj == g.surface:
                continue
            sect = cross_section(other, g)
            if sect is not None:
                region = region.difference(sect)
        rows = np.nonzero(mesh.face == fi)[0]
        assert mesh.area[rows].sum() == pytest.approx(region.area, rel=1e-12)
        # a node that a resting solid cuts in two parts has a point per part: they share its dual cell
        _, first, node_of = np.unique(mesh.node[rows], axis=0, return_index=True, return_inverse=True)
        per_node = np.bincount(node_of.reshape(-1), mesh.area[rows])
        np.testing.assert_allclose(per_node, reference_weights(mesh, fi, region)[first], atol=1e-12)
    # the shelf's sides touch the wall along an edge only: fully meshed
    for k in (2, 3):
        rows = face_points(mesh, 4, k)
        assert mesh.area[rows].sum() == pytest.approx(polygon_area(scene.solids[3].polyhedron.face_polygon(k)), rel=1e-12)


def test_pieces_are_exactly_what_each_point_stands_for():
    scene = furnished_room()
    window = Patch(np.array([[4, 0.5, 1], [4, 2.5, 1], [4, 2.5, 2.1], [4, 0.5, 2.1]], float), "glass")
    board = Patch(np.array([[0, 0.3, 0.9], [0, 0.3, 1.9], [0, 1.7, 1.9], [0, 1.7, 0.9]], float), "black")
    scene = Scene(materials=MATERIALS, room=scene.room, solids=scene.solids, patches=(window, board))
    mesh = build_mesh(scene, width=0.23)
    assert len(mesh.piece_owner) > mesh.n  # some cells are split
    assert np.all((mesh.piece_owner >= 0) & (mesh.piece_owner < mesh.n))
    np.testing.assert_array_equal(np.unique(mesh.piece_owner), np.arange(mesh.n))
    for fi, g in enumerate(mesh.faces):
        rows = np.nonzero(mesh.face == fi)[0]
        sel = np.nonzero(np.isin(mesh.piece_owner, rows))[0]
        polys = [shapely.Polygon(to_2d(g, mesh.piece_polygons[p, : mesh.piece_counts[p]])) for p in sel]
        areas = shapely.area(polys)
        for p in sel[:: max(1, len(sel) // 10)]:
            c2 = to_2d(g, mesh.piece_polygons[p, : mesh.piece_counts[p]])
            d1, d2 = c2[1] - c2[0], c2[2] - c2[0]
            assert d1[0] * d2[1] - d1[1] * d2[0] > 0
            assert np.max(np.abs((mesh.piece_polygons[p] - g.origin) @ g.normal)) < 1e-12
        # per point, the pieces add up to its weight, and they do not overlap
        np.testing.assert_allclose(np.bincount(mesh.piece_owner[sel] - rows[0], areas, minlength=len(rows)), mesh.area[rows], rtol=1e-12)
        assert shapely.union_all(polys).area == pytest.approx(areas.sum(), rel=1e-9)
    # on the floor, the union of a point's pieces is its dual cell minus the footprints
    g = grid_of(mesh, 0, 4)
    fi = mesh.faces.index(g)
    covered = shapely.union_all([footprint(s, g) for s in scene.solids[:3]])
    region = face_region(g).difference(covered)
    rows = np.nonzero(mesh.face == fi)[0]
    i, j = mesh.node[rows].T
    boxes = shapely.box((i - 0.5) * g.wu, (j - 0.5) * g.wv, (i + 0.5) * g.wu, (j + 0.5) * g.wv)
    for r, box in zip(rows, boxes):
        mine = [shapely.Polygon(to_2d(g, mesh.piece_polygons[p, : mesh.piece_counts[p]])) for p in np.nonzero(mesh.piece_owner == r)[0]]
        assert shapely.union_all(mine).symmetric_difference(box.intersection(region)).area < 1e-12


def cross_section(solid: Surface, grid) -> shapely.Polygon | None:
    """The part of the face's plane inside the solid when lifted a little to the receiving side, by shapely."""
    h = 1e-6
    planes = solid.polyhedron.planes
    big = shapely.box(-100, -100, 100, 100)
    region = big
    for a, d in zip(planes[:, :3], planes[:, 3]):
        gu, gv = a @ grid.eu, a @ grid.ev
        c = a @ (grid.origin + h * grid.normal) + d
        if math.hypot(gu, gv) < 1e-12:
            if c >= 0:
                return None
            continue
        # half-plane gu s + gv t + c <= 0, as a big polygon
        n = np.array([gu, gv]) / math.hypot(gu, gv)
        c /= math.hypot(gu, gv)
        p0 = -c * n
        tdir = np.array([-n[1], n[0]])
        half = shapely.Polygon([p0 + 1e3 * tdir, p0 - 1e3 * tdir, p0 - 1e3 * tdir - 1e3 * n, p0 + 1e3 * tdir - 1e3 * n])
        region = region.intersection(half)
        if region.is_empty:
            return None
    return region


def test_bookcase_against_a_wall_and_a_box_through_it():
    room = box_room([0, 0, 0], [5, 4, 3])
    case = box_solid([1, 0, 0], [2.2, 0.35, 2.0], name="bookcase")
    beam = box_solid([3.0, 3.0, 2.0], [3.4, 4.6, 2.3], name="beam")  # pokes out through y+
    scene = Scene(materials=MATERIALS, room=room, solids=(case, beam))
    mesh = build_mesh(scene, width=0.2)
    wall = face_points(mesh, 0, 2)
    assert mesh.area[wall].sum() == pytest.approx(15.0 - 1.2 * 2.0, rel=1e-12)
    assert (1, 2) in mesh.stats.faces_covered and len(face_points(mesh, 1, 2)) == 0
    assert np.all(mesh.points[wall][:, 0] >= 0)
    # the beam: its parts outside the room are not meshed, the wall has a hole where it passes
    assert mesh.area[face_points(mesh, 2, 4)].sum() == pytest.approx(0.4 * 1.0, rel=1e-12)
    assert mesh.area[face_points(mesh, 2, 0)].sum() == pytest.approx(1.0 * 0.3, rel=1e-12)
    assert mesh.area[face_points(mesh, 0, 3)].sum() == pytest.approx(15.0 - 0.4 * 0.3, rel=1e-12)
    assert (2, 3) in mesh.stats.faces_covered
    assert np.all(mesh.points[mesh.surface == 2][:, 1] <= 4.0 + 1e-12)


def test_boxes_side_by_side_hide_only_where_they_touch():
    a = box_solid([0, 0, 0], [1, 1, 1], name="a")
    b = box_solid([1, 0.5, 0], [2, 1.5, 0.5], name="b")
    mat = Patch(np.array([[0.25, 0.25, 1], [0.25, 0.625, 1], [0.75, 0.625, 1], [0.75, 0.25, 1]], float), "rug")
    mesh = build_mesh(Scene(materials=MATERIALS, solids=(a, b), patches=(mat,)), width=0.125)
    # a's x+ face loses the 0.5 x 0.5 square b presses on it, b's x- face the same square
    assert mesh.area[face_points(mesh, 0, 1)].sum() == pytest.approx(1.0 - 0.25, rel=1e-12)
    assert mesh.area[face_points(mesh, 1, 0)].sum() == pytest.approx(0.5 - 0.25, rel=1e-12)
    # a patch on a solid's face (seen from outside)
    top = face_points(mesh, 0, 5)
    p = mesh.points[top]
    on_mat = (p[:, 0] > 0.25 - 1e-9) & (p[:, 0] < 0.75 + 1e-9) & (p[:, 1] > 0.25 - 1e-9) & (p[:, 1] < 0.625 + 1e-9)
    in_mat = (p[:, 0] > 0.25 + 1e-9) & (p[:, 0] < 0.75 - 1e-9) & (p[:, 1] > 0.25 + 1e-9) & (p[:, 1] < 0.625 - 1e-9)
    names = np.array(mesh.material_names)[mesh.material[top]]
    # 3 x 2 nodes strictly inside, 14 on its edge with a point each for rug and desk
    assert in_mat.sum() == 3 * 2 and (on_mat & ~in_mat).sum() == 2 * 14
    assert np.all(names[in_mat] == "rug") and np.all(names[~on_mat] == "desk")
    assert mesh.area[top][names == "rug"].sum() == pytest.approx(0.5 * 0.375, rel=1e-12)


def test_a_gap_larger_than_the_contact_tolerance_is_not_contact():
    room = box_room([0, 0, 0], [4, 3, 2.5])
    lifted = box_solid([1, 1, 1e-2], [2, 2, 0.7])  # 1 cm: 4 % of W = 0.25 m, above TOL.contact
    mesh = build_mesh(Scene(materials=MATERIALS, room=room, solids=(lifted,)), width=0.25)
    assert mesh.area[face_points(mesh, 0, 4)].sum() == pytest.approx(12.0, rel=1e-13)
    assert mesh.area[face_points(mesh, 1, 4)].sum() == pytest.approx(1.0, rel=1e-13)


@pytest.mark.parametrize("gap", [1e-6, 1e-3, 2e-3])
def test_a_solid_hovering_within_the_contact_tolerance_rests_on_the_face(gap):
    """Regression: a desk 1 um above the floor left nodes under it, which then darkened sensors by its foot."""
    room = box_room([0, 0, 0], [4, 3, 2.5])
    lifted = box_solid([1, 1, gap], [2, 2, 0.7])
    mesh = build_mesh(Scene(materials=MATERIALS, room=room, solids=(lifted,)), width=0.25)
    assert TOL.contact * 0.25 > gap
    assert mesh.area[face_points(mesh, 0, 4)].sum() == pytest.approx(11.0, rel=1e-12)  # the floor less the desk's foot
    assert len(face_points(mesh, 1, 4)) == 0  # and the desk's underside is gone too
    # a thin solid lying in the gap is still caught: lifts in between are tried, not only the ends
    rug = box_solid([1, 1, 1e-6], [2, 2, 5e-4])
    mesh = build_mesh(Scene(materials=MATERIALS, room=room, solids=(rug,)), width=0.25)
    assert mesh.area[face_points(mesh, 0, 4)].sum() == pytest.approx(11.0, rel=1e-12)


def test_furnished_room_mesh_is_fast_and_finite():
    scene = furnished_room()
    build_mesh(scene, width=0.1)
    t = time.perf_counter()
    mesh = build_mesh(scene, width=0.06)
    seconds = time.perf_counter() - t
    assert mesh.n > 5000
    assert seconds < 3.0  # about 0.1 s alone on one core; generous for a loaded machine
    for name in ("points", "normals", "area", "cell_polygons", "cell_size"):
        assert np.all(np.isfinite(getattr(mesh, name)))
    assert np.all(mesh.area > 0) and np.all(mesh.cell_counts >= 3)
    assert np.all(mesh.cell_counts <= mesh.cell_polygons.shape[1])
    assert mesh.material.dtype == np.int64 and mesh.face.dtype == np.int64
    # each face's points are contiguous and listed in its node_index
    assert np.all(np.diff(mesh.face) >= 0)
    for fi, g in enumerate(mesh.faces):
        rows = np.nonzero(mesh.face == fi)[0]
        np.testing.assert_array_equal(g.node_index[mesh.node[rows, 0], mesh.node[rows, 1]], rows)
        assert np.sum(g.node_index >= 0) == len(rows)
        assert g.global_face == scene.face_offsets()[g.surface] + g.face


# --------------------------------------------------------------------------
# default width, lookups, errors
# --------------------------------------------------------------------------


def test_default_width_is_readable_and_near_the_target():
    room = box_room([0, 0, 0], [8, 6, 3])  # 180 m^2: sqrt(180/4000) = 0.212 -> 0.2
    scene = Scene(materials=MATERIALS, room=room)
    assert default_width(scene) == _readable_check(math.sqrt(180 / TARGET_CELLS))
    for hi in ([3, 2.5, 2.4], [20, 12, 5], [0.4, 0.3, 0.2], [130, 70, 40]):
        scene = Scene(materials=MATERIALS, room=box_room([0, 0, 0], hi))
        w = default_width(scene)
        mant = w / 10 ** math.floor(math.log10(w) + 1e-12)
        assert any(abs(mant - r) < 1e-9 for r in (1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6, 8, 10))
        area = sum(scene.room.polyhedron.face_areas())
        assert 0.75 < area / w**2 / TARGET_CELLS < 1.33
    # dark faces do not count
    dark = Scene(materials=MATERIALS, room=box_room([0, 0, 0], [8, 6, 3], xm="black", xp="black", ym="black", yp="black"))
    assert default_width(dark) == pytest.approx(math.sqrt(96 / TARGET_CELLS), rel=0.12)


def _readable_check(x):
    """An independent rounding to 1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6, 8 x 10^k (nearest in log scale)."""
    e = math.floor(math.log10(x))
    cands = [r * 10.0**k for k in (e - 1, e, e + 1) for r in (1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6, 8)]
    return round(min(cands, key=lambda c: abs(math.log(x / c))), 12)


def test_lookup_at_a_node_returns_that_point():
    mesh = build_mesh(furnished_room(), width=0.25)
    on_node = np.zeros(mesh.n, bool)
    for fi, g in enumerate(mesh.faces):
        rows = np.nonzero(mesh.face == fi)[0]
        expect = g.origin + np.outer(mesh.node[rows, 0] * g.wu, g.eu) + np.outer(mesh.node[rows, 1] * g.wv, g.ev)
        on_node[rows] = np.linalg.norm(mesh.points[rows] - expect, axis=1) < 1e-12
    assert on_node.sum() > 0.9 * mesh.n
    idx, w = interpolation_weights(mesh, mesh.face[on_node], mesh.points[on_node])
    rows = np.nonzero(on_node)[0]
    assert np.all(w.max(axis=1) == 1.0)
    np.testing.assert_array_equal(idx[np.arange(len(rows)), np.argmax(w, axis=1)], rows)
    assert np.all(w.sum(axis=1) == 1.0)


def test_lookup_reproduces_bilinear_functions_on_a_full_rectangle(rng):
    room = box_room([0, 0, 0], [4, 3, 2.5])
    mesh = build_mesh(Scene(materials=MATERIALS, room=room), width=0.37)
    for fi, g in enumerate(mesh.faces):
        rows = np.nonzero(mesh.face == fi)[0]
        tu, tv = to_2d(g, mesh.points[rows]).T / [[g.wu], [g.wv]]
        c = rng.normal(size=4)
        f = c[0] + c[1] * tu + c[2] * tv + c[3] * tu * tv
        values = np.zeros(mesh.n)
        values[rows] = f
        s = rng.uniform(0, 1, size=(200, 2)) * [g.nu * g.wu, g.nv * g.wv]
        q = g.origin + np.outer(s[:, 0], g.eu) + np.outer(s[:, 1], g.ev)
        idx, w = interpolation_weights(mesh, np.full(200, fi), q)
        qu, qv = s[:, 0] / g.wu, s[:, 1] / g.wv
        np.testing.assert_allclose((values[idx] * w).sum(axis=1), c[0] + c[1] * qu + c[2] * qv + c[3] * qu * qv, atol=1e-11)
        assert np.all(mesh.face[idx] == fi)


def test_lookup_renormalises_around_missing_nodes_and_falls_back_to_the_nearest(rng):
    scene = furnished_room()
    mesh = build_mesh(scene, width=0.25)
    g = grid_of(mesh, 0, 4)
    fi = mesh.faces.index(g)
    # next to the desk's edge x = 1 (nodes at x = 1.25 are under the desk)
    q = np.array([[1.1, 1.05, 0.0]])
    idx, w = interpolation_weights(mesh, np.array([fi]), q)
    assert np.all(w >= 0) and w.sum() == pytest.approx(1.0, abs=1e-15)
    used = idx[0][w[0] > 0]
    assert np.all(mesh.face[used] == fi)
    np.testing.assert_allclose(sorted(mesh.points[used, 0]), [1.0, 1.0])
    # weights of the two remaining nodes in proportion to their bilinear weights: along y
    ys = mesh.points[idx[0], 1]
    wy = {round(y, 9): ww for y, ww in zip(ys, w[0]) if ww > 0}
    assert wy[1.0] == pytest.approx(0.8, rel=1e-12) and wy[1.25] == pytest.approx(0.2, rel=1e-12)
    # deep under the desk no node has a point: the nearest point of the floor
    q = np.array([[1.5, 1.0, 0.0], [1.45, 0.95, 0.0]])
    idx, w = interpolation_weights(mesh, np.full(2, fi), q)
    rows = np.nonzero(mesh.face == fi)[0]
    for k in range(2):
        nearest = rows[np.argmin(np.linalg.norm(mesh.points[rows] - q[k], axis=1))]
        assert idx[k, 0] == nearest and w[k, 0] == 1.0 and w[k, 1:].sum() == 0.0
    # anywhere at all, even off the face: valid indices, weights >= 0 summing to 1
    n = 3000
    faces = rng.integers(0, len(mesh.faces), n)
    q = rng.uniform(-2, 6, size=(n, 3))
    idx, w = interpolation_weights(mesh, faces, q)
    assert np.all(np.isfinite(w)) and np.all(w >= 0)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-14)
    assert np.all((idx >= 0) & (idx < mesh.n))
    assert np.all(mesh.face[idx] == faces[:, None])


def test_mesh_face_of_and_reflectance():
    scene = furnished_room()
    mesh = build_mesh(scene, width=0.3)
    off = scene.face_offsets()
    assert off[-1] == sum(len(s.polyhedron.faces) for s in scene.surfaces)
    table = mesh_face_of(mesh, np.arange(off[-1]))
    for fi, g in enumerate(mesh.faces):
        assert table[g.global_face] == fi
    assert table[off[1] + 4] == -1  # desk's underside
    assert np.sum(table >= 0) == len(mesh.faces)
    rho = mesh.reflectance(MATERIALS)
    assert rho.shape == (mesh.n,)
    np.testing.assert_array_equal(rho, [MATERIALS[mesh.material_names[m]] for m in mesh.material])
    assert mesh.material_names == tuple(sorted(MATERIALS))
    with pytest.raises(ArgumentError, match="desk"):
        mesh.reflectance({k: v for k, v in MATERIALS.items() if k != "desk"})
    with pytest.raises(ArgumentError):
        mesh_face_of(mesh, np.array([off[-1]]))


def test_bad_input_is_refused():
    scene = Scene(materials=MATERIALS, room=box_room([0, 0, 0], [4, 3, 2.5]))
    for w in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(SceneError, match="width"):
            build_mesh(scene, width=w)
    with pytest.raises(SceneError, match=str(MAX_NODES)):
        build_mesh(scene, width=1e-4)
    mesh = build_mesh(scene, width=0.5)
    with pytest.raises(ArgumentError):
        interpolation_weights(mesh, np.array([len(mesh.faces)]), np.zeros((1, 3)))
    with pytest.raises(ArgumentError):
        interpolation_weights(mesh, np.array([0]), np.array([[np.nan, 0, 0]]))
    with pytest.raises(SceneError, match="patch"):
        build_mesh(Scene(materials=MATERIALS, room=scene.room, patches=(Patch(np.array([[1, 1, 1], [2, 1, 1], [2, 2, 1.0]]), "glass"),)))
    empty = build_mesh(Scene(materials=MATERIALS, room=box_room([0, 0, 0], [1, 1, 1], xm="black", xp="black", ym="black", yp="black", zm="black", zp="black")))
    assert empty.n == 0 and empty.faces == () and empty.cell_polygons.shape[0] == 0


# --------------------------------------------------------------------------
# properties: random convex polygons in random planes
# --------------------------------------------------------------------------


@st.composite
def convex_polygons(draw):
    pts = np.array(draw(st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), min_size=3, max_size=9)))
    try:
        hull = ConvexHull(pts)
    except QhullError:
        assume(False)
    assume(hull.volume > 0.02)
    return pts[hull.vertices]


rotations = st.tuples(st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi)).map(
    lambda a: Rotation.from_euler("zyx", a).as_matrix()
)
offsets = st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-50, 50)).map(np.array)


def _no_ties(mesh: Mesh) -> bool:
    """eq. (10) rounds at half-integers: keep clear of them, where rounding may go either way."""
    for g in mesh.faces:
        for extent, w in ((g.nu * g.wu, g.wu), (g.nv * g.wv, g.wv)):
            x = extent / mesh.width + 0.5
            if abs(x - round(x)) < 1e-6:
                return False
    return True


@given(convex_polygons(), rotations, offsets, st.floats(0.05, 1.0))
def test_property_weights_sum_to_face_area(poly, rot, off, width):
    solid = safe_prism(poly, 0.3, rot, off)
    mesh = build_mesh(Scene(materials=MATERIALS, solids=(solid,)), width=width)
    assert len(mesh.faces) == len(solid.polyhedron.faces)
    for fi, g in enumerate(mesh.faces):
        a = polygon_area(g.polygon)
        assert abs(mesh.area[mesh.face == fi].sum() - a) <= 1e-12 * a
    assert np.all(mesh.area > 0) and np.all(np.isfinite(mesh.points))


@given(convex_polygons(), rotations, st.floats(0.05, 1.0), st.sampled_from([0.125, 0.5, 2.0, 8.0]))
def test_property_weights_scale_as_s_squared(poly, rot, width, s):
    a = build_mesh(Scene(materials=MATERIALS, solids=(safe_prism(poly, 0.3, rot),)), width=width)
    b = build_mesh(Scene(materials=MATERIALS, solids=(safe_prism(poly, 0.3, rot, scale=s),)), width=width * s)
    assume(_no_ties(a))
    assert a.n == b.n
    np.testing.assert_allclose(np.sort(b.area), s**2 * np.sort(a.area), rtol=1e-9, atol=1e-12 * s**2 * width**2)


@given(convex_polygons(), rotations, offsets, st.floats(0.05, 1.0))
def test_property_rigid_motion_leaves_weights_unchanged(poly, rot, off, width):
    a = build_mesh(Scene(materials=MATERIALS, solids=(safe_prism(poly, 0.3),)), width=width)
    b = build_mesh(Scene(materials=MATERIALS, solids=(safe_prism(poly, 0.3, rot, off),)), width=width)
    assume(_no_ties(a) and _no_ties(b))
    assert a.n == b.n
    np.testing.assert_allclose(np.sort(b.area), np.sort(a.area), rtol=1e-9, atol=1e-12 * width**2)
    # the points move with the solid
    pa = np.sort(np.linalg.norm(a.points - a.points.mean(axis=0), axis=1))
    pb = np.sort(np.linalg.norm(b.points - b.points.mean(axis=0), axis=1))
    np.testing.assert_allclose(pa, pb, atol=1e-9)


def test_scaling_by_ten_regression():
    poly = SHAPES["hexagon"]
    a = build_mesh(Scene(materials=MATERIALS, solids=(safe_prism(poly, 0.3),)), width=0.21)
    b = build_mesh(Scene(materials=MATERIALS, solids=(safe_prism(poly, 0.3, scale=10.0),)), width=2.1)
    np.testing.assert_allclose(np.sort(b.area), 100 * np.sort(a.area), rtol=1e-9)


# --------------------------------------------------------------------------
# what the mesh skipped: typed, with an explicit public form
# --------------------------------------------------------------------------


def test_stats_are_typed_and_their_summary_is_the_public_json():
    """`MeshStats.summary()` writes the keys and values of ``solve --json``'s "skipped" -> "mesh"
    explicitly (renaming a field cannot change the public output)."""
    import json

    from nishita_jax.mesh import MeshStats
    from nishita_jax.pipeline import prepare

    scene = furnished_room()
    mesh = build_mesh(scene, width=0.25)
    st = mesh.stats
    assert isinstance(st, MeshStats)
    summary = st.summary()
    assert list(summary) == [
        "width", "global_faces", "faces_meshed", "faces_dark", "faces_covered", "nodes", "nodes_off_face",
        "nodes_dark", "nodes_covered", "points_moved", "points_split", "area_covered", "area_dark",
    ]
    assert summary["faces_covered"] == [list(p) for p in st.faces_covered] and [1, 4] in summary["faces_covered"]
    assert summary["faces_meshed"] == len(mesh.faces) and summary["global_faces"] == int(scene.face_offsets()[-1])
    assert json.loads(json.dumps(summary)) == summary  # plain JSON types
    assert prepare(dataclasses.replace(scene, mesh=MeshSettings(width=0.25))).stats.mesh == summary


def test_check_prints_the_skipped_parts_for_a_reader():
    from nishita_jax.report import describe_mesh

    scene = furnished_room()
    mesh = build_mesh(scene, width=0.25)
    text = "\n".join(describe_mesh(scene, mesh, seconds=0.1))
    assert "not meshed, covered: desk face 4, side face 4, stool face 0, shelf face 0, monitor face 4" in text
    assert "not meshed, reflectance 0: none" in text
    assert f"nodes: {mesh.stats.nodes} examined" in text
    assert "[(" not in text and "-0 " not in text and "e-1" not in text
    # rounding of either sign prints as 0, never -0 or 4e-16
    tiny = dataclasses.replace(mesh, stats=dataclasses.replace(mesh.stats, area_dark=-4.3e-16, area_covered=1.23456))
    line = [l for l in describe_mesh(scene, tiny, seconds=0.1) if "area" in l][0]
    assert line.endswith("1.235 m² covered, 0 m² of reflectance 0"), line
    # a surface with several covered faces is named once
    from nishita_jax.examples import example_path
    from nishita_jax.scenefile import load_scene

    shipped = load_scene(example_path("computer-room"))
    assert "bookcase-1 faces 3 and 4" in "\n".join(describe_mesh(shipped, build_mesh(shipped), seconds=0.1))


def test_the_mesh_reads_the_faces_the_scene_placed_each_patch_on():
    """A rug under a desk lies on the floor and on the desk's underside (`Patch.faces`); the floor
    meshes the rug where the desk does not cover it, and the underside is covered."""
    room = box_room([0, 0, 0], [4, 3, 2.5], zm="floor")
    desk = box_solid([1, 0.5, 0], [2, 1.5, 0.75], name="desk")
    rug = Patch(np.array([[0.5, 0.25, 0], [2.5, 0.25, 0], [2.5, 1.25, 0], [0.5, 1.25, 0]], float), "rug")
    scene = Scene(materials=MATERIALS, room=room, solids=(desk,), patches=(rug,))
    off = scene.face_offsets()
    assert scene.patches[0].faces == (off[0] + 4, off[1] + 4)
    mesh = build_mesh(scene, width=0.25)
    rows = face_points(mesh, 0, 4)
    names = np.array(mesh.material_names)[mesh.material[rows]]
    assert mesh.area[rows][names == "rug"].sum() == pytest.approx(2.0 * 1.0 - 1.0 * 0.75, rel=1e-12)
    assert (1, 4) in mesh.stats.faces_covered
