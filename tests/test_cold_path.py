"""The cold path: a command imports only what it uses; the brute-force geometry that replaced
scipy on it gives what scipy gives."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, cKDTree

from nishita_jax.neighbours import close_pairs, pairs_between, pairs_within
from nishita_jax.polytopes import chebyshev_ball, halfspace_triangles, hull_planes

BOX = """
name = "box"
[materials]
wall = 0.5
floor = 0.3
desk = 0.4
[mesh]
width = 0.5
[room]
min = [0, 0, 0]
max = [3, 2, 2.5]
material = "wall"
faces = { "z-" = "floor" }
[[solid]]
name = "desk"
min = [1, 0.6, 0]
max = [2, 1.4, 0.7]
material = "desk"
[[light]]
type = "area"
vertices = [[1.2, 0.8, 2.5], [1.2, 1.2, 2.5], [1.8, 1.2, 2.5], [1.8, 0.8, 2.5]]
luminance = 2000
[[sensor]]
name = "floor"
position = [0.5, 1.0, 0.0]
normal = [0, 0, 1]
"""

SLOW = ("scipy", "trimesh", "OpenImageIO", "optimistix")


def test_solve_of_a_box_room_imports_none_of_the_slow_packages(tmp_path):
    scene = tmp_path / "box.toml"
    scene.write_text(BOX)
    code = ("import sys\nfrom nishita_jax.cli import main\n"
            f"rc = main(['solve', {str(scene)!r}, '--csv', {str(tmp_path / 'out.csv')!r}])\n"
            f"print('LOADED', sorted({{m.split('.')[0] for m in sys.modules}} & {set(SLOW)!r}), rc)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env={"NISHITA_JAX_CACHE": "0", "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)})
    assert out.returncode == 0, out.stderr
    assert "LOADED [] 0" in out.stdout, out.stdout + out.stderr
    assert (tmp_path / "out.csv").read_text().count("\n") == 2


def test_the_console_exit_skips_teardown_but_keeps_outputs_streams_and_status(tmp_path):
    """`cli.run` ends the process with os._exit after main: the CSV is whole, what was printed
    reaches a pipe, the atexit handlers ran, and a bad input still exits with status 2."""
    scene = tmp_path / "box.toml"
    scene.write_text(BOX)
    env = {"NISHITA_JAX_CACHE": "0", "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    code = ("import atexit, sys\natexit.register(lambda: print('ATEXIT', file=sys.stderr))\n"
            "sys.argv[0] = 'nishita-jax'\nfrom nishita_jax.cli import run\nrun()\nprint('NOT REACHED')\n")
    out = subprocess.run([sys.executable, "-c", code, "solve", str(scene), "--csv", str(tmp_path / "out.csv")],
                         capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr
    assert "floor" in out.stdout and "NOT REACHED" not in out.stdout
    assert out.stderr.rstrip().endswith("ATEXIT")
    assert (tmp_path / "out.csv").read_text().count("\n") == 2
    bad = subprocess.run([sys.executable, "-m", "nishita_jax.cli", "solve", str(tmp_path / "missing.toml")],
                         capture_output=True, text=True, timeout=300, env=env)
    assert bad.returncode == 2 and "nishita-jax: error:" in bad.stderr


def _cloud(seed: int, n: int, flat: bool) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    if flat:  # a nearly flat cloud: slivers and near-coplanar facets
        p[: n // 2, 2] *= 1e-3
    return p


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(5, 40), flat=st.booleans())
def test_hull_planes_are_qhulls_facets(seed, n, flat):
    p = _cloud(seed, n, flat)
    qhull = ConvexHull(p).equations
    mine = hull_planes(p)
    # every qhull facet is one of the planes, and every plane a qhull facet
    assert np.abs(qhull[:, None, :] - mine[None]).max(axis=-1).min(axis=1).max() < 1e-8
    assert np.abs(mine[:, None, :] - qhull[None]).max(axis=-1).min(axis=1).max() < 1e-8


def test_hull_planes_of_a_flat_set_is_none():
    square = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0.5, 0.5, 0]], dtype=float)
    assert hull_planes(square) is None
    assert hull_planes(np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3]], dtype=float)) is None


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(5, 14))
def test_chebyshev_ball_and_corners_match_highs_and_qhull(seed, n):
    planes = ConvexHull(_cloud(seed, n, False)).equations
    assert len(planes) <= 24  # 2n - 4 facets at most: the sizes the brute force takes
    centre, radius = chebyshev_ball(planes)
    res = linprog([0, 0, 0, -1], A_ub=np.hstack([planes[:, :3], np.ones((len(planes), 1))]), b_ub=-planes[:, 3],
                  bounds=[(None, None)] * 3 + [(0, None)], method="highs")
    assert abs(radius - res.x[3]) < 1e-9
    assert np.all(planes[:, :3] @ centre + planes[:, 3] <= -radius + 1e-9)
    local = planes.copy()
    local[:, 3] += planes[:, :3] @ centre
    tris = halfspace_triangles(local)
    corners = HalfspaceIntersection(local, np.zeros(3)).intersections
    # the triangles close the same solid: its volume, as tetrahedra from the interior origin
    volume = np.abs(np.einsum("ij,ij->i", tris[:, 0], np.cross(tris[:, 1], tris[:, 2]))).sum() / 6.0
    assert abs(volume - ConvexHull(corners).volume) < 1e-9 * max(1.0, volume)


@pytest.mark.parametrize("block", [1 << 22, 97])
def test_neighbours_are_the_k_d_trees_pairs(block, monkeypatch):
    """The same pairs as scipy's k-d tree (and, for the near field's pairs, as all n^2 distances),
    whether the candidates come in one block or in many."""
    from nishita_jax import neighbours

    monkeypatch.setattr(neighbours, "_BLOCK_CANDIDATES", block)
    rng = np.random.default_rng(3)
    for n, m, r in [(800, 120, 0.6), (300, 300, 0.01), (200, 20, 9.0), (50, 50, 0.0)]:
        a = rng.random((n, 3)) * [6, 4, 2.8]
        b = rng.random((m, 3)) * [6, 4, 2.8]
        a[:3] = b[:3]  # coincident points: distance 0 is within every radius
        dm = cKDTree(a).sparse_distance_matrix(cKDTree(b), r, output_type="ndarray")
        order = np.lexsort((dm["j"], dm["i"]))
        i, j, d = pairs_between(a, b, r)
        assert np.array_equal(i, dm["i"][order]) and np.array_equal(j, dm["j"][order])
        assert np.allclose(d, dm["v"][order], rtol=1e-15, atol=0)
        pairs = cKDTree(a).query_pairs(r, output_type="ndarray")
        assert np.array_equal(pairs_within(a, r), pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))])
        size = (0.5 + rng.random(n)) * r / 3.0
        i, j = close_pairs(a, size, 3.0)
        d = np.linalg.norm(a[:, None] - a[None], axis=2)
        want = (d < 3.0 * np.maximum(size[:, None], size[None])) & ~np.eye(n, dtype=bool)
        got = np.zeros((n, n), bool)
        got[i, j] = True
        assert len(i) == want.sum() == close_pairs(a, size, 3.0, count_only=True) and np.array_equal(got, want)
        assert np.all(i[: len(i) // 2] < j[: len(i) // 2]) and np.array_equal(i[len(i) // 2:], j[: len(i) // 2])
    far = np.array([[0.0, 0.0, 0.0], [1e9, 0.0, 0.0], [1e-9, 0.0, 0.0]])  # a radius far below the spread
    assert pairs_within(far, 1e-8).tolist() == [[0, 2]]


def _profile_lines(stderr: str) -> dict[str, float]:
    body = stderr.split("nishita-jax: profile:\n", 1)[1]
    out = {}
    for line in body.splitlines():
        name, value = re.match(r"^\s+(.+?)\s+([0-9.]+) s", line).groups()
        out[name] = float(value)
    return out


def test_profile_prints_the_stages_the_json_holds(tmp_path, capsys):
    from nishita_jax.cli import main

    scene = tmp_path / "box.toml"
    scene.write_text(BOX + '\n[camera]\neye = [2.8, 0.2, 1.5]\ntarget = [1, 1.5, 0.5]\nwidth = 8\nheight = 6\nsamples = 1\n')
    assert main(["solve", str(scene), "--json", str(tmp_path / "s.json"), "--profile"]) == 0
    seconds = json.loads((tmp_path / "s.json").read_text())["seconds"]
    shown = _profile_lines(capsys.readouterr().err)
    # one clock: the profile is the JSON's seconds, stage by stage, and adds up to no more than the wall time
    assert {k: round(v, 3) for k, v in seconds.items() if k != "total"} == {k[len("solve "):]: v for k, v in shown.items() if k.startswith("solve ")}
    assert sum(v for k, v in shown.items() if k != "wall") <= shown["wall"] + 0.01
    assert main(["render", str(scene), "-o", str(tmp_path / "v.png"), "--profile"]) == 0
    shown = _profile_lines(capsys.readouterr().err)
    assert {"solve visibility", "solve form_factors", "render rays", "render direct", "render compose", "wall"} <= set(shown)


@pytest.mark.parametrize("where", ["blocked", "0"])
def test_compilation_cache_is_off_where_it_cannot_be_written(tmp_path, monkeypatch, where):
    import jax

    from nishita_jax import cli

    (tmp_path / "file").write_text("a file, not a folder")
    monkeypatch.setenv("NISHITA_JAX_CACHE", str(tmp_path / "file" / "jax") if where == "blocked" else "0")
    before = jax.config.jax_compilation_cache_dir
    cli._enable_compilation_cache()
    assert jax.config.jax_compilation_cache_dir == before


def test_compilation_cache_goes_where_the_variable_says(tmp_path, monkeypatch):
    import jax

    from nishita_jax import cli

    before = jax.config.jax_compilation_cache_dir
    monkeypatch.setenv("NISHITA_JAX_CACHE", str(tmp_path / "cache"))
    try:
        cli._enable_compilation_cache()
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "cache")
        assert (tmp_path / "cache").is_dir()
    finally:
        jax.config.update("jax_compilation_cache_dir", before)


def test_hull_planes_of_a_penumbra_volume_with_coplanar_points():
    # a desk under a quad source, stretched from each source corner as `volumes.shadow_volumes`
    # does: the tips of parallel edges are coplanar in fours and eights
    from nishita_jax.geometry import box_polyhedron

    desk = box_polyhedron([1.0, 0.6, 0.0], [2.0, 1.4, 0.7]).vertices
    quad = np.array([[1.2, 0.8, 2.5], [1.2, 1.2, 2.5], [1.8, 1.2, 2.5], [1.8, 0.8, 2.5]])
    tips = quad[:, None, :] + 3.0 * (desk[None] - quad[:, None, :])
    points = np.concatenate([desk, tips.reshape(-1, 3)])
    points = (points - points.mean(axis=0)) / np.abs(points - points.mean(axis=0)).max()
    qhull = ConvexHull(points).equations
    mine = hull_planes(points)
    assert np.abs(qhull[:, None, :] - mine[None]).max(axis=-1).min(axis=1).max() < 1e-9
    assert np.abs(mine[:, None, :] - qhull[None]).max(axis=-1).min(axis=1).max() < 1e-9
