"""The ``[mesh]``, ``[solve]`` and ``[fit]`` tables of a scene: frozen settings, each value
checked when built (``mesh.width: ...``), so that a scene made in Python is refused as a scene
file would be."""
from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from . import rules

__all__ = ["MeshSettings", "SolveSettings", "FitSettings", "LINKS", "MAX_BOUNCES", "METHODS"]


@dataclasses.dataclass(frozen=True)
class MeshSettings:
    """``[mesh]``; a width out of range is refused when built (``mesh.width: ...``)."""

    #: W of eq. (10) in metres; None: chosen by the program (`mesh.default_width`)
    width: float | None = None
    #: two-pass adaptive refinement (`nishita_jax.refine`), off by default: it is more accurate
    #: than the uniform default on the benchmark rooms but holds 1.3 times its nodes (README, "Accuracy")
    refine: bool = False
    #: which pairs of mesh points the interreflection links: "all" (the dense or tiled
    #: operator) or "hierarchical" (`nishita_jax.hierarchy`: far groups as one link)
    links: str = "all"

    def __post_init__(self) -> None:
        if self.width is not None:
            object.__setattr__(self, "width", rules.number(self.width, rules.at("mesh.width"), lo=0.0, lo_open=True))
        if self.refine is not False:
            object.__setattr__(self, "refine", rules.boolean(self.refine, rules.at("mesh.refine")))
        rules.one_of(self.links, LINKS, rules.at("mesh.links"))

    def to_dict(self) -> dict:
        """The ``[mesh]`` table with only what differs from the defaults."""
        out: dict = {} if self.width is None else {"width": self.width}
        if self.refine:
            out["refine"] = self.refine
        if self.links != "all":
            out["links"] = self.links
        return out


#: the values of ``[mesh] links``
LINKS = ("all", "hierarchical")

#: the most bounces a fixed K may ask for.
MAX_BOUNCES = 10_000
METHODS = ("series", "solve")


@dataclasses.dataclass(frozen=True)
class SolveSettings:
    """``[solve]``; a setting out of range is refused when built (``solve.tol: ...``)."""

    bounces: int | Literal["auto"] = "auto"
    tol: float = 1e-3
    method: Literal["series", "solve"] = "series"
    shadows: bool = True

    def __post_init__(self) -> None:
        if self.bounces != "auto":
            err = rules.at("solve.bounces")
            if isinstance(self.bounces, str):
                raise err(f"must be \"auto\" or an integer (got '{self.bounces}')")
            if isinstance(self.bounces, bool) or not isinstance(self.bounces, int | np.integer):
                raise err(f"must be \"auto\" or an integer, not {rules.kind(self.bounces)}")
            object.__setattr__(self, "bounces", rules.integer(self.bounces, err, lo=0, hi=MAX_BOUNCES))
        object.__setattr__(self, "tol", rules.number(self.tol, rules.at("solve.tol"), lo=0.0, hi=1.0, lo_open=True, hi_open=True))
        rules.one_of(self.method, METHODS, rules.at("solve.method"))
        object.__setattr__(self, "shadows", rules.boolean(self.shadows, rules.at("solve.shadows")))

    def to_dict(self) -> dict:
        """The ``[solve]`` table (shadows only when off)."""
        return {"bounces": self.bounces, "tol": self.tol, "method": self.method, **({} if self.shadows else {"shadows": False})}


@dataclasses.dataclass(frozen=True)
class FitSettings:
    free: tuple[str, ...] = ()
    light_scale: bool = False

    def to_dict(self) -> dict:
        """The ``[fit]`` table, empty when nothing is fitted."""
        return {"free": list(self.free), "light_scale": self.light_scale} if self.free or self.light_scale else {}
