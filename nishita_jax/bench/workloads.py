"""The workloads users run (W1 meter readings, W2 calculation surfaces, W3 a picture, W4 a fit) and their targets."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from typing import Sequence

import numpy as np

from .._types import NDArray
from ..errors import InternalError
from ..examples import load_example
from ..examples.builders import behind_sources, inside_solids, peer_compatible, points_scene, surface_grid_scene
from ..export import export_mitsuba, export_radiance, run_mitsuba, run_radiance
from ..mesh import default_width
from ..rays import camera_rays, cast_rays
from ..scene import Scene
from ..sensors import scene_targets
from ..stats import JSONValue
from .core import Bench, Row, finest_row, fmt, mitsuba_rows, nishita_rows, radiance_rows, score, write_scene
from .measure import llvm_env, load_average, mitsuba_image_variant, spawn
from .metrics import max_abs, median_reference, relative_errors, rms, setting_for_error, time_at_error
from .peers import suite_peers

__all__ = ["suite_w1", "suite_w2", "suite_w3", "suite_w4"]


def _system_points(bench: Bench, problem: str, system: str, time_key: str = "cold") -> list[tuple[float, float]]:
    """(RMS error, seconds) of a system's ladder; every Radiance run is a fresh process, so its best run counts."""
    def seconds(r: Row) -> float | None:
        if system == "Radiance":
            return _best_time(r)
        value = getattr(r, time_key)
        return value if value is not None else r.cold

    return [(r.rms, seconds(r)) for r in bench.rows
            if r.problem == problem and r.system == system and r.rms is not None
            and not (system == "Radiance" and r.extra.get("settings", {}).get("aa", 0) != 0)
            and not (system == "nishita-jax" and r.extra.get("method") != "auto")]


def _best_time(r: Row) -> float | None:
    ts = [t for t in (r.cold, r.warm) if t is not None]
    return min(ts) if ts else None


def suite_w1(bench: Bench) -> None:
    """W1: the computer room's sensors from the command line, cold."""
    suite_peers(bench, only=("computer-room",))
    ref = bench.references.get("computer-room")
    if ref is None:
        bench.say("W1: no reference for the computer room")
        return
    print(f"\n# W1 meter readings (load {load_average()})")
    compat, _ = peer_compatible(dataclasses.replace(load_example("computer-room"), grids=(), camera=None))
    path = write_scene(bench, "w1-computer-room", compat)
    out_json = os.path.join(bench.folder("w1"), "solve.json")
    repeats = 1 if bench.quick else 3

    def cli(cache: str) -> tuple[float, dict]:
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "nishita_jax.cli", "solve", path, "--json", out_json],
                              env={**os.environ, "NISHITA_JAX_CACHE": cache}, capture_output=True, text=True)
        seconds = time.perf_counter() - t0
        if proc.returncode != 0:
            raise InternalError(f"nishita-jax solve failed: {proc.stderr[-1500:]}")
        with open(out_json) as fh:
            return seconds, json.load(fh)

    empty = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory(prefix="nj-cache-") as cache:
            empty.append(cli(cache))
    warm_cache = bench.folder("w1", "jax-cache")
    cli(warm_cache)  # fills the compilation cache
    warmed = [cli(warm_cache) for _ in range(repeats)]
    summary = warmed[0][1]
    lux = np.array([s["total"] for s in summary["sensors"]])
    rel = relative_errors(lux, np.asarray(ref["lux"]))
    err = rms(rel)
    t_empty = min(t for t, _ in empty)
    t_warm = min(t for t, _ in warmed)
    rad, how = time_at_error(_system_points(bench, "computer-room", "Radiance"), err)
    mit, how_m = time_at_error(_system_points(bench, "computer-room", "Mitsuba", "cold"), err)
    stage = summary["seconds"]
    w1 = {"rms": err, "max": max_abs(rel), "mesh_points": summary["mesh_points"], "bounces": summary["bounces"],
          "cold_empty_cache_s": t_empty, "cold_warm_cache_s": t_warm, "all_empty": [t for t, _ in empty], "all_warm": [t for t, _ in warmed],
          "stage_seconds": stage, "radiance_s_at_same_error": rad, "radiance_how": how, "mitsuba_s_at_same_error": mit, "mitsuba_how": how_m}
    bench.workloads["W1"] = w1
    bench.table("W1 meter readings: the computer room's 32 sensors, `python -m nishita_jax.cli solve` (best of %d)" % repeats, [
        {"system": "nishita-jax default", "settings": f"w={summary['mesh_width']:g} auto ({summary['mesh_points']} points, {summary['bounces']} bounces)",
         "cold s (empty JAX cache)": t_empty, "cold s (warm JAX cache)": t_warm, "RMS rel": err, "max rel": max_abs(rel)},
        {"system": "Radiance", "settings": f"-ab 8 -aa 0 at the same RMS ({how})", "cold s (empty JAX cache)": rad, "cold s (warm JAX cache)": rad,
         "RMS rel": err, "max rel": None},
        {"system": "Mitsuba", "settings": f"at the same RMS ({how_m})", "cold s (empty JAX cache)": mit, "cold s (warm JAX cache)": mit,
         "RMS rel": err, "max rel": None},
    ])
    inside = sum(v for k, v in stage.items() if k != "total")
    bench.say(f"W1: stages inside the run {', '.join(f'{k} {v:.2f} s' for k, v in stage.items() if k != 'total')} (sum {inside:.2f} s); "
              f"outside them (Python start, importing JAX and the package, reading, compiling) {t_warm - inside:.2f} s with the "
              f"compilation cache warm, {t_empty - inside:.2f} s with it empty")
    for label, t in (("empty JAX cache", t_empty), ("warm JAX cache", t_warm)):
        ok = err <= 0.01 and rad is not None and t <= 2.0 * rad
        _target(bench, "W1", f"default reaches <= 1 % RMS in a cold wall time <= 2x Radiance's at that error ({label})", ok,
                f"RMS {err:.3%}; cold {t:.2f} s vs Radiance {fmt(rad)} s ({how}): {t / rad if rad else math.inf:.2f}x (limit 2x)")


