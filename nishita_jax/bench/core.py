"""The bench's record (`Row`, `Bench`), tables, and the ladders of settings run for every system."""

from __future__ import annotations

import dataclasses
import os
import sys
from typing import Sequence

import numpy as np

from .._types import NDArray
from ..errors import InternalError
from ..examples.builders import scene_toml
from ..export import export_mitsuba, export_radiance
from ..scene import Scene
from ..stats import JSONValue
from .measure import peers_available, spawn
from .metrics import max_abs, relative_errors, rms

__all__ = ["Row", "Bench", "fmt", "markdown", "write_scene", "nishita_rows", "radiance_rows", "mitsuba_rows", "finest_row", "score"]


@dataclasses.dataclass
class Row:
    """One measured point: a system at one setting on one problem."""

    problem: str
    system: str
    settings: str
    points: int
    cold: float | None
    warm: float | None
    peak_mib: float | None
    lux: list[float] = dataclasses.field(default_factory=list, repr=False)
    rms: float | None = None
    max: float | None = None
    extra: dict = dataclasses.field(default_factory=dict)

    def public(self) -> dict:
        """The row for bench.json: everything but the per-point values."""
        d = dataclasses.asdict(self)
        d.pop("lux")
        return d


@dataclasses.dataclass
class Bench:
    """What one ``bench`` invocation measured, and where it writes."""

    out: str
    quick: bool = False
    rows: list[Row] = dataclasses.field(default_factory=list)
    references: dict = dataclasses.field(default_factory=dict)
    workloads: dict = dataclasses.field(default_factory=dict)
    targets: list = dataclasses.field(default_factory=list)
    tables: list = dataclasses.field(default_factory=list)
    notes: list = dataclasses.field(default_factory=list)
    sections: dict = dataclasses.field(default_factory=dict)
    peers: dict = dataclasses.field(default_factory=peers_available)
    #: options of single suites from the command line (references: rooms, regenerate, seeds, spp)
    options: dict = dataclasses.field(default_factory=dict)

    def folder(self, *parts: str) -> str:
        path = os.path.join(self.out, "work", *parts)
        os.makedirs(path, exist_ok=True)
        return path

    def say(self, text: str) -> None:
        print(text)
        sys.stdout.flush()
        self.notes.append(text)

    def table(self, title: str, rows: list[dict], keys: Sequence[str] | None = None) -> None:
        self.tables.append((title, rows, keys))
        print(markdown(title, rows, keys))
        sys.stdout.flush()


def fmt(x: JSONValue) -> str:
    """A table cell: 4 significant digits, - for None."""
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        if x == 0.0:
            return "0"
        if abs(x) >= 1e4 or abs(x) < 1e-3:
            return f"{x:.3g}"
        return f"{x:.4g}"
    return str(x)


def markdown(title: str, rows: list[dict], keys: Sequence[str] | None = None) -> str:
    """A titled Markdown table of `rows` (columns `keys`, default the first row's)."""
    lines = [f"\n## {title}\n"]
    if not rows:
        return "\n".join(lines + ["(nothing)"])
    keys = list(keys or rows[0])
    lines.append("| " + " | ".join(keys) + " |")
    lines.append("|" + "---|" * len(keys))
    for r in rows:
        lines.append("| " + " | ".join(fmt(r.get(k)) for k in keys) + " |")
    return "\n".join(lines)


def write_scene(bench: Bench, name: str, scene: Scene) -> str:
    """`scene` as a file in the bench's work folder, for the workers."""
    path = os.path.join(bench.folder("scenes"), f"{name}.toml")
    with open(path, "w") as fh:
        fh.write(scene_toml(scene))
    return path


def nishita_rows(bench: Bench, problem: str, path: str, npoints: int, widths: Sequence[float | None],
                  default_methods: Sequence, x64_list: Sequence[bool] = (True, False), warm: int = 1,
                  pick: NDArray | None = None, f32_widths: Sequence[float | None] | None = None,
                  error_estimate: bool = False) -> list[Row]:
    """nishita-jax at each width ("auto"), and every method of `default_methods` at the default width; with
    error_estimate, each row's `extra["error"]` is `total_error` at the points (as `solve` writes it)."""

    def picked(values: list[float]) -> NDArray:
        return np.asarray(values)[pick] if pick is not None else np.asarray(values)

    rows = []
    for x64 in x64_list:
        for w in (widths if x64 or f32_widths is None else f32_widths):
            methods = list(default_methods) if w is None else ["auto"]
            try:
                res = spawn("nishita", {"scene": path, "width": w, "methods": methods, "warm": warm,
                                        "error_estimate": error_estimate}, x64=x64)
            except InternalError as exc:
                bench.say(f"  nishita-jax {problem} w={w}: {exc}")
                continue
            for r in res["rows"]:
                lux = picked(r["lux"])
                label = f"{'default ' if w is None else ''}w={r['width']:g} {'K=' + str(r['method']) if isinstance(r['method'], int) else r['method']} {'f64' if x64 else 'f32'}"
                rows.append(Row(problem, "nishita-jax" if x64 else "nishita-jax f32", label, npoints, r["cold"], r["warm"], res["peak_mib"],
                                lux.tolist(), extra={"width": r["width"], "method": r["method"], "bounces": r["bounces"], "result": r["result"],
                                                     "mesh_points": r["mesh_points"], "form_factors": r["form_factors"],
                                                     "prepare_cold": r["prepare_cold"], "stage_seconds": r["stage_seconds"],
                                                     "default": w is None, "x64": x64,
                                                     **({} if r.get("error") is None else {"error": picked(r["error"]).tolist()})}))
            warm_s = res["rows"][0]["warm"]
            print(f"  {problem}: nishita-jax {'f64' if x64 else 'f32'} w={w}: cold {res['rows'][0]['cold']:.2f} s "
                  f"warm {'-' if warm_s is None else f'{warm_s:.2f}'} s ({res['rows'][0]['mesh_points']} mesh points)")
            sys.stdout.flush()
    return rows


