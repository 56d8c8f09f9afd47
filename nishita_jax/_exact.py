"""The exact float64 segment test against convex solids (`visibility`'s referee), and groups of solids.

A segment is blocked where it enters a solid shrunk by eta (Cyrus-Beck against its planes).
The solids are tried through their boxes, and through the boxes of groups of nearby solids
first, so that a query against a floor of hundreds of solids tests the few near it.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from ._types import Bool, Float, Int, NDArray
from .geometry import ConvexPolyhedron

__all__ = ["GROUP_SIZE", "SolidGroups", "exact_blocked", "padded_planes", "solid_groups"]

#: segments per batch of plane tests (bounds the temporaries)
_CHUNK = 1 << 16
#: (segment, box) tests at once
_EXACT_ENTRIES = 1 << 22
#: segments per solid from which the exact test loops over the solids instead of pairing them
#: (computer room, 14 solids: the loop wins from about 2,000 segments a call; open-plan, 31, from
#: about 5,000; a floor's 532 solids: the pairs, through the groups, at every size measured)
_LOOP_SEGMENTS = 100
#: solids per group (`solid_groups`): the exact test and the hierarchy's shaft test try the
#: groups' boxes first
GROUP_SIZE = 8


@dataclasses.dataclass(frozen=True, eq=False)
class SolidGroups:
    """The solids in groups of nearby ones, each group with the box of its members' boxes.

    A segment or shaft piece that misses a group's box misses every member's (a box test only
    gains from a smaller box), so queries against many solids test the groups first and the
    solids of the groups they meet: on a floor of 532 solids a segment meets a few desks.

    member (S,): the solids, group by group; start (G,): each group's first place in member;
    group (S,): each solid's group; bounds (G, 2, 3): the groups' boxes; table (G, size): each
    group's solids, -1 padded."""

    member: Int[NDArray, " S"]
    start: Int[NDArray, " G"]
    group: Int[NDArray, " S"]
    bounds: Float[NDArray, "G 2 3"]
    table: Int[NDArray, "G size"]