def _target(bench: Bench, workload: str, what: str, ok: bool | None, numbers: str) -> None:
    bench.targets.append({"workload": workload, "target": what, "met": ok, "numbers": numbers})
    print(f"  target {workload}: {what}: {'MET' if ok else ('NOT MET' if ok is not None else 'stated')} -- {numbers}")


def _w2_scene(bench: Bench) -> Scene:
    compat, _ = peer_compatible(dataclasses.replace(load_example("computer-room"), camera=None))
    return surface_grid_scene(compat, spacing=0.1, workplane=0.25, height=0.8)


def suite_w2(bench: Bench, subset: int = 200, widths: Sequence[float | None] = (0.45, 0.3, None, 0.2, 0.15, 0.12),
             rad_ads: Sequence[int] = (256, 1024, 4096), mit_spps: Sequence[int] = (1024, 16384, 262144)) -> None:
    """W2: calculation surfaces, tens of thousands of points."""
    print(f"\n# W2 calculation surfaces (load {load_average()})")
    scene = _w2_scene(bench)
    targets = scene_targets(scene)
    pts, nrm = targets.points, targets.normals
    total = len(pts)
    # points inside solids, and points behind a source that peer_compatible moved off its face
    # (the peers' meters would look through the source), are solved but not compared
    valid = ~inside_solids(scene, pts, nrm) & ~behind_sources(scene, pts)
    rng = np.random.default_rng(7)
    pick = np.sort(rng.choice(np.flatnonzero(valid), size=min(subset, int(valid.sum())), replace=False))
    path = write_scene(bench, "w2-surfaces", scene)
    sub = points_scene(scene, pts[pick], nrm[pick])
    print(f"  {total} points ({int(valid.sum())} outside solids), {len(scene.grids)} grids; peers on {len(pick)} of them")
    rows = nishita_rows(bench, "W2", path, total, list(widths), ["auto"], (True,), warm=1, pick=pick)
    one = points_scene(scene, pts[pick[:1]], nrm[pick[:1]])
    peer_rows = []
    rad_ladder = [{"ab": 8, "ad": ad, "aa": 0} for ad in rad_ads] + [{"ab": 8, "ad": ad, "aa": 0, "lw": 1e-3} for ad in rad_ads[:2]]
    mit_ladder = list(mit_spps)
    if bench.peers.get("radiance"):
        fixed = radiance_rows(bench, "W2-one", one, 1, rad_ladder[:1], repeats=1)
        peer_rows += _extrapolate(radiance_rows(bench, "W2", sub, len(pick), rad_ladder, repeats=1), fixed[0].cold if fixed else 0.0, total)
    if bench.peers.get("mitsuba"):
        fixed = mitsuba_rows(bench, "W2-one", one, 1, mit_ladder[:1], repeats=1)
        peer_rows += _extrapolate(mitsuba_rows(bench, "W2", sub, len(pick), mit_ladder, repeats=1), fixed[0].cold if fixed else 0.0, total)
    finest = {s: finest_row(rows + peer_rows, s) for s in ("nishita-jax", "Radiance", "Mitsuba")}
    finest = {s: r for s, r in finest.items() if r is not None}
    ref, spread = median_reference({f"{s} ({r.settings})": np.asarray(r.lux) for s, r in finest.items()})
    bench.references["W2"] = {"scene": f"peer-compatible computer room, {total} grid points", "points": int(len(pick)),
                              "reference": "per-point median of " + ", ".join(f"{s} {r.settings}" for s, r in finest.items()),
                              "spread": spread, "lux": ref.tolist()}
    score(bench, "W2", rows + peer_rows, ref)
    w2: dict[str, JSONValue] = {"points": total, "subset": int(len(pick)), "spread": spread}
    for level in (0.01, 0.003):
        nj, how = time_at_error(_system_points(bench, "W2", "nishita-jax"), level, monte_carlo=False)
        peers = {s: time_at_error(_system_points(bench, "W2", s), level) for s in ("Radiance", "Mitsuba")}
        peers = {s: v for s, v in peers.items() if v[0] is not None}
        faster = min(peers.items(), key=lambda kv: kv[1][0]) if peers else None
        ratio = faster[1][0] / nj if (faster and nj) else None
        w2[f"{level:.1%}"] = {"nishita-jax_s": nj, "how": how, "peers": peers, "ratio": ratio}
        _target(bench, "W2", f"at {level:.1%} RMS at least 30x faster than the faster peer", (ratio is not None and ratio >= 30) if nj else False,
                f"nishita-jax {fmt(nj)} s ({how}) vs {faster[0] if faster else '-'} {fmt(faster[1][0]) if faster else '-'} s "
                f"({faster[1][1] if faster else '-'}, extrapolated to {total} points): {fmt(ratio)}x (spread of the reference {spread['max - min (RMS over points)']:.2%})")
        if nj is None or (ratio is not None and ratio < 30):
            near = min((r for r in rows if r.rms is not None), key=lambda r: abs(math.log(max(r.rms, 1e-12) / level)))
            bench.say(f"  W2 at {level:.1%}: where the time goes at {near.settings} (RMS {near.rms:.2%}): "
                      + ", ".join(f"{k} {v:.2f} s" for k, v in near.extra["stage_seconds"].items()))
    bench.workloads["W2"] = w2


