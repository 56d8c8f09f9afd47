"""The furnished benchmark rooms: ``office-night``, ``office-day`` and ``open-plan``, built in code.

They hold what the shipped computer room lacks and real rooms have: desks
with knee spaces (a top slab on two side panels, a modesty panel raised off
the floor), an open bookshelf, a cabinet standing against a wall, a column
from floor to ceiling, thin partitions between desks, a wall-washer tube
close to a wall and a room larger than 10 m.  Their sensors sit in the
places that are hard for a mesh: the floor of a knee space, the underside of
a desk top, shelf boards, partition faces, cabinet tops, the wall beside a
tube, ceiling corners.  Every source is one that the peers model as
nishita-jax does (area, linear, point: Mitsuba 3 has no IES emitter), so
that an independent reference can be made for each (`nishita_jax.bench.references`).

``python -m nishita_jax.examples.rooms [--out FOLDER]`` writes the three
files again; the tests check that the shipped ones equal what this writes.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Sequence

import numpy as np

from ..errors import UsageError
from .builders import toml_value

__all__ = ["ROOM_NAMES", "floor_dict", "room_dict", "room_text", "main"]

#: the rooms this module builds, in the order they are written
ROOM_NAMES = ("office-night", "office-day", "open-plan", "office-uplit")

_OFFICE_SIZE = (6.0, 4.5, 2.8)
_OPEN_SIZE = (14.0, 9.0, 3.0)
_UPLIT_SIZE = (7.2, 5.4, 3.0)
_SLAB = 0.04  # desk top thickness
_PANEL = 0.03  # desk side panels, modesty panels and partitions
_TOP = 0.74  # desk top height


def _box(name: str, lo: Sequence[float], hi: Sequence[float], material: str) -> dict:
    return {"name": name, "min": [float(x) for x in lo], "max": [float(x) for x in hi], "material": material}


def _desk(name: str, x0: float, y0: float, x1: float, y1: float, modesty: bool) -> list[dict]:
    """A desk over [x0, x1] x [y0, y1]: top slab, two side panels, and a modesty panel at y1 raised 0.2 m."""
    below = _TOP - _SLAB
    parts = [_box(f"{name} top", (x0, y0, below), (x1, y1, _TOP), "desk"),
             _box(f"{name} left panel", (x0, y0, 0.0), (x0 + _PANEL, y1, below), "desk"),
             _box(f"{name} right panel", (x1 - _PANEL, y0, 0.0), (x1, y1, below), "desk")]
    if modesty:
        parts.append(_box(f"{name} modesty panel", (x0 + _PANEL, y1 - 0.05 - _PANEL, 0.2), (x1 - _PANEL, y1 - 0.05, below), "desk"))
    return parts


def _sensor(name: str, position: Sequence[float], normal: Sequence[float]) -> dict:
    return {"name": name, "position": [float(x) for x in position], "normal": [float(x) for x in normal]}


def _area(x0: float, y0: float, x1: float, y1: float, z: float, luminance: float) -> dict:
    """A horizontal panel emitting down (counter-clockwise seen from below)."""
    return {"type": "area", "vertices": [[x0, y0, z], [x0, y1, z], [x1, y1, z], [x1, y0, z]], "luminance": float(luminance)}


def _up(x0: float, y0: float, x1: float, y1: float, z: float, luminance: float) -> dict:
    """A horizontal panel emitting up, at the ceiling (counter-clockwise seen from above)."""
    return {"type": "area", "vertices": [[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], "luminance": float(luminance)}


def _ceiling_corners(size: Sequence[float], inset: float) -> list[dict]:
    sx, sy, sz = size
    return [_sensor(f"ceiling corner {tag}", (x, y, sz), (0, 0, -1))
            for tag, x, y in (("sw", inset, inset), ("se", sx - inset, inset), ("nw", inset, sy - inset), ("ne", sx - inset, sy - inset))]


def _office(day: bool) -> dict:  # long: the room is data, written out piece by piece
    sx, sy, sz = _OFFICE_SIZE
    solids = _desk("desk-1", 1.0, 0.8, 2.6, 1.6, True) + _desk("desk-2", 3.4, 0.8, 5.0, 1.6, True)
    # the open bookshelf against the north wall: two sides, a plinth, three shelves and a top board, no back
    bx0, bx1, by0 = 0.4, 1.6, sy - 0.35
    solids += [_box("shelf left side", (bx0, by0, 0.0), (bx0 + 0.02, sy, 2.0), "shelf"),
               _box("shelf right side", (bx1 - 0.02, by0, 0.0), (bx1, sy, 2.0), "shelf"),
               _box("shelf plinth", (bx0 + 0.02, by0, 0.0), (bx1 - 0.02, sy, 0.08), "shelf")]
    solids += [_box(f"shelf board {k}", (bx0 + 0.02, by0, z), (bx1 - 0.02, sy, z + 0.02), "shelf")
               for k, z in enumerate((0.5, 0.95, 1.4), start=1)]
    solids += [_box("shelf top", (bx0 + 0.02, by0, 1.98), (bx1 - 0.02, sy, 2.0), "shelf"),
               _box("cabinet", (sx - 0.5, 2.0, 0.0), (sx, 3.2, 1.1), "cabinet"),
               _box("column", (3.0, 3.0, 0.0), (3.3, 3.3, sz), "column")]
    lights = [_area(1.5, 0.9, 2.1, 1.5, 2.7, 2500.0), _area(3.9, 0.9, 4.5, 1.5, 2.7, 2500.0),
              {"type": "linear", "start": [0.4, 3.9, 2.6], "end": [1.6, 3.9, 2.6], "intensity": 150.0},
              {"type": "point", "position": [3.0, 2.3, 2.5], "intensity": 300.0},
              {"type": "point", "position": [4.8, 1.05, 1.25], "intensity": 60.0}]
    patches = [{"vertices": [[0.0, 0.6, 0.0], [0.0, 1.5, 0.0], [0.0, 1.5, 2.1], [0.0, 0.6, 2.1]], "material": "door"}]
    if day:
        window = [[1.0, 0.0, 0.9], [5.0, 0.0, 0.9], [5.0, 0.0, 2.2], [1.0, 0.0, 2.2]]
        patches.append({"vertices": window, "material": "glass"})
        # the window as a uniform area source emitting into the room (+y): counter-clockwise seen from inside
        lights.append({"type": "area", "vertices": [window[0], window[3], window[2], window[1]], "luminance": 1800.0})
    sensors = []
    for k, x0 in ((1, 1.0), (2, 3.4)):
        xc = x0 + 0.8
        sensors += [_sensor(f"desk-{k} top centre", (xc, 1.2, _TOP), (0, 0, 1)),
                    _sensor(f"desk-{k} top front edge", (x0 + 0.3, 0.85, _TOP), (0, 0, 1)),
                    _sensor(f"desk-{k} knee-space floor", (xc, 1.25, 0.0), (0, 0, 1)),
                    _sensor(f"desk-{k} knee-space floor by the panel", (x0 + 0.1, 1.0, 0.0), (0, 0, 1)),
                    _sensor(f"desk-{k} top underside", (xc, 1.1, _TOP - _SLAB), (0, 0, -1)),
                    _sensor(f"desk-{k} left panel inside", (x0 + _PANEL, 1.2, 0.35), (1, 0, 0)),
                    _sensor(f"desk-{k} modesty panel front", (xc, 1.6 - 0.05 - _PANEL, 0.45), (0, -1, 0))]
    sensors += [_sensor(f"shelf board {k} top", (1.0, sy - 0.2, z + 0.02), (0, 0, 1)) for k, z in enumerate((0.5, 0.95, 1.4), start=1)]
    sensors += [_sensor("shelf board 2 underside", (1.0, sy - 0.2, 0.95), (0, 0, -1)),
                _sensor("shelf plinth top", (1.0, sy - 0.2, 0.08), (0, 0, 1)),
                _sensor("shelf top board", (1.0, sy - 0.2, 2.0), (0, 0, 1)),
                _sensor("shelf right side outside", (bx1, sy - 0.2, 1.0), (1, 0, 0)),
                _sensor("cabinet top", (sx - 0.25, 2.6, 1.1), (0, 0, 1)),
                _sensor("cabinet front", (sx - 0.5, 2.6, 0.6), (-1, 0, 0)),
                _sensor("floor by the cabinet", (sx - 0.6, 2.6, 0.0), (0, 0, 1))]
    sensors += [_sensor(f"column {tag}", p, n) for tag, p, n in
                (("south face", (3.15, 3.0, 1.5), (0, -1, 0)), ("north face", (3.15, 3.3, 1.5), (0, 1, 0)),
                 ("west face", (3.0, 3.15, 1.5), (-1, 0, 0)), ("east face", (3.3, 3.15, 1.5), (1, 0, 0)),
                 ("foot, floor", (3.05, 2.95, 0.0), (0, 0, 1)), ("head, ceiling", (3.35, 3.15, sz), (0, 0, -1)))]
    sensors += [_sensor("north wall above the shelf, near the tube", (1.0, sy, 2.4), (0, -1, 0)),
                _sensor("ceiling above the tube", (1.0, 3.9, sz), (0, 0, -1)),
                _sensor("west wall 1.5 m", (0.0, 2.6, 1.5), (1, 0, 0)),
                _sensor("east wall 1.8 m", (sx, 1.0, 1.8), (-1, 0, 0)),
                _sensor("south wall beside the window", (5.5, 0.0, 1.2), (0, 1, 0)),
                _sensor("ceiling centre", (3.0, 2.25, sz), (0, 0, -1)),
                _sensor("floor centre", (2.9, 2.4, 0.0), (0, 0, 1)),
                _sensor("floor, north-east corner", (sx - 0.1, sy - 0.1, 0.0), (0, 0, 1))]
    sensors += _ceiling_corners(_OFFICE_SIZE, 0.1)
    grid = {"name": "workplane", "origin": [0.6, 0.45, 0.8], "u": [4.6, 0.0, 0.0], "v": [0.0, 2.7, 0.0], "nu": 6, "nv": 4}
    materials = {"wall": 0.6, "floor": 0.25, "ceiling": 0.8, "desk": 0.45, "shelf": 0.4, "cabinet": 0.35, "column": 0.5, "door": 0.3}
    if day:
        materials["glass"] = 0.1
    return {"name": f"office ({'day' if day else 'night'})", "materials": materials,
            "room": {"min": [0.0, 0.0, 0.0], "max": list(_OFFICE_SIZE), "material": "wall", "faces": {"z-": "floor", "z+": "ceiling"}},
            "patch": patches, "solid": solids, "light": lights, "sensor": sensors, "grid": [grid]}


def _open_plan() -> dict:  # long: the room is data, written out piece by piece
    sx, sy, sz = _OPEN_SIZE
    solids, sensors = [], []
    for c, x0 in ((1, 2.0), (2, 7.0)):
        # two desks side by side in each of two rows, back to back across a partition
        for r, (y0, y1, facing) in enumerate(((3.0, 3.8, -1), (3.83, 4.63, 1)), start=1):
            for d, dx in ((1, 0.0), (2, 1.7)):
                solids += _desk(f"desk-{c}{r}{d}", x0 + dx, y0, x0 + dx + 1.6, y1, False)
        solids.append(_box(f"partition-{c}", (x0, 3.8, 0.0), (x0 + 3.3, 3.83, 1.35), "partition"))
        xm = x0 + 0.8
        sensors += [_sensor(f"desk-{c}11 top", (xm, 3.3, _TOP), (0, 0, 1)),
                    _sensor(f"desk-{c}22 top", (xm + 1.7, 4.3, _TOP), (0, 0, 1)),
                    _sensor(f"desk-{c}11 knee-space floor", (xm, 3.5, 0.0), (0, 0, 1)),
                    _sensor(f"desk-{c}21 top underside", (xm, 4.2, _TOP - _SLAB), (0, 0, -1)),
                    _sensor(f"partition-{c} south face above the desk", (xm + 1.7, 3.8, 0.85), (0, -1, 0)),
                    _sensor(f"partition-{c} north face 1.1 m", (xm, 3.83, 1.1), (0, 1, 0)),
                    _sensor(f"partition-{c} top", (x0 + 1.65, 3.815, 1.35), (0, 0, 1))]
    solids += [_box("screen", (11.5, 1.0, 0.0), (11.53, 4.0, 1.6), "partition"),
               _box("cabinet-1", (2.0, sy - 0.5, 0.0), (3.2, sy, 1.2), "cabinet"),
               _box("cabinet-2", (6.0, sy - 0.5, 0.0), (7.2, sy, 1.2), "cabinet"),
               _box("cabinet-3", (sx - 0.5, 5.0, 0.0), (sx, 6.2, 2.0), "cabinet"),
               _box("column", (6.2, 6.0, 0.0), (6.6, 6.4, sz), "column")]
    lights = [_area(x - 0.3, y - 0.3, x + 0.3, y + 0.3, sz - 0.05, 2500.0)
              for x, y in ((3.6, 2.4), (3.6, 5.3), (8.6, 2.4), (8.6, 5.3), (12.5, 2.5), (12.5, 7.0))]
    lights += [{"type": "linear", "start": [0.25, 1.0, 2.8], "end": [0.25, 8.0, 2.8], "intensity": 120.0},  # the wall-washer
               {"type": "linear", "start": [2.0, 7.0, 2.6], "end": [5.3, 7.0, 2.6], "intensity": 150.0},
               {"type": "linear", "start": [7.0, 7.0, 2.6], "end": [10.3, 7.0, 2.6], "intensity": 150.0},
               {"type": "linear", "start": [6.0, 1.0, 2.7], "end": [6.0, 5.5, 2.7], "intensity": 100.0},
               {"type": "point", "position": [11.0, 7.5, 2.4], "intensity": 400.0},
               {"type": "point", "position": [1.5, 1.0, 2.2], "intensity": 250.0}]
    sensors += [_sensor("screen west face", (11.5, 2.5, 1.0), (-1, 0, 0)), _sensor("screen east face", (11.53, 2.5, 1.0), (1, 0, 0)),
                _sensor("cabinet-1 top", (2.6, sy - 0.25, 1.2), (0, 0, 1)), _sensor("cabinet-2 top", (6.6, sy - 0.25, 1.2), (0, 0, 1)),
                _sensor("cabinet-3 top", (sx - 0.25, 5.6, 2.0), (0, 0, 1)), _sensor("cabinet-1 front", (2.6, sy - 0.5, 0.6), (0, -1, 0)),
                _sensor("cabinet-3 front", (sx - 0.5, 5.6, 1.0), (-1, 0, 0)),
                _sensor("column south face", (6.4, 6.0, 1.5), (0, -1, 0)), _sensor("column west face", (6.2, 6.2, 1.5), (-1, 0, 0)),
                _sensor("column east face", (6.6, 6.2, 1.5), (1, 0, 0)), _sensor("column north face", (6.4, 6.4, 1.5), (0, 1, 0)),
                _sensor("west wall by the tube 2.5 m", (0.0, 4.5, 2.5), (1, 0, 0)),
                _sensor("west wall by the tube 1.5 m", (0.0, 4.5, 1.5), (1, 0, 0)),
                _sensor("west wall by the tube 0.5 m", (0.0, 4.5, 0.5), (1, 0, 0)),
                _sensor("west wall near the tube's end", (0.0, 8.3, 2.0), (1, 0, 0)),
                _sensor("ceiling above the wall-washer", (0.25, 4.5, sz), (0, 0, -1)),
                _sensor("north wall 1.5 m", (4.5, sy, 1.5), (0, -1, 0)), _sensor("east wall 1.5 m", (sx, 3.0, 1.5), (-1, 0, 0)),
                _sensor("south wall 1.5 m", (9.0, 0.0, 1.5), (0, 1, 0)),
                _sensor("floor centre", (6.8, 5.2, 0.0), (0, 0, 1)), _sensor("floor by the screen", (11.7, 2.5, 0.0), (0, 0, 1)),
                _sensor("floor south-east", (13.0, 1.0, 0.0), (0, 0, 1)), _sensor("floor north-west", (1.0, 8.0, 0.0), (0, 0, 1)),
                _sensor("ceiling centre", (7.0, 4.5, sz), (0, 0, -1))]
    sensors += _ceiling_corners(_OPEN_SIZE, 0.15)
    grid = {"name": "workplane", "origin": [0.7, 0.6, 0.8], "u": [12.6, 0.0, 0.0], "v": [0.0, 7.5, 0.0], "nu": 10, "nv": 6}
    materials = {"wall": 0.6, "floor": 0.2, "ceiling": 0.8, "desk": 0.45, "partition": 0.5, "cabinet": 0.35, "column": 0.5}
    return {"name": "open-plan office", "materials": materials,
            "room": {"min": [0.0, 0.0, 0.0], "max": list(_OPEN_SIZE), "material": "wall", "faces": {"z-": "floor", "z+": "ceiling"}},
            "solid": solids, "light": lights, "sensor": sensors, "grid": [grid]}


#: the whole floor of issue 15 (not shipped as a file: its scale is the point, `floor_dict`)
_FLOOR_SIZE = (50.0, 40.0, 3.0)


def floor_dict() -> dict:
    """A 2,000 m^2 open-plan floor, 50 m x 40 m x 3 m: 40 clusters of four desks back to back across a
    partition (160 desks, knee spaces as in open-plan), two cores of 6 m x 8 m (lifts, stairs), ten
    columns, and ceiling panels on a 4 m grid (120).  For the scale measurements of issue 15
    (benchmarks/bench_hierarchy.py floor WIDTH); its sensors are a few of each kind of place."""
    sx, sy, sz = _FLOOR_SIZE
    solids, sensors = [], []
    cores = ((10.0, 16.0, 16.0, 24.0), (34.0, 40.0, 16.0, 24.0))
    for k, (x0, x1, y0, y1) in enumerate(cores, start=1):
        solids.append(_box(f"core-{k}", (x0, y0, 0.0), (x1, y1, sz), "column"))
    for x in (5.0, 21.0, 29.0, 45.0):  # off the panels' 4 m grid
        for y in (10.0, 30.0):
            solids.append(_box(f"column-{x:g}-{y:g}", (x - 0.25, y - 0.25, 0.0), (x + 0.25, y + 0.25, sz), "column"))
    solids += [_box("column-25-20a", (24.75, 19.75, 0.0), (25.25, 20.25, sz), "column"),
               _box("column-25-20b", (2.75, 19.75, 0.0), (3.25, 20.25, sz), "column")]
    for r, y0 in enumerate((3.0, 6.5, 25.5, 32.0, 35.5), start=1):
        for c, x0 in enumerate((1.5, 7.5, 13.5, 19.5, 26.5, 32.5, 38.5, 44.5), start=1):
            for row, (ya, yb) in enumerate(((y0, y0 + 0.8), (y0 + 0.83, y0 + 1.63)), start=1):
                for d, dx in ((1, 0.0), (2, 1.7)):
                    solids += _desk(f"desk-{r}{c}{row}{d}", x0 + dx, ya, x0 + dx + 1.6, yb, False)
            solids.append(_box(f"partition-{r}{c}", (x0, y0 + 0.8, 0.0), (x0 + 3.3, y0 + 0.83, 1.35), "partition"))
            if c in (1, 5):
                sensors += [_sensor(f"desk-{r}{c}11 top", (x0 + 0.8, y0 + 0.3, _TOP), (0, 0, 1)),
                            _sensor(f"desk-{r}{c}11 knee-space floor", (x0 + 0.8, y0 + 0.5, 0.0), (0, 0, 1)),
                            _sensor(f"partition-{r}{c} south face", (x0 + 2.5, y0 + 0.8, 0.85), (0, -1, 0))]
    lights = [_area(x - 0.3, y - 0.3, x + 0.3, y + 0.3, sz - 0.05, 2500.0)
              for x in np.arange(2.0, sx, 4.0) for y in np.arange(2.0, sy, 4.0)
              if not any(a - 0.5 < x < b + 0.5 and c - 0.5 < y < e + 0.5 for a, b, c, e in cores)]
    sensors += [_sensor("core-1 west face", (10.0, 20.0, 1.5), (-1, 0, 0)), _sensor("core-2 east face", (40.0, 20.0, 1.5), (1, 0, 0)),
                _sensor("floor centre", (25.0, 15.0, 0.0), (0, 0, 1)), _sensor("ceiling centre", (25.0, 17.0, sz), (0, 0, -1)),  # off the column at 25, 20 (its top covers the ceiling: 0 lux)
                _sensor("south wall 1.5 m", (25.0, 0.0, 1.5), (0, 1, 0)), _sensor("west wall 1.5 m", (0.0, 20.0, 1.5), (1, 0, 0))]
    sensors += _ceiling_corners(_FLOOR_SIZE, 0.15)
    materials = {"wall": 0.6, "floor": 0.2, "ceiling": 0.8, "desk": 0.45, "partition": 0.5, "column": 0.5}
    return {"name": "open-plan floor, 2 000 m2", "materials": materials,
            "room": {"min": [0.0, 0.0, 0.0], "max": list(_FLOOR_SIZE), "material": "wall", "faces": {"z-": "floor", "z+": "ceiling"}},
            "solid": solids, "light": [dict(l, vertices=[[float(v) for v in p] for p in l["vertices"]]) for l in lights], "sensor": sensors}


def _uplit() -> dict:  # long: the room is data, written out piece by piece
    """An office lit mostly by its ceiling: pendants that light up and down, a wall uplighter, a cove."""
    sx, sy, sz = _UPLIT_SIZE
    solids = _desk("desk-1", 1.6, 1.0, 3.2, 1.8, True) + _desk("desk-2", 4.0, 1.0, 5.6, 1.8, True)
    solids += [_box("cabinet", (sx - 0.45, 3.0, 0.0), (sx, 4.6, 2.6), "cabinet"),  # 0.4 m under the ceiling
               _box("column", (3.4, 3.6, 0.0), (3.75, 3.95, sz), "column")]
    lights = []
    for x in (2.4, 4.8):
        # each pendant 0.7 m under the ceiling: a panel down, and one up whose spot on the ceiling is the
        # brightest thing in the room
        lights += [_area(x - 0.6, 1.25, x + 0.6, 1.55, 2.3, 1200.0), _up(x - 0.6, 1.25, x + 0.6, 1.55, 2.32, 3000.0)]
    lights += [_up(0.05, 2.5, 0.25, 3.1, 1.9, 4000.0),  # the wall uplighter, 5 cm off the west wall
               {"type": "linear", "start": [0.5, sy - 0.15, sz - 0.15], "end": [6.2, sy - 0.15, sz - 0.15], "intensity": 80.0}]
    sensors = []
    for k, x0 in ((1, 1.6), (2, 4.0)):
        xc = x0 + 0.8
        sensors += [_sensor(f"desk-{k} top centre", (xc, 1.4, _TOP), (0, 0, 1)),
                    _sensor(f"desk-{k} top front edge", (x0 + 0.3, 1.05, _TOP), (0, 0, 1)),
                    _sensor(f"desk-{k} knee-space floor", (xc, 1.45, 0.0), (0, 0, 1)),
                    _sensor(f"desk-{k} top underside", (xc, 1.3, _TOP - _SLAB), (0, 0, -1)),
                    _sensor(f"ceiling above pendant {k}", (xc, 1.4, sz), (0, 0, -1)),
                    _sensor(f"ceiling beside pendant {k}", (xc, 2.4, sz), (0, 0, -1))]
    sensors += [_sensor("ceiling between the pendants", (3.6, 1.4, sz), (0, 0, -1)),
                _sensor("ceiling above the uplighter", (0.15, 2.8, sz), (0, 0, -1)),
                _sensor("ceiling 0.6 m from the uplighter", (0.75, 2.8, sz), (0, 0, -1)),
                _sensor("west wall above the uplighter", (0.0, 2.8, 2.4), (1, 0, 0)),
                _sensor("west wall below the uplighter", (0.0, 2.8, 1.5), (1, 0, 0)),
                _sensor("west wall beside the uplighter", (0.0, 3.6, 2.0), (1, 0, 0)),
                _sensor("ceiling over the cove", (3.6, sy - 0.1, sz), (0, 0, -1)),
                _sensor("north wall under the cove", (3.6, sy, 2.4), (0, -1, 0)),
                _sensor("north wall 1.2 m", (1.0, sy, 1.2), (0, -1, 0)),
                _sensor("cabinet top", (sx - 0.2, 3.8, 2.6), (0, 0, 1)),
                _sensor("ceiling over the cabinet", (sx - 0.2, 3.8, sz), (0, 0, -1)),
                _sensor("east wall over the cabinet", (sx, 3.8, 2.8), (-1, 0, 0)),
                _sensor("cabinet front", (sx - 0.45, 3.8, 1.3), (-1, 0, 0)),
                _sensor("floor by the cabinet", (sx - 0.6, 3.8, 0.0), (0, 0, 1)),
                _sensor("south wall 1.5 m", (3.6, 0.0, 1.5), (0, 1, 0)),
                _sensor("east wall 1.5 m", (sx, 1.5, 1.5), (-1, 0, 0)),
                _sensor("ceiling centre", (3.0, 3.0, sz), (0, 0, -1)),
                _sensor("floor centre", (3.0, 3.0, 0.0), (0, 0, 1)),
                _sensor("floor, south-west corner", (0.1, 0.1, 0.0), (0, 0, 1))]
    sensors += [_sensor(f"column {tag}", p, n) for tag, p, n in
                (("south face", (3.575, 3.6, 1.5), (0, -1, 0)), ("east face", (3.75, 3.775, 1.5), (1, 0, 0)),
                 ("head, ceiling", (3.8, 3.775, sz), (0, 0, -1)))]
    sensors += _ceiling_corners(_UPLIT_SIZE, 0.15)
    grid = {"name": "workplane", "origin": [0.6, 0.5, 0.8], "u": [6.0, 0.0, 0.0], "v": [0.0, 4.4, 0.0], "nu": 6, "nv": 4}
    materials = {"wall": 0.6, "floor": 0.25, "ceiling": 0.85, "desk": 0.45, "cabinet": 0.5, "column": 0.55}
    return {"name": "uplit office", "materials": materials,
            "room": {"min": [0.0, 0.0, 0.0], "max": list(_UPLIT_SIZE), "material": "wall", "faces": {"z-": "floor", "z+": "ceiling"}},
            "solid": solids, "light": lights, "sensor": sensors, "grid": [grid]}


_HEADERS = {
    "office-night": ("A furnished office, 6 m x 4.5 m x 2.8 m, at night: two desks with knee spaces (a top slab",
                     "on two side panels and a raised modesty panel), an open bookshelf against the north wall,",
                     "a cabinet against the east wall and a column from floor to ceiling.  Two ceiling panels,",
                     "a tube over the shelf and two point sources.  A benchmark room (nishita_jax/examples/rooms.py",
                     "writes this file): its sensors are in the places that are hard for a mesh."),
    "office-day": ("The office of office-night.toml by day: the same room, sources and sensors, plus a window",
                   "in the south wall, taken as a uniform area source (sky luminance).  A benchmark room",
                   "(nishita_jax/examples/rooms.py writes this file)."),
    "open-plan": ("An open-plan office, 14 m x 9 m x 3 m: two clusters of four desks back to back across thin",
                  "partitions, a free-standing screen, three cabinets against the walls and a column.  Twelve",
                  "sources of three kinds: six ceiling panels, four tubes (one a wall-washer 0.25 m from the",
                  "west wall) and two point sources.  A benchmark room (nishita_jax/examples/rooms.py writes",
                  "this file): its sensors are in the places that are hard for a mesh."),
    "office-uplit": ("An office, 7.2 m x 5.4 m x 3 m, lit mostly by its ceiling: two pendants 0.7 m under it that",
                     "light both down and up, a wall uplighter 5 cm off the west wall and a cove tube along the",
                     "north wall; two desks with knee spaces, a tall cabinet 0.4 m under the ceiling and a column.",
                     "The spots on the ceiling are ten times the room's light.  A benchmark room",
                     "(nishita_jax/examples/rooms.py writes this file)."),
}


def room_dict(name: str) -> dict:
    """The scene dict of the benchmark room `name` (one of `ROOM_NAMES`); `UsageError` for another."""
    if name == "office-night":
        return _office(day=False)
    if name == "office-day":
        return _office(day=True)
    if name == "open-plan":
        return _open_plan()
    if name == "office-uplit":
        return _uplit()
    raise UsageError(f"no benchmark room '{name}' (available: {', '.join(ROOM_NAMES)})")


def room_text(name: str) -> str:
    """The scene file text of the benchmark room `name`: a header comment, then its tables."""
    d = room_dict(name)
    lines = [f"name = {toml_value(d['name'])}"] + [f"# {line}" for line in _HEADERS[name]]
    for key in ("materials", "room"):
        lines += ["", f"[{key}]"] + [f"{k} = {toml_value(v)}" if "-" not in k else f'"{k}" = {toml_value(v)}' for k, v in d[key].items()]
    for key in ("patch", "solid", "light", "sensor", "grid"):
        for item in d.get(key, []):
            lines += ["", f"[[{key}]]"] + [f"{k} = {toml_value(v)}" for k, v in item.items()]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m nishita_jax.examples.rooms [--out FOLDER]``: write the benchmark rooms' files."""
    parser = argparse.ArgumentParser(prog="python -m nishita_jax.examples.rooms", description="write the benchmark rooms' scene files")
    parser.add_argument("--out", default=os.path.dirname(os.path.abspath(__file__)), help="the folder (default: the package's)")
    args = parser.parse_args(argv)
    for name in ROOM_NAMES:
        path = os.path.join(args.out, f"{name}.toml")
        with open(path, "w") as fh:
            fh.write(room_text(name))
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
