"""What `pipeline.prepare` reports about its stages, and the JSON every output is written as.

* `plain`: any statistics or summary as JSON values (dicts with string
  keys, lists, str, int, float, bool, None), NumPy scalars and arrays
  converted; a NaN or an infinity is refused (a bug: valid input never makes
  one) or, for the benchmark's records, written as null.  Every JSON the
  package writes goes through it.
* `Skipped`: the ``skipped`` entry of ``nishita-jax solve --json`` (and of
  `pipeline.Result.summary`): what each stage skipped or settled cheaply.
  Its JSON keys are written here, explicitly, so that renaming something
  inside a stage does not change the public JSON::

      "skipped": {
        "mesh":         the mesh's statistics (`mesh.build_mesh`: faces
                        meshed, dark and covered, nodes dropped, ...),
        "direct":       {"mesh": ..., "targets": ...}: direct light at the
                        mesh points and at the sensors and grid points
                        (`shadows.direct_illuminance`: points lit, in
                        umbra, in penumbra, skipped, the share settled by
                        shadow volumes),
        "visibility":   the shadow functions v_ij (`visibility`: pairs
                        tested, culled, blocked, the backend),
        "form_factors": the operator (`formfactor.make_operator`: kind,
                        near pairs, row sums, rows scaled),
        "targets":      {"interpolated": N, "gathered": N},
        "warm_start":   {"basis_vectors": N[, "why": ...]} (only when
                        prepared with warm_start=True)
      }

  Each stage's own entry is the dict of that stage's keys: its stats
  object's ``summary()``, or the dict a stage still keeps as its stats
  (`stage_summary` takes either).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Literal, Mapping, Protocol, Union, runtime_checkable

import numpy as np

from .errors import InternalError

__all__ = ["JSONValue", "plain", "HasSummary", "stage_summary", "TargetCounts", "WarmStartStats", "Skipped"]

if TYPE_CHECKING:
    JSONValue = Union[None, bool, int, float, str, list["JSONValue"], dict[str, "JSONValue"]]
else:
    # a run-time checker resolves "JSONValue" in the module of the function it
    # checks, not here: below the top level it sees plain lists and dicts
    JSONValue = Union[None, bool, int, float, str, list, dict]


def plain(x: object, *, nonfinite: Literal["refuse", "null"] = "refuse") -> JSONValue:
    """`x` as JSON values: mappings (keys as strings), lists and tuples, NumPy arrays and scalars.

    nonfinite: "refuse" raises `InternalError` at a NaN or an infinity (no
    output file may hold one); "null" writes None in its place.  Anything
    else that is not a JSON value is refused the same way.
    """
    if isinstance(x, Mapping):
        return {str(k): plain(v, nonfinite=nonfinite) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v, nonfinite=nonfinite) for v in x]
    if isinstance(x, np.ndarray):
        return plain(x.tolist(), nonfinite=nonfinite)
    if x is None or isinstance(x, str):
        return x
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        if math.isfinite(float(x)):
            return float(x)
        if nonfinite == "null":
            return None
        raise InternalError("a non-finite number was about to be written; this is a bug, please report it")
    raise InternalError(f"a {type(x).__name__} was about to be written as JSON; this is a bug, please report it")


@runtime_checkable
class HasSummary(Protocol):
    """A stage's typed statistics: its `summary` is the dict of the stage's JSON keys."""

    def summary(self) -> Mapping[str, object]: ...


def stage_summary(stats: Mapping[str, object] | HasSummary) -> dict[str, JSONValue]:
    """A stage's statistics as JSON values: its ``summary()``, or the stage's dict itself.

    The stages are getting typed statistics, each with a ``summary()`` of
    today's keys; a stage that still keeps a dict is taken as it is.
    """
    raw = stats if isinstance(stats, Mapping) else stats.summary()
    out = plain(raw)
    assert isinstance(out, dict)
    return out


@dataclasses.dataclass(frozen=True)
class TargetCounts:
    """Sensors and grid points read from the mesh by the bilinear lookup, and those gathered."""

    interpolated: int
    gathered: int

    def summary(self) -> dict[str, JSONValue]:
        return {"interpolated": int(self.interpolated), "gathered": int(self.gathered)}


@dataclasses.dataclass(frozen=True)
class WarmStartStats:
    """The warm start's basis: its number of vectors, and why there is none (`why`) when 0."""

    basis_vectors: int
    why: str | None = None

    def summary(self) -> dict[str, JSONValue]:
        out: dict[str, JSONValue] = {"basis_vectors": int(self.basis_vectors)}
        if self.why is not None:
            out["why"] = self.why
        return out


@dataclasses.dataclass(frozen=True)
class Skipped:
    """What each stage of `pipeline.prepare` skipped or settled cheaply (see the module docstring).

    mesh, direct_mesh, direct_targets, visibility, form_factors: each stage's
    own statistics, as `stage_summary` gives them (dicts of JSON values);
    targets: the lookup against the gather; warm_start: None unless prepared
    with ``warm_start=True``.
    """

    mesh: dict[str, JSONValue]
    direct_mesh: dict[str, JSONValue]
    direct_targets: dict[str, JSONValue]
    visibility: dict[str, JSONValue]
    form_factors: dict[str, JSONValue]
    targets: TargetCounts
    warm_start: WarmStartStats | None = None

    def summary(self) -> dict[str, JSONValue]:
        """The JSON ``skipped`` entry, keys as the module docstring lists them."""
        out: dict[str, JSONValue] = {
            "mesh": self.mesh,
            "direct": {"mesh": self.direct_mesh, "targets": self.direct_targets},
            "visibility": self.visibility,
            "form_factors": self.form_factors,
            "targets": self.targets.summary(),
        }
        if self.warm_start is not None:
            out["warm_start"] = self.warm_start.summary()
        return out