def _extrapolate(rows: list[Row], fixed: float, total: int) -> list[Row]:
    """Peer times on a subset of points, stretched to `total` points: fixed + per point x total."""
    for r in rows:
        r.extra["measured_cold"], r.extra["subset"] = r.cold, r.points
        per_point = max(r.cold - fixed, 0.0) / max(r.points - 1, 1)
        r.cold = fixed + per_point * (total - 1)
        if r.warm is not None:
            r.warm = fixed + max(r.warm - fixed, 0.0) / max(r.points - 1, 1) * (total - 1)
        r.settings += f" (x{total / r.points:.0f} extrapolated)"
        r.points = total
    return rows


def _camera_points(scene: Scene) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Pixel-centre rays of the camera and what they hit: (origins, directions, hit points, normals), H*W each."""
    o, d = camera_rays(scene.camera, 1)
    hit = cast_rays(scene.surfaces, o, d)
    return o, d, hit.point, hit.normal


def suite_w3(bench: Bench, subset: int = 200, widths: Sequence[float | None] = (None, 0.15), finest_width: float = 0.12,
             mit_spps: Sequence[int] = (4, 16, 64, 256), mit_points_spp: int = 131072, rad_ads: Sequence[int] = (128, 512, 2048)) -> None:
    """W3: the camera view at 640 x 480, all three systems."""
    print(f"\n# W3 a picture (load {load_average()})")
    shipped = load_example("computer-room")
    compat, _ = peer_compatible(dataclasses.replace(shipped, grids=()))
    compat = dataclasses.replace(compat, sensors=(), camera=shipped.camera)
    h, w = int(shipped.camera.height), int(shipped.camera.width)
    rows, pics = _w3_nishita(bench, compat, widths)
    good, pick, ratio = _interior_pixels(pics[None], subset)
    o, d, hp, hn = _camera_points(compat)
    rho = ratio.ravel()[pick]
    pts_scene = points_scene(compat, hp[pick], hn[pick])
    pts_path = write_scene(bench, "w3-points", pts_scene)
    print(f"  {int(good.sum())} interior pixels of {h * w}; errors on {len(pick)} of them")
    # E at the pixels' points from the three systems' finest settings -> the reference luminance
    finest = {}
    nj = spawn("nishita", {"scene": pts_path, "width": finest_width, "methods": ["auto"], "warm": 0})
    finest[f"nishita-jax w={finest_width:g}"] = rho * np.asarray(nj["rows"][0]["lux"]) / np.pi
    ray_file = os.path.join(bench.folder("w3"), "rays.txt")
    np.savetxt(ray_file, np.hstack([o[pick], d[pick]]), fmt="%.17g")
    if bench.peers.get("mitsuba"):
        xml = os.path.join(bench.folder("w3", "mitsuba-points"), "scene.xml")
        export_mitsuba(pts_scene, xml)
        finest[f"Mitsuba spp {mit_points_spp}"] = rho * np.asarray(spawn("mitsuba", {"xml": xml, "spp": mit_points_spp})["lux"]) / np.pi
        rows += _w3_mitsuba(bench, compat, mit_spps, pick)
    if bench.peers.get("radiance"):
        rows += _w3_radiance(bench, compat, rad_ads, ray_file, np.hstack([o[pick[:1]], d[pick[:1]]]), len(pick))
        finest[f"Radiance rtrace -ad {rad_ads[-1]}"] = np.asarray(rows[-1].lux)
    ref, spread = median_reference(finest)
    bench.references["W3"] = {"scene": "peer-compatible computer room, camera view 640 x 480", "points": int(len(pick)),
                              "reference": "luminance rho E / pi at interior pixels, E the per-point median of " + ", ".join(finest),
                              "spread": spread, "lux": ref.tolist()}
    for r in rows:
        if r.system == "nishita-jax":
            r.lux = pics[r.extra["width"]]["luminance"].ravel()[pick].tolist()
    score(bench, "W3", rows, ref)
    bench.workloads["W3"] = {"pixels": h * w, "interior_pixels": int(good.sum()), "subset": int(len(pick)), "spread": spread,
                             "rows": [r.public() for r in rows]}
    for r in rows:
        _target(bench, "W3", f"{r.system} {r.settings}", None, f"cold {fmt(r.cold)} s, warm {fmt(r.warm)} s, RMS {fmt(r.rms)}, max {fmt(r.max)}")


def _w3_nishita(bench: Bench, compat: Scene, widths: Sequence[float | None]) -> tuple[list[Row], dict[float | None, dict[str, NDArray]]]:
    """nishita-jax's renders at each width, in fresh processes: (rows, the pictures' arrays by width)."""
    cam = compat.camera
    h, w = int(cam.height), int(cam.width)
    path = write_scene(bench, "w3-picture", compat)
    rows, pics = [], {}
    for width in widths:
        image = os.path.join(bench.folder("w3"), f"nishita-{width}.npz")
        res = spawn("render", {"scene": path, "width": width, "image": image, "repeats": 2})
        pics[width] = dict(np.load(image))
        label = f"{'default w=' + format(default_width(compat), 'g') if width is None else f'w={width:g}'} samples {cam.samples}"
        rows.append(Row("W3", "nishita-jax", label, h * w, res["import"] + res["times"][0], min(res["times"][1:]), res["peak_mib"], extra={"width": width}))
        print(f"  W3: nishita-jax {label}: cold {rows[-1].cold:.2f} s, warm {rows[-1].warm:.2f} s")
    return rows, pics


def _interior_pixels(pic: dict[str, NDArray], subset: int) -> tuple[NDArray, NDArray, NDArray]:
    """(H, W) interior pixels (a 3 x 3 block on one face and material, no source seen), `subset` of them
    picked at random (flat indices), and pi L / E at every pixel (rho where it is interior)."""
    lum, ill, face = pic["luminance"], pic["illuminance"], pic["face_id"]
    ratio = np.where(ill > 0, np.pi * lum / np.where(ill > 0, ill, 1.0), -1.0)
    good = (face >= 0) & (ill > 0)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            good &= np.roll(np.roll(face, di, 0), dj, 1) == face
            good &= np.abs(np.roll(np.roll(ratio, di, 0), dj, 1) - ratio) <= 1e-9
    good[[0, -1], :] = False
    good[:, [0, -1]] = False
    good &= (ratio > 0) & (ratio < 1)  # a pixel that sees a source has L > rho E / pi
    rng = np.random.default_rng(11)
    pick = np.sort(rng.choice(np.flatnonzero(good.ravel()), size=min(subset, int(good.sum())), replace=False))
    return good, pick, ratio


def _w3_mitsuba(bench: Bench, compat: Scene, mit_spps: Sequence[int], pick: NDArray) -> list[Row]:
    """Mitsuba's pictures through a perspective sensor at each sample count."""
    cam = compat.camera
    h, w = int(cam.height), int(cam.width)
    cam_xml = _mitsuba_camera_xml(compat, bench.folder("w3", "mitsuba-camera"))
    variant = mitsuba_image_variant()
    rows = []
    for spp in mit_spps:
        image = os.path.join(bench.folder("w3"), f"mitsuba-{spp}.npy")
        res = spawn("mitsuba_image", {"xml": cam_xml, "spp": spp, "variant": variant, "image": image, "repeats": 2 if spp <= 16 else 1},
                    env=llvm_env())
        img = np.load(image)
        rows.append(Row("W3", "Mitsuba", f"spp {spp} ({variant})", h * w, res["times"][0], min(res["times"][1:]) if len(res["times"]) > 1 else None,
                        res["peak_mib"], img.ravel()[pick].tolist(), extra={"spp": spp, "variant": variant}))
        print(f"  W3: Mitsuba spp {spp}: {res['times'][0]:.2f} s")
    return rows


