"""The stored Mitsuba references and the accuracy suite's arithmetic (bench/references.py, bench/accuracy.py)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time

import numpy as np
import pytest

from helpers import unchecked

from nishita_jax.bench.accuracy import accuracy_figures, reference_values
from nishita_jax.bench.references import (
    REFERENCE_ROOMS,
    Reference,
    extend_reference,
    load_reference,
    make_reference,
    reference_path,
    reference_scene,
    scene_hash,
    with_direct,
    write_reference,
)
from nishita_jax.bench.measure import mitsuba_image_variant
from nishita_jax.bench.quadrature import direct_by_quadrature
from nishita_jax.bench.references import _mitsuba_version
from nishita_jax.errors import ArgumentError, UsageError
from nishita_jax.examples.builders import closed_room_scene
from nishita_jax.scenefile import loads_scene
from nishita_jax.sensors import scene_targets


def _synthetic(per_seed, names=("a", "b", "c")) -> Reference:
    return Reference("synthetic", tuple(names), np.asarray(per_seed, dtype=np.float64), tuple(range(len(per_seed))), 1000,
                     "0" * 64, "test", "scalar_rgb")


@pytest.mark.parametrize("name", REFERENCE_ROOMS)
def test_the_stored_reference_loads_and_matches_its_scene(name):
    ref = load_reference(name)  # refuses a stale one
    scene, dropped = reference_scene(name)
    assert ref.names == tuple(scene_targets(scene).names) and ref.dropped == dropped
    assert len(ref.seeds) >= 4 and len(set(ref.seeds)) == len(ref.seeds)
    assert ref.per_seed.shape == (len(ref.seeds), len(ref.names))
    assert np.all(ref.mean > 0) and np.all(ref.stderr > 0)
    # the stored summary is what the per-seed estimates give
    with open(reference_path(name)) as fh:
        d = json.load(fh)
    assert np.allclose(d["mean"], ref.mean, rtol=1e-12) and np.allclose(d["stderr"], ref.stderr, rtol=1e-12)
    assert d["paths_per_point"] == ref.spp_per_seed * len(ref.seeds)


def test_a_stale_reference_is_refused(tmp_path):
    name = REFERENCE_ROOMS[0]
    with open(reference_path(name)) as fh:
        d = json.load(fh)
    d["scene_hash"] = "f" * 64
    path = str(tmp_path / "stale.json")
    with open(path, "w") as fh:
        json.dump(d, fh)
    with pytest.raises(UsageError, match="stale"):
        load_reference(name, path=path)
    assert load_reference(name, path=path, check=False).scene_hash == "f" * 64
    with pytest.raises(UsageError, match="no stored reference for 'attic'"):
        load_reference("attic")


def test_the_scene_hash_sees_geometry_materials_and_sources():
    base = closed_room_scene()
    h = scene_hash(base)
    assert scene_hash(closed_room_scene()) == h
    assert scene_hash(closed_room_scene(size=(4.0, 3.0, 2.501))) != h
    assert scene_hash(closed_room_scene(rho=0.51)) != h
    assert scene_hash(closed_room_scene(intensity=501.0)) != h


def test_accuracy_arithmetic_against_hand_figures():
    ref = _synthetic([[1.0, 2.0, 4.0], [3.0, 2.0, 6.0]])
    assert np.allclose(ref.mean, [2.0, 2.0, 5.0]) and np.allclose(ref.stderr, [1.0, 0.0, 1.0])
    fig = accuracy_figures(np.array([2.2, 1.9, 5.0]), ref)
    assert fig["rms"] == pytest.approx(math.sqrt((0.1**2 + 0.05**2) / 3))
    assert fig["worst"] == pytest.approx(0.1) and fig["worst at"] == "a"
    assert fig["stderr rms"] == pytest.approx(math.sqrt((0.5**2 + 0.2**2) / 3))
    assert fig["resolved"] is False and fig["paths/point"] == 2000
    # a subset in another order picks the points by name
    sub = accuracy_figures(np.array([5.5, 1.0]), ref, names=["c", "a"])
    assert sub["rms"] == pytest.approx(math.sqrt((0.1**2 + 0.5**2) / 2)) and sub["worst"] == pytest.approx(-0.5)
    assert sub["worst at"] == "a"
    mean, se = reference_values(ref, ["b", "c"])
    assert np.allclose(mean, [2.0, 5.0]) and np.allclose(se, [0.0, 1.0])
    # the error estimate's coverage: |2.2 - 2| = 0.2 within 0.25, |1.9 - 2| = 0.1 not within 0.05, 5.0 exact
    assert fig["covered"] is None
    cov = accuracy_figures(np.array([2.2, 1.9, 5.0]), ref, error=np.array([0.25, 0.05, 0.0]))
    assert cov["covered"] == pytest.approx(2.0 / 3.0)
    with unchecked(), pytest.raises(ArgumentError, match="error estimates"):
        accuracy_figures(np.array([2.2, 1.9, 5.0]), ref, error=np.array([1.0, 1.0]))


def test_accuracy_refuses_what_it_cannot_score():
    ref = _synthetic([[1.0, 2.0, 4.0], [3.0, 2.0, 6.0]])
    with pytest.raises(ArgumentError):
        accuracy_figures(np.array([1.0, np.nan, 2.0]), ref)
    with pytest.raises(ArgumentError):
        accuracy_figures(np.array([1.0, 2.0]), ref)
    with pytest.raises(UsageError, match="no point named 'z'"):
        reference_values(ref, ["a", "z"])


def test_a_fresh_short_run_agrees_with_the_stored_reference(tmp_path):
    """Independent seeds (1000+) at a few hundred paths: within their joint standard error of the stored mean."""
    pytest.importorskip("mitsuba")
    stored = load_reference("closed-room")
    fresh = make_reference("closed-room", str(tmp_path), seeds=4, spp=512, first_seed=1000, direct=False)
    assert fresh.names == stored.names and fresh.seeds == (1000, 1001, 1002, 1003)
    z = (fresh.mean - stored.mean) / np.hypot(fresh.stderr, stored.stderr)
    assert np.all(np.isfinite(z)) and np.median(np.abs(z)) < 2.0
    # more seeds follow the last ones and keep the first estimates
    more = extend_reference(fresh, str(tmp_path), 6)
    assert more.seeds == (1000, 1001, 1002, 1003, 1004, 1005) and np.array_equal(more.per_seed[:4], fresh.per_seed)
    assert more.paths_per_point == 6 * 512 and extend_reference(more, str(tmp_path), 5) is more
    # and a reference written and read back is the same
    back = load_reference("closed-room", path=write_reference(more, str(tmp_path / "r.json")), check=False)
    assert np.array_equal(back.per_seed, more.per_seed) and back.seeds == more.seeds
    # a direct part: Mitsuba's total less its run at reflectance 0 plus the quadrature, which agree here
    # (a point source, no tube) within the short run's noise; it survives a round trip and an extension
    direct = with_direct(more, str(tmp_path), seeds=3, spp=256, samples=1024)
    assert direct.direct_per_seed.shape == (3, len(more.names)) and direct.direct_spp == 256
    d_mean = direct.direct_per_seed.mean(0)
    assert np.allclose(direct.mean, more.per_seed.mean(0) - d_mean + direct.direct_exact, rtol=1e-12)
    assert np.all(direct.stderr >= more.stderr)
    # (a point source's direct light is one shadow ray in Mitsuba: no noise; its card stands 1e-4 off the point)
    se = direct.direct_per_seed.std(0, ddof=1) / np.sqrt(3)
    assert np.all(direct.direct_exact > 0)
    assert np.all(np.abs(d_mean - direct.direct_exact) <= 3e-4 * direct.direct_exact + 4.0 * se)
    again = load_reference("closed-room", path=write_reference(direct, str(tmp_path / "d.json")), check=False)
    assert np.array_equal(again.direct_exact, direct.direct_exact) and np.array_equal(again.mean, direct.mean)
    assert again.direct_seconds == direct.direct_seconds > 0
    assert again.direct_variant == direct.direct_variant == mitsuba_image_variant()
    # a direct part made again replaces the first one's time, and reuses its quadrature
    redone = with_direct(direct, str(tmp_path), seeds=2, spp=256, keep_quadrature=True)
    assert redone.seconds == pytest.approx(more.seconds + redone.direct_seconds, rel=1e-12)
    assert np.array_equal(redone.direct_exact, direct.direct_exact) and redone.direct_per_seed.shape[0] == 2
    longer = extend_reference(direct, str(tmp_path), 7)
    assert np.array_equal(longer.direct_exact, direct.direct_exact) and len(longer.seeds) == 7


def test_an_extension_by_another_mitsuba_is_refused_before_it_runs(tmp_path):
    """Regression: the check came after the run (25 minutes of the computer room's seeds), on a
    machine whose Dr.Jit found no libLLVM and ran scalar_rgb beside a reference made in llvm_ad_rgb."""
    pytest.importorskip("mitsuba")
    stored = load_reference("closed-room")
    other = dataclasses.replace(stored, variant="no_such_variant")
    started = time.perf_counter()
    with pytest.raises(UsageError, match="cannot be pooled"):
        extend_reference(other, str(tmp_path), len(stored.seeds) + 1)
    assert time.perf_counter() - started < 5.0 and not os.listdir(tmp_path)
    moved = dataclasses.replace(stored, scene_hash="0" * len(stored.scene_hash), mitsuba=_mitsuba_version(),
                                variant=mitsuba_image_variant())
    with pytest.raises(UsageError, match="scene has changed"):
        extend_reference(moved, str(tmp_path), len(stored.seeds) + 1)


def test_a_broken_direct_part_is_refused(tmp_path):
    with open(reference_path("closed-room")) as fh:
        d = json.load(fh)
    d["direct_per_seed"] = [[1.0] * len(d["names"])]  # one seed: no standard error
    d["direct_exact"] = [1.0] * len(d["names"])
    path = str(tmp_path / "broken.json")
    with open(path, "w") as fh:
        json.dump(d, fh)
    with pytest.raises(UsageError, match="direct part"):
        load_reference("closed-room", path=path, check=False)


def test_the_references_quadrature_agrees_with_the_exact_direct_light():
    """The references' quadrature (point, tube and panel, shadowed by a box) is the exact direct light."""
    scene = loads_scene("""
[materials]
wall = 0.5
[room]
min = [0, 0, 0]
max = [4, 3, 2.5]
material = "wall"
[[solid]]
min = [1.0, 1.0, 0.0]
max = [1.6, 1.8, 0.9]
material = "wall"
[[light]]
type = "point"
position = [2.0, 1.5, 2.2]
intensity = 300
[[light]]
type = "linear"
start = [0.3, 0.5, 2.3]
end = [0.3, 2.5, 2.3]
intensity = 100
[[light]]
type = "area"
vertices = [[2.5, 1.0, 2.45], [2.5, 2.0, 2.45], [3.1, 2.0, 2.45], [3.1, 1.0, 2.45]]
luminance = 2000
[[sensor]]
name = "penumbra of the box"
position = [1.9, 1.9, 0.0]
normal = [0, 0, 1]
[[sensor]]
name = "the wall under the tube, seen along it"
position = [0.0, 2.8, 2.0]
normal = [1, 0, 0]
[[sensor]]
name = "the box's top"
position = [1.3, 1.4, 0.9]
normal = [0, 0, 1]
""")
    targets = scene_targets(scene)
    quad = direct_by_quadrature(scene, targets.points, targets.normals, samples=1 << 14)
    exact = _exact_direct(scene)
    np.testing.assert_allclose(quad, exact, rtol=2e-3)
    # the first point sees part of the tube past the box: without the box it would read more
    open_room = dataclasses.replace(scene, solids=())
    assert direct_by_quadrature(open_room, targets.points[:1], targets.normals[:1], samples=1 << 14)[0] > 1.03 * exact[0] > 0


def _exact_direct(scene):
    from nishita_jax.sensors import target_light

    return np.asarray(target_light(scene, read=True).direct.total)


def test_a_long_direct_run_is_stored_in_batches_of_seeds():
    from nishita_jax.bench.references import _batched

    runs = np.random.default_rng(3).random((128, 5))
    rows, per_row = _batched(runs)
    assert rows.shape == (16, 5) and per_row == 8
    assert np.allclose(rows.mean(0), runs.mean(0), rtol=1e-14)
    odd, one = _batched(runs[:30])
    assert odd.shape == (30, 5) and one == 1
