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

The direct light is not Mitsuba's where it can be had exactly: Mitsuba has no
line source, and the export's tube (a cylinder of radius 1e-3 of the scene)
is not a line where a receiving plane passes near it (`quadrature`).  A
reference with a direct part (`with_direct`; ``bench references --direct``
adds one to the stored references) is Mitsuba's total, less Mitsuba's run of
the same room at reflectance 0 (its own seeds), plus the direct light of
`quadrature.direct_by_quadrature`, which is written for the references alone;
its standard error adds the two runs' in quadrature.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import importlib.metadata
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
from .quadrature import QUADRATURE_SAMPLES, direct_by_quadrature, supports_quadrature

__all__ = ["REFERENCE_ROOMS", "SPP_PER_SEED", "SEEDS", "Reference", "reference_scene", "scene_hash", "reference_path",
           "load_reference", "make_reference", "extend_reference", "with_direct", "write_reference", "relative_stderr", "summary_row",
           "suite_references"]

#: the rooms without a closed form that get a stored reference
REFERENCE_ROOMS = ("office-night", "office-day", "open-plan", "office-uplit", "computer-room", "computer-room-day", "closed-room")
#: paths per point in one seed's run (see the module docstring for why not more)
SPP_PER_SEED = 2**18
#: seeds per reference by default: 16 x 2^18 = 2^22 paths per point
SEEDS = 16
#: the run at reflectance 0 of a direct part: its seeds (numbered from DIRECT_FIRST_SEED, apart from the
#: total's) and paths per point per seed; direct light alone converges fast, and a pixel's float32 sum
#: drifts with its samples (the closed room's point source read 0.4 % off the exact light at 2^20)
DIRECT_SEEDS = 128
DIRECT_SPP = 2**16
#: the direct run is stored as this many rows, each the mean of DIRECT_SEEDS / DIRECT_ROWS seeds
DIRECT_ROWS = 16
DIRECT_FIRST_SEED = 10001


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
    #: the direct part (see the module docstring): Mitsuba at reflectance 0 (rows x points, each row
    #: `direct_spp` paths per point: a batch of seeds) and the quadrature's direct light (points); None:
    #: Mitsuba's total alone
    direct_per_seed: Float[NDArray, "S0 T"] | None = None
    direct_exact: Float[NDArray, " T"] | None = None
    direct_spp: int = 0
    #: of `seconds`, the direct part's run: a new direct part replaces it, not adds to it
    direct_seconds: float | None = None
    #: the Mitsuba variant of the direct part's run (None: not recorded; the run is apart from the
    #: total's, so it need not be the total's)
    direct_variant: str | None = None

    @property
    def mean(self) -> Float[NDArray, " T"]:
        total = np.mean(self.per_seed, axis=0)
        if self.direct_exact is None:
            return total
        return total - np.mean(self.direct_per_seed, axis=0) + self.direct_exact

    @property
    def stderr(self) -> Float[NDArray, " T"]:
        """Standard error of the mean over seeds (lux), the direct part's run added in quadrature."""
        se = np.std(self.per_seed, axis=0, ddof=1) / np.sqrt(len(self.seeds))
        if self.direct_per_seed is None:
            return se
        d = self.direct_per_seed
        return np.hypot(se, np.std(d, axis=0, ddof=1) / np.sqrt(len(d)))

    @property
    def paths_per_point(self) -> int:
        return int(self.spp_per_seed * len(self.seeds))

    def to_json(self) -> dict:
        return {"room": self.room, "scene_hash": self.scene_hash, "mitsuba": self.mitsuba, "variant": self.variant,
                "spp_per_seed": self.spp_per_seed, "seeds": list(self.seeds), "paths_per_point": self.paths_per_point,
                "dropped": list(self.dropped), "seconds": self.seconds, "made": self.made, "names": list(self.names),
                "mean": self.mean.tolist(), "stderr": self.stderr.tolist(), "per_seed": np.asarray(self.per_seed).tolist(),
                **({} if self.direct_exact is None else {
                    "direct_spp": self.direct_spp, "direct_seconds": self.direct_seconds, "direct_variant": self.direct_variant, "direct_per_seed": np.asarray(self.direct_per_seed).tolist(),
                    "direct_exact": np.asarray(self.direct_exact).tolist()})}

    @classmethod
    def from_json(cls, d: dict) -> "Reference":
        per_seed = np.asarray(d["per_seed"], dtype=np.float64)
        if per_seed.shape != (len(d["seeds"]), len(d["names"])) or not np.all(np.isfinite(per_seed)):
            raise UsageError(f"reference {d.get('room')}: per_seed is not seeds x points of finite numbers")
        direct, exact = None, None
        if "direct_exact" in d:
            direct = np.asarray(d["direct_per_seed"], dtype=np.float64)
            exact = np.asarray(d["direct_exact"], dtype=np.float64)
            if (direct.ndim != 2 or len(direct) < 2 or direct.shape[1] != len(d["names"]) or exact.shape != (len(d["names"]),)
                    or not (np.all(np.isfinite(direct)) and np.all(np.isfinite(exact)))):
                raise UsageError(f"reference {d.get('room')}: its direct part is not (2+ rows) x points and points of finite numbers")
        return cls(d["room"], tuple(d["names"]), per_seed, tuple(int(s) for s in d["seeds"]), int(d["spp_per_seed"]),
                   d["scene_hash"], d["mitsuba"], d["variant"], tuple(d.get("dropped", ())), d.get("seconds"), d.get("made"),
                   direct, exact, int(d.get("direct_spp", 0)), d.get("direct_seconds"),
                   d.get("direct_variant"))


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