def _w3_radiance(bench: Bench, compat: Scene, rad_ads: Sequence[int], ray_file: str, one_ray: NDArray, n_rays: int) -> list[Row]:
    """Radiance's rtrace over the picked pixels' camera rays, its time extrapolated to the whole picture."""
    cam = compat.camera
    rfolder = bench.folder("w3", "radiance")
    export_radiance(dataclasses.replace(compat, camera=None), rfolder)
    shutil.copyfile(ray_file, os.path.join(rfolder, "rays.txt"))
    np.savetxt(os.path.join(rfolder, "one.txt"), one_ray, fmt="%.17g")
    rows: list[Row] = []
    for ad in rad_ads:
        settings = {"ab": 8, "ad": ad, "aa": 0}
        one = spawn("radiance_rays", {"folder": rfolder, "rays": "one.txt", "settings": settings})
        res = spawn("radiance_rays", {"folder": rfolder, "rays": "rays.txt", "settings": settings})
        row = Row("W3", "Radiance", f"rtrace -ab 8 -ad {ad} -aa 0", n_rays, res["times"][0], None, res["peak_mib"], res["lux"],
                  extra={"settings": settings})
        rows += _extrapolate([row], one["times"][0], int(cam.height) * int(cam.width))
        print(f"  W3: Radiance -ad {ad}: {res['times'][0]:.2f} s on {n_rays} rays")
    return rows