def solid_groups(bounds: Float[NDArray, "S 2 3"], size: int = GROUP_SIZE) -> SolidGroups:
    """Groups of at most `size` of the solids with these boxes: the boxes' centres halved at the median of their
    longer extent until each part is small enough (deterministic: ties by index)."""
    S = len(bounds)
    centre = bounds.mean(axis=1)
    parts, todo = [], ([np.arange(S)] if S else [])
    while todo:
        idx = todo.pop()
        if len(idx) <= size:
            parts.append(idx)
            continue
        c = centre[idx]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        idx = idx[np.lexsort((idx, c[:, axis]))]
        todo += [idx[len(idx) // 2:], idx[: len(idx) // 2]]
    parts.sort(key=lambda x: int(x.min()))
    member = np.concatenate(parts) if parts else np.zeros(0, np.int64)
    sizes = np.array([len(x) for x in parts], np.int64)
    group = np.zeros(S, np.int64)
    group[member] = np.repeat(np.arange(len(parts)), sizes)
    start = np.cumsum(sizes) - sizes
    box = bounds[member]
    outer = np.stack([np.minimum.reduceat(box[:, 0], start, axis=0), np.maximum.reduceat(box[:, 1], start, axis=0)], axis=1) \
        if S else np.zeros((0, 2, 3))
    table = np.full((len(parts), int(sizes.max(initial=0))), -1, np.int64)
    table[np.repeat(np.arange(len(parts)), sizes), np.arange(S) - np.repeat(start, sizes)] = member
    return SolidGroups(member=member, start=start, group=group, bounds=outer, table=table)


def padded_planes(polyhedra: Sequence[ConvexPolyhedron]) -> Float[NDArray, "P F 4"]:
    """Every solid's planes padded to one count with (0, 0, 0, -1) (`_blocked_by_padded_planes`)."""
    faces = max((len(p.planes) for p in polyhedra), default=0)
    out = np.tile(np.array([0.0, 0.0, 0.0, -1.0]), (len(polyhedra), faces, 1))
    for k, p in enumerate(polyhedra):
        out[k, : len(p.planes)] = p.planes
    return out


def exact_blocked(bounds: Float[NDArray, "P 2 3"], groups: SolidGroups, planes: Float[NDArray, "P F 4"], a: Float[NDArray, "N 3"],
                  b: Float[NDArray, "N 3"], eta: float) -> Bool[NDArray, " N"]:
    """The referee: a->b (already pulled in) against every solid whose box the segment's box meets
    (bounds, their `solid_groups`, their `padded_planes`).

    The (segment, solid) pairs are found for all solids at once, through the boxes of groups of
    nearby solids first (`solid_groups`), and tested together on the solids' planes padded to
    one count: a loop over the solids cost a few microseconds per solid per call, which on a
    floor of 532 solids was most of the hierarchical links' time."""
    blocked = np.zeros(len(a), dtype=bool)
    if len(a) == 0:
        return blocked
    faces = np.count_nonzero(np.any(planes[..., :3] != 0.0, axis=2), axis=1)  # the padding is at the end
    if len(a) >= _LOOP_SEGMENTS * len(bounds):
        # many segments, few solids: one pass per solid over contiguous arrays, skipping the
        # segments already blocked, costs less than gathering every (segment, solid) pair
        lo, hi = np.minimum(a, b).T.copy(), np.maximum(a, b).T.copy()  # axis by axis, contiguous
        for k in range(len(bounds)):
            meet = ~blocked
            for axis in range(3):
                meet &= (hi[axis] >= bounds[k, 0, axis]) & (lo[axis] <= bounds[k, 1, axis])
            live = np.flatnonzero(meet)
            for s in range(0, len(live), _CHUNK):
                idx = live[s : s + _CHUNK]
                blocked[idx] = _blocked_by_planes(a[idx], b[idx] - a[idx], planes[k, : faces[k]], eta)
        return blocked
    grouped = len(groups.start) < len(bounds)
    boxes = groups.bounds if grouped else bounds
    step = max(1, _EXACT_ENTRIES // max(1, len(boxes)))
    for s in range(0, len(a), step):
        aa, bb = a[s : s + step], b[s : s + step]
        lo, hi = np.minimum(aa, bb), np.maximum(aa, bb)
        seg, solid = np.nonzero(_boxes_meet(lo, hi, boxes))
        if grouped:
            member = groups.table[solid]
            valid = member >= 0
            seg, solid = np.repeat(seg, valid.sum(axis=1)), member[valid]
            box = bounds[solid]
            keep = np.all((hi[seg] >= box[:, 0]) & (lo[seg] <= box[:, 1]), axis=1)
            seg, solid = seg[keep], solid[keep]
        # by the solids' own face count: a box pays for 6 planes, not for the most any solid has
        count = faces[solid]
        for f in np.unique(count):
            these = np.flatnonzero(count == f)
            for t in range(0, len(these), _CHUNK):
                i, k = seg[these[t : t + _CHUNK]], solid[these[t : t + _CHUNK]]
                hit = _blocked_by_padded_planes(aa[i], bb[i] - aa[i], planes[k, :f], eta)
                blocked[s + i[hit]] = True
    return blocked


def _boxes_meet(lo: Float[NDArray, "n 3"], hi: Float[NDArray, "n 3"], bounds: Float[NDArray, "B 2 3"]) -> Bool[NDArray, "n B"]:
    """Which of the boxes each box [lo, hi] meets."""
    meet = np.ones((len(lo), len(bounds)), dtype=bool)
    for axis in range(3):
        meet &= (hi[:, axis, None] >= bounds[None, :, 0, axis]) & (lo[:, axis, None] <= bounds[None, :, 1, axis])
    return meet


def _blocked_by_planes(
    a: Float[NDArray, "N 3"], d: Float[NDArray, "N 3"], planes: Float[NDArray, "F 4"], eta: float
) -> Bool[NDArray, " N"]:
    """Does a + t d, 0 < t < 1, enter {F < -eta for every plane} of one solid? (Cyrus-Beck)"""
    # (F, N) layout: reductions over the short face axis run along contiguous rows
    num = -(planes[:, :3] @ a.T + (planes[:, 3] + eta)[:, None])
    return _clipped(num, planes[:, :3] @ d.T, axis=0)


def _blocked_by_padded_planes(
    a: Float[NDArray, "K 3"], d: Float[NDArray, "K 3"], planes: Float[NDArray, "K F 4"], eta: float
) -> Bool[NDArray, " K"]:
    """`_blocked_by_planes` with one solid per segment (its planes, k by k).

    The planes are padded with (0, 0, 0, -1): a plane every point is inside, parallel to every
    segment, which changes no verdict."""
    num = -(np.einsum("kfc,kc->kf", planes[..., :3], a) + (planes[..., 3] + eta))
    return _clipped(num, np.einsum("kfc,kc->kf", planes[..., :3], d), axis=1)


def _clipped(num: Float[NDArray, "..."], den: Float[NDArray, "..."], axis: int) -> Bool[NDArray, "..."]:
    """Whether some t in (0, 1) has t den < num on every plane (the planes along `axis`)."""
    pos = den > 0.0
    neg = den < 0.0
    t = num / np.where(pos | neg, den, 1.0)
    t_hi = np.min(np.where(pos, t, 1.0), axis=axis, initial=1.0)
    t_lo = np.max(np.where(neg, t, 0.0), axis=axis, initial=0.0)
    parallel_out = np.any(~(pos | neg) & (num <= 0.0), axis=axis)
    return (t_lo < t_hi) & ~parallel_out
