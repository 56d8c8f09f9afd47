"""Independent references: Mitsuba 3 path tracing of every benchmark room that has no closed form.

nishita-jax never votes in its own reference.  Each room's reference is the
mean over several independent seeds of Mitsuba 3's path tracer (the
``path`` integrator, unbounded depth with Russian roulette, null-BSDF
sources: they neither block nor reflect, as the contract says; see
`nishita_jax.export`), at every sensor and grid point, with its standard
error (the spread of the per-seed estimates over sqrt(seeds)).  It is made
on the room's `peer_compatible` copy (sources lying on a face moved 1e-4 of
the scene off it, black behind), which is the scene the accuracy suite
solves too.

A reference is stored in the package, ``examples/references/NAME.json``,
with the per-seed estimates, the paths per point, the seeds, Mitsuba's
version and variant, and a hash of the exported Mitsuba scene (geometry,
materials and sources as the peer is given them): `load_reference` refuses
a reference whose scene has changed since.  ``nishita-jax bench references``
checks and summarises them; ``--regenerate`` makes them again (long: about
10 minutes a room on two cores), ``--extend --seeds N`` adds seeds to a
stored one up to N.

Each seed's run renders ``spp`` paths per point (2^18 by default) and the
seeds are averaged here in float64: Mitsuba sums a pixel's samples in
float32, which reads 0.4 % high at 2^20 samples in one pixel (the peers
suite measured it on the integrating sphere).
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import os
import tempfile
from importlib import resources
from typing import Sequence

import numpy as np

from .._types import Float, NDArray
from ..errors import UsageError
from ..examples import load_example
from ..examples.builders import peer_compatible
from ..export import export_mitsuba
from ..scene import Scene
from ..sensors import scene_targets
from .measure import llvm_env, mitsuba_image_variant, spawn

__all__ = ["REFERENCE_ROOMS", "SPP_PER_SEED", "SEEDS", "Reference", "reference_scene", "scene_hash", "reference_path",
           "load_reference", "make_reference", "extend_reference", "write_reference", "relative_stderr", "summary_row", "suite_references"]

#: the rooms without a closed form that get a stored reference
REFERENCE_ROOMS = ("office-night", "office-day", "open-plan", "office-uplit", "computer-room", "computer-room-day", "closed-room")
#: paths per point in one seed's run (see the module docstring for why not more)
SPP_PER_SEED = 2**18
#: seeds per reference by default: 16 x 2^18 = 2^22 paths per point
SEEDS = 16


@dataclasses.dataclass(frozen=True)
class Reference:
    """A stored reference: per-point mean and standard error of independent Mitsuba runs, and how it was made."""

    room: str
    names: tuple[str, ...]
    per_seed: Float[NDArray, "S T"]
    seeds: tuple[int, ...]
    spp_per_seed: int
    scene_hash: str
    mitsuba: str
    variant: str
    dropped: tuple[str, ...] = ()
    seconds: float | None = None
    made: str | None = None

    @property
    def mean(self) -> Float[NDArray, " T"]:
        return np.mean(self.per_seed, axis=0)

    @property
    def stderr(self) -> Float[NDArray, " T"]:
        """Standard error of the mean over seeds (lux)."""
        return np.std(self.per_seed, axis=0, ddof=1) / np.sqrt(len(self.seeds))

    @property
    def paths_per_point(self) -> int:
        return int(self.spp_per_seed * len(self.seeds))

    def to_json(self) -> dict:
        return {"room": self.room, "scene_hash": self.scene_hash, "mitsuba": self.mitsuba, "variant": self.variant,
                "spp_per_seed": self.spp_per_seed, "seeds": list(self.seeds), "paths_per_point": self.paths_per_point,
                "dropped": list(self.dropped), "seconds": self.seconds, "made": self.made, "names": list(self.names),
                "mean": self.mean.tolist(), "stderr": self.stderr.tolist(), "per_seed": np.asarray(self.per_seed).tolist()}

    @classmethod
    def from_json(cls, d: dict) -> "Reference":
        per_seed = np.asarray(d["per_seed"], dtype=np.float64)
        if per_seed.shape != (len(d["seeds"]), len(d["names"])) or not np.all(np.isfinite(per_seed)):
            raise UsageError(f"reference {d.get('room')}: per_seed is not seeds x points of finite numbers")
        return cls(d["room"], tuple(d["names"]), per_seed, tuple(int(s) for s in d["seeds"]), int(d["spp_per_seed"]),
                   d["scene_hash"], d["mitsuba"], d["variant"], tuple(d.get("dropped", ())), d.get("seconds"), d.get("made"))


def reference_scene(name: str) -> tuple[Scene, tuple[str, ...]]:
    """The scene a room's reference is made on (its `peer_compatible` copy, no camera), and the sensors left out."""
    return peer_compatible(dataclasses.replace(load_example(name), camera=None))


def scene_hash(scene: Scene) -> str:
    """SHA-256 of the Mitsuba export of `scene`: the XML and every mesh file, by name."""
    h = hashlib.sha256()
    with tempfile.TemporaryDirectory(prefix="nj-ref-") as tmp:
        export_mitsuba(scene, os.path.join(tmp, "scene.xml"))
        for root, _, files in sorted(os.walk(tmp)):
            for f in sorted(files):
                path = os.path.join(root, f)
                h.update(os.path.relpath(path, tmp).encode())
                with open(path, "rb") as fh:
                    h.update(fh.read())
    return h.hexdigest()


def reference_path(name: str) -> str:
    """Where the package keeps the reference of room `name`."""
    return str(resources.files("nishita_jax.examples") / "references" / f"{name}.json")