def _mitsuba_camera_xml(scene: Scene, folder: str) -> str:
    """The scene exported for Mitsuba with a perspective sensor of its camera in place of point sensors."""
    xml = os.path.join(folder, "camera.xml")
    export_mitsuba(dataclasses.replace(scene, sensors=(), grids=(), camera=None), xml)
    cam = scene.camera

    def v(a) -> str:
        return ", ".join(repr(float(x)) for x in a)

    sensor = (f'  <sensor type="perspective"><float name="fov" value="{float(cam.fov)!r}"/><string name="fov_axis" value="x"/>'
              f'<transform name="to_world"><lookat origin="{v(cam.eye)}" target="{v(cam.target)}" up="{v(cam.up)}"/></transform>'
              '<sampler type="independent"><integer name="sample_count" value="4"/></sampler>'
              f'<film type="hdrfilm"><integer name="width" value="{int(cam.width)}"/><integer name="height" value="{int(cam.height)}"/>'
              '<string name="pixel_format" value="rgb"/><rfilter type="box"/></film></sensor>\n</scene>')
    with open(xml) as fh:
        text = fh.read()
    with open(xml, "w") as fh:
        fh.write(text.replace("</scene>", sensor))
    return xml


def _level(r: Row, key: str) -> int:
    return int(r.extra["settings"]["ad"] if key == "ad" else r.extra["spp"])


