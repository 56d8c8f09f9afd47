"""Measuring in fresh processes: the workers, `_spawn`, peak memory and load, which peers are installed."""

from __future__ import annotations

import contextlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from typing import Callable

import numpy as np

from ..errors import InternalError
from ..pipeline import evaluate, prepare
from ..scenefile import load_scene
from .errors import _LLVM, _MITSUBA_Y, _RADIANCE_Y
from .scenes import _with_width


def _peak_mib() -> float:
    """High-water mark of this process's resident memory since the last `_reset_peak`, MiB."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _reset_peak() -> None:
    # Linux: writing 5 to clear_refs resets VmHWM, so that each setting gets its own peak
    with contextlib.suppress(OSError):
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _method(spec, scene):
    from ..solve import LinearSolve, Series

    if spec == "solve":
        return LinearSolve()
    if spec == "auto":
        return Series(bounces=None, rtol=scene.solve.tol)
    return Series(bounces=int(spec), rtol=scene.solve.tol)


def _worker_nishita(req: dict, t_start: float) -> dict:
    """Cold then warm: import (timed by the caller's t_start), read, prepare, evaluate every method."""
    t_import = time.perf_counter() - t_start
    _reset_peak()
    t0 = time.perf_counter()
    scene = load_scene(req["scene"])
    t_read = time.perf_counter() - t0
    width = req.get("width")
    t0 = time.perf_counter()
    prepared = prepare(scene, width=width)
    t_prep = time.perf_counter() - t0
    rows = []
    for spec in req["methods"]:
        t0 = time.perf_counter()
        r = evaluate(prepared, method=_method(spec, scene))
        t_eval = time.perf_counter() - t0
        rows.append({"method": spec, "eval_cold": t_eval, "lux": r.target_total.tolist(), "bounces": r.bounces,
                     "result": r.result_code, "mesh_points": r.mesh_points, "form_factors": r.operator_kind,
                     "width": float(prepared.mesh.width), "stage_seconds": dict(prepared.seconds)})
    warm_prep = []
    for _ in range(int(req.get("warm", 1))):
        t0 = time.perf_counter()
        again = prepare(scene, width=width)
        warm_prep.append(time.perf_counter() - t0)
        for row, spec in zip(rows, req["methods"]):
            t0 = time.perf_counter()
            evaluate(again, method=_method(spec, scene))
            row.setdefault("eval_warm", []).append(time.perf_counter() - t0)
        del again
    import jax

    for row in rows:
        row["cold"] = t_import + t_read + t_prep + row["eval_cold"]
        row["warm"] = min(p + e for p, e in zip(warm_prep, row.get("eval_warm", []))) if warm_prep else None
        row["prepare_cold"], row["prepare_warm"] = t_prep, min(warm_prep) if warm_prep else None
    return {"rows": rows, "import": t_import, "peak_mib": _peak_mib(), "x64": bool(jax.config.jax_enable_x64)}


def _worker_radiance(req: dict, t_start: float) -> dict:
    from ..export import run_radiance

    times, lux = [], None
    for _ in range(int(req.get("repeats", 1))):
        values, seconds = run_radiance(req["folder"], **req["settings"])
        times.append(seconds)
        lux = values if lux is None else lux
    return {"lux": np.asarray(lux).tolist(), "times": times,
            "peak_mib": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0}


def _worker_radiance_rays(req: dict, t_start: float) -> dict:
    """rtrace over rays (origin, direction), luminance of what each sees, cd/m²."""
    from ..export import _radiance_env, _radiance_options

    folder = req["folder"]
    env = _radiance_env()
    opts = _radiance_options(req["settings"])
    times, lum = [], None
    for _ in range(int(req.get("repeats", 1))):
        t0 = time.perf_counter()
        subprocess.run(["sh", "-c", "oconv scene.rad > scene.oct"], cwd=folder, env=env, check=True, capture_output=True)
        with open(os.path.join(folder, req["rays"])) as fin:
            proc = subprocess.run(["sh", "-c", f"rtrace -h {opts} scene.oct"], cwd=folder, env=env, stdin=fin,
                                  capture_output=True, text=True)
        times.append(time.perf_counter() - t0)
        if proc.returncode != 0:
            raise InternalError(f"rtrace failed: {proc.stderr[-1000:]}")
        rgb = np.array([[float(x) for x in line.split()[:3]] for line in proc.stdout.splitlines() if line.strip()])
        lum = 179.0 * rgb @ np.array(_RADIANCE_Y) if lum is None else lum
    return {"lux": np.asarray(lum).tolist(), "times": times,
            "peak_mib": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0}


def _worker_mitsuba(req: dict, t_start: float) -> dict:
    from ..export import run_mitsuba

    _reset_peak()
    times, lux = [], None
    for _ in range(int(req.get("repeats", 1))):
        t0 = time.perf_counter()  # the first call also imports mitsuba and sets the variant
        values, _ = run_mitsuba(req["xml"], int(req["spp"]), variant=req.get("variant", "scalar_rgb"))
        times.append(time.perf_counter() - t0)
        lux = values if lux is None else lux
    return {"lux": np.asarray(lux).tolist(), "times": times, "peak_mib": _peak_mib()}


def _worker_mitsuba_image(req: dict, t_start: float) -> dict:
    _reset_peak()
    times = []
    for rep in range(int(req.get("repeats", 1))):
        t0 = time.perf_counter()
        import mitsuba as mi

        mi.set_variant(req["variant"])
        scene = mi.load_file(req["xml"])
        img = np.asarray(mi.render(scene, spp=int(req["spp"]), seed=rep), dtype=np.float64)
        times.append(time.perf_counter() - t0)
        if rep == 0:
            np.save(req["image"], img[..., :3] @ np.array(_MITSUBA_Y))
    return {"times": times, "peak_mib": _peak_mib()}


def _worker_render(req: dict, t_start: float) -> dict:
    from ..pipeline import render_scene

    t_import = time.perf_counter() - t_start
    _reset_peak()
    times = []
    for rep in range(int(req.get("repeats", 1))):
        t0 = time.perf_counter()
        scene = load_scene(req["scene"])
        if req.get("width") is not None:
            scene = _with_width(scene, req["width"])
        pic = render_scene(scene, samples=req.get("samples"))
        times.append(time.perf_counter() - t0)
        if rep == 0:
            np.savez(req["image"], luminance=pic.luminance, illuminance=pic.illuminance, face_id=pic.face_id)
    return {"times": times, "import": t_import, "peak_mib": _peak_mib()}


def _worker_w4(req: dict, t_start: float) -> dict:
    """Workload W4 inside one process: prepare once, evaluate once per reflectance set."""
    import jax.numpy as jnp

    scene = load_scene(req["scene"])
    t0 = time.perf_counter()
    prepared = prepare(scene, dtype=jnp.float32 if req.get("float32") else None, warm_start=bool(req.get("warm_start")))
    t_prep = time.perf_counter() - t0
    rhos = req["reflectances"]
    times, lux, bounces = [], [], []
    for rho in rhos:
        t0 = time.perf_counter()
        r = evaluate(prepared, reflectance=rho)
        times.append(time.perf_counter() - t0)
        lux.append(r.sensor_total.tolist())
        bounces.append(r.bounces)
    # the reuse must not change the answer: the last set from scratch
    fresh = evaluate(prepare(scene.with_reflectances(rhos[-1])))
    check = float(np.max(np.abs(fresh.sensor_total - np.asarray(lux[-1])) / np.maximum(np.abs(fresh.sensor_total), 1e-300)))
    return {"prepare": t_prep, "times": times, "lux": lux, "check_rel": check, "seconds": dict(prepared.seconds),
            "bounces": bounces, "mesh_points": int(prepared.mesh.n), "form_factors": r.operator_kind}


_WORKERS: dict[str, Callable[[dict, float], dict]] = {
    "nishita": _worker_nishita,
    "radiance": _worker_radiance,
    "radiance_rays": _worker_radiance_rays,
    "mitsuba": _worker_mitsuba,
    "mitsuba_image": _worker_mitsuba_image,
    "render": _worker_render,
    "w4": _worker_w4,
}


def _worker(kind: str, request: str, response: str, t_start: float) -> None:
    """Entry point of a worker process (see `_spawn`)."""
    with open(request) as fh:
        req = json.load(fh)
    out = _WORKERS[kind](req, t_start)
    with open(response, "w") as fh:
        json.dump(out, fh)


def _spawn(kind: str, req: dict, *, x64: bool = True, timeout: float = 1800.0, env: dict | None = None) -> dict:
    """Run one measurement in a fresh Python process; its JSON answer.

    The process starts its clock before importing nishita_jax (and with it
    JAX), so that a cold time includes the imports and compilation.
    """
    with tempfile.TemporaryDirectory(prefix="nj-bench-") as tmp:
        rq, rs = os.path.join(tmp, "request.json"), os.path.join(tmp, "response.json")
        with open(rq, "w") as fh:
            json.dump(req, fh)
        code = ("import time; t0 = time.perf_counter(); import nishita_jax.bench as b; "
                f"b._worker({kind!r}, {rq!r}, {rs!r}, t0)")
        full_env = {**os.environ, "NISHITA_JAX_X64": "1" if x64 else "0", "JAX_PLATFORMS": os.environ.get("JAX_PLATFORMS", "cpu")}
        full_env.pop("JAX_ENABLE_X64", None)
        full_env.update(env or {})
        try:
            proc = subprocess.run([sys.executable, "-c", code], env=full_env, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            raise InternalError(f"{kind} worker ran past {timeout:.0f} s") from None
        if proc.returncode != 0 or not os.path.exists(rs):
            raise InternalError(f"{kind} worker failed (exit {proc.returncode}): {proc.stderr.strip()[-1500:]}")
        with open(rs) as fh:
            return json.load(fh)


def _llvm_env() -> dict:
    if "DRJIT_LIBLLVM_PATH" in os.environ:
        return {}
    return {"DRJIT_LIBLLVM_PATH": _LLVM} if os.path.exists(_LLVM) else {}


def _mitsuba_image_variant() -> str:
    return "llvm_ad_rgb" if (os.environ.get("DRJIT_LIBLLVM_PATH") or os.path.exists(_LLVM)) else "scalar_rgb"


def peers_available() -> dict[str, bool]:
    """Which peers can run here: Radiance (rtrace on PATH or pyradiance) and Mitsuba 3."""
    out = {}
    try:
        from ..export import _radiance_env

        _radiance_env()
        out["radiance"] = True
    except ImportError:
        out["radiance"] = False
    try:
        import importlib.util

        out["mitsuba"] = importlib.util.find_spec("mitsuba") is not None
    except (ImportError, ValueError):
        out["mitsuba"] = False
    return out