def _mitsuba_runs(scene: Scene, folder: str, seeds: list[int], spp: int, timeout: float) -> dict:
    """Mitsuba on `scene`'s export in `folder`, one run of `spp` paths per point per seed, in a fresh process."""
    xml = os.path.join(folder, "scene.xml")
    export_mitsuba(scene, xml)
    return spawn("mitsuba_seeds", {"xml": xml, "spp": int(spp), "seeds": seeds, "variant": mitsuba_image_variant()}, timeout=timeout,
                 env=llvm_env())


def make_reference(name: str, folder: str, *, seeds: int = SEEDS, spp: int = SPP_PER_SEED, first_seed: int = 1,
                   timeout: float = 7200.0, direct: bool = True) -> Reference:
    """Path-trace room `name` with `seeds` independent seeds of `spp` paths per point, in a fresh process.

    Seeds start at 1: seed 0 is the one the peers suite's Mitsuba rows run
    with, which must be independent of the reference they are scored against.
    direct: add the direct part (`with_direct`) where the room's sources allow it.
    """
    scene, dropped = reference_scene(name)
    chosen = list(range(first_seed, first_seed + int(seeds)))
    res = _mitsuba_runs(scene, folder, chosen, spp, timeout)
    ref = Reference(name, tuple(scene_targets(scene).names), np.asarray(res["per_seed"], dtype=np.float64), tuple(chosen), int(spp),
                    scene_hash(scene), res["mitsuba"], mitsuba_image_variant(), dropped, float(sum(res["times"])),
                    datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"))
    return with_direct(ref, folder, timeout=timeout) if direct and supports_quadrature(scene) else ref


def with_direct(ref: Reference, folder: str, *, seeds: int = DIRECT_SEEDS, spp: int = DIRECT_SPP,
                samples: int = QUADRATURE_SAMPLES, timeout: float = 7200.0, keep_quadrature: bool = False) -> Reference:
    """`ref` with its direct part made again: Mitsuba's room at reflectance 0, and the quadrature's direct light.

    The direct run takes 2^23 paths per point by default, at least twice the total's, so that it adds
    little to the reference's noise.  keep_quadrature: reuse `ref`'s quadrature where it has one (the
    same scene: the hash is checked).  Refused (`UsageError`) where the room has changed since `ref`
    was made, or has a source the quadrature does not integrate.
    """
    scene, _ = reference_scene(ref.room)
    if scene_hash(scene) != ref.scene_hash:
        raise UsageError(f"the stored reference for '{ref.room}' is stale: regenerate it before adding a direct part")
    if not supports_quadrature(scene):
        raise UsageError(f"reference {ref.room}: its sources are not all point, linear or area ones: no direct part")
    dark = scene.with_reflectances({m: 0.0 for m in scene.materials})
    targets = scene_targets(dark)
    res = _mitsuba_runs(dark, folder, list(range(DIRECT_FIRST_SEED, DIRECT_FIRST_SEED + int(seeds))), spp, timeout)
    if keep_quadrature and ref.direct_exact is not None:
        exact = ref.direct_exact
    else:
        exact = direct_by_quadrature(dark, targets.points, targets.normals, samples)
    base = (ref.seconds or 0.0) - (ref.direct_seconds or 0.0)
    spent = float(sum(res["times"]))
    runs, per_row = _batched(np.asarray(res["per_seed"], dtype=np.float64))
    return dataclasses.replace(ref, direct_per_seed=runs, direct_exact=exact, direct_spp=int(spp) * per_row,
                               seconds=base + spent, direct_seconds=spent, direct_variant=mitsuba_image_variant())


def _batched(runs: Float[NDArray, "S T"], rows: int = DIRECT_ROWS) -> tuple[Float[NDArray, "R T"], int]:
    """`runs` as at most `rows` rows, each the mean of as many consecutive seeds (and how many): the same
    mean, a standard error from the rows' spread, and a stored file of 16 rows, not 128."""
    per_row = max(1, len(runs) // rows) if len(runs) % rows == 0 else 1
    return runs.reshape(len(runs) // per_row, per_row, -1).mean(axis=1), per_row


def extend_reference(old: Reference, folder: str, seeds: int) -> Reference:
    """`old` with more seeds, up to `seeds` in all: the new ones follow its last, at its paths per seed."""
    more = int(seeds) - len(old.seeds)
    if more <= 0:
        return old
    # refused before the run, not after it: pooling seeds needs the same scene and the same Mitsuba
    here = (_mitsuba_version(), mitsuba_image_variant())
    if here != (old.mitsuba, old.variant):
        raise UsageError(f"reference {old.room}: made with Mitsuba {old.mitsuba} {old.variant}, this machine runs "
                         f"{here[0]} {here[1]}: its seeds cannot be pooled with new ones; regenerate it")
    if scene_hash(reference_scene(old.room)[0]) != old.scene_hash:
        raise UsageError(f"reference {old.room}: its scene has changed since it was made; regenerate it")
    new = make_reference(old.room, folder, seeds=more, spp=old.spp_per_seed, first_seed=max(old.seeds) + 1, direct=False)
    if (new.scene_hash, new.names, new.mitsuba, new.variant) != (old.scene_hash, old.names, old.mitsuba, old.variant):
        raise UsageError(f"reference {old.room}: cannot extend it, its scene or Mitsuba has changed since; regenerate it")
    # the direct part, if any, is the old one's: the same scene
    return dataclasses.replace(old, per_seed=np.vstack([old.per_seed, new.per_seed]), seeds=old.seeds + new.seeds,
                               seconds=(old.seconds or 0.0) + (new.seconds or 0.0), made=new.made)


def _mitsuba_version() -> str:
    """The installed Mitsuba's version, without importing it (`UsageError` where it is not installed)."""
    try:
        return importlib.metadata.version("mitsuba")
    except importlib.metadata.PackageNotFoundError:
        raise UsageError("references: Mitsuba 3 is not installed (pip install mitsuba)") from None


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
            "direct light": "Mitsuba" if ref.direct_exact is None else "quadrature",
            "Mitsuba": f"{ref.mitsuba} {ref.variant}", "seconds": ref.seconds, "stale": stale}


def suite_references(bench) -> None:
    """Check the stored references, or with ``--regenerate`` make them again; print their table.

    bench.options: ``rooms`` (default `REFERENCE_ROOMS`), ``regenerate``, ``extend`` (more seeds for a
    stored reference, up to ``seeds`` in all), ``direct`` (make a stored reference's direct part
    again, `with_direct`), ``seeds``, ``spp``.
    """
    opts = bench.options
    rows = []
    for name in opts.get("rooms") or REFERENCE_ROOMS:
        if name not in REFERENCE_ROOMS:
            raise UsageError(f"--room: no reference room '{name}' (available: {', '.join(REFERENCE_ROOMS)})")
        if opts.get("regenerate") or opts.get("extend") or opts.get("direct"):
            if not bench.peers.get("mitsuba"):
                raise UsageError("bench references --regenerate, --extend and --direct need Mitsuba 3 (pip install mitsuba)")
            folder = bench.folder("references", name)
            if opts.get("direct"):
                ref = with_direct(load_reference(name, check=False), folder)
            elif opts.get("extend"):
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