def _cheapest_setting(cands: list[Row], key: str, err: float) -> tuple[int, str, Row]:
    """(samples, how, a row of its family): the cheapest setting of a peer expected to reach `err`.

    A family shares every setting but the sample count (Radiance's -lw makes
    two); within one, error ~ samples^-1/2 (`setting_for_error`) and time ~
    samples, scaled from the nearest rung measured.
    """
    families: dict[tuple, list[Row]] = {}
    for r in cands:
        rest = tuple(sorted((k, v) for k, v in r.extra.get("settings", {}).items() if k != "ad"))
        families.setdefault(rest, []).append(r)
    best = None
    for rows in families.values():
        level, how = setting_for_error([(_level(r, key), r.rms) for r in rows], err)
        near = min(rows, key=lambda r: abs(math.log(_level(r, key) / level)))
        t = (_best_time(near) or math.inf) * level / _level(near, key)
        if best is None or t < best[0]:
            best = (t, level, how, near)
    return best[1], best[2], best[3]


def _w4_peer_reruns(bench: Bench, compat: Scene, sets: list[dict[str, float]], err: float) -> dict[str, dict]:
    """Each peer re-run 3 times with changed reflectances at its cheapest setting that reaches `err` RMS."""
    peers = {}
    for system in ("Radiance", "Mitsuba"):
        cands = [r for r in bench.rows if r.problem == "computer-room" and r.system == system and r.rms is not None
                 and not r.extra.get("settings", {}).get("aa")]
        if not cands:
            continue
        key = "ad" if system == "Radiance" else "spp"
        level, how, base = _cheapest_setting(cands, key, err)
        times_p = []
        for k in range(3):
            changed = compat.with_reflectances(sets[k])
            # a fit re-writes the scene and re-runs the peer; Mitsuba stays imported between runs
            t0 = time.perf_counter()
            if system == "Radiance":
                folder = bench.folder("w4", f"radiance-{k}")
                export_radiance(changed, folder)
                run_radiance(folder, **{**base.extra["settings"], "ad": level})
            else:
                xml = os.path.join(bench.folder("w4", f"mitsuba-{k}"), "scene.xml")
                export_mitsuba(changed, xml)
                run_mitsuba(xml, level)
            times_p.append(time.perf_counter() - t0)
        label = " ".join(f"-{k} {v:g}" for k, v in {**base.extra["settings"], "ad": level}.items()) if system == "Radiance" else f"spp {level}"
        peers[system] = {"settings": f"{label} ({how})", key: level, "runs": times_p,
                         "per_run": float(np.median(times_p)), "fifty_runs_extrapolated": 50 * float(np.median(times_p))}
    return peers