def load_reference(name: str, *, check: bool = True, path: str | None = None) -> Reference:
    """The stored reference of room `name` (from `path`, default the package's); `UsageError` if there is none,
    or (check) if its scene has changed since it was made."""
    path = path or reference_path(name)
    if not os.path.isfile(path):
        raise UsageError(f"no stored reference for '{name}' ({path}): run nishita-jax bench references --regenerate --room {name}")
    with open(path) as fh:
        ref = Reference.from_json(json.load(fh))
    if check:
        scene, _ = reference_scene(name)
        names = scene_targets(scene).names
        if ref.scene_hash != scene_hash(scene) or tuple(names) != ref.names:
            raise UsageError(f"the stored reference for '{name}' is stale: its scene has changed since it was made "
                             f"(run nishita-jax bench references --regenerate --room {name})")
    return ref


def make_reference(name: str, folder: str, *, seeds: int = SEEDS, spp: int = SPP_PER_SEED, first_seed: int = 1,
                   timeout: float = 7200.0) -> Reference:
    """Path-trace room `name` with `seeds` independent seeds of `spp` paths per point, in a fresh process.

    Seeds start at 1: seed 0 is the one the peers suite's Mitsuba rows run
    with, which must be independent of the reference they are scored against.
    """
    scene, dropped = reference_scene(name)
    xml = os.path.join(folder, "scene.xml")
    export_mitsuba(scene, xml)
    variant = mitsuba_image_variant()
    chosen = list(range(first_seed, first_seed + int(seeds)))
    res = spawn("mitsuba_seeds", {"xml": xml, "spp": int(spp), "seeds": chosen, "variant": variant}, timeout=timeout, env=llvm_env())
    return Reference(name, tuple(scene_targets(scene).names), np.asarray(res["per_seed"], dtype=np.float64), tuple(chosen), int(spp),
                     scene_hash(scene), res["mitsuba"], variant, dropped, float(sum(res["times"])),
                     datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"))


def extend_reference(old: Reference, folder: str, seeds: int) -> Reference:
    """`old` with more seeds, up to `seeds` in all: the new ones follow its last, at its paths per seed."""
    more = int(seeds) - len(old.seeds)
    if more <= 0:
        return old
    new = make_reference(old.room, folder, seeds=more, spp=old.spp_per_seed, first_seed=max(old.seeds) + 1)
    if (new.scene_hash, new.names, new.mitsuba, new.variant) != (old.scene_hash, old.names, old.mitsuba, old.variant):
        raise UsageError(f"reference {old.room}: cannot extend it, its scene or Mitsuba has changed since; regenerate it")
    return dataclasses.replace(new, per_seed=np.vstack([old.per_seed, new.per_seed]), seeds=old.seeds + new.seeds,
                               seconds=(old.seconds or 0.0) + (new.seconds or 0.0))


def write_reference(ref: Reference, path: str | None = None) -> str:
    """Store `ref` (default: in the package, `reference_path`); the path."""
    path = path or reference_path(ref.room)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as fh:
        json.dump(ref.to_json(), fh, indent=1)
        fh.write("\n")
    return path


def relative_stderr(ref: Reference) -> Float[NDArray, " T"]:
    """Each point's standard error over its mean (dark points floored as `metrics.relative_errors` does)."""
    mean = ref.mean
    floor = 1e-3 * float(np.max(np.abs(mean))) if mean.size else 1.0
    return ref.stderr / np.maximum(np.abs(mean), max(floor, 1e-300))


def summary_row(ref: Reference, stale: bool | None = None) -> dict:
    """One line of the references table."""
    rel = relative_stderr(ref)
    return {"room": ref.room, "points": len(ref.names), "seeds": len(ref.seeds), "paths/point": ref.paths_per_point,
            "median stderr %": 100.0 * float(np.median(rel)), "max stderr %": 100.0 * float(np.max(rel)),
            "Mitsuba": f"{ref.mitsuba} {ref.variant}", "seconds": ref.seconds, "stale": stale}


def suite_references(bench) -> None:
    """Check the stored references, or with ``--regenerate`` make them again; print their table.

    bench.options: ``rooms`` (default `REFERENCE_ROOMS`), ``regenerate``, ``extend`` (more seeds for a
    stored reference, up to ``seeds`` in all), ``seeds``, ``spp``.
    """
    opts = bench.options
    rows = []
    for name in opts.get("rooms") or REFERENCE_ROOMS:
        if name not in REFERENCE_ROOMS:
            raise UsageError(f"--room: no reference room '{name}' (available: {', '.join(REFERENCE_ROOMS)})")
        if opts.get("regenerate") or opts.get("extend"):
            if not bench.peers.get("mitsuba"):
                raise UsageError("bench references --regenerate needs Mitsuba 3 (pip install mitsuba)")
            folder = bench.folder("references", name)
            if opts.get("extend"):
                ref = extend_reference(load_reference(name), folder, opts.get("seeds") or SEEDS)
            else:
                ref = make_reference(name, folder, seeds=opts.get("seeds") or SEEDS, spp=opts.get("spp") or SPP_PER_SEED)
            print(f"  {name}: wrote {write_reference(ref)} ({ref.seconds:.0f} s)")
            rows.append(summary_row(ref, False))
            continue
        try:
            rows.append(summary_row(load_reference(name), False))
        except UsageError as exc:
            bench.say(f"  {name}: {exc}")
            if os.path.isfile(reference_path(name)):
                rows.append(summary_row(load_reference(name, check=False), True))
    bench.table("stored references (Mitsuba 3, independent seeds)", rows)