def _cold_then_warm(kind: str, req: dict, repeats: int, long_run: float, *, fresh_first: bool) -> tuple[dict, list[float]]:
    """A peer's first run in a fresh process (cold), then, unless it took `long_run` seconds,
    `repeats - 1` more in a second process (warm).  fresh_first: that process's own first
    run warms its imports (Mitsuba) and is dropped, so it runs one more."""
    first = spawn(kind, {**req, "repeats": 1})
    times = list(first["times"])
    if repeats > 1 and times[0] < long_run:
        more = spawn(kind, {**req, "repeats": repeats if fresh_first else repeats - 1})["times"]
        times += more[1:] if fresh_first else more
    return first, times


def radiance_rows(bench: Bench, problem: str, scene: Scene, npoints: int, ladder: Sequence[dict], repeats: int = 2,
                  long_run: float = 60.0) -> list[Row]:
    """Radiance at each setting of `ladder` on `scene`, each in fresh processes."""
    if not bench.peers.get("radiance"):
        bench.say(f"  {problem}: Radiance is not installed, skipped")
        return []
    folder = bench.folder("radiance", problem)
    export_radiance(scene, folder)
    rows = []
    for settings in ladder:
        first, times = _cold_then_warm("radiance", {"folder": folder, "settings": settings}, repeats, long_run, fresh_first=False)
        label = " ".join(f"-{k} {v:g}" for k, v in settings.items())
        rows.append(Row(problem, "Radiance", label, npoints, times[0], min(times[1:]) if len(times) > 1 else None, first["peak_mib"],
                        first["lux"], extra={"settings": settings, "times": times}))
        print(f"  {problem}: Radiance {label}: {times[0]:.2f} s")
        sys.stdout.flush()
    return rows


def mitsuba_rows(bench: Bench, problem: str, scene: Scene, npoints: int, ladder: Sequence[int], repeats: int = 2,
                 long_run: float = 30.0) -> list[Row]:
    """Mitsuba at each sample count of `ladder` on `scene`, each in fresh processes."""
    if not bench.peers.get("mitsuba"):
        bench.say(f"  {problem}: Mitsuba 3 is not installed, skipped")
        return []
    xml = os.path.join(bench.folder("mitsuba", problem), "scene.xml")
    export_mitsuba(scene, xml)
    rows = []
    for spp in ladder:
        res, times = _cold_then_warm("mitsuba", {"xml": xml, "spp": spp}, repeats, long_run, fresh_first=True)
        rows.append(Row(problem, "Mitsuba", f"spp {spp}", npoints, times[0], min(times[1:]) if len(times) > 1 else None,
                        res["peak_mib"], res["lux"], extra={"spp": spp, "times": times, "variant": "scalar_rgb"}))
        print(f"  {problem}: Mitsuba spp {spp}: {times[0]:.2f} s")
        sys.stdout.flush()
    return rows


def finest_row(rows: list[Row], system: str) -> Row | None:
    """The most expensive setting of a system (by its warm, else cold, time)."""
    mine = [r for r in rows if r.system == system and r.lux]
    if system == "nishita-jax":
        mine = [r for r in mine if r.extra.get("method") == "auto"]
    if not mine:
        return None
    if system == "nishita-jax":
        return min(mine, key=lambda r: r.extra["width"])
    if system == "Mitsuba":
        return max(mine, key=lambda r: r.extra["spp"])
    return max((r for r in mine if r.extra["settings"].get("aa", 0) == 0 and "lw" not in r.extra["settings"]),
               key=lambda r: r.extra["settings"]["ad"], default=None)


def score(bench: Bench, problem: str, rows: list[Row], reference: NDArray, mask: NDArray | None = None) -> None:
    """Each row's RMS and max relative error against `reference`; the rows join the bench's record."""
    for r in rows:
        v = np.asarray(r.lux, dtype=np.float64)
        ref = reference
        if mask is not None:
            v, ref = v[mask], ref[mask]
        rel = relative_errors(v, ref)
        r.rms, r.max = rms(rel), max_abs(rel)
    bench.rows.extend(rows)