def suite_w4(bench: Bench, evaluations: int = 50) -> None:
    """W4: a fit's inner loop, W1 with changed reflectances, 50 times in one process."""
    suite_peers(bench, only=("computer-room",))
    print(f"\n# W4 a fit (load {load_average()})")
    compat, _ = peer_compatible(dataclasses.replace(load_example("computer-room"), grids=(), camera=None))
    path = write_scene(bench, "w4-computer-room", compat)
    rng = np.random.default_rng(3)
    free = [m for m in compat.materials if compat.materials[m] > 0]
    sets = [{m: float(np.clip(compat.materials[m] * rng.uniform(0.8, 1.2), 0.01, 0.95)) for m in free} for _ in range(evaluations)]
    # a fit may store the form factors in float32 (prepare(scene, dtype=jnp.float32)):
    # half the bytes of the memory-bound bounces; both are measured, the target is read on it
    res64 = spawn("w4", {"scene": path, "reflectances": sets})
    res64w = spawn("w4", {"scene": path, "reflectances": sets, "warm_start": True})
    res = spawn("w4", {"scene": path, "reflectances": sets, "float32": True, "warm_start": True})
    lux32, lux64 = np.asarray(res["lux"]), np.asarray(res64["lux"])
    f32_vs_f64 = float(np.max(np.abs(lux32 - lux64) / np.maximum(np.abs(lux64), 1e-300)))
    times = np.asarray(res["times"])
    after = times[1:]
    after64 = np.asarray(res64["times"])[1:]
    w1 = bench.workloads.get("W1", {})
    err = w1.get("rms")
    if err is None:
        nj = [r for r in bench.rows if r.problem == "computer-room" and r.system == "nishita-jax" and r.extra.get("default") and r.extra.get("method") == "auto"]
        err = nj[0].rms if nj else 0.01
    peers = _w4_peer_reruns(bench, compat, sets, err)
    faster = min(peers.items(), key=lambda kv: kv[1]["per_run"]) if peers else None
    w4 = {"prepare_s": res["prepare"], "first_s": float(times[0]), "after_first_median_s": float(np.median(after)),
          "after_first_max_s": float(after.max()), "total_s": float(res["prepare"] + times.sum()), "check_rel": res["check_rel"],
          "peers": peers, "stage_seconds": res["seconds"], "operator": "float32", "float32_vs_float64_max_rel": f32_vs_f64,
          "float64": {"prepare_s": res64["prepare"], "check_rel": res64["check_rel"], "first_s": float(res64["times"][0]), "after_first_median_s": float(np.median(after64)),
                      "after_first_max_s": float(after64.max()), "total_s": float(res64["prepare"] + np.sum(res64["times"]))}}
    bench.workloads["W4"] = w4
    table = [{"system": "nishita-jax", "settings": f"prepare once, evaluate 50x, G in {name}", "per evaluation s (after the first)": float(np.median(a)),
              "slowest after the first s": float(a.max()), "first s": float(r["times"][0]), "prepare s": r["prepare"],
              "50 evaluations s": float(r["prepare"] + np.sum(r["times"]))}
             for name, r, a in (("float64", res64, after64), ("float64, warm start", res64w, np.asarray(res64w["times"])[1:]),
                                ("float32, warm start", res, after))]
    for s, p in peers.items():
        table.append({"system": s, "settings": p["settings"],
                      "per evaluation s (after the first)": p["per_run"], "slowest after the first s": max(p["runs"]),
                      "first s": p["runs"][0], "prepare s": None, "50 evaluations s": p["fifty_runs_extrapolated"]})
    bench.table(f"W4 a fit: 50 evaluations with changed reflectances (peers: 50 runs extrapolated from 3 timed re-runs at the setting "
                f"that reaches nishita-jax's W1 RMS {err:.2%})", table)
    bench.say(f"W4: the reused answer against a fresh prepare + evaluate (float64, cold series): {res64['check_rel']:.1e} (float64), "
              f"{res64w['check_rel']:.1e} (float64, warm start), {res['check_rel']:.1e} (float32, warm start); float32 warm against "
              f"float64 cold, all 50 x {lux64.shape[1]} sensor totals: {f32_vs_f64:.1e} (max relative; the series stops at rtol 1e-3)")
    b = float(np.median(res["bounces"]))
    bench.say(f"W4: where an evaluation's time goes: {b:g} bounces (median) of the {res['form_factors']} form factors of "
              f"{res['mesh_points']} mesh points, {np.median(after) / max(b, 1.0) * 1e3:.2f} ms a bounce "
              f"(one matrix-vector product, memory-bound), plus the sensors; prepare (not repeated): "
              + ", ".join(f"{k} {v:.2f} s" for k, v in res["seconds"].items()))
    if faster:
        ratio = faster[1]["per_run"] / float(after.max())
        _target(bench, "W4", "each re-evaluation after the first >= 100x faster than re-running the faster peer", ratio >= 100,
                f"G in float32, warm start: slowest re-evaluation {after.max():.4f} s (median {np.median(after):.4f} s) vs {faster[0]} "
                f"{faster[1]['per_run']:.3f} s per run: {ratio:.0f}x (G in float64: slowest {after64.max():.4f} s, "
                f"{faster[1]['per_run'] / float(after64.max()):.0f}x)")
