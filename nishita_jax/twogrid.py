"""The error estimate's coarse solution on the final mesh's own geometry: a two-grid estimate.

`Result.target_error` compares the solution at width W with one at 2W.  That
one was a second `prepare` at twice the width (a second mesh, direct light,
visibility, form factors and gather): 1.5-1.8 s of a 4.6-4.7 s cold `solve`
of the computer room's readings, for a number that is only an estimate.
Here it comes from the final mesh, as the coarse grid of a vertex-centred
two-grid method does:

* the coarse nodes are the points at even grid indices of their face (and
  at its last row and column, so that both edges of a face keep a node),
  a grid of twice the width (`coarse_space`);
* P reads a coarse function at every point bilinearly from the coarse nodes
  about it, of its face and material (a missing one gives its weight to the
  others), and R is its area-weighted transpose, the full weighting: each
  coarse node the mean of the points that read it, R[C, p] = P[p, C] a_p /
  sum_q P[q, C] a_q;
* the coarse equation is E = E0 + (P R G) diag(rho) E: the light each point
  receives from the room is held at the resolution of 2W (its mean over a
  coarse node's reach, read back bilinearly), while the direct light and
  the geometry (the near field, the exact gather at the targets, the linear
  reconstruction beside a receiver) stay the final pass's.

So the coarse pass is the final pass's model with G wrapped
(`AggregatedFormFactors`): no new geometry, one product with the final G per
bounce.  The direct light is kept at W deliberately: restricting E0 too
doubled the estimate beside surfaces whose direct light falls to zero at an
edge (the full weighting mixes the brighter interior into the edge node),
where the true error does not grow.  Against the stored independent
references at the default widths (`nishita-jax bench accuracy`'s rooms),
the estimate covers the true error at 98-100 % of the points (the second
`prepare` at 2W: 95-100 %), with a median estimate 5-10 times the error
(6-11 times); with E0 restricted as well, 99-100 % at 7-14 times, and 11
times the error at open-plan's worst points.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._types import AnyArray, Array, Float, Int, NDArray
from .formfactor import AbstractFormFactors
from .mesh import Mesh

__all__ = ["AggregatedFormFactors", "CoarseSpace", "coarse_space", "aggregate"]


@dataclasses.dataclass(frozen=True, eq=False)
class CoarseSpace:
    """The coarse space of a mesh (module docstring) as (n, 4) stencils into its coarse nodes.

    index (n, 4): the coarse nodes about each point; prolong (n, 4): P, the bilinear weights
    with which the point reads them; restrict (n, 4): R's weights, R[C, p] = P[p, C] a_p /
    sum_q P[q, C] a_q (each coarse node the area-weighted mean of the points that read it, the
    full weighting of vertex-centred multigrid); nodes: their number.
    """

    index: Int[NDArray, "n 4"]
    prolong: Float[NDArray, "n 4"]
    restrict: Float[NDArray, "n 4"]
    nodes: int


def _axis(i: Int[NDArray, " n"], last: Int[NDArray, " n"]) -> tuple[Int[NDArray, "n 2"], Float[NDArray, "n 2"]]:
    """Along one grid axis: the coarse indices (even, and the last node) about each node i, and weights."""
    coarse = (i % 2 == 0) | (i == last)
    lo = np.where(coarse, i, i - 1)
    hi = np.where(coarse, i, i + 1)
    return np.stack([lo, hi], axis=1), np.where(coarse[:, None], [[1.0, 0.0]], [[0.5, 0.5]])


def coarse_space(mesh: Mesh) -> CoarseSpace:
    """The coarse nodes of a mesh and its (n, 4) stencils: the points of even grid indices (and of a
    face's last row and column), each point read bilinearly from those about it on its face and
    of its material.  A missing coarse node (not meshed, another material) gives its weight to
    the others; a point with none about it is a coarse node itself."""
    n = mesh.n
    face, material = mesh.face.astype(np.int64), mesh.material.astype(np.int64)
    i, j = mesh.node[:, 0].astype(np.int64), mesh.node[:, 1].astype(np.int64)
    nu = np.array([g.nu for g in mesh.faces], np.int64)[face] if n else np.zeros(0, np.int64)
    nv = np.array([g.nv for g in mesh.faces], np.int64)[face] if n else np.zeros(0, np.int64)
    mi, mj = int(i.max(initial=0)) + 2, int(j.max(initial=0)) + 2
    nm = int(material.max(initial=0)) + 1

    def code(a: NDArray, b: NDArray) -> NDArray:
        return ((face * nm + material) * mi + a) * mj + b

    own = code(i, j)
    order = np.argsort(own, kind="stable")
    keys = own[order]
    ci, wi = _axis(i, nu)
    cj, wj = _axis(j, nv)
    point = np.full((n, 4), -1, np.int64)
    prolong = np.zeros((n, 4))
    for k, (a, b) in enumerate(((0, 0), (1, 0), (0, 1), (1, 1))):
        c = code(ci[:, a], cj[:, b])
        at = np.minimum(np.searchsorted(keys, c), max(n - 1, 0))
        found = (keys[at] == c) & (wi[:, a] * wj[:, b] > 0.0) if n else np.zeros(0, bool)
        point[:, k] = np.where(found, order[at], -1)
        prolong[:, k] = np.where(found, wi[:, a] * wj[:, b], 0.0)
    orphan = prolong.sum(axis=1) == 0.0
    point[orphan, 0], prolong[orphan, 0] = np.flatnonzero(orphan), 1.0
    prolong /= prolong.sum(axis=1, keepdims=True)
    # the coarse nodes: the points some point reads (those at coarse indices, and the orphans)
    used = np.unique(point[point >= 0])
    number = np.full(n, -1, np.int64)
    number[used] = np.arange(len(used))
    index = np.where(point >= 0, number[np.maximum(point, 0)], 0)
    mass = prolong * mesh.area[:, None]
    total = np.bincount(index.ravel(), mass.ravel(), minlength=len(used))
    # a coarse node of zero area (a caller's mesh): its points alike
    reads = np.bincount(index.ravel(), (prolong > 0).ravel().astype(float), minlength=len(used))
    restrict = np.where(total[index] > 0.0, mass / np.where(total[index] > 0.0, total[index], 1.0),
                        (prolong > 0) / np.maximum(reads[index], 1.0))
    return CoarseSpace(index=index, prolong=prolong, restrict=restrict, nodes=len(used))


class AggregatedFormFactors(AbstractFormFactors):
    """P R G of an operator G (module docstring): its products are G's, restricted to the coarse
    nodes and read back at every point.  index, prolong, restrict from `coarse_space`."""

    inner: AbstractFormFactors
    index: Int[Array, "n 4"]
    prolong: Float[Array, "n 4"]
    restrict: Float[Array, "n 4"]
    nodes: int = eqx.field(static=True)

    @property
    def n(self) -> int:
        return self.inner.n

    @property
    def dtype(self) -> np.dtype:
        return self.inner.dtype

    @property
    def kind(self) -> str:
        return f"{self.inner.kind}, two-grid"

    @property
    def stats(self) -> dict[str, int | float | str]:
        return {**self.inner.stats, "coarse_nodes": self.nodes}

    def coarse(self, y: Float[AnyArray, " n"]) -> Float[Array, " n"]:
        """P R y."""
        c = jax.ops.segment_sum((self.restrict * y[:, None]).ravel(), self.index.ravel(), num_segments=self.nodes)
        return jnp.sum(self.prolong * c[self.index], axis=1)

    def matvec(self, x: Float[AnyArray, " n"]) -> Float[Array, " n"]:
        return self.coarse(self.inner.matvec(x))

    def rmatvec(self, y: Float[AnyArray, " n"]) -> Float[Array, " n"]:
        # (P R)^T = R^T P^T: the same stencils, the two weights' roles swapped
        y = jnp.asarray(y, self.dtype)
        c = jax.ops.segment_sum((self.prolong * y[:, None]).ravel(), self.index.ravel(), num_segments=self.nodes)
        return self.inner.rmatvec(jnp.sum(self.restrict * c[self.index], axis=1))

    def row_sums(self) -> Float[Array, " n"]:
        return self.coarse(self.inner.row_sums())


def aggregate(mesh: Mesh, operator: AbstractFormFactors) -> AggregatedFormFactors:
    """P R G of a mesh's operator: the coarse pass's G (the mesh's direct light, the targets'
    lookups and gather stay the final pass's)."""
    space = coarse_space(mesh)
    return AggregatedFormFactors(inner=operator, index=jnp.asarray(space.index, jnp.int32),
                                 prolong=jnp.asarray(space.prolong, operator.dtype),
                                 restrict=jnp.asarray(space.restrict, operator.dtype), nodes=space.nodes)
